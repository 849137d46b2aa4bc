"""The ``mmdelm`` command line (``mmdelm ...`` or ``python -m mmdelm ...``).

``mmdelm predict`` finds the best grasps in RGB-D images nobody annotated, with a model the
pipeline's ``ship`` stage (``stages/ship.py``) fitted on every labelled rectangle:

    mmdelm predict --rgb pcd0100r.png --depth pcd0100d.tiff [--model NPZ] [--out DIR] [--top-k K]
    mmdelm predict --folder DIR [--model NPZ] [--out DIR] [--top-k K]

The shipped model and the prediction itself are :mod:`mmdelm.predict`. A user error (a bad
input file, an --out that cannot be written) is reported on stderr in one line that begins with
the offending file, the exit status is 2, and nothing is written for that image; a batch goes on
with the next image and ends with a summary line.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from tqdm import tqdm

from mmdelm import __version__
from mmdelm import compare as compare_module
from mmdelm.compare import CompareError, compare_results, findings_table, verdict
from mmdelm.predict import (
    DEFAULT_MAX_PIXELS,
    DEFAULT_MODEL,
    MIN_VALID_DEPTH_FRACTION,
    TABLETOP_DEPTH_M,
    InputError,
    check_out,
    folder_pairs,
    load_shipped,
    predict_image,
)

DEFAULT_OUT = Path("outputs/predict")  # outputs/ is git-ignored in the checkout
DEFAULT_TOP_K = 5
#: Exit status for bad input (argparse uses the same for a bad command line).
EXIT_BAD_INPUT = 2


# --------------------------------------------------------------------------------------------
# command line


def _say(message: str) -> None:
    """One line on stderr (through tqdm, so a progress bar stays intact)."""
    tqdm.write(f"mmdelm predict: {message}", file=sys.stderr)


def _error(message: str) -> None:
    _say(f"error: {message}")


def run_predict(args: argparse.Namespace) -> int:
    """``mmdelm predict``: exit status 0, or :data:`EXIT_BAD_INPUT` if any image was skipped."""
    if args.model == DEFAULT_MODEL and not DEFAULT_MODEL.is_file():
        _error(f"{DEFAULT_MODEL}: no such file (the pipeline's shipped model: run `dvc repro ship` "
               "in the checkout, or pass --model)")
        return EXIT_BAD_INPUT
    try:
        check_out(args.out)
        shipped = load_shipped(args.model)
        pairs = folder_pairs(args.folder) if args.folder else [(args.rgb, args.depth)]
    except InputError as exc:
        _error(str(exc))
        return EXIT_BAD_INPUT
    skipped: Counter[str] = Counter()
    for rgb, depth in tqdm(pairs, desc="predict", unit="image", disable=args.folder is None):
        try:
            predict_image(rgb, depth, shipped, args.out, args.top_k, args.max_pixels)
        except InputError as exc:
            _error(str(exc))
            skipped[exc.reason] += 1
    if args.folder:
        n_skipped = sum(skipped.values())
        reasons = ", ".join(f"{n} {reason}" for reason, n in skipped.most_common())
        _say(f"{args.folder}: {len(pairs) - n_skipped} done, {n_skipped} skipped" + (f": {reasons}" if reasons else ""))
    return EXIT_BAD_INPUT if skipped else 0


def run_compare(args: argparse.Namespace) -> int:
    """``mmdelm compare``: 0 when the results agree, 1 when some differ, 2 when no comparison
    can be made."""
    try:
        findings = compare_results(args.root, args.against, args.atol,
                                   compare_module.ACROSS_KERNELS if args.across_kernels else None)
    except CompareError as exc:
        print(f"mmdelm compare: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(findings_table(findings, args.against, args.across_kernels))
    return 0 if verdict(findings) else 1


def positive_int(text: str) -> int:
    """argparse type of --top-k and --max-pixels: an int >= 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


PREDICT_HELP = f"""\
Find the best grasp rectangles in RGB-D images with a shipped model.

For each image, writes into --out:
  <stem>.json  the ranked grasps (rank, centre (x, y) px, angle_deg of the closing edge p0->p1
               in [0, 180) with y down, opening_px, plate_length_px, score, corners (4 x 2 px,
               Cornell order p0..p3)), the inputs, the model file and its metadata summary,
               the number of candidates and the seconds per step; strict JSON (no NaN);
  <stem>.png   the RGB image with the top-k grasps drawn: the best in green, the others in
               amber; thick bars are the gripper plates.
<stem> is the RGB file's name without its suffix (pcd0100r.png -> pcd0100r). The JSON is the
commit marker: an earlier <stem>.json is removed first, then the PNG and then the JSON are
written, each atomically (a temporary file renamed into place) and fsynced with the folder.
So a JSON always describes the PNG beside it, and a PNG without its JSON (after a crash or an
interrupt) is no prediction.

Depth is a float32 TIFF in metres (.tiff, .tif; the Kaggle re-release) or a PCD v.7 ASCII point
cloud in millimetres (.pcd, .txt; the original release): the depth of a pixel is its point's
distance from the sensor, and missing pixels are inpainted as the patches stage does. The
median of the valid depth (finite, > 0; in metres, a PCD's after conversion) must be within
{TABLETOP_DEPTH_M[0]:g}-{TABLETOP_DEPTH_M[1]:g} m, that of a tabletop scene (so depth in millimetres is refused), and at least
{MIN_VALID_DEPTH_FRACTION:.0%} of the pixels must be valid: an image with fewer is bad input (exit status 2, nothing
written), not an image without grasps.

Images (and a PCD's points) over --max-pixels are refused from their file header, before
they are decoded.

--folder predicts every pcdXXXXr.png under DIR (Cornell layout, any nesting) with its
pcdXXXXd.tiff, else its pcdXXXX.txt. A bad image, or one whose outputs cannot be written, is
reported in its own line and skipped; the others are still predicted, a last line says
"DIR: N done, M skipped: <count> <reason>, ...", and the exit status is then 2.

Exit status: 0 on success; 2 for a user error, reported in one line on stderr naming the file,
with nothing written for that image: a missing or unreadable file, an image over
--max-pixels, depth of another size than the RGB, not in metres or with too few valid pixels,
a model file that is not a valid file of its format version (a missing, extra or mistyped
array, parameter or state entry, NaN weights), without shipping metadata or with metadata of
the wrong types, not the model its metadata describes, or one that cannot score a blank
candidate when loaded, a model that gives non-finite
scores, an --out that is not a folder or cannot be created (checked before any image), an
output file that cannot be written; argparse's usage errors also exit with 2.
"""


def build_parser() -> argparse.ArgumentParser:
    """The ``mmdelm`` parser and its ``predict`` and ``compare`` subcommands."""
    parser = argparse.ArgumentParser(
        prog="mmdelm",
        description="Grasp recognition and detection with multi-modal deep extreme learning machines.",
        epilog="`mmdelm predict --help` documents the prediction. The training pipeline is `dvc repro`.",
    )
    parser.add_argument("--version", action="version", version=f"mmdelm {__version__}")
    commands = parser.add_subparsers(title="commands", dest="command", required=True, metavar="COMMAND")
    predict = commands.add_parser(
        "predict", help="find grasps in RGB-D images (JSON + annotated PNG per image)",
        description=PREDICT_HELP, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    inputs = predict.add_mutually_exclusive_group(required=True)
    inputs.add_argument("--rgb", type=Path, metavar="PNG", help="the colour image (8-bit RGB PNG); needs --depth")
    inputs.add_argument("--folder", type=Path, metavar="DIR", help="a Cornell-layout folder: predict every image in it")
    predict.add_argument("--depth", type=Path, metavar="TIFF|PCD", help="the depth of --rgb (see above)")
    predict.add_argument("--model", type=Path, default=DEFAULT_MODEL, metavar="NPZ",
                         help="shipped model file, written by `dvc repro ship`; its pruning model, prefilter and ranker, "
                              "where it has them, are read from beside it (default: %(default)s, relative to the working directory)")
    predict.add_argument("--out", type=Path, default=DEFAULT_OUT, metavar="DIR",
                         help="output folder, created if needed (default: %(default)s)")
    predict.add_argument("--top-k", type=positive_int, default=DEFAULT_TOP_K, metavar="K",
                         help="grasps to keep after non-maximum suppression (default: %(default)s)")
    predict.add_argument("--max-pixels", type=positive_int, default=DEFAULT_MAX_PIXELS, metavar="N",
                         help="refuse an image (or a PCD) of more than N pixels (points), read from its header "
                              "(default: %(default)s)")
    predict.set_defaults(run=run_predict, parser=predict)
    compare = commands.add_parser(
        "compare", help="compare a rerun's results with those committed at a git revision",
        description=compare_module.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Exit status: 0 the results agree, 1 some differ, 2 no comparison (no dvc.lock, no such revision).",
    )
    compare.add_argument("--against", default="HEAD", metavar="REV",
                         help="the git revision whose committed results to compare with (default: %(default)s)")
    compare.add_argument("--atol", type=float, default=0.0, metavar="A",
                         help="numbers within A agree (default: %(default)s, bit for bit)")
    compare.add_argument("--across-kernels", action="store_true",
                         help="a rerun on another BLAS kernel: only the tables and curves decide, each within "
                              "the envelope measured between kernels (mmdelm.compare.ACROSS_KERNELS)")
    compare.add_argument("--root", type=Path, default=Path("."), metavar="DIR",
                         help="the checkout that ran dvc repro (default: the working directory)")
    compare.set_defaults(run=run_compare, parser=compare)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mmdelm`` console script and of ``python -m mmdelm``."""
    args = build_parser().parse_args(argv)
    if args.command == "predict" and (args.rgb is None) != (args.depth is None):
        args.parser.error("--rgb and --depth go together (or use --folder alone)")
    logging.basicConfig(level=logging.WARNING, format="mmdelm: %(levelname)s: %(message)s")
    return args.run(args)
