"""Benchmark of the ELM core (run by hand; prints Markdown tables, saves them to results_elm.md).

(a) ``ELMClassifier.fit`` at N=6400, d=1728, L=4000, float32 beside hpelm 1.0.10's ELM
    (``hpelm.ELM(1728, 2, precision='single'); add_neurons(4000, 'sigm'); train(X, T)``) on the
    same data in the same run, fits alternating (target, issue 19: mmdelm at most
    ``TARGET_A`` x its FLOP floor at the run's peak; hpelm is the anchor beside it, best of each);
    then hpelm as installed, in a fresh process without the OpenBLAS setting mmdelm makes on
    import (``mmdelm.OPENBLAS_THREAD_TIMEOUT``), so both comparisons are shown.
(b) ``MMDELM.fit`` at the paper's size (N=6400, n_hidden=4000, k1=k2=2, d=1728+576), float32,
    each fit in a fresh subprocess: wall time against the FLOP floor below at the matrix-multiply
    peak measured in the same run (target, issue 19: time <= ``TARGET_B`` x floor / peak), peak RSS (< 2 GiB), and
    the seconds, flops and GFLOP/s of each phase (``mmdelm.profiling.profile``).

FLOP floor of ``MMDELM.fit`` (what the algorithm as the paper defines it cannot avoid; one
multiply-add = 2 flops; N samples; an ELM-AE layer maps d inputs to L outputs):

* random orthonormal weights (Kasun et al.): orthonormalising the d x L Gaussian,
  ``2 m k^2 - 2 k^3 / 3`` with m = max(d, L), k = min(d, L) (accumulating k Householder
  reflectors; Cholesky-QR, used for m >= 2k, costs ``k^3`` more);
* random projection ``X A``: ``2 N d L`` (the sigmoid and bias are not counted);
* ridge layer (L != d), eq. (7): Gram ``H^T H`` by syrk ``N L^2``, right-hand side ``H^T X``
  ``2 N L d``, Cholesky ``L^3 / 3``, the two triangular solves for the output weights
  ``2 L^2 d`` (eq. (8), N < L: ``N^2 L + 2 N L d + N^3/3 + 2 N^2 d``);
* Procrustes layer (L == d), eq. (13): ``M = H^T X`` ``2 N L^2`` and ONE polar decomposition of
  the L x L matrix M, the cheapest correct way. The M of the ELM-AE have condition numbers
  1e7-1e12, beyond float32's 1/eps: the cheapest complete method in flops, via the symmetric
  eigendecomposition of ``M^T M`` (``22 L^3/3``: syrk ``L^3``, tridiagonal reduction ``4 L^3/3``,
  back-transformation ``2 L^3``, then ``M V S^{-1} V^T`` ``3 L^3``), squares that condition and
  returns a non-orthogonal, wrong factor in float32, so it is not counted as the floor (it is
  reported beside, as "strict"). The cheapest correct (backward-stable) method we know is the
  scaled Newton iteration with an explicit inverse at ``2 L^3`` per step (LU ``2L^3/3``, inverse
  from the factors ``4L^3/3``), after splitting off the dominant singular subspace when a large
  gap separates it (``16 L^2 k + 12 L^2 p`` flops; that lowers the condition number by the gap);
  the floor counts the steps that EXACT optimal scaling needs (``newton_steps``) for the condition
  number estimated in the run (5-6 steps here, 2 L^3 each; mmdelm's Byers-Xu scaling needs the
  same number);
* the update ``g(X W + b)``: ``2 N d L``;
* readout (eq. 7, q classes): ``N L^2 + 2 N L q + L^3/3 + 2 L^2 q``.

The ratio reported is ``time / (floor flops / peak)``, peak = the best 4000^3 sgemm rate seen in
this run (in the parent and in every child right before its fit; the best is the most
conservative choice). Time taken by other processes on the machine during each measurement is
recorded (they distort timings on a 2-core machine, which is shared); each measurement first
waits (up to ``--quiet-wait`` s) for the machine to be idle.

hpelm is not a project dependency. Put it in a benchmark-only environment::

    python3.11 -m venv /tmp/benchenv
    /tmp/benchenv/bin/pip install hpelm==1.0.10 numpy==2.4.6 scipy==1.17.1

and run this file with that interpreter (it imports mmdelm from ../src), or with the project's
interpreter: hpelm is then timed in a subprocess of ``--hpelm-python`` (default
/tmp/benchenv/bin/python) on the same data. Usage::

    /tmp/benchenv/bin/python benchmarks/bench_elm.py            # everything
    .venv/bin/python benchmarks/bench_elm.py --part b --repeats 3
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT))

import mmdelm  # noqa: E402,F401  (before numpy: see mmdelm.OPENBLAS_THREAD_TIMEOUT)
import numpy as np  # noqa: E402

from mmdelm import profiling  # noqa: E402
from mmdelm.io import write_text  # noqa: E402
from mmdelm.models import MMDELM, ELMClassifier  # noqa: E402
from mmdelm.models import scratch  # noqa: E402
from mmdelm.models.linalg.polar import DEFLATE_MAX_K  # noqa: E402

from benchmarks.blas import blas_kernel  # noqa: E402

N, D_RGB, D_DEPTH, L = 6400, 1728, 576, 4000
#: Issue 19's targets on the user's kernel: ELMClassifier.fit and MMDELM.fit at most this many
#: times their FLOP floor at the sgemm peak measured in the same run.
TARGET_A, TARGET_B = 1.15, 1.3
PHASES = ("weights", "projection", "gram", "solve", "polar")


# --------------------------------------------------------------------------------------------
# data


def synthetic(n: int = N, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Correlated, image-like float32 features (a 48-dim latent seen through random linear maps,
    plus noise) and binary labels; the RGB and depth blocks share the latent."""
    rng = np.random.default_rng(seed)
    z = rng.standard_normal((n, 48))
    x_rgb = z @ rng.standard_normal((48, D_RGB)) + 0.5 * rng.standard_normal((n, D_RGB)) + 100.0
    x_depth = z[:, :24] @ rng.standard_normal((24, D_DEPTH)) + 0.3 * rng.standard_normal((n, D_DEPTH))
    y = (z[:, 0] + 0.5 * z[:, 1] + 0.3 * rng.standard_normal(n) > 0).astype(np.int64)
    return x_rgb.astype(np.float32), x_depth.astype(np.float32), y


def data_a(n: int = N, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """iid standard-normal float32 features and labels from a random hyperplane: hpelm's own
    (unregularised) Cholesky succeeds on them, so its fast path is what is timed (on
    correlated, offset data like ``synthetic`` its Gram is singular and it drops to lstsq)."""
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((n, D_RGB), dtype=np.float32)
    y = (X @ rng.standard_normal(D_RGB, dtype=np.float32) > 0).astype(np.int64)
    return X, y


# --------------------------------------------------------------------------------------------
# analytic flop counts (one multiply-add = 2 flops)


def newton_steps(kappa: float, n: int, eps: float) -> int:
    """Steps of the optimally scaled Newton iteration (each maps the singular-value interval
    ``[1, kappa]`` to ``[1, (sqrt(kappa) + 1/sqrt(kappa))/2]``) until every singular value is
    within ``10 sqrt(n) eps`` of 1 (mmdelm's stopping rule)."""
    tol = 10.0 * np.sqrt(n) * eps
    k = 0
    kappa = max(float(kappa), 1.0)
    while kappa - 1.0 > tol and k < 50:
        kappa = (np.sqrt(kappa) + 1.0 / np.sqrt(kappa)) / 2.0
        k += 1
    return k


def polar_floor(n: int, layer=None, strict: bool = False) -> float:
    """ONE polar decomposition of an n x n Procrustes matrix, the cheapest correct way (see the
    module docstring): ``2 n'^3`` per step of the optimally scaled Newton iteration for the
    condition number the fitted layer's iteration estimated (``n' = n - k`` after splitting off a
    k-dimensional dominant subspace, whose ~16 n^2 k + 12 n^2 p flops are added).
    ``strict=True``: the eigendecomposition count ``22 n^3 / 3`` (not correct in float32 here)."""
    if strict or layer is None or layer.solve_info_.path != "newton" or not layer.solve_info_.extra.get("trace"):
        return 22.0 * n**3 / 3.0
    extra = layer.solve_info_.extra
    k = int(extra.get("deflated", 0))
    kappa = -float(extra["trace"][0])
    eps = float(np.finfo(np.dtype(layer.dtype)).eps)
    m = n - k
    f = 2.0 * m**3 * newton_steps(kappa, m, eps)
    if k:
        f += 16.0 * n * n * k + 12.0 * n * n * min(DEFLATE_MAX_K + 8, n // 4)
    return f


def floor_ridge(n: int, L: int, q: int) -> float:
    """Ridge output weights of an n x L hidden layer for q targets (eq. 7 or 8, smaller system)."""
    if n < L:  # dual, eq. (8)
        return n * n * L + 2.0 * n * L * q + n**3 / 3.0 + 2.0 * n * n * q
    return n * L * L + 2.0 * n * L * q + L**3 / 3.0 + 2.0 * L * L * q


def floor_ae_layer(n: int, d: int, L: int, polar: float | None = None) -> float:
    """One ELM-AE layer d -> L on n samples; ``polar``: the flops of its polar factor (Procrustes
    layers; default the strict count)."""
    m, k = max(d, L), min(d, L)
    f = 2.0 * m * k * k - 2.0 * k**3 / 3.0  # orthonormal weights
    f += 2.0 * n * d * L  # projection
    if L == d:
        f += 2.0 * n * L * L + (polar_floor(L) if polar is None else polar)  # Procrustes
    else:
        f += floor_ridge(n, L, d)
    return f + 2.0 * n * d * L  # update


def floor_model(model, n: int, strict: bool = False) -> tuple[float, dict[str, float]]:
    """Floor flops of a fitted deep model (every ELM-AE layer of its pieces, then the readout)."""
    parts: dict[str, float] = {}
    for piece in model.pieces_:
        if piece.stack is None:
            continue
        for layer in piece.stack.layers_:
            d, L_ = layer.W_.shape
            polar = polar_floor(L_, layer, strict) if layer.solver_ == "procrustes" else None
            parts[f"{layer.name}[{layer.layer_index}]"] = floor_ae_layer(n, d, L_, polar)
    L_code, C = model.readout_.coef_.shape
    parts["readout"] = floor_ridge(n, L_code, C)
    return sum(parts.values()), parts


def floor_elm(n: int, d: int, L: int, C: int) -> float:
    return 2.0 * n * d * L + floor_ridge(n, L, C)


# --------------------------------------------------------------------------------------------
# measurements


def _busy_seconds() -> float:
    with open("/proc/stat") as fh:
        f = [float(x) for x in fh.readline().split()[1:]]
    return (f[0] + f[1] + f[2] + f[5] + f[6] + (f[7] if len(f) > 7 else 0.0)) / os.sysconf("SC_CLK_TCK")


def _own_seconds() -> float:
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


class ForeignLoad:
    """CPU time other processes used while a block ran: busy jiffies of the whole machine
    (/proc/stat) minus this process's and its children's CPU time (they distort timings on a
    2-core machine; the report quotes them)."""

    def __enter__(self) -> "ForeignLoad":
        self.t0, self.b0, self.o0 = time.perf_counter(), _busy_seconds(), _own_seconds()
        return self

    def __exit__(self, *exc) -> None:
        wall = time.perf_counter() - self.t0
        foreign = max(0.0, (_busy_seconds() - self.b0) - (_own_seconds() - self.o0))
        self.cores = foreign / wall if wall > 0 else 0.0  # average number of cores taken by others


def wait_quiet(limit_s: float, threshold: float = 0.15, window: float = 1.0) -> float:
    """Wait until other processes use less than ``threshold`` cores over ``window`` seconds (at
    most ``limit_s`` seconds); returns the seconds waited."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < limit_s:
        b0, o0 = _busy_seconds(), _own_seconds()
        time.sleep(window)
        if (_busy_seconds() - b0) - (_own_seconds() - o0) < threshold * window:
            break
    return time.perf_counter() - t0


def peak_gflops(repeats: int = 5, dtypes=(np.float32, np.float64)) -> dict[str, float]:
    """Best ``A @ B`` rate at 4000^3 (GFLOP/s) per dtype."""
    rng = np.random.default_rng(0)
    res = {}
    for dt in dtypes:
        A = rng.standard_normal((4000, 4000)).astype(dt)
        B = rng.standard_normal((4000, 4000)).astype(dt)
        A @ B
        best = np.inf
        for _ in range(repeats if dt == np.float32 else max(2, repeats // 2)):
            t = time.perf_counter()
            A @ B
            best = min(best, time.perf_counter() - t)
        res[np.dtype(dt).name] = 2 * 4000**3 / best / 1e9
    return res


HPELM_CHILD = r"""
import sys, time, json, numpy as np
for _n, _v in (("int", int), ("float", float), ("bool", bool), ("object", object)):
    if _n not in np.__dict__:
        setattr(np, _n, _v)   # hpelm 1.0.10 predates numpy's removal of these aliases
import hpelm
z = np.load(sys.argv[1])
X, T = z["X"], z["T"]
times = []
for r in range(int(sys.argv[2]) + 1):  # the first, warm-up fit is not timed
    e = hpelm.ELM(X.shape[1], T.shape[1], precision="single")
    e.add_neurons(int(sys.argv[3]), "sigm")
    t = time.perf_counter(); e.train(X, T); dt = time.perf_counter() - t
    if r:
        times.append(dt)
print(json.dumps({"times": times, "hpelm": getattr(hpelm, "__version__", "1.0.10"),
                  "numpy": np.__version__}))
"""


def _hpelm_child(python: str, X: np.ndarray, T: np.ndarray, repeats: int, env: dict[str, str]) -> list[float]:
    """Times of ``repeats`` hpelm fits (after one untimed) in a fresh process of ``python``
    with the environment ``env``."""
    with tempfile.TemporaryDirectory() as d:
        data = Path(d) / "data.npz"
        np.savez(data, X=X, T=T)
        out = subprocess.run([python, "-c", HPELM_CHILD, str(data), str(repeats), str(L)],
                             capture_output=True, text=True, check=True, env=dict(env))
    return json.loads(out.stdout.strip().splitlines()[-1])["times"]


def _hpelm_in_process():
    try:
        for name, val in (("int", int), ("float", float), ("bool", bool), ("object", object)):
            if name not in np.__dict__:
                setattr(np, name, val)
        import hpelm  # noqa: F401

        return hpelm
    except ImportError:
        return None


#: a measurement during which other processes used more cores than this is repeated
CLEAN_CORES = 0.1


def bench_a(repeats: int, hpelm_python: str, quiet_wait: float, max_attempts: int) -> dict:
    """``repeats`` clean pairs (mmdelm fit, hpelm fit: other processes below ``CLEAN_CORES``),
    after one untimed warm-up pair; at most ``max_attempts`` timed pairs."""
    X, y = data_a()
    T = np.eye(2, dtype=np.float32)[y]
    hp = _hpelm_in_process()
    mm_times, hp_times, loads, dropped = [], [], [], 0
    hp_note = "in-process"
    model = None
    attempt = -1
    while len(mm_times) < repeats and attempt < max_attempts:
        attempt += 1  # attempt 0: warm-up (thread pools, first-touch allocations), not timed
        wait_quiet(quiet_wait)
        with ForeignLoad() as load:
            model = ELMClassifier(n_hidden=L, lam=1.0, random_state=attempt)
            t = time.perf_counter()
            model.fit(X, y)
            t_mm = time.perf_counter() - t
            t_hp = None
            if hp is not None:
                e = hp.ELM(X.shape[1], 2, precision="single")
                e.add_neurons(L, "sigm")
                t = time.perf_counter()
                e.train(X, T)
                t_hp = time.perf_counter() - t
        if attempt == 0:
            continue
        if load.cores > CLEAN_CORES and attempt < max_attempts - (repeats - len(mm_times)) + 1:
            dropped += 1
            continue
        mm_times.append(t_mm)
        loads.append(load.cores)
        if t_hp is not None:
            hp_times.append(t_hp)
    child_python = sys.executable if hp is not None else hpelm_python
    hp_default: list[float] = []
    if Path(child_python).exists():
        if hp is None:
            hp_times = _hpelm_child(child_python, X, T, repeats, os.environ)
            hp_note = f"subprocess {hpelm_python} (after the mmdelm fits)"
        # hpelm as its users run it: OpenBLAS's default idle spin (importing mmdelm shortens it)
        hp_default = _hpelm_child(child_python, X, T, repeats,
                                  {k: v for k, v in os.environ.items() if k != "OPENBLAS_THREAD_TIMEOUT"})
    elif hp is None:
        hp_note = "hpelm not available"
    assert model is not None
    with profiling.profile() as prof:
        t = time.perf_counter()
        ELMClassifier(n_hidden=L, lam=1.0, random_state=0).fit(X, y)
        t_profiled = time.perf_counter() - t
    return {
        "mmdelm": mm_times,
        "hpelm": hp_times,
        "hpelm_default": hp_default,
        "loads": loads,
        "dropped": dropped,
        "hpelm_how": hp_note,
        "flops": floor_elm(N, D_RGB, L, 2),
        "train_acc": model.score(X, y),
        "phases": prof,
        "profiled_seconds": t_profiled,
    }


def touch_memory(gib: float) -> float:
    """Allocate, write and free ``gib`` GiB (seconds taken). On this VM the first touch of memory
    a process has not used yet costs ~2 ms/MiB (the hypervisor backs guest pages lazily) against
    ~0.15 ms/MiB for memory freed and reused; a fit in a fresh process pays that for its whole
    working set, a fit in a process that has run before (the pipeline's cv/sweep stages fit many
    models per process) does not."""
    t = time.perf_counter()
    blocks = [np.ones(1 << 26, dtype=np.float32) for _ in range(int(round(gib * 4)))]  # 256 MiB each
    del blocks
    return time.perf_counter() - t


def fit_mmdelm_child(n: int, n_hidden: int, peak_repeats: int = 3, profile_phases: bool = True,
                     warm_gib: float = 0.0) -> dict:
    """Fit MMDELM once on ``synthetic(n)`` (call in a fresh process); a JSON-able record.
    ``warm_gib``: touch that much memory first (:func:`touch_memory`; the peak RSS is then not
    the fit's own)."""
    x_rgb, x_depth, y = synthetic(n)
    peak = peak_gflops(peak_repeats, dtypes=(np.float32,))["float32"] if peak_repeats else None
    warm_s = touch_memory(warm_gib) if warm_gib else 0.0
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    model = MMDELM(n_hidden=n_hidden, lam=1.0, k1=2, k2=2, random_state=0)
    with ForeignLoad() as load, profiling.profile() as prof:
        t = time.perf_counter()
        model.fit([x_rgb, x_depth], y)
        dt = time.perf_counter() - t
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    floor, parts = floor_model(model, n)
    floor_strict, parts_strict = floor_model(model, n, strict=True)
    kappas = {f"{l.name}[{l.layer_index}]": [-l.solve_info_.extra["trace"][0], l.solve_info_.extra.get("deflated", 0)]
              for p in model.pieces_ if p.stack is not None for l in p.stack.layers_
              if l.solve_info_.path == "newton" and l.solve_info_.extra.get("trace")}
    steps = {f"{l.name}[{l.layer_index}]": [l.solve_info_.path, l.solve_info_.extra.get("newton_steps", 0),
                                             l.solve_info_.extra.get("newton_schulz_steps", 0)]
             for p in model.pieces_ if p.stack is not None for l in p.stack.layers_}
    fallbacks = [f"{l.name}[{l.layer_index}]" for p in model.pieces_ if p.stack is not None
                 for l in p.stack.layers_ if l.solve_info_.fallback] + (
        ["readout"] if model.readout_.solve_info_.fallback else [])
    return {"n": n, "n_hidden": n_hidden, "seconds": dt, "peak_rss_kib": rss1, "rss_before_fit_kib": rss0,
            "scratch_kept_bytes": scratch.held_bytes(),
            "floor": floor, "floor_parts": parts, "floor_strict": floor_strict,
            "polar_floor": {k: parts[k] - parts_strict[k] + 22.0 * n_hidden**3 / 3.0 for k in kappas},
            "kappa_deflated": kappas, "phases": prof if profile_phases else {},
            "steps": steps, "fallbacks": fallbacks, "peak_gflops": peak, "foreign_cores": load.cores,
            "warm_gib": warm_gib, "warm_seconds": warm_s,
            "train_acc": model.score([x_rgb, x_depth], y)}


def run_child(args: list[str], quiet_wait: float) -> dict:
    wait_quiet(quiet_wait)
    out = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(out.stderr)
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench_b(repeats: int, quiet_wait: float, max_attempts: int, warm_gib: float) -> tuple[list[dict], list[dict], int]:
    """``repeats`` fits in fresh processes during which other processes stayed below
    ``CLEAN_CORES`` (at most ``max_attempts``; the last ones are kept whatever the load), each
    cold (the process's first touch of its memory included; its peak RSS is the fit's) and, if
    ``warm_gib``, once more in a fresh process that touched ``warm_gib`` GiB first."""
    cold, warm, dropped = [], [], 0
    for kind, args, out in (("cold", [], cold), ("warm", ["--child-warm", str(warm_gib)], warm)):
        if kind == "warm" and not warm_gib:
            continue
        for attempt in range(max_attempts):
            if len(out) >= repeats:
                break
            r = run_child(["--child-mmdelm", str(N), str(L), *args], quiet_wait)
            if r["foreign_cores"] > CLEAN_CORES and max_attempts - attempt > repeats - len(out):
                dropped += 1
                continue
            out.append(r)
    return cold, warm, dropped


# --------------------------------------------------------------------------------------------
# report


def phase_table(phases: dict, total: float, peak: float) -> list[str]:
    lines = ["| phase | seconds | share | GFLOP (run) | GFLOP/s | % of sgemm peak |", "|---|---|---|---|---|---|"]
    covered = 0.0
    for name in PHASES:
        if name not in phases:
            continue
        sec, fl, _calls = phases[name]
        covered += sec
        rate = fl / 1e9 / sec if sec > 0 else 0.0
        lines.append(f"| {name} | {sec:.2f} | {100 * sec / total:.0f}% | {fl / 1e9:.0f} | "
                     + (f"{rate:.0f} | {100 * rate / peak:.0f}% |" if fl else "- | - |"))
    lines.append(f"| other (standardise, joins, checks) | {max(0.0, total - covered):.2f} | "
                 f"{100 * max(0.0, total - covered) / total:.0f}% | | | |")
    for name in sorted(k for k in phases if "/" in k):  # parts of a phase
        sec, fl, calls = phases[name]
        rate = fl / 1e9 / sec if sec > 0 else 0.0
        lines.append(f"| - {name} ({calls} calls) | {sec:.2f} | {100 * sec / total:.0f}% | {fl / 1e9:.0f} | "
                     + (f"{rate:.0f} | {100 * rate / peak:.0f}% |" if fl else "- | - |"))
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--part", choices=("a", "b", "all"), default="all")
    ap.add_argument("--repeats", type=int, default=3, help="MMDELM fits (fresh processes)")
    ap.add_argument("--repeats-a", type=int, default=5, help="alternating ELMClassifier / hpelm fits")
    ap.add_argument("--hpelm-python", default="/tmp/benchenv/bin/python")
    ap.add_argument("--quiet-wait", type=float, default=60.0,
                    help="seconds to wait at most for an idle machine before each measurement")
    ap.add_argument("--warm-gib", type=float, default=1.5,
                    help="(b) also time fits in fresh processes that touched this much memory first (0: no)")
    ap.add_argument("--max-attempts", type=int, default=8,
                    help="measurements tried at most per part (those disturbed by other processes are repeated)")
    ap.add_argument("--out", default=str(Path(__file__).with_name("results_elm.md")))
    ap.add_argument("--no-save", action="store_true")
    ap.add_argument("--child-mmdelm", nargs=2, type=int, metavar=("N", "N_HIDDEN"), help=argparse.SUPPRESS)
    ap.add_argument("--child-warm", type=float, default=0.0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_mmdelm:
        print(json.dumps(fit_mmdelm_child(*args.child_mmdelm, warm_gib=args.child_warm)))
        return

    env = {k: os.environ.get(k, "(unset)") for k in ("OPENBLAS_CORETYPE", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_THREAD_TIMEOUT")}
    wait_quiet(args.quiet_wait)
    with ForeignLoad() as load_peak:
        peak = peak_gflops()
    lines = [
        "# ELM benchmark",
        "",
        f"- command: `{' '.join([Path(sys.executable).as_posix()] + sys.argv)}` (from {ROOT}); hpelm "
        "1.0.10 lives only in that benchmark environment, not in the project's dependencies",
        f"- machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores (shared with other "
        f"sessions' processes); numpy {np.__version__}; env {', '.join(f'{k}={v}' for k, v in env.items())}",
        f"- BLAS: {blas_kernel()} (`benchmarks/both_kernels.py` runs this file both ways)",
        "PEAK_LINE",
        f"- CPU taken by other processes (average cores of 2) during: peak {load_peak.cores:.2f}, PART_A, PART_B",
        "",
    ]
    notes: list[str] = []
    phase_sections: list[str] = []
    load_a = load_b = None
    peaks = [peak["float32"]]
    a = runs = None
    if args.part in ("a", "all"):
        with ForeignLoad() as load_a:
            a = bench_a(args.repeats_a, args.hpelm_python, args.quiet_wait, args.max_attempts + args.repeats_a)
    if args.part in ("b", "all"):
        with ForeignLoad() as load_b:
            runs, warm_runs, dropped_b = bench_b(args.repeats, args.quiet_wait, args.max_attempts, args.warm_gib)
        peaks += [r["peak_gflops"] for r in runs + warm_runs if r["peak_gflops"]]
    p32 = max(peaks)
    lines[lines.index("PEAK_LINE")] = (
        f"- measured matmul peak (4000^3 sgemm, best in this run: parent best of 5 and each MMDELM child best "
        f"of 3): **{p32:.0f} GFLOP/s float32** (parent alone {peak['float32']:.0f}), "
        f"{peak['float64']:.0f} GFLOP/s float64")
    lines += ["| what | best (s) | median (s) | GFLOP (floor) | GFLOP/s (best) | % of sgemm peak | target | met |",
              "|---|---|---|---|---|---|---|---|"]
    if a is not None:
        mm_b, mm_m = min(a["mmdelm"]), float(np.median(a["mmdelm"]))
        gf = a["flops"] / 1e9
        floor_a = gf / p32
        ratios_a = [t / floor_a for t in a["mmdelm"]]
        lines.append(f"| (a) ELMClassifier.fit N={N} d={D_RGB} L={L} f32 | {mm_b:.2f} | {mm_m:.2f} | {gf:.0f} | "
                     f"{gf / mm_b:.0f} | {100 * gf / mm_b / p32:.0f}% | <= {TARGET_A} x floor ({TARGET_A * floor_a:.2f} s) | "
                     f"{'yes' if mm_b <= TARGET_A * floor_a else 'NO'} ({mm_b / floor_a:.2f}x, fits "
                     f"{min(ratios_a):.2f}-{max(ratios_a):.2f}x; floor {floor_a:.2f} s"
                     + (f"; {mm_b / min(a['hpelm']):.2f}x hpelm" if a["hpelm"] else "") + ") |")
        if a["hpelm"]:
            hb, hm = min(a["hpelm"]), float(np.median(a["hpelm"]))
            lines.append(f"| (a) hpelm 1.0.10 ELM.train, same data and OpenBLAS settings | {hb:.2f} | {hm:.2f} | "
                         f"{gf:.0f} | {gf / hb:.0f} | {100 * gf / hb / p32:.0f}% | | |")
        if a["hpelm_default"]:
            db, dm = min(a["hpelm_default"]), float(np.median(a["hpelm_default"]))
            lines.append(f"| (a) hpelm as installed (fresh process, OpenBLAS's default idle spin) | {db:.2f} | "
                         f"{dm:.2f} | {gf:.0f} | {gf / db:.0f} | {100 * gf / db / p32:.0f}% | "
                         f"(anchor: mmdelm {mm_b / db:.2f}x this) | |")
        notes.append(
            f"(a) hpelm timed {a['hpelm_how']}; {len(a['mmdelm'])} timed pairs after one untimed warm-up pair "
            f"(alternating when in-process; {a['dropped']} pairs disturbed by other processes (> {CLEAN_CORES} cores) "
            f"repeated); other processes took {', '.join('%.2f' % c for c in a['loads'])} cores during the kept "
            f"pairs; mmdelm times {', '.join(f'{t:.2f}' for t in a['mmdelm'])} s, hpelm "
            f"{', '.join(f'{t:.2f}' for t in a['hpelm'])} s (as installed: "
            f"{', '.join(f'{t:.2f}' for t in a['hpelm_default'])} s, a fresh process after the pairs, "
            "OPENBLAS_THREAD_TIMEOUT unset: both of its OpenBLAS pools spin ~0.1 s after each call); ratio of medians "
            + (f"{mm_m / float(np.median(a['hpelm'])):.2f}x" if a["hpelm"] else "n/a")
            + f"; mmdelm train accuracy {a['train_acc']:.3f}; flops = projection 2NdL + syrk NL^2 + potrf L^3/3 "
            "(+ small terms), the same count for both.")
        phase_sections += ["", f"Phases of one more ELMClassifier fit, profiled ({a['profiled_seconds']:.2f} s; "
                           f"against the {p32:.0f} GFLOP/s peak):", "",
                           *phase_table(a["phases"], a["profiled_seconds"], p32)]
    if runs is not None:
        best = min(runs, key=lambda r: r["seconds"])
        secs = [r["seconds"] for r in runs]
        rss = max(r["peak_rss_kib"] for r in runs) / 2**20
        gf = best["floor"] / 1e9
        b = best["seconds"]
        floor_s = best["floor"] / (p32 * 1e9)
        ratio = b / floor_s
        lines.append(f"| (b) MMDELM.fit N={N} L={L} k1=k2=2 d={D_RGB}+{D_DEPTH} f32, fresh process (cold memory) | "
                     f"{b:.1f} | {float(np.median(secs)):.1f} | {gf:.0f} | {gf / b:.0f} | {100 * gf / b / p32:.0f}% | "
                     f"<= {TARGET_B} x floor ({TARGET_B * floor_s:.1f} s) | {'yes' if ratio <= TARGET_B else 'NO'} "
                     f"({ratio:.2f}x, fits {min(secs) / floor_s:.2f}-{max(secs) / floor_s:.2f}x; floor {floor_s:.1f} s) |")
        strict_s = best["floor_strict"] / (p32 * 1e9)
        lines.append(f"| (b) the same fit against the strict floor (polar at 22n^3/3, not correct in float32) | "
                     f"| | {best['floor_strict'] / 1e9:.0f} | | | <= {TARGET_B} x ({TARGET_B * strict_s:.1f} s) | "
                     f"{'yes' if b / strict_s <= TARGET_B else 'NO'} ({b / strict_s:.2f}x; floor {strict_s:.1f} s) |")
        if warm_runs:
            wb = min(warm_runs, key=lambda r: r["seconds"])
            wf = wb["floor"] / (p32 * 1e9)
            lines.append(f"| (b) MMDELM.fit, process memory warm ({args.warm_gib:g} GiB touched first, as in a process "
                         f"that fitted before) | {wb['seconds']:.1f} | "
                         f"{float(np.median([r['seconds'] for r in warm_runs])):.1f} | {wb['floor'] / 1e9:.0f} | "
                         f"{wb['floor'] / 1e9 / wb['seconds']:.0f} | {100 * wb['floor'] / 1e9 / wb['seconds'] / p32:.0f}% | "
                         f"<= {TARGET_B} x floor ({TARGET_B * wf:.1f} s) | {'yes' if wb['seconds'] / wf <= TARGET_B else 'NO'} "
                         f"({wb['seconds'] / wf:.2f}x; strict {wb['seconds'] / (wb['floor_strict'] / (p32 * 1e9)):.2f}x) |")
        lines.append(f"| (b) MMDELM.fit peak RSS (fresh process) | {rss:.2f} GiB | | | | | < 2 GiB | "
                     f"{'yes' if rss < 2 else 'NO'} |")
        phase_sections += ["", f"Phases of the best MMDELM fit ({b:.1f} s; executed flops of the algorithm as run, "
                           f"against the {p32:.0f} GFLOP/s peak):", "", *phase_table(best["phases"], b, p32)]
        executed = profiling.executed_gflop(best["phases"]) * 1e9
        notes.append(
            f"(b) times {', '.join(f'{s:.1f}' for s in secs)} s cold, "
            f"{', '.join('%.1f' % r['seconds'] for r in warm_runs) or '-'} s warm (touching the memory took "
            f"{', '.join('%.1f' % r['warm_seconds'] for r in warm_runs) or '-'} s: ~2 ms/MiB on this VM's first touch) "
            f"({dropped_b} fits disturbed by other processes "
            f"(> {CLEAN_CORES} cores) repeated; other processes took "
            f"{', '.join('%.2f' % r['foreign_cores'] for r in runs)} cores during each fit); "
            f"executed {executed / 1e9:.0f} GFLOP = {executed / best['floor']:.2f}x the floor; "
            "floor by layer (GFLOP): " + ", ".join(f"{k} {v / 1e9:.0f}" for k, v in best["floor_parts"].items())
            + "; polar floors (GFLOP; condition estimate after the split, split dimension, optimally scaled "
            "Newton steps): " + ", ".join(
                f"{k} {best['polar_floor'][k] / 1e9:.0f} (kappa {kd[0]:.1e}, k={kd[1]}, "
                f"{newton_steps(kd[0], L - kd[1], float(np.finfo(np.float32).eps))} steps)"
                for k, kd in best["kappa_deflated"].items())
            + f"; polar/ridge steps [path, Newton, Newton-Schulz]: {best['steps']}; float64 fallbacks: "
            f"{best['fallbacks'] or 'none'}; RSS before fit (data + libraries) "
            f"{best['rss_before_fit_kib'] / 2**20:.2f} GiB; scratch memory kept for the next fit after it "
            f"(`models.scratch`, part of the peak) {best['scratch_kept_bytes'] / 2**30:.2f} GiB; "
            f"train accuracy {best['train_acc']:.4f}.")
    lines += [*phase_sections, "", *[f"- {n}" for n in notes], ""]
    text = "\n".join(lines)
    text = text.replace("PART_A", f"(a) {load_a.cores:.2f}" if load_a else "(a) -")
    text = text.replace("PART_B", f"(b) {load_b.cores:.2f}" if load_b else "(b) -")
    print(text)
    if not args.no_save:
        write_text(args.out, text)


if __name__ == "__main__":
    main()
