"""Is a rerun's result the committed one? (``mmdelm compare``, issue 17 section 4.)

After ``dvc repro`` in a clone, ``git status`` lists every metrics file as modified, because
each records its own seconds. This module tells drift from noise: it compares the results in
the working tree with those committed at a git revision (``HEAD`` by default), value by value,
leaving out what measures time.

- **Results**: the stage outputs that git keeps (``cache: false`` in ``dvc.yaml``, so they have
  a copy at the revision). A CSV is compared cell by cell, a JSON document leaf by leaf, with
  every column, key or path component named like a timing left out (:func:`is_timing`:
  the word ``seconds`` in its name, or a name ending in ``_s``, such as ``gflop_per_s``). Numbers agree when within ``atol``
  (default 0: the same machine kind and BLAS kernel give them bit for bit); text, booleans and
  missing values must be equal. Any other file (a figure, a markdown table) is compared by its
  bytes and reported, but does not decide: figures and tables are drawn from the compared
  values, and some show timings or the git revision.
- **Data**: the outputs DVC caches (``data/raw``, the patches, the fitted models) are compared
  by the md5 that ``dvc.lock`` records at the revision and in the working tree. They do not
  decide either (the sweep's cached rows store fit seconds), but they show where a difference
  begins.
- **Outputs in one lock only**: a result the revision keeps and the working tree's ``dvc.lock``
  no longer lists decides (it differs: the rerun lost it); a new output is listed, not decided.

- **Across BLAS kernels** (``--across-kernels``): a rerun whose OpenBLAS picked another kernel
  (AVX-512 against Haswell) rounds its sums differently, so its models differ in their last bits
  and some verdicts flip. Then only the tables and curves decide (:data:`ACROSS_KERNELS`), each
  within the envelope measured between the two kernels, with the counts of work that ran
  (:data:`KERNEL_DEPENDENT`) left out; the per-fold and per-image results are reported only.

The verdict is "same" when every result agrees. Nothing is written; a path in a ``dvc.lock``
that leaves the checkout is refused by name.
"""

from __future__ import annotations

import io
import json
import math
import re
import subprocess
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace
from pathlib import Path, PurePosixPath
from typing import Any

import pandas as pd
import yaml

from mmdelm.checks import one_line

#: A column, key or path component with such a name holds a measured time or a speed: one of
#: its ``_``-separated words is ``seconds`` (``fit_seconds``, ``fit_seconds_mean``), or it ends
#: in ``_s`` (a stage's ``cv_s``, ``gflop_per_s``).
TIMING_NAME = re.compile(r"^((.*_)?seconds(_.*)?|.*_s)$")
#: Results compared by value (any other file by its bytes, which do not decide).
VALUED = (".csv", ".json")
#: How many differing values a finding names (the rest are counted).
SHOWN = 3
#: The largest gap (percentage points) between the results of two fresh-clone ``make repro``
#: at e64df68 (Table 2: at 095aba3) on one machine, same code and data, OpenBLAS's AVX-512 (SkylakeX) kernel against
#: its Haswell kernel (README, "Across BLAS kernels"), in the files that decide under
#: ``--across-kernels``: the paper's tables and curves, means over folds. Per-fold and
#: per-image results (a fold's accuracy moves by a test sample, an image's top-1 by a near tie)
#: and the shipped model's digests are reported, not decided.
KERNEL_GAPS: dict[str, float] = {
    "metrics/table1.json": 0.04,  # rgb's mean 74.71 -> 74.67
    # (the pruner's share of the score, ca112fd) top-1 by the metric 59.12 -> 61.01 (the rule 87.56 -> 85.87);
    # with the smoothing (255138b) 61.10 -> 62.50 (the rule 88.46 -> 87.56): the larger gap is kept
    "metrics/detection.json": 1.89,
    "reports/plots/fig11_accuracy_vs_n_hidden.csv": 0.0375,  # n_h 500's mean
    "reports/plots/fig12_accuracy_vs_lambda.csv": 0.369,  # lambda 100's std over folds (a mean: 0.300)
}
#: How much wider than the one measured gap the tolerance of each file is.
ENVELOPE_MARGIN = 2.0
#: ``--across-kernels``: each deciding file and the absolute tolerance of its numbers.
ACROSS_KERNELS: dict[str, float] = {path: ENVELOPE_MARGIN * gap for path, gap in KERNEL_GAPS.items()}
#: Keys that count the work that ran (how many solver iterations a layer took), which moves
#: with the kernel's rounding: left out like timings under ``--across-kernels``.
KERNEL_DEPENDENT = frozenset({"gflop"})


class CompareError(ValueError):
    """The comparison cannot be made (no git revision, a malformed ``dvc.lock``); one line."""


@dataclass(frozen=True)
class Finding:
    """One output compared: its ``path``, ``kind`` ("result" or "data"), whether it ``agrees``
    and a one-line ``detail``. ``decides``: whether it takes part in the verdict."""

    path: str
    kind: str
    agrees: bool
    decides: bool
    detail: str


def is_timing(name: str) -> bool:
    """Whether a column or key called ``name`` holds a measured time (:data:`TIMING_NAME`)."""
    return bool(TIMING_NAME.match(name))


def _git(root: Path, *args: str) -> bytes | None:
    """Stdout of ``git args`` in ``root``; None when git fails (e.g. no such file there)."""
    done = subprocess.run(["git", "-C", str(root), *args], capture_output=True, check=False)
    return done.stdout if done.returncode == 0 else None


def lock_outputs(text: str, where: str) -> dict[str, dict[str, Any]]:
    """Every output of a ``dvc.lock`` document ``text`` (named ``where`` in errors): path ->
    its lock entry (md5, size, ...). CompareError for a malformed lock or a path that leaves
    the checkout (absolute, or with ``..``)."""
    try:
        lock = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CompareError(f"{where}: not YAML ({one_line(exc)})") from None
    stages = lock.get("stages") if isinstance(lock, dict) else None
    if not isinstance(stages, dict):
        raise CompareError(f"{where}: no 'stages' mapping (not a dvc.lock)")
    outputs: dict[str, dict[str, Any]] = {}
    for name, stage in stages.items():
        for entry in (stage or {}).get("outs", []) if isinstance(stage, dict) else []:
            path = entry.get("path") if isinstance(entry, dict) else None
            if not isinstance(path, str):
                raise CompareError(f"{where}: stage {name!r} has an output without a path: {entry!r}")
            posix = PurePosixPath(path)
            if posix.is_absolute() or ".." in posix.parts:
                raise CompareError(f"{where}: stage {name!r} has an output outside the checkout: {path!r}")
            outputs[path] = entry
    return outputs


def _leaves(value: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """(path, leaf) of a JSON document, dicts and lists walked in order (``a.b[0].c``)."""
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _leaves(item, f"{prefix}.{key}" if prefix else str(key))
    elif isinstance(value, list):
        for i, item in enumerate(value):
            yield from _leaves(item, f"{prefix}[{i}]")
    else:
        yield prefix, value


def _left_out(name: str, also: frozenset[str]) -> bool:
    """Whether a column or key called ``name`` is not compared: a timing, or one of ``also``."""
    return is_timing(name) or name in also


def _left_out_names(path: str, also: frozenset[str] = frozenset()) -> set[str]:
    """The components of a leaf path (``a.b[0].c``) that are left out (:func:`_left_out`)."""
    return {part for part in re.split(r"[.\[\]]+", path) if part and _left_out(part, also)}


def _same(a: Any, b: Any, atol: float) -> bool:
    """Two cells or leaves agree: equal, both missing, or numbers within ``atol``."""
    missing = [x is None or (isinstance(x, float) and math.isnan(x)) for x in (a, b)]
    if any(missing):
        return all(missing)
    numbers = [isinstance(x, (int, float)) and not isinstance(x, bool) for x in (a, b)]
    if all(numbers):
        return a == b or abs(a - b) <= atol
    return a == b


def _gap(a: Any, b: Any) -> float:
    """``|a - b|`` of two differing numbers; infinite when either is not a number (no ``atol``
    makes them agree)."""
    numbers = [isinstance(x, (int, float)) and not isinstance(x, bool) and not math.isnan(x) for x in (a, b)]
    return abs(a - b) if all(numbers) else math.inf


def _report(differences: list[str], gaps: list[float], compared: int, what: str,
            ignored: list[str]) -> tuple[bool, str]:
    """(agrees, detail) from the differing values' descriptions and their :func:`_gap`; a
    detail with differences ends with the ``--atol`` that would let them agree, if one would."""
    timings = [name for name in ignored if is_timing(name)]
    others = [name for name in ignored if not is_timing(name)]  # (``also``: e.g. KERNEL_DEPENDENT)
    left_out = (f"; timings left out: {', '.join(timings)}" if timings else "") + (
        f"; also left out: {', '.join(others)}" if others else "")
    if not differences:
        return True, f"all {compared} {what} agree{left_out}"
    shown = "; ".join(differences[:SHOWN]) + (f"; and {len(differences) - SHOWN} more" if len(differences) > SHOWN else "")
    largest = max(gaps)
    within = f"; within --atol {largest:.3g}" if math.isfinite(largest) else ""
    return False, f"{len(differences)} of {compared} {what} differ: {shown}{within}{left_out}"


def compare_json(ours: bytes, theirs: bytes, atol: float, also: frozenset[str] = frozenset()) -> tuple[bool, str]:
    """Leaf by leaf, timing paths (and those through a key in ``also``) left out: (agrees,
    detail). Ours is the working tree's."""
    a, b = (dict(_leaves(json.loads(x))) for x in (ours, theirs))
    ignored = sorted(set().union(*(_left_out_names(p, also) for p in a.keys() | b.keys())))
    keys = [k for k in dict.fromkeys([*b, *a]) if not _left_out_names(k, also)]
    differing = [k for k in keys if k not in a or k not in b or not _same(a[k], b[k], atol)]
    differences = [f"{k}: {b.get(k, '(none)')!r} -> {a.get(k, '(none)')!r}" for k in differing]
    return _report(differences, [_gap(a.get(k), b.get(k)) for k in differing], len(keys), "values", ignored)


def compare_csv(ours: bytes, theirs: bytes, atol: float, also: frozenset[str] = frozenset()) -> tuple[bool, str]:
    """Cell by cell, timing columns (and those in ``also``) left out: (agrees, detail). Ours is
    the working tree's."""
    a, b = (pd.read_csv(io.BytesIO(x)) for x in (ours, theirs))
    ignored = sorted({c for c in [*a.columns, *b.columns] if _left_out(str(c), also)})
    if list(a.columns) != list(b.columns):
        return False, f"columns differ: {list(b.columns)} -> {list(a.columns)}"
    if len(a) != len(b):
        return False, f"{len(b)} rows -> {len(a)}"
    columns = [c for c in a.columns if not _left_out(str(c), also)]
    differences, gaps = [], []
    for column in columns:
        for row, (x, y) in enumerate(zip(a[column].tolist(), b[column].tolist())):
            if not _same(x, y, atol):
                differences.append(f"row {row} {column}: {y!r} -> {x!r}")
                gaps.append(_gap(x, y))
    return _report(differences, gaps, len(a) * len(columns), "cells", ignored)


def compare_results(root: Path, against: str = "HEAD", atol: float = 0.0,
                    envelope: Mapping[str, float] | None = None) -> list[Finding]:
    """Every output of the working tree's ``dvc.lock`` in ``root`` against revision ``against``
    (module docstring). CompareError when ``against`` has no ``dvc.lock``.

    ``envelope`` (``--across-kernels``: :data:`ACROSS_KERNELS`): only the results it names
    decide, each with its own tolerance and with the :data:`KERNEL_DEPENDENT` keys left out;
    every other result is compared with ``atol`` and reported, not decided."""
    if atol < 0 or not math.isfinite(atol):
        raise CompareError(f"--atol must be a finite number >= 0, got {atol}")
    if not against or against.startswith("-"):  # git would read it as an option
        raise CompareError(f"--against {against!r}: expected a git revision (a commit, branch or tag)")
    root = Path(root)
    theirs_lock = _git(root, "show", f"{against}:dvc.lock")
    if theirs_lock is None:
        raise CompareError(f"{root}: no dvc.lock at revision {against!r} (git show {against}:dvc.lock failed)")
    lock_file = root / "dvc.lock"
    if not lock_file.is_file():
        raise CompareError(f"{lock_file}: no such file (run dvc repro first)")
    ours = lock_outputs(lock_file.read_text(), str(lock_file))
    theirs = lock_outputs(theirs_lock.decode(), f"{against}:dvc.lock")
    findings = []
    for path in sorted(ours.keys() | theirs.keys()):
        listed = _git(root, "ls-tree", "-r", "-z", "--name-only", against, "--", path) or b""
        committed = [name for name in listed.decode().split("\0") if name]
        if path not in theirs:  # a new output: nothing to compare it with
            findings.append(Finding(path, "data", False, False, f"only in the working tree's dvc.lock (not at {against})"))
            continue
        if path not in ours:  # a result the revision has and the rerun no longer writes
            findings.extend(Finding(name, "result", False, True, "no longer an output of dvc.lock") for name in committed)
            if not committed:
                findings.append(Finding(path, "data", False, False, f"only in {against}'s dvc.lock"))
            continue
        if not committed:  # a cached output: only its md5 is at the revision
            same = ours[path].get("md5") == theirs[path].get("md5")
            detail = "same md5" if same else f"md5 {theirs[path].get('md5')} -> {ours[path].get('md5')}"
            findings.append(Finding(path, "data", same, False, detail))
            continue
        for name in committed:  # the output's file, or each file of its folder
            theirs_bytes = _git(root, "show", f"{against}:{name}") or b""
            if envelope is None:
                findings.append(_compare_result(root, name, theirs_bytes, atol))
            elif name in envelope:
                findings.append(_compare_result(root, name, theirs_bytes, envelope[name], KERNEL_DEPENDENT))
            else:
                f = _compare_result(root, name, theirs_bytes, atol)
                note = "" if f.agrees else " (not decided across kernels)"
                findings.append(replace(f, decides=False, detail=f.detail + note))
        folder = root / path
        if folder.is_dir():
            for extra in sorted(str(f.relative_to(root).as_posix()) for f in folder.rglob("*") if f.is_file()):
                if extra not in committed:
                    findings.append(Finding(extra, "result", False, Path(extra).suffix.lower() in VALUED,
                                            f"not at {against}"))
    return findings


def _compare_result(root: Path, path: str, committed: bytes, atol: float,
                    also: frozenset[str] = frozenset()) -> Finding:
    """A git-kept output against its committed bytes."""
    current = root / path
    if not current.is_file():
        return Finding(path, "result", False, True, "missing in the working tree")
    ours = current.read_bytes()
    suffix = current.suffix.lower()
    if suffix in VALUED:
        try:
            agrees, detail = (compare_csv if suffix == ".csv" else compare_json)(ours, committed, atol, also)
        except (ValueError, pd.errors.ParserError) as exc:  # json.JSONDecodeError is a ValueError
            return Finding(path, "result", False, True, f"unreadable: {one_line(exc)}")
        return Finding(path, "result", agrees, True, detail)
    same = ours == committed
    return Finding(path, "result", same, False, "same bytes" if same else "bytes differ (not compared by value)")


def findings_table(findings: list[Finding], against: str, across_kernels: bool = False) -> str:
    """The findings as a plain-text table, the verdict last."""
    width = max([len(f.path) for f in findings] + [4])
    lines = [f"{'path':<{width}}  {'kind':<6}  {'':<8}  detail"]
    for f in findings:
        mark = "same" if f.agrees else ("DIFFERS" if f.decides else "differs")
        lines.append(f"{f.path:<{width}}  {f.kind:<6}  {mark:<8}  {f.detail}")
    deciding = [f for f in findings if f.decides]
    bad = [f.path for f in deciding if not f.agrees]
    how = " within the envelope across BLAS kernels" if across_kernels else ""
    summary = (f"same results as {against}{how}: {len(deciding)} result files agree" if not bad
               else f"results differ from {against}{how} in {len(bad)} of {len(deciding)} files: {', '.join(bad)}")
    return "\n".join([*lines, "", summary])


def verdict(findings: list[Finding]) -> bool:
    """Whether every deciding finding agrees."""
    return all(f.agrees for f in findings if f.decides)


__all__ = [
    "CompareError", "Finding", "compare_csv", "compare_json", "compare_results", "findings_table",
    "is_timing", "lock_outputs", "verdict",
]
