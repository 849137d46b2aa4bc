"""The synthetic dataset is the same bytes on every machine (docs/method.md, "Synthetic data"):
a small set generated under each CPU dispatch setting below (glibc's libm variants, numpy's
SIMD targets, OpenCV's SIMD paths and IPP) must hash, file by file, to the digests committed in
``tests/data/synthetic_bytes.json``.

A deliberate change of the generator's output changes the digests: regenerate them with
``PYTHONPATH=src:. python -m tests.synthetic.test_synthetic_bytes > tests/data/synthetic_bytes.json``.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import pytest

from mmdelm.synthetic import SyntheticConfig, generate_dataset
from tests.helpers import ROOT

REFERENCE = ROOT / "tests" / "data" / "synthetic_bytes.json"
# Two objects of one session (a labelled bottle, a transparent Frisbee) on a cloth table (its
# texture takes sines of whole images), one image each. TIFF depth only: a point cloud is exact
# arithmetic and printf of the same depth and colours, and writing it would take most of the time.
CONFIG = SyntheticConfig(n_objects=2, images_per_object=1.0, seed=29, foam_table_fraction=0.0)


def file_digests(root: Path) -> dict[str, str]:
    """Relative posix path -> sha256 of every file under ``root``."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _numpy_targets() -> str:
    """numpy's SIMD dispatch targets that this CPU runs (NPY_DISABLE_CPU_FEATURES wants exact names)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    return " ".join(t for t in __cpu_dispatch__ if __cpu_features__.get(t))


def _opencv_targets() -> str:
    """OpenCV's dispatched features that this CPU runs: ``*NAME`` without ``?`` in its feature line."""
    return ",".join(t[1:] for t in cv2.getCPUFeaturesLine().split() if t.startswith("*") and not t.endswith("?"))


SETTINGS = {
    "glibc libm without AVX-512/AVX2/FMA/AVX": lambda: {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX512F,-AVX2,-FMA,-AVX"},
    "numpy without its SIMD dispatch": lambda: {"NPY_DISABLE_CPU_FEATURES": _numpy_targets()},
    "OpenCV without SIMD dispatch and IPP": lambda: {"OPENCV_CPU_DISABLE": _opencv_targets(), "OPENCV_IPP": "disabled"},
}


def _compare(found: dict[str, str], setting: str) -> None:
    expected = json.loads(REFERENCE.read_text())
    differ = sorted(k for k in set(found) | set(expected) if found.get(k) != expected.get(k))
    assert not differ, f"{setting}: {len(differ)} of {len(expected)} files differ from {REFERENCE.name}: {differ}"


def test_default_dispatch_gives_committed_bytes(tmp_path: Path) -> None:
    generate_dataset(tmp_path / "raw", CONFIG, progress=False, workers=1)
    _compare(file_digests(tmp_path / "raw"), "default dispatch")


@pytest.mark.slow  # a fresh interpreter and a generation per setting: ~4 s each
@pytest.mark.parametrize("setting", sorted(SETTINGS))
def test_other_dispatch_gives_committed_bytes(setting: str) -> None:
    env = SETTINGS[setting]()
    if not all(env.values()):
        pytest.skip(f"{setting}: nothing to disable on this CPU")
    path = os.pathsep.join([str(ROOT / "src"), str(ROOT), os.environ.get("PYTHONPATH", "")])
    done = subprocess.run([sys.executable, "-m", "tests.synthetic.test_synthetic_bytes"], cwd=ROOT, capture_output=True,
                          text=True, env={**os.environ, **env, "PYTHONPATH": path}, timeout=300)
    assert done.returncode == 0, done.stderr
    _compare(json.loads(done.stdout), setting)


if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as tmp:
        generate_dataset(Path(tmp) / "raw", CONFIG, progress=False, workers=1)
        print(json.dumps(file_digests(Path(tmp) / "raw"), indent=1, sort_keys=True))
