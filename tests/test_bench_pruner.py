"""benchmarks/bench_pruner.py's --pruners syntax: chains parse, bad items are one line."""

import sys

import pytest

from benchmarks import bench_pruner
from benchmarks.bench_pruner import parse_pruner

NAMES = ["rgb", "depth", "mm_delm"]


def test_a_pruner_and_a_chain_parse_into_levels():
    assert parse_pruner("rgb:250", NAMES) == [("rgb", 250, None)]
    assert parse_pruner("depth:250/1000,mm_delm:250", NAMES) == [("depth", 250, 1000), ("mm_delm", 250, None)]


@pytest.mark.parametrize("item, message", [
    ("rgb", "'rgb' is not NAME:N_HIDDEN"),
    ("rgb:0", "'rgb:0' is not NAME:N_HIDDEN"),
    ("rgb:250/", "'rgb:250/' is not NAME:N_HIDDEN"),
    ("ir:250", "'ir' is not a model of params.yaml"),
    ("depth:250,mm_delm:250", "every level but the last keeps"),
    ("depth:250/1000", "every level but the last keeps"),
])
def test_a_bad_pruner_is_named_in_one_line(item, message):
    with pytest.raises(ValueError, match=message) as error:
        parse_pruner(item, NAMES)
    assert f"--pruners {item!r}" in str(error.value) and "\n" not in str(error.value)


def test_the_command_line_refuses_a_bad_pruner_before_loading_data(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["bench_pruner.py", "--pruners", "rgb:250", "ir:250"])
    monkeypatch.setattr(bench_pruner.PatchSet, "load", lambda path: pytest.fail("data loaded"))
    with pytest.raises(SystemExit) as exit_:
        bench_pruner.main()
    assert exit_.value.code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1].endswith(
        "--pruners 'ir:250': 'ir' is not a model of params.yaml (rgb, depth, shallow_fusion, mm_delm)")
