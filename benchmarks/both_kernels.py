"""Run a benchmark twice, as these machines set the environment and as a user's machine has it.

The second run is the same command with ``OPENBLAS_CORETYPE`` and ``OPENBLAS_L2_SIZE`` unset
(:mod:`benchmarks.blas`), so OpenBLAS picks its own kernel (AVX-512 where the processor has it;
issue 19). Each run measures its own peak; before each, the kernel it gets is printed::

    python benchmarks/both_kernels.py benchmarks/bench_predict.py --every 100 --no-comparison
    python benchmarks/both_kernels.py benchmarks/bench_elm.py --part b --no-save
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.blas import user_environment  # noqa: E402

#: Prints the kernel a process with a given environment gets (numpy loads OpenBLAS).
PROBE = "import numpy, sys; sys.path.insert(0, sys.argv[1]); from benchmarks.blas import blas_kernel; print(blas_kernel())"


def main() -> int:
    if len(sys.argv) < 2 or sys.argv[1] in ("-h", "--help"):
        print(__doc__)
        return 0 if len(sys.argv) >= 2 else 2
    command = [sys.executable, *sys.argv[1:]]
    status = 0
    for title, env in (("as this machine sets it", dict(os.environ)), ("as on a user's machine", user_environment(os.environ))):
        kernel = subprocess.run([sys.executable, "-c", PROBE, str(ROOT)], env=env, capture_output=True, text=True,
                                check=True).stdout.strip()
        print(f"## {title}\n\n- BLAS: {kernel}\n", flush=True)
        status = max(status, subprocess.run(command, env=env).returncode)
        print(flush=True)
    return status


if __name__ == "__main__":
    sys.exit(main())
