"""Run a benchmark twice, as these machines set the environment and as a user's machine has it.

The second run is the same command with ``OPENBLAS_CORETYPE`` and ``OPENBLAS_L2_SIZE`` unset
(:mod:`benchmarks.blas`), so OpenBLAS picks its own kernel (AVX-512 where the processor has it;
issue 19). Each run measures its own peak; before each, the kernel it gets is printed::

    python benchmarks/both_kernels.py benchmarks/bench_predict.py --every 100 --no-comparison
    python benchmarks/both_kernels.py benchmarks/bench_elm.py --part b --no-save
    python benchmarks/both_kernels.py --out benchmarks/results_elm.md benchmarks/bench_elm.py --no-save

``--out FILE`` (before the benchmark) also writes both runs' output, one section per kernel,
to ``FILE`` (atomically, once both have run; not when either fails).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "src"))

from benchmarks.blas import user_environment  # noqa: E402
from mmdelm.io import write_text  # noqa: E402

#: Prints the kernel a process with a given environment gets (numpy loads OpenBLAS).
PROBE = "import numpy, sys; sys.path.insert(0, sys.argv[1]); from benchmarks.blas import blas_kernel; print(blas_kernel())"


def main() -> int:
    args = sys.argv[1:]
    out = None
    if args[:1] == ["--out"]:
        if len(args) < 2:
            print("both_kernels.py: --out needs a file name", file=sys.stderr)
            return 2
        out, args = Path(args[1]), args[2:]
    if not args or args[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if args else 2
    command = [sys.executable, *args]
    status = 0
    sections: list[str] = []
    for title, env in (("as this machine sets it", dict(os.environ)), ("as on a user's machine", user_environment(os.environ))):
        kernel = subprocess.run([sys.executable, "-c", PROBE, str(ROOT)], env=env, capture_output=True, text=True,
                                check=True).stdout.strip()
        header = f"## {title}\n\n- BLAS: {kernel}\n"
        print(header, flush=True)
        # the benchmark's stdout is streamed as it runs and kept for --out; its stderr passes through
        proc = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, text=True)
        assert proc.stdout is not None
        lines = []
        for line in proc.stdout:
            print(line, end="", flush=True)
            lines.append(line)
        status = max(status, proc.wait())
        print(flush=True)
        # the benchmark's headings two levels down, under this kernel's
        sections.append(header + "\n" + "".join("##" + ln if ln.startswith("#") else ln for ln in lines).strip() + "\n")
    if out is not None and status == 0:
        text = f"# {Path(command[1]).name} on both kernels\n\n- command: `python benchmarks/both_kernels.py " \
               f"--out {out.as_posix()} {' '.join(args)}`\n\n" + "\n".join(sections)
        write_text(out, text)
    return status


if __name__ == "__main__":
    sys.exit(main())
