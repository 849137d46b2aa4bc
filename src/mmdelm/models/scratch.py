"""Scratch memory: the large temporaries of one fit, kept for the next.

Why: on a virtual machine whose hypervisor backs guest memory lazily and takes freed pages back
(virtio-balloon free page reporting, as on the machines this project is measured on), the
first write to memory that was freed more than a few seconds ago costs about 2-3 ms per MiB,
so filling a fresh 6400 x 4000 float32 hidden layer (98 MiB) costs ~0.3 s on top of the GEMM
that computes it (~0.3 s). A fit's large temporaries (standardised inputs, hidden layers and
intermediate codes, Gram matrices, polar-iteration buffers) are taken from a bounded pool
(:func:`take`) and given back when dead (:func:`give`), so a process that fits many models
(a cross-validation, a sweep, a benchmark) writes to memory it already holds. The numbers are
the same bit for bit: only where they are stored changes (every buffer is fully written
before it is read).

At most :data:`MAX_BYTES` are kept, the least recently given dropped first; :func:`clear`
returns them all to the system.
"""

from __future__ import annotations

import sys
import threading
from typing import Any

import numpy as np

__all__ = ["take", "give", "clear", "held_bytes", "MAX_BYTES", "MIN_BYTES"]

#: most bytes kept for reuse (about one n_h = 4000 MM-DELM fit's working set at N = 6400)
MAX_BYTES = 1 << 30
#: smaller arrays are left to malloc, which reuses small blocks itself
MIN_BYTES = 1 << 22

_FREE: list[np.ndarray] = []  # flat uint8 views of dead buffers, the most recently given last
_LOCK = threading.Lock()


def take(shape: tuple[int, ...], dtype: Any, order: str = "C") -> np.ndarray:
    """An uninitialised C- or F-contiguous array (like ``np.empty``), in a kept buffer of at
    least its size and less than twice it when there is one."""
    dtype = np.dtype(dtype)
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if nbytes < MIN_BYTES:
        return np.empty(shape, dtype=dtype, order=order)
    raw = None
    with _LOCK:
        fits = [i for i, r in enumerate(_FREE) if nbytes <= r.nbytes < 2 * nbytes]
        if fits:
            raw = _FREE.pop(min(fits, key=lambda i: _FREE[i].nbytes))
    if raw is None:
        return np.empty(shape, dtype=dtype, order=order)
    return raw[:nbytes].view(dtype).reshape(shape, order=order)


def give(a: np.ndarray) -> None:
    """Keep the memory of ``a``, a temporary its caller no longer reads, for a later
    :func:`take`. The caller must hold ``a`` under one name only and not use it afterwards;
    an array that something else still references (another name, a view, a container) is
    left alone (CPython reference counts), as are small arrays and memory numpy does not own."""
    if not isinstance(a, np.ndarray) or a.nbytes < MIN_BYTES or not (a.flags.c_contiguous or a.flags.f_contiguous):
        return
    owner = a if a.base is None else a.base  # (numpy points a view's base at the owner)
    if (not isinstance(owner, np.ndarray) or not owner.flags.owndata or not owner.flags.writeable
            or not (owner.flags.c_contiguous or owner.flags.f_contiguous)):
        return
    # a temporary held by its caller under one name has _ONE_NAME references here (the caller's
    # name, this parameter, _references' argument); the owner of a view has as many (the view's
    # base pointer, the name owner) and an owner that is ``a`` itself one more (the name owner)
    if owner is a:
        if _references(a) > _ONE_NAME + 1:
            return
    elif _references(a) > _ONE_NAME or _references(owner) > _ONE_NAME:
        return
    raw = owner.reshape(-1, order="A").view(np.uint8)
    with _LOCK:
        _FREE.append(raw)
        total = sum(r.nbytes for r in _FREE)
        while _FREE and total > MAX_BYTES:
            total -= _FREE.pop(0).nbytes


def _references(a: Any) -> int:
    return sys.getrefcount(a)


def _probe(a: Any) -> int:
    return _references(a)


def _one_name() -> int:
    """What :func:`give` counts for an array its caller holds under one name, measured through
    the same call chain: the interpreter's own reference counting differs between versions."""
    held = object()
    return _probe(held)


_ONE_NAME = _one_name()


def held_bytes() -> int:
    """Bytes kept for reuse now."""
    with _LOCK:
        return sum(r.nbytes for r in _FREE)


def clear() -> None:
    """Give every kept buffer back to the system."""
    with _LOCK:
        _FREE.clear()
