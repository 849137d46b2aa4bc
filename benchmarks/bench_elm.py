"""Benchmark of the ELM core (run by hand; prints Markdown tables, saves them to results_elm.md).

(a) ``ELMClassifier.fit`` at N=6400, d=1728, L=4000, float32 beside hpelm 1.0.10's ELM
    (``hpelm.ELM(1728, 2, precision='single'); add_neurons(4000, 'sigm'); train(X, T)``) on the
    same data in the same run, fits alternating (target: mmdelm <= 0.6 x hpelm, best of each).
(b) ``MMDELM.fit`` at the paper's size (N=6400, n_hidden=4000, k1=k2=2, d=1728+576), float32,
    each fit in a fresh subprocess: wall time against the FLOP floor below at the matrix-multiply
    peak measured in the same run (target: time <= 1.45 x floor / peak), peak RSS (< 2 GiB), and
    the seconds, flops and GFLOP/s of each phase (``mmdelm.models.linalg.profile``).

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
  the L x L matrix M counted at ``22 L^3 / 3``: the cheapest complete method we know (syrk of
  ``M^T M`` ``L^3``, symmetric eigendecomposition: tridiagonal reduction ``4 L^3/3`` and
  back-transformation ``2 L^3``, then ``M V S^{-1} V^T``: ``L^3 + 2 L^3``). In float32 that method
  is NOT accurate for these M (condition 1e7-1e12; eigh squares it), so it is a floor, not an
  achievable cost: the backward-stable scaled Newton iteration that mmdelm runs costs ``2 L^3``
  per step (LU + inverse), 5-7 steps here;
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

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from mmdelm.io import write_text  # noqa: E402
from mmdelm.models import MMDELM, ELMClassifier  # noqa: E402
from mmdelm.models import linalg  # noqa: E402

N, D_RGB, D_DEPTH, L = 6400, 1728, 576, 4000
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


def polar_floor(n: int) -> float:
    """ONE polar decomposition, the cheapest complete method (see the module docstring)."""
    return 22.0 * n**3 / 3.0


def floor_ridge(n: int, L: int, q: int) -> float:
    """Ridge output weights of an n x L hidden layer for q targets (eq. 7 or 8, smaller system)."""
    if n < L:  # dual, eq. (8)
        return n * n * L + 2.0 * n * L * q + n**3 / 3.0 + 2.0 * n * n * q
    return n * L * L + 2.0 * n * L * q + L**3 / 3.0 + 2.0 * L * L * q


def floor_ae_layer(n: int, d: int, L: int) -> float:
    m, k = max(d, L), min(d, L)
    f = 2.0 * m * k * k - 2.0 * k**3 / 3.0  # orthonormal weights
    f += 2.0 * n * d * L  # projection
    if L == d:
        f += 2.0 * n * L * L + polar_floor(L)  # Procrustes
    else:
        f += floor_ridge(n, L, d)
    return f + 2.0 * n * d * L  # update


def floor_mmdelm(n: int, d_in: tuple[int, ...], sizes: list[int], k1: int, q: int = 2) -> tuple[float, dict[str, float]]:
    """Floor flops of ``MMDELM(n_hidden=sizes, k1, k2=len(sizes)-k1)`` on inputs of widths ``d_in``."""
    parts: dict[str, float] = {}
    codes = []
    for j, d in enumerate(d_in):
        for i in range(k1):
            parts[f"branch{j}[{i}]"] = floor_ae_layer(n, d, sizes[i])
            d = sizes[i]
        codes.append(d)
    d = sum(codes)
    for i in range(k1, len(sizes)):
        parts[f"shared[{i - k1}]"] = floor_ae_layer(n, d, sizes[i])
        d = sizes[i]
    parts["readout"] = floor_ridge(n, d, q)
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


def _hpelm_in_process():
    try:
        for name, val in (("int", int), ("float", float), ("bool", bool), ("object", object)):
            if name not in np.__dict__:
                setattr(np, name, val)
        import hpelm  # noqa: F401

        return hpelm
    except ImportError:
        return None


def bench_a(repeats: int, hpelm_python: str, quiet_wait: float) -> dict:
    X, y = data_a()
    T = np.eye(2, dtype=np.float32)[y]
    hp = _hpelm_in_process()
    mm_times, hp_times = [], []
    hp_note = "in-process"
    model = None
    for r in range(repeats + 1):  # r = 0: warm-up (thread pools, first-touch allocations), not timed
        wait_quiet(quiet_wait)
        model = ELMClassifier(n_hidden=L, lam=1.0, random_state=r)
        t = time.perf_counter()
        model.fit(X, y)
        if r:
            mm_times.append(time.perf_counter() - t)
        if hp is not None:
            e = hp.ELM(X.shape[1], 2, precision="single")
            e.add_neurons(L, "sigm")
            t = time.perf_counter()
            e.train(X, T)
            if r:
                hp_times.append(time.perf_counter() - t)
    if hp is None:
        if Path(hpelm_python).exists():
            with tempfile.TemporaryDirectory() as d:
                data = Path(d) / "data.npz"
                np.savez(data, X=X, T=T)
                out = subprocess.run([hpelm_python, "-c", HPELM_CHILD, str(data), str(repeats), str(L)],
                                     capture_output=True, text=True, check=True)
                hp_times = json.loads(out.stdout.strip().splitlines()[-1])["times"]
            hp_note = f"subprocess {hpelm_python} (after the mmdelm fits)"
        else:
            hp_note = "hpelm not available"
    assert model is not None
    with linalg.profile() as prof:
        ELMClassifier(n_hidden=L, lam=1.0, random_state=0).fit(X, y)
    return {
        "mmdelm": mm_times,
        "hpelm": hp_times,
        "hpelm_how": hp_note,
        "flops": floor_elm(N, D_RGB, L, 2),
        "train_acc": model.score(X, y),
        "phases": prof,
    }


def fit_mmdelm_child(n: int, n_hidden: int, peak_repeats: int = 3, profile_phases: bool = True) -> dict:
    """Fit MMDELM once on ``synthetic(n)`` (call in a fresh process); a JSON-able record."""
    x_rgb, x_depth, y = synthetic(n)
    peak = peak_gflops(peak_repeats, dtypes=(np.float32,))["float32"] if peak_repeats else None
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    model = MMDELM(n_hidden=n_hidden, lam=1.0, k1=2, k2=2, random_state=0)
    with ForeignLoad() as load, linalg.profile() as prof:
        t = time.perf_counter()
        model.fit([x_rgb, x_depth], y)
        dt = time.perf_counter() - t
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    floor, parts = floor_mmdelm(n, (D_RGB, D_DEPTH), [n_hidden] * 4, 2)
    steps = {f"{l.name}[{l.layer_index}]": [l.solve_info_.path, l.solve_info_.extra.get("newton_steps", 0),
                                             l.solve_info_.extra.get("newton_schulz_steps", 0)]
             for p in model.pieces_ if p.stack is not None for l in p.stack.layers_}
    fallbacks = [f"{l.name}[{l.layer_index}]" for p in model.pieces_ if p.stack is not None
                 for l in p.stack.layers_ if l.solve_info_.fallback] + (
        ["readout"] if model.readout_.solve_info_.fallback else [])
    return {"n": n, "n_hidden": n_hidden, "seconds": dt, "peak_rss_kib": rss1, "rss_before_fit_kib": rss0,
            "floor": floor, "floor_parts": parts, "phases": prof if profile_phases else {},
            "steps": steps, "fallbacks": fallbacks, "peak_gflops": peak, "foreign_cores": load.cores,
            "train_acc": model.score([x_rgb, x_depth], y)}


def run_child(args: list[str], quiet_wait: float) -> dict:
    wait_quiet(quiet_wait)
    out = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(out.stderr)
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench_b(repeats: int, quiet_wait: float) -> list[dict]:
    return [run_child(["--child-mmdelm", str(N), str(L)], quiet_wait) for _ in range(repeats)]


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
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--part", choices=("a", "b", "all"), default="all")
    ap.add_argument("--repeats", type=int, default=3, help="MMDELM fits (fresh processes)")
    ap.add_argument("--repeats-a", type=int, default=5, help="alternating ELMClassifier / hpelm fits")
    ap.add_argument("--hpelm-python", default="/tmp/benchenv/bin/python")
    ap.add_argument("--quiet-wait", type=float, default=60.0,
                    help="seconds to wait at most for an idle machine before each measurement")
    ap.add_argument("--out", default=str(Path(__file__).with_name("results_elm.md")))
    ap.add_argument("--no-save", action="store_true")
    ap.add_argument("--child-mmdelm", nargs=2, type=int, metavar=("N", "N_HIDDEN"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_mmdelm:
        print(json.dumps(fit_mmdelm_child(*args.child_mmdelm)))
        return

    env = {k: os.environ.get(k, "(unset)") for k in ("OPENBLAS_CORETYPE", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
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
        "PEAK_LINE",
        f"- CPU taken by other processes (average cores of 2) during: peak {load_peak.cores:.2f}, PART_A, PART_B",
        "",
    ]
    notes: list[str] = []
    load_a = load_b = None
    peaks = [peak["float32"]]
    a = runs = None
    if args.part in ("a", "all"):
        with ForeignLoad() as load_a:
            a = bench_a(args.repeats_a, args.hpelm_python, args.quiet_wait)
    if args.part in ("b", "all"):
        with ForeignLoad() as load_b:
            runs = bench_b(args.repeats, args.quiet_wait)
        peaks += [r["peak_gflops"] for r in runs if r["peak_gflops"]]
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
        lines.append(f"| (a) ELMClassifier.fit N={N} d={D_RGB} L={L} f32 | {mm_b:.2f} | {mm_m:.2f} | {gf:.0f} | "
                     f"{gf / mm_b:.0f} | {100 * gf / mm_b / p32:.0f}% | <= 0.6 x hpelm | "
                     + (f"{'yes' if mm_b <= 0.6 * min(a['hpelm']) else 'NO'} ({mm_b / min(a['hpelm']):.2f}x) |"
                        if a["hpelm"] else "n/a |"))
        if a["hpelm"]:
            hb, hm = min(a["hpelm"]), float(np.median(a["hpelm"]))
            lines.append(f"| (a) hpelm 1.0.10 ELM.train, same data | {hb:.2f} | {hm:.2f} | {gf:.0f} | {gf / hb:.0f} | "
                         f"{100 * gf / hb / p32:.0f}% | | |")
        notes.append(
            f"(a) hpelm timed {a['hpelm_how']}; {args.repeats_a} timed repeats after one untimed warm-up fit each "
            f"(alternating when in-process); mmdelm times {', '.join(f'{t:.2f}' for t in a['mmdelm'])} s, hpelm "
            f"{', '.join(f'{t:.2f}' for t in a['hpelm'])} s; ratio of medians "
            + (f"{mm_m / float(np.median(a['hpelm'])):.2f}x" if a["hpelm"] else "n/a")
            + f"; mmdelm train accuracy {a['train_acc']:.3f}; flops = projection 2NdL + syrk NL^2 + potrf L^3/3 "
            "(+ small terms), the same count for both; mmdelm phases: "
            + ", ".join(f"{k} {v[0]:.2f} s" for k, v in a["phases"].items()) + ".")
    if runs is not None:
        best = min(runs, key=lambda r: r["seconds"])
        secs = [r["seconds"] for r in runs]
        rss = max(r["peak_rss_kib"] for r in runs) / 2**20
        gf = best["floor"] / 1e9
        b = best["seconds"]
        floor_s = best["floor"] / (p32 * 1e9)
        ratio = b / floor_s
        lines.append(f"| (b) MMDELM.fit N={N} L={L} k1=k2=2 d={D_RGB}+{D_DEPTH} f32 | {b:.1f} | "
                     f"{float(np.median(secs)):.1f} | {gf:.0f} | {gf / b:.0f} | {100 * gf / b / p32:.0f}% | "
                     f"<= 1.45 x floor ({1.45 * floor_s:.1f} s) | {'yes' if ratio <= 1.45 else 'NO'} "
                     f"({ratio:.2f}x; floor {floor_s:.1f} s) |")
        lines.append(f"| (b) MMDELM.fit peak RSS (fresh process) | {rss:.2f} GiB | | | | | < 2 GiB | "
                     f"{'yes' if rss < 2 else 'NO'} |")
        lines += ["", f"Phases of the best MMDELM fit ({b:.1f} s; executed flops of the algorithm as run, "
                  f"against the {p32:.0f} GFLOP/s peak):", ""]
        lines += phase_table(best["phases"], b, p32)
        executed = sum(v[1] for v in best["phases"].values())
        notes.append(
            f"(b) times {', '.join(f'{s:.1f}' for s in secs)} s (other processes took "
            f"{', '.join('%.2f' % r['foreign_cores'] for r in runs)} cores during each fit); "
            f"executed {executed / 1e9:.0f} GFLOP = {executed / best['floor']:.2f}x the floor; "
            "floor by layer (GFLOP): " + ", ".join(f"{k} {v / 1e9:.0f}" for k, v in best["floor_parts"].items())
            + f"; polar/ridge steps [path, Newton, Newton-Schulz]: {best['steps']}; float64 fallbacks: "
            f"{best['fallbacks'] or 'none'}; RSS before fit (data + libraries) "
            f"{best['rss_before_fit_kib'] / 2**20:.2f} GiB; train accuracy {best['train_acc']:.4f}.")
    lines += ["", *[f"- {n}" for n in notes], ""]
    text = "\n".join(lines)
    text = text.replace("PART_A", f"(a) {load_a.cores:.2f}" if load_a else "(a) -")
    text = text.replace("PART_B", f"(b) {load_b.cores:.2f}" if load_b else "(b) -")
    print(text)
    if not args.no_save:
        write_text(args.out, text)


if __name__ == "__main__":
    main()
