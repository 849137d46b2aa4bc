"""Write params.yaml: conf/ composed by Hydra exactly as `dvc exp run` does it.

    python -m stages.params [override ...]     e.g.  python -m stages.params model.n_hidden=2000

`dvc repro` only reads params.yaml, so run this after editing conf/ (tests/test_config.py fails
while the two disagree).
"""

from __future__ import annotations

import sys
from pathlib import Path

from dvc.utils.hydra import compose_and_dump

from mmdelm.io import atomic_path

ROOT = Path(__file__).resolve().parent.parent


def write_params(overrides: list[str], output: Path = ROOT / "params.yaml") -> None:
    """Compose conf/config.yaml with ``overrides`` and dump the resolved result to ``output``."""
    with atomic_path(output) as tmp:
        compose_and_dump(tmp, str(ROOT / "conf"), None, "config", str(ROOT), overrides)


if __name__ == "__main__":
    write_params(sys.argv[1:])
