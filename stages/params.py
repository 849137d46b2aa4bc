"""Write params.yaml: conf/ composed by Hydra exactly as `dvc exp run` composes it.

    python -m stages.params

`dvc repro` only reads params.yaml, so run this after editing conf/ (tests/test_config.py fails
while the two disagree). Overrides are not taken here: `dvc exp run` recomposes params.yaml from
conf/ and would silently drop them. Run a variation as a DVC experiment instead, for single
keys and config groups alike: `dvc exp run -S common.n_hidden=2000 -S sweep=paper`.
"""

from __future__ import annotations

import sys
from pathlib import Path

from dvc.utils.hydra import compose_and_dump

from mmdelm.io import atomic_path

ROOT = Path(__file__).resolve().parent.parent


def write_params(output: Path = ROOT / "params.yaml") -> None:
    """Compose conf/config.yaml and dump the resolved result to ``output``."""
    with atomic_path(output) as tmp:
        compose_and_dump(tmp, str(ROOT / "conf"), None, "config", str(ROOT), [])


if __name__ == "__main__":
    if sys.argv[1:]:
        sys.exit("stages.params takes no overrides (dvc exp run would drop them); use "
                 f"`dvc exp run {' '.join('-S ' + a for a in sys.argv[1:])}` instead")
    write_params()
