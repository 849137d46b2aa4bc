"""Which BLAS kernel a benchmark runs on, and the environment of a user's machine (issue 19).

These machines set ``OPENBLAS_CORETYPE`` (and ``OPENBLAS_L2_SIZE``) for old OpenBLAS builds;
on their AVX-512 processors that forces the Haswell kernel on the current OpenBLAS of the pinned
numpy and scipy wheels, at about half the matrix-multiply speed that a user's machine (neither
variable set) gets. Tests and CI keep the variables as they are; benchmarks report both.
"""

from __future__ import annotations

from collections.abc import Mapping

#: The variables these machines set and a user's machine does not.
FORCED = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")


def user_environment(env: Mapping[str, str]) -> dict[str, str]:
    """``env`` without the :data:`FORCED` variables."""
    return {k: v for k, v in env.items() if k not in FORCED}


def blas_kernel() -> str:
    """The BLAS libraries loaded in this process and the kernel each chose (threadpoolctl,
    the ``bench`` extra), with the :data:`FORCED` variables as they are set."""
    import os

    forced = ", ".join(f"{k}={os.environ.get(k, '(unset)')}" for k in FORCED)
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return f"kernel unknown (pip install -e '.[bench]' for threadpoolctl); {forced}"
    libraries = [f"{i['internal_api']} {i['version']} ({i.get('prefix')}): {i.get('architecture')} kernel, "
                 f"{i['num_threads']} threads" for i in threadpool_info() if i.get("user_api") == "blas"]
    return f"{'; '.join(libraries) or 'no BLAS library loaded'}; {forced}"
