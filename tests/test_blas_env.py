"""Importing mmdelm (and the stages, which import it first) sets OpenBLAS's idle-spin time before
numpy loads its OpenBLAS, unless the environment already sets it (mmdelm.OPENBLAS_THREAD_TIMEOUT)."""

from __future__ import annotations

import os
import subprocess
import sys

import mmdelm
from tests.helpers import ROOT


PRINT_TIMEOUT = "import os, sys; print(os.environ.get('OPENBLAS_THREAD_TIMEOUT'), 'numpy' in sys.modules)"


def _run(code: str, timeout: str | None = None) -> str:
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_THREAD_TIMEOUT"}
    if timeout is not None:
        env["OPENBLAS_THREAD_TIMEOUT"] = timeout
    env["PYTHONPATH"] = str(ROOT / "src")
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                          check=True).stdout.strip()


def test_import_sets_the_thread_timeout_before_numpy_loads():
    assert _run("import mmdelm; " + PRINT_TIMEOUT) == f"{mmdelm.OPENBLAS_THREAD_TIMEOUT} False"


def test_a_value_in_the_environment_is_kept():
    assert _run("import mmdelm; " + PRINT_TIMEOUT, timeout="8") == "8 False"


def test_stages_set_it_before_numpy_loads():
    # `python -m stages.<name>` imports the package `stages` first
    assert _run("import stages; " + PRINT_TIMEOUT) == f"{mmdelm.OPENBLAS_THREAD_TIMEOUT} False"
