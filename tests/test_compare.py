"""mmdelm compare: a rerun's results against those committed, timings left out."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from mmdelm.cli import main
from mmdelm import compare as compare_module
from mmdelm.compare import ACROSS_KERNELS, CompareError, compare_results, is_timing, lock_outputs, verdict
from tests.helpers import ROOT

TABLE = "model,fold,accuracy,fit_seconds\nrgb,0,0.75,12.5\nrgb,1,0.8125,13.0\n"
METRICS = {"image": {"acc": 84.54, "folds": [84.0, 85.08]}, "cv_s": 1806.2, "gflop": 91122.386}


def lock(outs: dict[str, str]) -> str:
    """A dvc.lock of one stage with the outputs ``outs`` (path -> md5)."""
    lines = ["schema: '2.0'", "stages:", "  cv:", "    cmd: python -m stages.cv", "    outs:"]
    for path, md5 in outs.items():
        lines += [f"    - path: {path}", "      hash: md5", f"      md5: {md5}"]
    return "\n".join(lines) + "\n"


def git(root: Path, *args: str) -> None:
    subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True)


@pytest.fixture
def repo(tmp_path: Path) -> Path:
    """A committed checkout: a CSV, a JSON, a folder of results in git, and a cached output
    (data/model, ignored by git: only its md5 is in the lock)."""
    (tmp_path / "metrics").mkdir()
    (tmp_path / "metrics/table.csv").write_text(TABLE)
    (tmp_path / "metrics/cv.json").write_text(json.dumps(METRICS))
    (tmp_path / "reports/predict").mkdir(parents=True)
    (tmp_path / "reports/predict/a.json").write_text(json.dumps({"grasps": [1, 2], "seconds": {"total": 0.5}}))
    (tmp_path / "reports/predict/a.png").write_bytes(b"\x89PNG one")
    (tmp_path / "data").mkdir()
    (tmp_path / "data/model").write_bytes(b"weights")
    (tmp_path / ".gitignore").write_text("/data\n")
    (tmp_path / "dvc.lock").write_text(lock({"data/model": "aaa", "metrics/table.csv": "b1", "metrics/cv.json": "b2",
                                             "reports/predict": "b3.dir"}))
    git(tmp_path, "init", "-q")
    git(tmp_path, "add", "-A")
    git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "results")
    return tmp_path


def by_path(findings):
    return {f.path: f for f in findings}


def test_timing_names():
    for name in ("seconds", "fit_seconds", "fit_seconds_mean", "seconds_total", "cv_s", "gflop_per_s"):
        assert is_timing(name), name
    for name in ("accuracy", "gflop", "images", "s", "milliseconds", "lambdas", "n_samples"):
        assert not is_timing(name), name


def test_an_unchanged_checkout_agrees(repo):
    findings = by_path(compare_results(repo))
    assert verdict(findings.values())
    assert set(findings) == {"data/model", "metrics/table.csv", "metrics/cv.json", "reports/predict/a.json",
                             "reports/predict/a.png"}
    assert findings["metrics/table.csv"].detail == "all 6 cells agree; timings left out: fit_seconds"
    assert findings["metrics/cv.json"].detail == "all 4 values agree; timings left out: cv_s"
    assert findings["data/model"].kind == "data" and findings["data/model"].detail == "same md5"


def test_a_rerun_that_changed_only_timings_agrees(repo):
    (repo / "metrics/table.csv").write_text(TABLE.replace("12.5", "99.0").replace("13.0", "1.5"))
    (repo / "metrics/cv.json").write_text(json.dumps({**METRICS, "cv_s": 5.0}))
    (repo / "reports/predict/a.json").write_text(json.dumps({"grasps": [1, 2], "seconds": {"total": 9.0}}))
    assert verdict(compare_results(repo))


def test_a_changed_value_is_named(repo, capsys):
    (repo / "metrics/table.csv").write_text(TABLE.replace("0.8125", "0.8126"))
    (repo / "metrics/cv.json").write_text(json.dumps({**METRICS, "image": {"acc": 84.54, "folds": [84.0, 85.1]}}))
    findings = by_path(compare_results(repo))
    assert not verdict(findings.values())
    assert findings["metrics/table.csv"].detail.startswith("1 of 6 cells differ: row 1 accuracy: 0.8125 -> 0.8126")
    assert findings["metrics/cv.json"].detail.startswith("1 of 4 values differ: image.folds[1]: 85.08 -> 85.1")
    assert main(["compare", "--root", str(repo)]) == 1
    out = capsys.readouterr().out.splitlines()
    assert out[-1] == "results differ from HEAD in 2 of 3 files: metrics/cv.json, metrics/table.csv"


def test_atol_lets_close_numbers_agree(repo):
    (repo / "metrics/table.csv").write_text(TABLE.replace("0.8125", "0.81250004"))
    assert not verdict(compare_results(repo))
    assert verdict(compare_results(repo, atol=1e-6))
    with pytest.raises(CompareError, match="--atol must be a finite number >= 0, got -1"):
        compare_results(repo, atol=-1)


def test_a_difference_names_the_atol_that_would_let_it_agree(repo):
    # two accuracies moved (0.8125 -> 0.8, 0.75 -> 0.7625: gaps 0.0125 each) and a fold accuracy
    # (85.08 -> 85.33: gap 0.25); the largest gap is the --atol named, and that --atol agrees
    (repo / "metrics/table.csv").write_text(TABLE.replace("0.8125", "0.8").replace("0.75", "0.7625"))
    (repo / "metrics/cv.json").write_text(json.dumps({**METRICS, "image": {"acc": 84.54, "folds": [84.0, 85.33]}}))
    findings = by_path(compare_results(repo))
    assert findings["metrics/table.csv"].detail.startswith("2 of 6 cells differ: ")
    assert "; within --atol 0.0125;" in findings["metrics/table.csv"].detail
    assert "; within --atol 0.25;" in findings["metrics/cv.json"].detail
    assert not verdict(compare_results(repo, atol=0.2)) and verdict(compare_results(repo, atol=0.25 + 1e-9))


def test_text_and_shape_changes_differ(repo):
    (repo / "metrics/table.csv").write_text(TABLE.replace("rgb,1", "depth,1"))
    detail = by_path(compare_results(repo))["metrics/table.csv"].detail
    assert "row 1 model: 'rgb' -> 'depth'" in detail and "--atol" not in detail  # no atol makes text agree
    (repo / "metrics/table.csv").write_text(TABLE + "rgb,2,0.5,1.0\n")
    assert by_path(compare_results(repo))["metrics/table.csv"].detail == "2 rows -> 3"


def test_cached_data_and_figures_are_reported_but_do_not_decide(repo):
    (repo / "dvc.lock").write_text((repo / "dvc.lock").read_text().replace("md5: aaa", "md5: ccc"))
    (repo / "reports/predict/a.png").write_bytes(b"\x89PNG two")
    findings = by_path(compare_results(repo))
    assert verdict(findings.values())
    assert (findings["data/model"].agrees, findings["data/model"].detail) == (False, "md5 aaa -> ccc")
    assert (findings["reports/predict/a.png"].agrees, findings["reports/predict/a.png"].decides) == (False, False)


def test_missing_and_extra_results_differ(repo):
    (repo / "metrics/cv.json").unlink()
    (repo / "reports/predict/b.json").write_text("{}")
    findings = by_path(compare_results(repo))
    assert findings["metrics/cv.json"].detail == "missing in the working tree"
    assert findings["reports/predict/b.json"].detail == "not at HEAD" and findings["reports/predict/b.json"].decides
    assert not verdict(findings.values())


def test_an_output_the_lock_dropped_differs_and_a_new_one_does_not_decide(repo):
    outs = {"data/model": "aaa", "metrics/cv.json": "b2", "reports/predict": "b3.dir", "metrics/new.json": "b4"}
    (repo / "dvc.lock").write_text(lock(outs))  # metrics/table.csv dropped, metrics/new.json added
    (repo / "metrics/new.json").write_text("{}")
    findings = by_path(compare_results(repo))
    dropped, added = findings["metrics/table.csv"], findings["metrics/new.json"]
    assert (dropped.agrees, dropped.decides, dropped.detail) == (False, True, "no longer an output of dvc.lock")
    assert (added.agrees, added.decides) == (False, False) and "not at HEAD" in added.detail
    assert not verdict(findings.values())
    (repo / "dvc.lock").write_text(lock({**outs, "metrics/table.csv": "b1"}))
    assert verdict(compare_results(repo))  # the new output alone does not make it differ


def test_an_unreadable_result_differs(repo):
    (repo / "metrics/cv.json").write_text("{not json")
    finding = by_path(compare_results(repo))["metrics/cv.json"]
    assert not finding.agrees and finding.detail.startswith("unreadable: ")


@pytest.mark.parametrize("path", ["../outside.csv", "/etc/passwd"])
def test_a_lock_path_outside_the_checkout_is_refused(repo, path):
    (repo / "dvc.lock").write_text(lock({path: "x"}))
    with pytest.raises(CompareError, match=f"dvc.lock: stage 'cv' has an output outside the checkout: '{path}'"):
        compare_results(repo)


def test_no_comparison_is_one_line_and_exit_2(repo, capsys):
    assert main(["compare", "--root", str(repo), "--against", "no-such-rev"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"mmdelm compare: error: {repo}: no dvc.lock at revision 'no-such-rev' "
                   "(git show no-such-rev:dvc.lock failed)"]
    with pytest.raises(CompareError, match="--against '--output=x': expected a git revision"):
        compare_results(repo, against="--output=x")  # (git would take it for an option)
    assert not (repo / "x").exists()
    (repo / "dvc.lock").write_text("stages: [1, 2]\n")
    with pytest.raises(CompareError, match="dvc.lock: no 'stages' mapping"):
        compare_results(repo)


def test_across_kernels_only_the_enveloped_results_decide_each_within_its_tolerance(repo, capsys, monkeypatch):
    # another kernel moved a fold accuracy in the JSON by 0.25 (within its envelope 0.3), the work
    # count (gflop: kernel-dependent, left out), and a per-fold CSV cell (not in the envelope)
    (repo / "metrics/cv.json").write_text(json.dumps({**METRICS, "image": {"acc": 84.54, "folds": [84.0, 85.33]},
                                                      "gflop": 91000.0}))
    (repo / "metrics/table.csv").write_text(TABLE.replace("0.8125", "0.8"))
    envelope = {"metrics/cv.json": 0.3}
    assert not verdict(compare_results(repo))
    findings = by_path(compare_results(repo, envelope=envelope))
    assert verdict(findings.values())
    cv = findings["metrics/cv.json"]
    assert cv.agrees and cv.decides and cv.detail == "all 3 values agree; timings left out: cv_s; also left out: gflop"
    table = findings["metrics/table.csv"]
    assert (table.agrees, table.decides) == (False, False) and table.detail.endswith("(not decided across kernels)")
    # beyond its tolerance the enveloped result differs
    assert not verdict(compare_results(repo, envelope={"metrics/cv.json": 0.2}))
    # the command line uses the measured envelope, and says so in its verdict
    monkeypatch.setattr(compare_module, "ACROSS_KERNELS", envelope)
    assert main(["compare", "--root", str(repo), "--across-kernels"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == (
        "same results as HEAD within the envelope across BLAS kernels: 1 result files agree")


def test_the_measured_envelope_names_results_the_lock_keeps_in_git():
    outputs = lock_outputs((ROOT / "dvc.lock").read_text(), "dvc.lock")
    assert ACROSS_KERNELS
    for path, tol in ACROSS_KERNELS.items():
        assert any(path == p or path.startswith(p.rstrip("/") + "/") for p in outputs), path
        assert (ROOT / path).is_file() and 0 < tol < 5, (path, tol)
