"""A setting that the library refuses, refused as the config check refuses one: one line and
exit 2 (a separate module so that only the stages using it depend on it in dvc.yaml)."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import TypeVar

from mmdelm.config import EXIT_CONFIG

T = TypeVar("T")


def checked(build: Callable[[], T]) -> T:
    """``build()``, or its ValueError (a bad setting, the message naming the key) printed as
    ``config: <message>`` and exit status 2."""
    try:
        return build()
    except ValueError as exc:
        print(f"config: {exc}", file=sys.stderr)
        raise SystemExit(EXIT_CONFIG) from None
