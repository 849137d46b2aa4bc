"""DVC experiments on a tiny copy of this repository, as a user runs them.

`dvc repro` runs every stage of dvc.yaml and each writes the outputs declared for it; `dvc exp run
-S` reruns exactly the stages that read the changed key; queued experiments run in
their own copy of the repository with their own library code, reuse the sweep rows they share
with the baseline, and an experiment equal to the baseline reruns nothing; a local-folder remote
round-trips the cache. (Slow: a few pipeline runs of a few seconds each.)
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from tests.helpers import TINY_PROJECT, dvc, env, sh, tiny_project

pytestmark = pytest.mark.slow

#: Appended to conf/config.yaml of the copy: a few images, tiny models, a 2 x 2 sweep.
TINY = TINY_PROJECT + """common:
  n_hidden: 20
sweep:
  n_hidden: [10, 20]
  lam: [1.0, 100.0]
  fixed_n_hidden: 20
regime:
  fraction: 0.5
detect:
  angles_deg: [0.0, 90.0]
"""

STAGE_RAN = re.compile(r"Running stage '([^']+)'")


def commit(repo: Path, message: str) -> None:
    sh(repo, "git", "add", "-A")
    sh(repo, "git", "commit", "-q", "-m", message)


@pytest.fixture(scope="module")
def repo(tmp_path_factory) -> Path:
    """A git repository of this project at the tiny config, `dvc repro`-ed and committed."""
    repo = tmp_path_factory.mktemp("exp") / "repo"
    tiny_project(repo, TINY)
    ran = STAGE_RAN.findall(dvc(repo, "repro"))
    # every stage ran (and wrote every output dvc.yaml declares for it: DVC fails on a missing one)
    assert sorted(ran) == sorted(yaml.safe_load((repo / "dvc.yaml").read_text())["stages"])
    commit(repo, "baseline results")
    return repo


def test_stages_that_run_model_kernels_record_their_seconds_and_flops(repo):
    for name in ("cv", "sweep", "detection", "ship", "regime"):
        record = json.loads((repo / "metrics" / f"{name}.json").read_text())
        assert record[f"{name}_s"] > 0 and record["gflop"] > 0, (name, record)
        # the ratio of the unrounded values: the seconds are recorded to 0.01 s (tiny stages here:
        # a few hundredths on a fast machine), the GFLOP to 0.001 and their ratio to 0.1
        seconds, gflop = record[f"{name}_s"], record["gflop"]
        low, high = (gflop - 0.0005) / (seconds + 0.005), (gflop + 0.0005) / max(seconds - 0.005, 1e-9)
        assert low - 0.05 <= record["gflop_per_s"] <= high + 0.05, (name, record)
        assert record["sgemm_peak_gflop_per_s"] > 0, (name, record)  # the anchor, measured in the same process


def run_queue(repo: Path, timeout: float = 600) -> dict[str, str]:
    """Start one worker, wait for the queue to drain; each experiment's log by name."""
    subprocess.run([str(Path(sys.executable).parent / "dvc"), "queue", "start", "-j", "1"], cwd=repo, env=env(),
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True, timeout=60)
    deadline = time.monotonic() + timeout
    try:
        while True:
            status = dvc(repo, "queue", "status")
            if not re.search(r"\b(Queued|Running)\b", status):
                break
            assert time.monotonic() < deadline, status
            time.sleep(5)  # (each `dvc queue status` takes a core for ~2 s from the worker)
    finally:
        dvc(repo, "queue", "stop")
    rows = [line.split() for line in status.splitlines() if line.strip() and not line.startswith(("Task", "Worker"))]
    assert all(row[-1] == "Success" for row in rows), status
    return {row[1]: dvc(repo, "queue", "logs", row[1]) for row in rows}


def experiments(repo: Path) -> dict[str, dict]:
    """name -> {"rev", "params", "metrics"} of every experiment `dvc exp show` lists."""
    shown = json.loads(dvc(repo, "exp", "show", "--json"))
    out = {}
    for baseline in shown:
        for exp in baseline.get("experiments") or []:
            rev = exp["revs"][0]
            data = rev["data"]
            out[exp["name"]] = {
                "rev": rev["rev"],
                "params": data["params"]["params.yaml"]["data"],
                "metrics": {path: m["data"] for path, m in data["metrics"].items()},
            }
    return out


def test_queued_experiments_rerun_exactly_the_stages_that_read_the_key_with_their_own_library_code(repo):
    # one queue run (a worker and a copy of the repository per experiment are the slow part):
    # one experiment equal to the baseline, and one at another n_h whose library code differs
    # from the workspace's
    dvc(repo, "exp", "run", "--queue", "-n", "baseline-again", "-S", "common.n_hidden=20")
    # (a report module: the sweep's row cache is keyed by the library code the sweep loads)
    library = repo / "src" / "mmdelm" / "report" / "index.py"
    original = library.read_text()
    marker = "<!-- library of the queued experiment -->"
    # (index_markdown's return, the module's last one: the page then starts with the marker)
    head, found, tail = original.rpartition('    return "\\n".join(lines)\n')
    assert found
    library.write_text(head + f'    return "{marker}\\n" + "\\n".join(lines)\n' + tail)
    assert marker in library.read_text()
    dvc(repo, "exp", "run", "--queue", "-n", "own-code", "-S", "common.n_hidden=30")
    library.write_text(original)  # the workspace no longer has the change; the experiment does
    logs = run_queue(repo)
    assert sorted(logs) == ["baseline-again", "own-code"]
    exps = experiments(repo)
    assert sh(repo, "git", "show", f"{exps['own-code']['rev']}:reports/index.md").startswith(marker)
    assert marker not in library.read_text()
    assert {name: exps[name]["params"]["common"]["n_hidden"] for name in logs} == {
        "baseline-again": 20, "own-code": 30}
    # n_h = 20 is the baseline: nothing to run
    assert STAGE_RAN.findall(logs["baseline-again"]) == []
    # Every model reads common.n_hidden; the data stages read no model. The sweep and the regime
    # curve read their model's node but set n_h themselves: the sweep only adds Table 1's new
    # point from the predictions and the regime's rows are all cached, computing nothing.
    own = logs["own-code"]
    assert set(STAGE_RAN.findall(own)) == {"cv", "table1", "sweep", "detection", "ship", "predict_real", "regime",
                                           "report"}, own
    assert re.search(r" rows \(0 computed now, \d+ cached\)", own), own  # the sweep
    assert re.search(r" rows \(0 computed now\) -> ", own), own  # the regime curve
    # `dvc exp show` lists Table 1's accuracies per experiment
    for name in logs:
        table1 = exps[name]["metrics"]["metrics/table1.json"]
        assert set(table1["image"]) == {"rgb", "depth", "shallow_fusion", "mm_delm"}
        assert all(0 <= v <= 100 for v in table1["image"].values())


def test_local_remote_round_trip(repo, tmp_path):
    remote = tmp_path / "remote"
    dvc(repo, "remote", "add", "--local", "-f", "-d", "tmp", str(remote))
    dvc(repo, "push", "--run-cache")
    clone = tmp_path / "clone"
    sh(tmp_path, "git", "clone", "-q", str(repo), str(clone))
    dvc(clone, "remote", "add", "--local", "-d", "tmp", str(remote))
    # a fresh clone pulls what it lacks and reruns nothing
    assert STAGE_RAN.findall(dvc(clone, "exp", "run", "--pull")) == []
    assert (clone / "data" / "predictions.npz").is_file()
    assert "up to date" in dvc(clone, "status")
