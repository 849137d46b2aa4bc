"""Benchmark of the ELM core (run by hand; prints a Markdown table, saves it to results_elm.md).

(a) ``ELMClassifier.fit`` at N=6400, d=1728, L=4000, float32 beside hpelm 1.0.10's ELM
    (``hpelm.ELM(1728, 2, precision='single'); add_neurons(4000, 'sigm'); train(X, T)``) on the
    same data in the same run (target: mmdelm <= 0.75 x hpelm).
(b) ``MMDELM.fit`` at the paper's size (N=6400, n_hidden=4000, k1=k2=2, d=1728+576), float32,
    in a fresh subprocess: wall time and peak RSS (targets: < 45 s, < 3 GiB).

Every time is quoted with its achieved GFLOP/s, the flops of each matmul / factorisation counted
analytically from the fitted model (``flops_*`` below), against this machine's measured sgemm
peak (4000^3).

hpelm is not a project dependency. Put it in a benchmark-only environment, e.g.::

    python -m venv /tmp/benchenv
    /tmp/benchenv/bin/pip install hpelm==1.0.10 numpy==2.4.6 scipy==1.17.1

and run this file with that interpreter (it imports mmdelm from ../src), or with the project's
interpreter: hpelm is then timed in a subprocess of ``--hpelm-python`` (default
/tmp/benchenv/bin/python) on the same data. Usage::

    /tmp/benchenv/bin/python benchmarks/bench_elm.py            # everything
    python benchmarks/bench_elm.py --part a --repeats 3
    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python benchmarks/bench_elm.py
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

N, D_RGB, D_DEPTH, L = 6400, 1728, 576, 4000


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


# --------------------------------------------------------------------------------------------
# analytic flop counts (one multiply-add = 2 flops; syrk = N L^2; potrf = L^3/3)


def _flops_random_weights(d: int, L: int, weights: str) -> float:
    if weights != "orthogonal":
        return 0.0
    m, k = max(d, L), min(d, L)
    if m >= 2 * k:  # Cholesky-QR: syrk + potrf + trsm
        return 2.0 * m * k * k + k**3 / 3.0
    return 2.0 * m * k * k - 2.0 * k**3 / 3.0  # ?orgqr of k reflectors


def _flops_ridge(n: int, L: int, q: int, path: str) -> float:
    if path == "dual":
        return n * n * L + n**3 / 3.0 + 2.0 * n * n * q + 2.0 * n * L * q
    return n * L * L + 2.0 * n * L * q + L**3 / 3.0 + 2.0 * L * L * q


def flops_ae_layer(layer, n: int) -> float:
    d, L = layer.W_.shape
    f = _flops_random_weights(d, L, layer.weights) + 2.0 * n * d * L  # draw + projection
    info = layer.solve_info_
    if layer.solver_ == "procrustes":
        f += 2.0 * n * L * d  # M = H^T T
        if info.path == "newton":
            newton = info.extra.get("newton_steps", info.iterations)
            schulz = info.extra.get("newton_schulz_steps", 0)
            f += newton * (8.0 / 3.0) * L**3 + schulz * 3.0 * L**3  # getrf+getrs / syrk+symm
        else:
            f += 22.0 * L**3  # SVD (rough)
    else:
        f += _flops_ridge(n, L, d, info.path)
    return f + 2.0 * n * d * L  # update g(X W + b)


def flops_mmdelm(model: MMDELM, n: int) -> tuple[float, dict[str, float]]:
    parts: dict[str, float] = {}
    for stack in list(model.branch_stacks_) + [model.shared_stack_]:
        if stack is None:
            continue
        for layer in stack.layers_:
            parts[f"{layer.name}[{layer.layer_index}] {layer.solver_}"] = flops_ae_layer(layer, n)
    L_code, C = model.readout_.coef_.shape
    parts["readout"] = _flops_ridge(n, L_code, C, model.readout_.solve_info_.path)
    return sum(parts.values()), parts


def flops_elm(n: int, d: int, L: int, C: int) -> float:
    return 2.0 * n * d * L + _flops_ridge(n, L, C, "primal")


# --------------------------------------------------------------------------------------------
# measurements


class ForeignLoad:
    """CPU time other processes used while a block ran: busy jiffies of the whole machine
    (/proc/stat) minus this process's and its children's CPU time (they distort timings on a
    2-core machine; the report quotes them)."""

    @staticmethod
    def _busy() -> float:
        with open("/proc/stat") as fh:
            f = [float(x) for x in fh.readline().split()[1:]]
        return (f[0] + f[1] + f[2] + f[5] + f[6] + (f[7] if len(f) > 7 else 0.0)) / os.sysconf("SC_CLK_TCK")

    @staticmethod
    def _own() -> float:
        a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime

    def __enter__(self) -> "ForeignLoad":
        self.t0, self.b0, self.o0 = time.perf_counter(), self._busy(), self._own()
        return self

    def __exit__(self, *exc) -> None:
        wall = time.perf_counter() - self.t0
        foreign = max(0.0, (self._busy() - self.b0) - (self._own() - self.o0))
        self.cores = foreign / wall if wall > 0 else 0.0  # average number of cores taken by others


def peak_gflops(repeats: int = 5) -> dict[str, float]:
    rng = np.random.default_rng(0)
    res = {}
    for dt in (np.float32, np.float64):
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


def data_a(n: int = N, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """iid standard-normal float32 features and labels from a random hyperplane: hpelm's own
    (unregularised) Cholesky succeeds on them, so its fast path is what is timed (on
    correlated, offset data like ``synthetic`` its Gram is singular and it drops to lstsq)."""
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((n, D_RGB), dtype=np.float32)
    y = (X @ rng.standard_normal(D_RGB, dtype=np.float32) > 0).astype(np.int64)
    return X, y


def bench_a(repeats: int, hpelm_python: str) -> dict:
    X, y = data_a()
    T = np.eye(2, dtype=np.float32)[y]
    hp = _hpelm_in_process()
    mm_times, hp_times = [], []
    hp_note = "in-process"
    model = None
    for r in range(repeats + 1):  # r = 0: warm-up (thread pools, first-touch allocations), not timed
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
            hp_note = f"subprocess {hpelm_python}"
        else:
            hp_note = "hpelm not available"
    assert model is not None
    return {
        "mmdelm": mm_times,
        "hpelm": hp_times,
        "hpelm_how": hp_note,
        "flops": flops_elm(N, D_RGB, L, 2),
        "train_acc": model.score(X, y),
    }


def child_mmdelm() -> None:
    """Fit MMDELM once at the paper's size; print JSON (run in a fresh process)."""
    x_rgb, x_depth, y = synthetic()
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    model = MMDELM(n_hidden=L, lam=1.0, k1=2, k2=2, random_state=0)
    t = time.perf_counter()
    model.fit([x_rgb, x_depth], y)
    dt = time.perf_counter() - t
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    total, parts = flops_mmdelm(model, N)
    steps = {f"{l.name}[{l.layer_index}]": (l.solve_info_.path, l.solve_info_.iterations)
             for s in list(model.branch_stacks_) + [model.shared_stack_] for l in s.layers_}
    print(json.dumps({"seconds": dt, "peak_rss_kib": rss1, "rss_before_fit_kib": rss0,
                      "flops": total, "parts": parts, "steps": steps,
                      "train_acc": model.score([x_rgb, x_depth], y)}))


def bench_b(repeats: int) -> list[dict]:
    runs = []
    for _ in range(repeats):
        out = subprocess.run([sys.executable, __file__, "--child-mmdelm"], capture_output=True, text=True)
        if out.returncode != 0:
            raise RuntimeError(out.stderr)
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    return runs


# --------------------------------------------------------------------------------------------
# report


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--part", choices=("a", "b", "all"), default="all")
    ap.add_argument("--repeats", type=int, default=3, help="MMDELM fits (fresh processes)")
    ap.add_argument("--repeats-a", type=int, default=5, help="alternating ELMClassifier / hpelm fits")
    ap.add_argument("--hpelm-python", default="/tmp/benchenv/bin/python")
    ap.add_argument("--out", default=str(Path(__file__).with_name("results_elm.md")))
    ap.add_argument("--no-save", action="store_true")
    ap.add_argument("--child-mmdelm", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_mmdelm:
        child_mmdelm()
        return

    env = {k: os.environ.get(k, "(unset)") for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE", "OPENBLAS_NUM_THREADS")}
    with ForeignLoad() as load_peak:
        peak = peak_gflops()
    lines = [
        "# ELM benchmark",
        "",
        f"- command: `{' '.join([sys.executable] + sys.argv)}` (from {ROOT}); hpelm "
        "1.0.10 lives only in that benchmark environment, not in the project's dependencies",
        f"- machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; numpy {np.__version__}; "
        f"env {', '.join(f'{k}={v}' for k, v in env.items())}",
        f"- measured matmul peak (4000^3, best of 5): **{peak['float32']:.0f} GFLOP/s float32**, "
        f"{peak['float64']:.0f} GFLOP/s float64",
        f"- CPU taken by other processes (average cores of 2) during: peak {load_peak.cores:.2f}, "
        "PART_A, PART_B",
        "",
        "| what | best (s) | median (s) | GFLOP (analytic) | GFLOP/s (best) | % of sgemm peak | target | met |",
        "|---|---|---|---|---|---|---|---|",
    ]
    notes = []
    load_a = load_b = None
    if args.part in ("a", "all"):
        with ForeignLoad() as load_a:
            a = bench_a(args.repeats_a, args.hpelm_python)
        mm_b, mm_m = min(a["mmdelm"]), float(np.median(a["mmdelm"]))
        gf = a["flops"] / 1e9
        lines.append(f"| (a) ELMClassifier.fit N={N} d={D_RGB} L={L} f32 | {mm_b:.2f} | {mm_m:.2f} | {gf:.0f} | "
                     f"{gf / mm_b:.0f} | {100 * gf / mm_b / peak['float32']:.0f}% | <= 0.75 x hpelm | "
                     + (f"{'yes' if mm_b <= 0.75 * min(a['hpelm']) else 'NO'} ({mm_b / min(a['hpelm']):.2f}x) |"
                        if a["hpelm"] else "n/a |"))
        if a["hpelm"]:
            hb, hm = min(a["hpelm"]), float(np.median(a["hpelm"]))
            lines.append(f"| (a) hpelm 1.0.10 ELM.train, same data | {hb:.2f} | {hm:.2f} | {gf:.0f} | {gf / hb:.0f} | "
                         f"{100 * gf / hb / peak['float32']:.0f}% | | |")
        notes.append(f"(a) hpelm timed {a['hpelm_how']}; {args.repeats_a} timed repeats after one untimed warm-up fit each (alternating when in-process); "
                     f"mmdelm train accuracy {a['train_acc']:.3f}; flops = projection 2NdL + syrk NL^2 "
                     f"+ potrf L^3/3 (+ small terms), the same count for both.")
    if args.part in ("b", "all"):
        with ForeignLoad() as load_b:
            runs = bench_b(args.repeats)
        secs = [r["seconds"] for r in runs]
        rss = max(r["peak_rss_kib"] for r in runs) / 2**20
        gf = runs[0]["flops"] / 1e9
        b = min(secs)
        lines.append(f"| (b) MMDELM.fit N={N} L={L} k1=k2=2 d={D_RGB}+{D_DEPTH} f32 | {b:.1f} | "
                     f"{float(np.median(secs)):.1f} | {gf:.0f} | {gf / b:.0f} | {100 * gf / b / peak['float32']:.0f}% | "
                     f"< 45 s | {'yes' if b < 45 else 'NO'} |")
        lines.append(f"| (b) MMDELM.fit peak RSS (fresh process) | {rss:.2f} GiB | | | | | < 3 GiB | "
                     f"{'yes' if rss < 3 else 'NO'} |")
        parts = runs[0]["parts"]
        notes.append("(b) flops by layer (GFLOP): " + ", ".join(f"{k} {v / 1e9:.0f}" for k, v in parts.items())
                     + f"; polar/ridge steps: {runs[0]['steps']}; RSS before fit (data + libraries) "
                     f"{runs[0]['rss_before_fit_kib'] / 2**20:.2f} GiB; train accuracy {runs[0]['train_acc']:.3f}.")
    lines += ["", *[f"- {n}" for n in notes], ""]
    text = "\n".join(lines)
    text = text.replace("PART_A", f"(a) {load_a.cores:.2f}" if load_a else "(a) -")
    text = text.replace("PART_B", f"(b) {load_b.cores:.2f}" if load_b else "(b) -")
    print(text)
    if not args.no_save:
        write_text(args.out, text)


if __name__ == "__main__":
    main()
