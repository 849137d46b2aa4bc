"""Scratch memory: the large temporaries of one fit, kept for the next.

Why: on a virtual machine whose hypervisor backs guest memory lazily and takes freed pages back
(virtio-balloon free page reporting, as on the machines this project is measured on), the
first write to memory that was freed more than a few seconds ago costs about 2-3 ms per MiB,
so filling a fresh 6400 x 4000 float32 hidden layer (98 MiB) costs ~0.3 s on top of the GEMM
that computes it (~0.3 s). The kernels take their large outputs and temporaries (standardised
inputs, hidden layers and intermediate codes, Gram matrices, polar-iteration buffers) from a
bounded pool (:func:`take`, a drop-in for ``np.empty``), so a process that fits many models (a
cross-validation, a sweep, a benchmark) writes to memory it already holds.

Nobody gives memory back by hand: an array from :func:`take` lends a pooled buffer, and the
buffer returns to the pool when that array and every view of it are gone (a finaliser on the
lease object that every such array reaches through its ``base``). So code that takes a buffer
only has to stop using it, as with ``np.empty``; a live view can never see its memory reused.
The numbers are the same bit for bit: only where they are stored changes (every caller writes
a buffer fully before it reads it).

At most :data:`MAX_BYTES` are kept, the least recently returned dropped first; :func:`clear`
returns them all to the system.
"""

from __future__ import annotations

import threading
import weakref
from collections import deque
from typing import Any

import numpy as np

__all__ = ["take", "clear", "held_bytes", "MAX_BYTES", "MIN_BYTES"]

#: most bytes kept for reuse (about one n_h = 4000 MM-DELM fit's working set at N = 6400)
MAX_BYTES = 1 << 30
#: smaller arrays are left to malloc, which reuses small blocks itself
MIN_BYTES = 1 << 22

_FREE: list[np.ndarray] = []  # flat uint8 buffers nothing reads, the most recently returned last
# Buffers whose last array just died. A finaliser runs wherever the last reference drops (also
# inside take, under the lock, when the garbage collector runs there), so it only appends here,
# which needs no lock; take, held_bytes and clear move these into _FREE under the lock.
_RETURNED: deque[np.ndarray] = deque()
_LOCK = threading.Lock()


class _Lease:
    """A pooled buffer lent out: the ``base`` that every array taken from it leads to."""

    __slots__ = ("__array_interface__", "__weakref__")

    def __init__(self, raw: np.ndarray) -> None:
        self.__array_interface__ = {"data": (raw.ctypes.data, False), "shape": raw.shape,
                                    "typestr": "|u1", "version": 3}


def take(shape: tuple[int, ...], dtype: Any, order: str = "C") -> np.ndarray:
    """An uninitialised C- or F-contiguous array (like ``np.empty``). A large one lives in a
    kept buffer of at least its size and less than twice it when there is one, and its buffer
    is kept for a later take when the array and its views are gone."""
    dtype = np.dtype(dtype)
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if nbytes < MIN_BYTES:
        return np.empty(shape, dtype=dtype, order=order)
    raw = None
    with _LOCK:
        _sort_returned()
        fits = [i for i, r in enumerate(_FREE) if nbytes <= r.nbytes < 2 * nbytes]
        if fits:
            raw = _FREE.pop(min(fits, key=lambda i: _FREE[i].nbytes))
    if raw is None:
        raw = np.empty(nbytes, dtype=np.uint8)
    lease = _Lease(raw)
    weakref.finalize(lease, _RETURNED.append, raw).atexit = False
    return np.asarray(lease)[:nbytes].view(dtype).reshape(shape, order=order)


def _sort_returned() -> None:
    """Move returned buffers into ``_FREE`` and drop the oldest beyond MAX_BYTES (under the lock)."""
    while _RETURNED:
        _FREE.append(_RETURNED.popleft())
    total = sum(r.nbytes for r in _FREE)
    while _FREE and total > MAX_BYTES:
        total -= _FREE.pop(0).nbytes


def held_bytes() -> int:
    """Bytes kept for reuse now."""
    with _LOCK:
        _sort_returned()
        return sum(r.nbytes for r in _FREE)


def clear() -> None:
    """Give every kept buffer back to the system."""
    with _LOCK:
        _RETURNED.clear()
        _FREE.clear()
