"""dvc.yaml declares what each stage runs and reads: its code deps are the import closure of the
module its cmd runs (stages.dvcyaml), its params exactly the config keys that module reads."""

from __future__ import annotations

import ast
import dataclasses
import importlib
import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml

from mmdelm.report.index import CONFIG_GROUPS
from stages import dvcyaml
from tests.helpers import PATH_VAR, ROOT

STAGES = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
CONFIG = yaml.safe_load((ROOT / "params.yaml").read_text())
#: A dvc.yaml param templated on another key: ``models.${sweep.model}``.
TEMPLATE = re.compile(r"\$\{([\w.]+)\}")
#: ``paths`` a stage reads that are not results: where downloads are cached between runs.
NOT_ARTIFACTS = {"download_cache"}


def test_dvc_yaml_code_deps_are_the_import_closures():
    text = (ROOT / "dvc.yaml").read_text()
    assert dvcyaml.render(text) == text, "dvc.yaml's code deps are stale: run `python -m stages.dvcyaml`"


def test_check_names_the_stage_whose_dep_is_missing_and_rewrite_restores_it(tmp_path, capsys):
    text = (ROOT / "dvc.yaml").read_text()
    dropped = text.replace("      - src/mmdelm/evaluation/splits.py\n", "", 1)  # the first: splits'
    extra = dropped.replace("      - stages/cv.py\n", "      - stages/cv.py\n      - src/mmdelm/predict.py\n", 1)
    path = tmp_path / "dvc.yaml"
    path.write_text(extra)
    assert dvcyaml.main(["--check"], path) == 1
    assert capsys.readouterr().err.startswith(f"{path}: the code deps of splits, cv differ")
    assert path.read_text() == extra  # --check writes nothing
    assert dvcyaml.main([], path) == 0
    assert path.read_text() == text and [p.name for p in tmp_path.iterdir()] == ["dvc.yaml"]


def test_a_stage_without_python_cmd_or_deps_is_one_line_naming_the_file(tmp_path):
    path = tmp_path / "dvc.yaml"
    path.write_text("stages:\n  a:\n    cmd: ./run.sh\n    deps:\n      - x\n")
    with pytest.raises(SystemExit, match=rf"^{path}: stage a: cmd './run.sh' is not `python -m"):
        dvcyaml.main([], path)
    path.write_text("stages:\n  a:\n    cmd: python -m stages.cv\n")
    with pytest.raises(SystemExit, match=rf"^{path}: stage\(s\) a have no deps"):
        dvcyaml.main([], path)


def write(root: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(textwrap.dedent(text))


def test_import_closure_follows_lazy_relative_and_package_imports(tmp_path):
    write(tmp_path, {
        "st/__init__.py": "import lib\n",
        "st/run.py": "import numpy\nfrom st import _app\n\ndef run():\n    from lib.b.c import f\n",
        "st/_app.py": "",
        "st/unused.py": "",
        "lib/__init__.py": "",
        "lib/b/__init__.py": "from . import d\n",
        "lib/b/c.py": "from ..e import g\n",
        "lib/b/d.py": "",
        "lib/e.py": "def g(): pass\n",
        "lib/unused.py": "",
    })
    packages = {"st": tmp_path / "st", "lib": tmp_path / "lib"}
    closure = [p.relative_to(tmp_path).as_posix() for p in dvcyaml.import_closure("st.run", packages)]
    assert closure == ["lib/__init__.py", "lib/b/__init__.py", "lib/b/c.py", "lib/b/d.py", "lib/e.py",
                       "st/__init__.py", "st/_app.py", "st/run.py"]


def test_an_import_by_computed_name_is_an_error_naming_file_and_line(tmp_path):
    write(tmp_path, {"st/__init__.py": "", "st/run.py": "import importlib\n\nimportlib.import_module('st.x')\n"})
    with pytest.raises(ValueError, match=rf"^{tmp_path / 'st' / 'run.py'}:3: import_module\(\) imports by a name"):
        dvcyaml.import_closure("st.run", {"st": tmp_path / "st"})


def test_the_static_closure_covers_what_running_each_stage_imports():
    # each stage imported in a fork of one process that has the third-party libraries loaded
    script = textwrap.dedent("""
        import json, os, sys
        import mmdelm, cv2, hydra, matplotlib.pyplot, numpy, omegaconf, pandas, scipy.linalg, tifffile, tqdm
        for module in sys.argv[1:]:
            pid = os.fork()
            if pid == 0:
                __import__(module)
                files = [m.__file__ for m in list(sys.modules.values()) if getattr(m, "__file__", None)]
                print(json.dumps([module, files]), flush=True)
                os._exit(0)
            assert os.waitpid(pid, 0)[1] == 0, module
    """)
    modules = [dvcyaml.stage_module(s["cmd"]) for s in STAGES.values()]
    done = subprocess.run([sys.executable, "-c", script, *modules], cwd=ROOT, capture_output=True, text=True,
                          timeout=120, env={**os.environ, "PYTHONPATH": f"{ROOT / 'src'}:{ROOT}", "MPLBACKEND": "Agg"})
    assert done.returncode == 0, done.stderr
    loaded = dict(json.loads(line) for line in done.stdout.splitlines())
    roots = tuple(str(p) for p in dvcyaml.PACKAGES.values())
    for module in modules:
        ran = {Path(f) for f in loaded[module] if f.startswith(roots)}
        assert ran and ran <= set(dvcyaml.import_closure(module)), (module, ran - set(dvcyaml.import_closure(module)))


def value(key: str):
    """The params.yaml value at dotted ``key``."""
    node = CONFIG
    for part in key.split("."):
        node = node[part]
    return node


def leaves(key: str) -> set[str]:
    """The leaf keys of params.yaml under dotted ``key`` (a list is one leaf; ``${x}`` in it is
    the value of ``x``, as DVC's templating reads it)."""
    key = TEMPLATE.sub(lambda m: str(value(m.group(1))), key)
    node = value(key)
    if not isinstance(node, dict):
        return {key}
    return {leaf for k in node for leaf in leaves(f"{key}.{k}")}


def one_model_keys(module: str) -> set[str]:
    """The config keys that name the models a stage module builds with ``one_model`` (its third
    argument, a literal)."""
    tree = ast.parse(dvcyaml.module_file(module).read_text())
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and dvcyaml._called_name(n) == "one_model"]
    assert all(len(c.args) == 3 and isinstance(c.args[2], ast.Constant) for c in calls), module
    return {c.args[2].value for c in calls}


def read_keys(stage: str) -> set[str]:
    """The leaf params a stage's module reads (paths aside): what a node it hands on is read for
    (``models`` whole by ``all_models``, one model's node by ``one_model``, the fields of a
    ``from_config`` dataclass, index.md's groups)."""
    module = dvcyaml.stage_module(STAGES[stage]["cmd"])
    keys: set[str] = set()
    for read in dvcyaml.config_reads(dvcyaml.module_file(module)):
        if read.key == "":
            assert read.reader == "index_markdown", f"{module} hands the whole config to {read.reader}"
            keys |= {leaf for group in CONFIG_GROUPS for leaf in leaves(group)}
        elif read.key == "models" and read.reader == "one_model":  # one_model(cfg.models, <name>, "<key>")
            for key in one_model_keys(module):
                keys |= leaves(f"models.{value(key)}")
        elif read.reader and read.reader.endswith(".from_config"):
            settings = getattr(importlib.import_module(module), read.reader.split(".")[0])
            keys |= {leaf for f in dataclasses.fields(settings) for leaf in leaves(f"{read.key}.{f.name}")}
        elif not read.key.startswith("paths."):
            keys |= leaves(read.key)
    return keys


@pytest.mark.parametrize("stage", list(STAGES))
def test_stage_params_are_exactly_the_keys_it_reads(stage):
    # the reads are found by the config's name: a stage naming it otherwise would read nothing
    tree = ast.parse(dvcyaml.module_file(dvcyaml.stage_module(STAGES[stage]["cmd"])).read_text())
    runs = [f.args.args[0].arg for f in tree.body if isinstance(f, ast.FunctionDef) and f.name == "run"]
    assert runs == [dvcyaml.CONFIG], f"{stage}: no run({dvcyaml.CONFIG}) function"
    listed = {leaf for param in STAGES[stage].get("params", []) for leaf in leaves(param)}
    reads = read_keys(stage)
    assert listed == reads, (f"dvc.yaml {stage} params: missing {sorted(reads - listed)}, "
                             f"not read {sorted(listed - reads)}")


@pytest.mark.parametrize("stage", list(STAGES))
def test_every_path_a_stage_reads_is_a_dep_or_an_out(stage):
    module = dvcyaml.module_file(dvcyaml.stage_module(STAGES[stage]["cmd"]))
    read = {r.key.split(".")[1] for r in dvcyaml.config_reads(module) if r.key.startswith("paths.")}
    entries = [next(iter(e)) if isinstance(e, dict) else e
               for kind in ("deps", "outs", "metrics") for e in STAGES[stage].get(kind, [])]
    declared = {m.group(1) for e in entries for m in PATH_VAR.finditer(e)}
    assert read - NOT_ARTIFACTS <= declared, f"{stage} reads paths {sorted(read - NOT_ARTIFACTS - declared)}"


def test_config_reads_resolve_aliases_methods_and_readers(tmp_path):
    write(tmp_path, {"st/run.py": """
        def helper(cfg):
            return cfg.a.x

        def run(cfg):
            s = cfg.b
            first = cfg.c.items[0]
            helper(cfg)
            Settings.from_config(to_dict(s))
            for k in cfg.d.keys():
                print(cfg["e"].y, s.z, first)
    """})
    reads = dvcyaml.config_reads(tmp_path / "st" / "run.py")
    assert reads == {dvcyaml.ConfigRead("a.x"), dvcyaml.ConfigRead("b", "Settings.from_config"),
                     dvcyaml.ConfigRead("c.items"), dvcyaml.ConfigRead("d"), dvcyaml.ConfigRead("e.y", "print"),
                     dvcyaml.ConfigRead("b.z", "print")}


def test_stages_that_build_or_load_models_depend_on_the_whole_models_folder():
    # a model a user adds to src/mmdelm/models/ (a new file, nothing else edited) is then a code dep
    # of every stage that builds one from the config (spec.py) or loads a model file (_base.py)
    models = dvcyaml.ROOT / "src" / "mmdelm" / "models"
    for name, stage in STAGES.items():
        deps = stage["deps"]
        closure = dvcyaml.import_closure(dvcyaml.stage_module(stage["cmd"]))
        builds = models / "spec.py" in closure or models / "_base.py" in closure
        assert ("src/mmdelm/models" in deps) == builds, name
        if builds:
            assert not [d for d in deps if d.startswith("src/mmdelm/models/")], name
    assert {"cv", "sweep", "regime", "detection", "ship"} <= {
        n for n, s in STAGES.items() if "src/mmdelm/models" in s["deps"]}
    assert "src/mmdelm/models" not in STAGES["download"]["deps"]
