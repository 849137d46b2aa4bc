"""Gather the result.json rows of a Hydra multirun folder into one tidy CSV (the sweep format).

    python -m stages.collect multirun/2026-12-15/10-00-00 [--out metrics/multirun.csv]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from mmdelm.evaluation.results import collect_multirun
from mmdelm.io import atomic_path


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="Hydra multirun folder (holds one subfolder per job)")
    parser.add_argument("--out", type=Path, default=None, help="CSV to write (default: <folder>/results.csv)")
    args = parser.parse_args(argv)
    frame = collect_multirun(args.folder)
    out = args.out or args.folder / "results.csv"
    with atomic_path(out) as tmp:
        frame.to_csv(tmp, index=False)
    print(f"{len(frame)} rows from {args.folder} -> {out}")
    return out


if __name__ == "__main__":
    main()
