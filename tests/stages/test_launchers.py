"""Scale-out launchers: the shipped launcher configs run the single-model app for real.

submitit's local executor goes through the same submission path as SLURM; the Ray launcher runs
on a local Ray instance when the `ray` extra is installed (skipped otherwise, except where
MMDELM_REQUIRE_RAY=1, as CI sets it: there a missing extra fails).
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import tempfile

import pandas as pd
import pytest

from mmdelm.evaluation.splits import make_splits, save_splits
from tests.helpers import ROOT, small_patches


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("data")
    patches = small_patches(120)
    patches.save(path / "patches.npz")
    save_splits(path / "splits.npz", make_splits(patches.image_id, patches.object_id, patches.label, 3, 0))
    return path


def run_multirun(launcher: str, data_dir, sweep_dir, extra: list[str] = (), env: dict[str, str] | None = None) -> pd.DataFrame:
    cmd = [sys.executable, "-m", "stages.train", "-m", f"hydra/launcher={launcher}", *extra,
           f"hydra.sweep.dir={sweep_dir}", f"paths.data={data_dir}", "evaluate.splits=[image]",
           "common.n_hidden=20", "common.lam=1,1e4"]
    # this checkout's library first: a job unpickles mmdelm before `stages` can put src/ first, and an
    # editable install may point at another checkout
    env = dict(os.environ, **(env or {}), PYTHONPATH=os.pathsep.join([str(ROOT / "src"), str(ROOT)]))
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    out = sweep_dir / "results.csv"
    subprocess.run([sys.executable, "-m", "stages.collect", str(sweep_dir), "--out", str(out)],
                   cwd=ROOT, env=env, check=True, capture_output=True, timeout=120)
    return pd.read_csv(out)


@pytest.mark.slow
def test_submitit_local_executor(data_dir, tmp_path):
    table = run_multirun("submitit_local_jobs", data_dir, tmp_path / "multirun")
    assert len(table) == 2 * 3 and sorted(table["lambda"].unique()) == [1.0, 1e4]
    assert table["accuracy"].between(0, 1).all()


RAY_MISSING = "the `ray` extra is not installed (pip install -e '.[ray]')"


@pytest.mark.slow
def test_ray_launcher_on_a_local_instance(data_dir, tmp_path):
    if importlib.util.find_spec("hydra_plugins.hydra_ray_launcher") is None:
        if os.environ.get("MMDELM_REQUIRE_RAY") == "1":
            pytest.fail(f"MMDELM_REQUIRE_RAY=1 but {RAY_MISSING}", pytrace=False)
        pytest.skip(RAY_MISSING)
    import psutil  # a dependency of ray

    # A fresh instance of our own (address=local: never RAY_ADDRESS's cluster or one `ray start`
    # left); its sockets live under its temp dir and a unix socket path has at most 107 bytes,
    # too few for pytest's tmp_path. No usage stats: the test must not reach for the network.
    with tempfile.TemporaryDirectory(prefix="ray", dir="/tmp") as ray_dir:
        table = run_multirun("ray_cluster", data_dir, tmp_path / "multirun",
                             ["hydra.launcher.ray.init.address=local", "+hydra.launcher.ray.init.num_cpus=2",
                              f"+hydra.launcher.ray.init._temp_dir={ray_dir}"],
                             env={"RAY_USAGE_STATS_ENABLED": "0"})
        left = [p.info["cmdline"] for p in psutil.process_iter(["cmdline"])
                if any(ray_dir in arg for arg in p.info["cmdline"] or ())]
    assert len(table) == 2 * 3 and table["accuracy"].between(0, 1).all()
    assert not left, f"Ray processes left running: {left}"
