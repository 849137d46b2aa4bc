"""Write the code deps of dvc.yaml: each stage's import closure, found statically.

    python -m stages.dvcyaml            # rewrite dvc.yaml's code deps
    python -m stages.dvcyaml --check    # exit 1, naming the stages, while dvc.yaml differs

A stage's code deps are the project files (under ``stages/`` and ``src/mmdelm/``) that running
its ``cmd`` (``python -m stages.<name>``) imports: its module and everything it imports, at the
top or inside a function (a lazy import runs too), with the ``__init__.py`` of every package on
the way (``import mmdelm.models.linalg`` runs ``mmdelm/__init__.py`` and
``mmdelm/models/__init__.py``). Only the code deps are rewritten; the data deps, outs and params
stay as written. Imports by computed name (``importlib``, ``__import__``, Hydra's
``instantiate``) cannot be followed statically: a file in a closure that uses one is an error,
but for the two homes of such imports (:data:`DYNAMIC_IMPORT_HOMES`): :mod:`mmdelm.models.spec`,
which builds a model from the ``_target_`` of its config and refuses any outside
``mmdelm.models``, and :mod:`mmdelm.models._base`, which looks a model file's class up in the
modules of ``mmdelm.models``. A stage whose closure holds either depends on the whole folder
``src/mmdelm/models/`` instead of its files, so a model a user adds there (a new file, no other
edit) is a code dep of every stage that may build or load it.
tests/stages/test_dvc_deps.py fails while dvc.yaml differs from what this writes, and checks each
stage's params against the config keys its module reads (:func:`config_reads`).
"""

from __future__ import annotations

import ast
import functools
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import yaml

from mmdelm.io import atomic_path

ROOT = Path(__file__).resolve().parent.parent
#: Where each top-level project package lives; imports of anything else are not the project's.
PACKAGES = {"stages": ROOT / "stages", "mmdelm": ROOT / "src" / "mmdelm"}
#: Calls that import a module named at run time (what the closure cannot follow).
DYNAMIC_IMPORTS = frozenset({"import_module", "__import__", "instantiate", "spec_from_file_location"})
#: Files that may import by computed name -> the folder every such import stays in (a stage
#: whose closure holds the file depends on that folder whole).
DYNAMIC_IMPORT_HOMES = {
    # a model's class from its config's _target_ (refused outside mmdelm.models)
    ROOT / "src" / "mmdelm" / "models" / "spec.py": ROOT / "src" / "mmdelm" / "models",
    # a model file's class, looked up in the modules of mmdelm.models (a user's model)
    ROOT / "src" / "mmdelm" / "models" / "_base.py": ROOT / "src" / "mmdelm" / "models",
}
DVC_YAML = ROOT / "dvc.yaml"
STAGE_CMD = re.compile(r"^python -m ([\w.]+)")
CODE_DEP = re.compile(r"^ {6}- (?:stages|src)/\S+\s*(?:#.*)?$")
GENERATED = "      # code: the import closure of its cmd (python -m stages.dvcyaml writes these)\n"


def module_file(module: str, packages: dict[str, Path] = PACKAGES) -> Path | None:
    """The file of a project module (``x/y.py`` or ``x/y/__init__.py``), None when it is not one.
    ``packages``: each top-level package's folder."""
    top, *rest = module.split(".")
    if top not in packages:
        return None
    base = packages[top].joinpath(*rest)
    for path in (base / "__init__.py", base.with_suffix(".py")):
        if path.is_file():
            return path
    return None


def _with_packages(module: str) -> list[str]:
    """``a.b.c`` -> ``a``, ``a.b``, ``a.b.c``: importing a module runs every package above it."""
    parts = module.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts) + 1)]


def _module_name(path: Path, packages: dict[str, Path]) -> str:
    top, root = next((top, root) for top, root in packages.items() if path.is_relative_to(root))
    parts = [top, *path.relative_to(root).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _called_name(call: ast.Call) -> str | None:
    func = call.func
    return func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else None


def imported_modules(path: Path, packages: dict[str, Path] = PACKAGES) -> set[str]:
    """Every module an ``import`` or ``from ... import`` anywhere in ``path`` may load (relative
    imports resolved; for ``from m import x`` both ``m`` and ``m.x``, which is a module or not).
    ValueError naming the file and line of an import by computed name."""
    name = _module_name(path, packages)
    return _imports(path, path.stat().st_mtime_ns, name if path.name == "__init__.py" else name.rpartition(".")[0])


@functools.lru_cache(maxsize=None)
def _imports(path: Path, mtime_ns: int, package: str) -> frozenset[str]:
    """:func:`imported_modules` of ``path`` in ``package`` (cached while the file is unchanged:
    every stage's closure parses the same library files)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
        elif (isinstance(node, ast.Call) and _called_name(node) in DYNAMIC_IMPORTS
              and path not in DYNAMIC_IMPORT_HOMES):
            raise ValueError(f"{path}:{node.lineno}: {_called_name(node)}() imports by a name computed at run "
                             "time, which stages.dvcyaml cannot follow; import the module by name")
    return frozenset(found)


def import_closure(module: str, packages: dict[str, Path] = PACKAGES) -> list[Path]:
    """The project files that ``python -m <module>`` imports, sorted (see the module docstring);
    ``packages``: the folder of each top-level project package (others are not followed)."""
    todo, seen, files = _with_packages(module), set(), set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        path = module_file(name, packages)
        if path is None:
            continue
        files.add(path)
        for imported in imported_modules(path, packages):
            todo.extend(_with_packages(imported))
    return sorted(files)


#: The name every stage gives its config (``run(cfg)``).
CONFIG = "cfg"


@dataclass(frozen=True)
class ConfigRead:
    """One read of the config in a stage module: ``key`` dotted (``"sweep.lam"``; ``"model"`` for
    a whole group, ``""`` for the whole config) and ``reader``, the dotted name of the call the
    node is handed to (through ``to_dict``; ``"PatchSettings.from_config"``), or None."""

    key: str
    reader: str | None = None


def _dotted(node: ast.expr) -> str | None:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        base = _dotted(node.value)
        return f"{base}.{node.attr}" if base else None
    return None


def _chain(node: ast.expr, aliases: dict[str, list[str]]) -> list[str] | None:
    """The config keys of ``cfg.a["b"].c`` (None when ``node`` is not rooted at the config)."""
    if isinstance(node, ast.Name):
        return [] if node.id == CONFIG else aliases.get(node.id)
    if isinstance(node, ast.Attribute):
        base = _chain(node.value, aliases)
        return None if base is None else [*base, node.attr]
    if isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Constant) and isinstance(node.slice.value, str):
        base = _chain(node.value, aliases)
        return None if base is None else [*base, node.slice.value]
    return None


def config_reads(path: Path) -> set[ConfigRead]:
    """Every read of the config in a stage module, found statically: the longest key chain of
    each expression rooted at ``cfg`` or at a local alias of a node (``s = cfg.sweep``), a method
    call or an index ending it. A bare ``cfg`` handed to a function of the same module is not a
    read (that function's body is analysed)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    parents = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
    local = {n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}
    aliases: dict[str, list[str]] = {}
    alias_values = set()
    for node in ast.walk(tree):
        if (isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name)
                and not isinstance(node.value, ast.Name)):
            keys = _chain(node.value, {})
            if keys is not None:
                aliases[node.targets[0].id] = keys
                alias_values.add(node.value)
    found = set()
    for node in ast.walk(tree):
        if not isinstance(node, ast.Name) or node.id not in (CONFIG, *aliases) or not isinstance(node.ctx, ast.Load):
            continue
        top = node
        while (isinstance(parents.get(top), (ast.Attribute, ast.Subscript))
               and _chain(parents[top], aliases) is not None):
            top = parents[top]
        if top in alias_values:
            continue
        keys = _chain(top, aliases)
        parent = parents.get(top)
        if isinstance(parent, ast.Call) and parent.func is top and isinstance(top, ast.Attribute):  # cfg.x.items()
            keys, top, parent = keys[:-1], top.value, parents.get(top.value)
        if isinstance(parent, ast.Call) and _dotted(parent.func) == "to_dict":
            top, parent = parent, parents.get(parent)
        reader = _dotted(parent.func) if isinstance(parent, ast.Call) and parent.func is not top else None
        if not keys and node.id == CONFIG and reader in local:
            continue
        found.add(ConfigRead(".".join(keys), reader))
    return found


def stage_module(cmd: str) -> str | None:
    """The module a dvc.yaml ``cmd`` runs (``python -m stages.cv ...`` -> ``stages.cv``)."""
    match = STAGE_CMD.match(cmd)
    return match.group(1) if match else None


def code_deps(module: str) -> list[str]:
    """The code deps of a stage running ``module``: its closure's files relative to the
    repository root, the stages' own package (``stages/``) first; the files of a folder of
    :data:`DYNAMIC_IMPORT_HOMES` as that folder, where the closure holds its home."""
    closure = import_closure(module)
    folders = sorted({folder for home, folder in DYNAMIC_IMPORT_HOMES.items() if home in closure})
    kept = [path for path in closure if not any(path.is_relative_to(folder) for folder in folders)]
    deps = [path.relative_to(ROOT).as_posix() for path in [*kept, *folders]]
    return sorted(deps, key=lambda f: (not f.startswith("stages/"), f))


def render(text: str, source: Path = DVC_YAML) -> str:
    """``text`` (dvc.yaml, read from ``source``) with each stage's code deps replaced by
    :func:`code_deps`, first in its ``deps``; every other line is kept as written. ValueError
    naming ``source`` for a stage without ``deps`` or whose ``cmd`` is not ``python -m``."""
    stages = yaml.safe_load(text)["stages"]
    missing = [name for name, stage in stages.items() if "deps" not in stage]
    if missing:
        raise ValueError(f"{source}: stage(s) {', '.join(missing)} have no deps (each lists at least its code)")
    lines = text.splitlines(keepends=True)
    out: list[str] = []
    stage = None
    i = 0
    while i < len(lines):
        line = lines[i]
        head = re.match(r"^  (\w+):\s*$", line)
        if head:
            stage = head.group(1)
        out.append(line)
        i += 1
        if stage in stages and line == "    deps:\n":
            kept = []
            while i < len(lines) and lines[i].startswith("      "):
                if lines[i] != GENERATED and not CODE_DEP.match(lines[i]):
                    kept.append(lines[i])
                i += 1
            cmd = stages[stage]["cmd"]
            if stage_module(cmd) is None:
                raise ValueError(f"{source}: stage {stage}: cmd {cmd!r} is not `python -m <module> ...`")
            out += [GENERATED, *(f"      - {dep}\n" for dep in code_deps(stage_module(cmd))), *kept]
    return "".join(out)


def main(argv: list[str], dvc_yaml: Path = DVC_YAML) -> int:
    """Rewrite ``dvc_yaml``'s code deps (``argv == []``) or only compare (``["--check"]``: 1 and a
    line naming the stages while they differ); the exit status."""
    if argv not in ([], ["--check"]):
        sys.exit(f"usage: python -m stages.dvcyaml [--check] (got {' '.join(argv)})")
    text = dvc_yaml.read_text(encoding="utf-8")
    try:
        new = render(text, dvc_yaml)
    except (ValueError, yaml.YAMLError) as error:
        sys.exit(f"{dvc_yaml}: {error}" if isinstance(error, yaml.YAMLError) else str(error))
    if new == text:
        return 0
    if argv:
        old, now = yaml.safe_load(text)["stages"], yaml.safe_load(new)["stages"]
        stale = [name for name in now if now[name]["deps"] != old[name]["deps"]]
        print(f"{dvc_yaml}: the code deps of {', '.join(stale) or 'its stages'} differ from their import "
              "closures; run `python -m stages.dvcyaml`", file=sys.stderr)
        return 1
    with atomic_path(dvc_yaml) as tmp:
        tmp.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
