"""What the stages that run models share: timing and flop counting of their kernels.

Apart from :mod:`stages._app`, which every stage imports: only these stages need the profile.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

from mmdelm import profiling


@contextmanager
def compute_record(stage: str) -> Iterator[dict[str, float]]:
    """Time the block and count the flops of the model kernels it runs
    (:func:`mmdelm.profiling.profile`); at exit the yielded dict holds ``<stage>_s`` (wall
    seconds), ``gflop`` (the kernels' analytic count), ``gflop_per_s`` (their ratio) and
    ``sgemm_peak_gflop_per_s`` (:func:`mmdelm.profiling.sgemm_peak`, measured right after the
    block in the same process), for the stage's metrics file: how far the stage runs from the
    machine's matrix-multiply peak."""
    record: dict[str, float] = {}
    start = time.perf_counter()
    with profiling.profile() as phases:
        yield record
    seconds = time.perf_counter() - start
    gflop = profiling.executed_gflop(phases)
    record.update({f"{stage}_s": round(seconds, 2), "gflop": round(gflop, 3),
                   "gflop_per_s": round(gflop / seconds, 1) if seconds > 0 else 0.0,
                   "sgemm_peak_gflop_per_s": round(profiling.sgemm_peak(), 1)})
