"""Plain helpers shared by the test modules (constants, data builders, config composition);
fixtures live in conftest.py. A test module imports from here, never from another test module."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from mmdelm.data.cornell import read_rectangles
from mmdelm.features.dataset import PatchSet
from mmdelm.models import DeepELM

ROOT = Path(__file__).resolve().parent.parent
#: Real Cornell files vendored in the repository (provenance in their SOURCES.md); the same
#: folder as ``paths.cornell_real`` in conf/paths/default.yaml.
REAL_DIR = ROOT / "tests" / "data" / "cornell-real"
PATH_VAR = re.compile(r"\$\{paths\.(\w+)\}")


def compose_conf(overrides: list[str] | None = None) -> dict:
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=overrides or [])
    return OmegaConf.to_container(cfg, resolve=True)


def stage_paths(stage: dict, kinds: tuple[str, ...], paths) -> list[str]:
    """A dvc.yaml stage's entries of ``kinds`` ("deps", "outs", "metrics", "plots"), with
    ``${paths.<key>}`` replaced by ``paths[key]``."""
    entries = [e for kind in kinds for e in stage.get(kind, [])]
    names = [next(iter(e)) if isinstance(e, dict) else e for e in entries]
    return [PATH_VAR.sub(lambda m: str(paths[m.group(1)]), name) for name in names]


def small_patches(n: int = 160, seed: int = 0) -> PatchSet:
    """Rectangles whose label depends on both modalities (so every model has signal)."""
    rng = np.random.default_rng(seed)
    x_rgb = rng.normal(size=(n, 1728)).astype(np.float32)
    x_depth = rng.normal(size=(n, 576)).astype(np.float32)
    label = ((x_rgb[:, :50].sum(1) + x_depth[:, :50].sum(1)) > 0).astype(np.int8)
    image_id = np.repeat(np.arange(n // 4), 4).astype(np.int32)
    return PatchSet(x_rgb, x_depth, np.ones((n, 576), bool), label, image_id, image_id // 2,
                    np.zeros((n, 4, 2), np.float32))


#: A tiny model config: the tests fit in well under a second.
TINY = ["common.n_hidden=24", "common.lam=10", "models.mm_delm.k1=1", "models.mm_delm.k2=1", "common.n_layers=2",
        "scorer.prune_n_hidden=16", "scorer.prefilter_n_hidden=16", "scorer.ranker.n_hidden=16",
        "detect.cascade_keep=1000"]  # (the tiny pruning model ranks at random: the ranker needs positives)
#: ... and without the ranker, for tests of the ship stage that have no images to mine.
NO_RANKER = "scorer.ranker=null"


def tiny_model(patches: PatchSet) -> DeepELM:
    return DeepELM(n_hidden=16, n_layers=1, random_state=0).fit(patches.x_depth, patches.label)


def rewrite_meta(source: Path, target: Path, **changes) -> None:
    """Copy the model file ``source`` to ``target`` with keys of its ``__meta__`` changed."""
    with np.load(source) as z:
        doc = json.loads(str(z["__meta__"][()]))
        arrays = {k: z[k] for k in z.files if k != "__meta__"}
    doc.update(changes)
    with open(target, "wb") as fh:
        np.savez(fh, __meta__=np.array(json.dumps(doc)), **arrays)


def compose_cfg(tmp_path: Path, overrides: list[str] = ()):
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        return compose("config", overrides=[
            f"paths.data={tmp_path}/data", f"paths.metrics={tmp_path}/metrics",
            # ++: the entry proposed for conf/paths/default.yaml, set whether it is there yet or not
            f"++paths.model={tmp_path}/data/model", *TINY, *overrides,
        ])


def ship_inputs(cfg, tmp_path: Path, images: bool = False) -> PatchSet:
    """The ship stage's inputs: the patch artifact (:func:`small_patches`) and
    metrics/download.json. With ``images``, also ``paths.raw`` holding the real pcd0100, to
    which the positive rectangles then belong, with its labelled rectangles' corners (cycled):
    the images the ranker mines."""
    patches = small_patches()
    if images:
        raw = Path(cfg.paths.raw)
        raw.mkdir(parents=True)
        for suffix in ("r.png", "d.tiff", "cpos.txt"):
            shutil.copy(REAL_DIR / f"pcd0100{suffix}", raw)
        truths = read_rectangles(raw / "pcd0100cpos.txt")
        positive = np.flatnonzero(patches.label == 1)
        image_id, corners = patches.image_id.copy(), patches.corners.copy()
        image_id[positive] = 100
        corners[positive] = truths[np.arange(positive.size) % len(truths)]
        patches = dataclasses.replace(patches, image_id=image_id, corners=corners)
    patches.save(cfg.paths.patches)
    (tmp_path / "metrics").mkdir(exist_ok=True)
    (tmp_path / "metrics" / "download.json").write_text(json.dumps({"source": "test", "counts": {"images": 40}}))
    return patches


def env() -> dict[str, str]:
    """The environment of a command run in a copy of the project: dvc.yaml's commands call
    `python`, so the interpreter running the tests comes first on PATH."""
    bin_dir = str(Path(sys.executable).parent)
    return dict(os.environ, PATH=bin_dir + os.pathsep + os.environ.get("PATH", ""), DVC_NO_ANALYTICS="1")


def sh(repo: Path, *args: str, timeout: float = 300) -> str:
    """Run a command in ``repo``; its stdout and stderr (fails the test on a non-zero exit)."""
    done = subprocess.run(args, cwd=repo, env=env(), capture_output=True, text=True, timeout=timeout)
    out = done.stdout + done.stderr
    assert done.returncode == 0, f"{' '.join(args)} failed:\n{out[-4000:]}"
    return out


def dvc(repo: Path, *args: str, timeout: float = 300) -> str:
    """``dvc <args>`` in ``repo`` (see :func:`sh`)."""
    return sh(repo, str(Path(sys.executable).parent / "dvc"), *args, timeout=timeout)


def copy_checkout(dest: Path) -> None:
    """The working tree's tracked and not-ignored files (so uncommitted work is tested too)."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT,
                           capture_output=True, check=True).stdout.decode().split("\0")
    for name in filter(None, files):
        if (ROOT / name).is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, dest / name)


#: Appended to conf/config.yaml of a copy of the project: a few images and 3 folds (a test adds
#: its own model and stage settings).
TINY_PROJECT = """
# tiny run (tests/helpers.py TINY_PROJECT)
data:
  synthetic:
    n_objects: 6
    images_per_object: 2.0
splits:
  n_folds: 3
scorer:
  ranker:
    n_hidden: 16
"""


def tiny_project(repo: Path, config: str) -> None:
    """A git repository of this project at ``repo``: the checkout (:func:`copy_checkout`) with
    ``config`` appended to conf/config.yaml and params.yaml composed from it, committed."""
    repo.mkdir()
    copy_checkout(repo)
    with open(repo / "conf" / "config.yaml", "a") as fh:
        fh.write(config)
    sh(repo, sys.executable, "-m", "stages.params")
    sh(repo, "git", "init", "-q", "-b", "main")
    sh(repo, "git", "config", "user.email", "test@example.com")
    sh(repo, "git", "config", "user.name", "test")
    sh(repo, "git", "add", "-A")
    sh(repo, "git", "commit", "-q", "-m", "tiny project")
