"""How the cost of ``MMDELM.fit`` grows with the data (run by hand; prints a Markdown table and
saves it to results_scaling.md).

``MMDELM(n_hidden=n_h, k1=2, k2=2, lam=1)`` on ``bench_elm.synthetic(N)`` (RGB 1728 + depth 576
features, float32) for N in {1600, 3200, 6400, 12800} x n_h in {1000, 2000, 4000}, every fit in a
fresh process (so its peak RSS is its own), smallest first, each after waiting (up to
``--quiet-wait`` s) for the machine to be idle; the CPU other processes took during each fit is
recorded.

Beside the measurements, the cost model ``t = a N n_h^2 + c N n_h + b n_h^3 + e n_h^2`` with
non-negative coefficients fitted by least squares on the relative errors (every point weighs the
same whatever its size); ``e n_h^2`` is the random orthonormal weights of the first layers
(``2 d n_h^2`` for d >= n_h, whatever N).
The ``N n_h^2`` term is the projections, Grams, right-hand sides and updates of the layers whose
input has width n_h or 2 n_h (about 34 flops per N n_h^2 for k1 = k2 = 2); the ``N n_h`` term the
first layers', whose inputs have the fixed widths d = 1728 and 576 (about 6 (1728 + 576) flops
per N n_h); the ``n_h^3`` term the Cholesky factors, the triangular solves and the three polar
factors (Newton steps). Where N < n_h the ridge layers solve the dual (N x N) system instead,
so their cost is ``N^2 n_h`` (those points are marked). Peak memory beside
``m = m0 + m1 N n_h + m2 n_h^2`` (least squares on the same points).

Usage::

    .venv/bin/python benchmarks/bench_scaling.py                   # the whole grid, 1 fit each
    .venv/bin/python benchmarks/bench_scaling.py --repeats 2 --n 1600 3200 --n-hidden 1000 2000
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_elm  # noqa: E402  (first: it imports mmdelm before numpy)
import numpy as np  # noqa: E402
import scipy.optimize  # noqa: E402
from mmdelm.io import write_text  # noqa: E402


def fit_model(columns: list[np.ndarray], y: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """Non-negative least squares ``y ~ sum_j columns[j] * c_j`` with row weights ``w`` (a cost
    model's coefficients are times per operation: never negative)."""
    A = np.column_stack(columns)
    if w is not None:
        A, y = A * w[:, None], y * w
    return scipy.optimize.nnls(A, y)[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[1600, 3200, 6400, 12800])
    ap.add_argument("--n-hidden", type=int, nargs="+", default=[1000, 2000, 4000])
    ap.add_argument("--repeats", type=int, default=1, help="fits per point (the best is kept)")
    ap.add_argument("--quiet-wait", type=float, default=120.0)
    ap.add_argument("--out", default=str(Path(__file__).with_name("results_scaling.md")))
    ap.add_argument("--no-save", action="store_true")
    args = ap.parse_args()

    t_start = time.perf_counter()
    bench_elm.wait_quiet(args.quiet_wait)
    with bench_elm.ForeignLoad() as load_peak:
        peak = bench_elm.peak_gflops(5, dtypes=(np.float32,))["float32"]
    grid = sorted(((n, h) for n in args.n for h in args.n_hidden), key=lambda p: p[0] * p[1] ** 2 + p[1] ** 3)
    rows = []
    for n, h in grid:
        runs = [bench_elm.run_child(["--child-mmdelm", str(n), str(h)], args.quiet_wait) for _ in range(args.repeats)]
        best = min(runs, key=lambda r: r["seconds"])
        best["all_seconds"] = [r["seconds"] for r in runs]
        best["peak_rss_kib"] = max(r["peak_rss_kib"] for r in runs)
        rows.append(best)
        print(f"N={n:6d} n_h={h:5d}: {best['seconds']:7.2f} s, peak RSS {best['peak_rss_kib'] / 2**20:.2f} GiB, "
              f"others {best['foreign_cores']:.2f} cores", flush=True)
    peak = max([peak] + [r["peak_gflops"] for r in rows if r["peak_gflops"]])

    N = np.array([r["n"] for r in rows], dtype=float)
    H = np.array([r["n_hidden"] for r in rows], dtype=float)
    t = np.array([r["seconds"] for r in rows])
    mem = np.array([r["peak_rss_kib"] / 2**20 for r in rows])
    a, c, b, e = fit_model([N * H**2, N * H, H**3, H**2], t, 1.0 / t)
    pred = a * N * H**2 + c * N * H + b * H**3 + e * H**2
    A = np.column_stack([np.ones_like(N), N * H, H**2])
    m0, m1, m2 = np.linalg.lstsq(A, mem, rcond=None)[0]
    mem_pred = A @ np.array([m0, m1, m2])

    lines = [
        "# MMDELM.fit: time and memory against N and n_h",
        "",
        f"- command: `{' '.join([Path(sys.executable).as_posix()] + sys.argv)}` (from {bench_elm.ROOT})",
        f"- machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores (shared with other "
        f"sessions' processes); numpy {np.__version__}; sgemm peak (4000^3, best in this run) {peak:.0f} GFLOP/s; "
        f"other processes took {load_peak.cores:.2f} cores during the peak measurement",
        f"- model: MMDELM(n_hidden=n_h, k1=2, k2=2, lam=1), float32, on bench_elm.synthetic(N) (d = 1728 + 576); "
        f"each fit in a fresh process, best of {args.repeats}; wall time {time.perf_counter() - t_start:.0f} s "
        "for the whole grid",
        f"- fitted time model: **t = {a:.3e} N n_h^2 + {c:.3e} N n_h + {b:.3e} n_h^3 + {e:.3e} n_h^2 seconds** "
        f"(non-negative relative least squares over all points); at the measured peak that is "
        f"{a * peak * 1e9:.1f} flops per N n_h^2, {c * peak * 1e9:.0f} per N n_h, {b * peak * 1e9:.1f} per n_h^3 "
        f"and {e * peak * 1e9:.0f} per n_h^2",
        f"- fitted memory model: peak RSS = {m0:.3f} + {m1 * 1e9:.3f}e-9 N n_h + {m2 * 1e9:.3f}e-9 n_h^2 GiB "
        "(least squares; includes the data, Python and the libraries)",
        "",
        "| N | n_h | time (s) | model (s) | model error | peak RSS (GiB) | memory model (GiB) | "
        "others' cores | Newton steps | note |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r, p, mp in zip(rows, pred, mem_pred):
        newton = sum(v[1] + v[2] for v in r["steps"].values() if v[0] == "newton")
        note = []
        if r["n"] < r["n_hidden"]:
            note.append("N < n_h: dual ridge")
        if r["fallbacks"]:
            note.append("float64 fallback: " + ", ".join(r["fallbacks"]))
        lines.append(f"| {r['n']} | {r['n_hidden']} | {r['seconds']:.2f} | {p:.2f} | {100 * (p / r['seconds'] - 1):+.0f}% | "
                     f"{r['peak_rss_kib'] / 2**20:.2f} | {mp:.2f} | {r['foreign_cores']:.2f} | {newton} | "
                     f"{'; '.join(note)} |")
    lines += [
        "",
        "Reading it: at fixed n_h the time grows about linearly in N (the N n_h^2 and N n_h terms: GEMMs) on top "
        "of a constant per n_h (Cholesky and polar factors, random weights). Four terms do not describe every "
        "point: the ridge layers switch to the dual (N x N) system where N < n_h, and the polar's Newton steps "
        "vary with the data; the model error of each point is in the table, so use the model for orders of "
        "magnitude (fitted on N >= 1600) and the measured rows where they apply.",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if not args.no_save:
        write_text(args.out, text)


if __name__ == "__main__":
    main()
