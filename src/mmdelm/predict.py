"""Prediction on new RGB-D images with a shipped model (what ``mmdelm predict`` runs).

:func:`load_shipped` reads a model that the pipeline's ``ship`` stage wrote
(:func:`mmdelm.shipping.ship`, whose docstring is the metadata schema, :data:`SHIP_SCHEMA`) and
:func:`predict_image` detects the best grasps of one image and writes its JSON and annotated PNG.

A user error raises :class:`InputError`: one line that begins with the offending file, with
nothing written for that image. The kinds, each with its :attr:`InputError.reason`: a missing
or unreadable file; an image of more than ``max_pixels`` pixels (read from the file's header,
before decoding); depth of another size than the RGB image, not in metres of a tabletop scene
(:data:`TABLETOP_DEPTH_M`), or with too few valid pixels (:data:`MIN_VALID_DEPTH_FRACTION`); a
model file that is not a valid model file of its format version
(:class:`~mmdelm.models.ModelFileError`), without shipping metadata or with metadata of
the wrong types, not the model its metadata describes, or one that cannot score a blank
candidate; a model that gives non-finite scores; an output that cannot be written.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import tifffile

from mmdelm.checks import one_line
from mmdelm.data.cornell import (
    fill_missing_depth,
    find_samples,
    point_cloud_points,
    read_depth_tiff,
    read_point_cloud,
    read_rgb,
)
from mmdelm.detection import (
    CandidatePatches,
    Detection,
    DetectionSettings,
    Grasp,
    Scorer,
    ScoringModel,
    detect,
    score_candidates,
)
from mmdelm.detection.candidates import feature_widths
from mmdelm.features.patches import PatchSettings
from mmdelm.geometry import draw_rectangle
from mmdelm.io import atomic_path, fsync_path, sha256_file
from mmdelm.models import load_model_with_metadata
from mmdelm.models.spec import model_spec
from mmdelm.shipping import PREFILTER_KEYS, SHIP_KEYS, SHIP_SCHEMA, WEIGHED_KEYS

#: Where the ship stage writes the model with the default config (relative to the checkout).
DEFAULT_MODEL = Path("data/model/mm_delm.npz")
#: Depth file suffix -> reader: Kaggle-style float32 TIFF in metres, or a PCD v.7 ASCII cloud
#: (Cornell names theirs pcdXXXX.txt).
DEPTH_FORMATS = {".tiff": "tiff", ".tif": "tiff", ".pcd": "pcd", ".txt": "pcd"}
#: Default largest image, pixels (``--max-pixels``): 4 megapixels, 13 times Cornell's 640 x 480
#: (an 8000 x 8000 image took 30 s and 8.4 GB, a 12000 x 12000 one ran out of memory).
DEFAULT_MAX_PIXELS = 4_000_000
#: Median of the valid depth of a tabletop Kinect scene, metres: Cornell's pcd0100d.tiff has
#: 1.20 m (0.03-2.03 m), the synthetic scenes' camera is 0.62-0.76 m above the table. The same
#: depth in millimetres has a median in the hundreds or thousands.
TABLETOP_DEPTH_M = (0.3, 3.0)
#: Fewest valid depth pixels (finite, > 0) an image may have, as a fraction: with fewer, the
#: inpainting would invent most of the scene (the real Cornell depth is 100 % valid).
MIN_VALID_DEPTH_FRACTION = 0.1

BEST_RGB = (0, 255, 0)
OTHER_RGB = (255, 200, 0)


class InputError(Exception):
    """A user error of ``mmdelm predict`` (a bad input file, an output that cannot be written):
    a one-line message that begins with the offending file. ``reason``: its kind, a few words,
    which a batch counts its skipped images by."""

    def __init__(self, message: str, reason: str):
        super().__init__(message)
        self.reason = reason


# --------------------------------------------------------------------------------------------
# the shipped model


@dataclass(frozen=True, eq=False)
class ShippedModel:
    """A loaded shipped model: its file, metadata, and how detection scores with it."""

    path: Path
    metadata: dict[str, Any]
    scorer: Scorer
    settings: DetectionSettings

    def summary(self) -> dict[str, Any]:
        """What a prediction records about the model that made it."""
        keys = ("model", "model_config", "prune", "prefilter", "ranker", "data", "mmdelm_version")
        return {"file": str(self.path), **{k: self.metadata[k] for k in keys}}


def _require(path: Path, metadata: dict[str, Any], keys: Mapping[str, type | tuple[type, ...]]) -> None:
    """InputError naming ``path`` unless ``metadata`` has every key, of its type."""
    missing = [k for k in keys if k not in metadata]
    if missing:
        raise InputError(f"{path}: incomplete shipping metadata (missing {', '.join(missing)})", "model file")
    wrong = [f"{k} is {type(metadata[k]).__name__}" for k, kind in keys.items() if not isinstance(metadata[k], kind)]
    if wrong:
        raise InputError(f"{path}: shipping metadata of the wrong type ({', '.join(wrong)})", "model file")


def _scoring_model(path: Path) -> tuple[ScoringModel, dict[str, Any]]:
    """The model in the shipped file ``path`` and the file's metadata."""
    try:
        model, metadata = load_model_with_metadata(path)
    except FileNotFoundError as exc:
        raise InputError(one_line(exc), "no such file") from None
    except (OSError, ValueError) as exc:  # ValueError: ModelFileError
        raise InputError(one_line(exc), "model file") from None
    schema = metadata.get("schema")
    if schema != SHIP_SCHEMA:
        found = "no shipping metadata" if schema is None else f"shipping metadata {schema!r}"
        raise InputError(
            f"{path}: a {type(model).__name__} with {found}, not {SHIP_SCHEMA!r}; ship one with `python -m stages.ship`",
            "model file",
        )
    _require(path, metadata, SHIP_KEYS)
    name = metadata["model"]
    try:
        spec = model_spec(name, metadata["model_config"])
        expected = spec.build()
    except (TypeError, ValueError) as exc:
        raise InputError(f"{path}: model_config cannot build {name!r} ({one_line(exc)})", "model file") from None
    # The class and the parameters: a DeepELM of the rgb entry is not one of the depth entry.
    if type(model) is not type(expected) or model.get_params() != expected.get_params():
        raise InputError(f"{path}: holds {model!r}, not the model {name!r} its metadata describes ({expected!r})",
                         "model file")
    return ScoringModel(model, spec), metadata


def _patch_settings(path: Path, patches: dict[str, Any]) -> PatchSettings:
    """The :class:`PatchSettings` of the ``patches`` config group recorded in ``path``."""
    try:
        settings = PatchSettings.from_config(patches)
    except KeyError as exc:
        raise InputError(f"{path}: the metadata's patches lack {exc}", "model file") from None
    # (bool is an int in Python, but not a size)
    wrong = [f.name for f in dataclasses.fields(settings) if isinstance(getattr(settings, f.name), bool)
             or not isinstance(getattr(settings, f.name), int if isinstance(f.default, int) else (int, float))]
    if wrong:
        raise InputError(f"{path}: the metadata's patches have {', '.join(wrong)} of the wrong type", "model file")
    return settings


def _check_usable(path: Path, scoring: ScoringModel, patches: PatchSettings) -> None:
    """InputError unless the model of the file ``path`` scores one blank candidate: a file that
    builds a model can still fail in use (a user's model class, its file lacking an attribute
    that its ``decision_function`` reads), and that is a bad model file, not a crash."""
    blank = {name: np.zeros((1, width), np.float32) for name, width in feature_widths(patches.size).items()}
    try:
        score_candidates(scoring.model, scoring.spec, CandidatePatches(np.zeros(1, np.int64), blank["rgb"], blank["depth"]))
    except Exception as exc:  # noqa: BLE001 - model code, a user's included, may raise anything
        raise InputError(f"{path}: its model cannot score a candidate ({type(exc).__name__}: {one_line(exc)})",
                         "model file") from None


def _companion_model(path: Path, reference: dict[str, Any], recorded: dict[str, Any], patches: PatchSettings,
                     role: str, keys: Mapping[str, type]) -> ScoringModel:
    """The model (``role``: "pruning model", "prefilter" or "ranker") that ``reference``, an entry of the
    final model's metadata with the ``keys``, points to: a file beside ``path``, of that sha256,
    cut with the same patch settings (``recorded`` in the final model's metadata, parsed as
    ``patches``)."""
    _require(path, reference, keys)
    if Path(reference["file"]).name != reference["file"]:  # beside the model, nowhere else
        raise InputError(f"{path}: the {role}'s file {reference['file']!r} is not a plain file name", "model file")
    companion = path.parent / reference["file"]
    if not companion.is_file():
        raise InputError(f"{companion}: no such file (the {role} of {path})", "no such file")
    if sha256_file(companion) != reference["sha256"]:
        raise InputError(f"{companion}: not the {role} {path} was shipped with (sha256 differs)", "model file")
    model, metadata = _scoring_model(companion)
    if metadata["patches"] != recorded:
        raise InputError(f"{companion}: its patch settings differ from those of {path}", "model file")
    _check_usable(companion, model, patches)
    return model


def load_shipped(path: str | Path) -> ShippedModel:
    """The shipped model at ``path`` with its pruning model, prefilter and ranker, where it has
    them; InputError otherwise."""
    path = Path(path)
    final, metadata = _scoring_model(path)
    patches = _patch_settings(path, metadata["patches"])
    _check_usable(path, final, patches)
    recorded = metadata["patches"]
    prune, prefilter = (_companion_model(path, metadata[key], recorded, patches, role, keys)
                        if metadata[key] else None
                        for key, role, keys in (("prune", "pruning model", WEIGHED_KEYS),
                                                ("prefilter", "prefilter", PREFILTER_KEYS)))
    try:
        settings = DetectionSettings.from_config(metadata["detect"])
        scorer = Scorer(final=final, prune=prune, patches=patches, prefilter=prefilter,
                        prune_weight=metadata["prune"]["weight"] if metadata["prune"] else 0.0)
        if metadata["ranker"]:
            ranker = _companion_model(path, metadata["ranker"], recorded, patches, "ranker", WEIGHED_KEYS)
            scorer = dataclasses.replace(scorer, ranker=ranker, ranker_weight=metadata["ranker"]["weight"])
    except (TypeError, ValueError) as exc:
        raise InputError(f"{path}: {one_line(exc)}", "model file") from None
    return ShippedModel(path, metadata, scorer, settings)


# --------------------------------------------------------------------------------------------
# images


def _reader_error(exc: Exception, kind: str) -> InputError:
    """The InputError of a reader's OSError or ValueError (which begin with the file)."""
    return InputError(one_line(exc), "no such file" if isinstance(exc, FileNotFoundError) else f"unreadable {kind}")


def _png_pixels(path: Path) -> int | None:
    """Width x height of a PNG from its IHDR chunk (the first 24 bytes); None if not a PNG,
    which :func:`~mmdelm.data.cornell.read_rgb` then reports."""
    with open(path, "rb") as fh:
        head = fh.read(24)
    if len(head) < 24 or not head.startswith(b"\x89PNG\r\n\x1a\n") or head[12:16] != b"IHDR":
        return None
    return int.from_bytes(head[16:20], "big") * int.from_bytes(head[20:24], "big")


def _tiff_pixels(path: Path) -> int:
    """Values in a TIFF's first image (what tifffile.imread reads), from its header: no pixel
    data is read."""
    try:
        with tifffile.TiffFile(path) as tif:
            shape = tif.series[0].shape if tif.series else None
    except ValueError as exc:  # tifffile.TiffFileError
        raise ValueError(f"{path}: unreadable TIFF ({one_line(exc)})") from None
    if shape is None:
        raise ValueError(f"{path}: unreadable TIFF (no image in it)")
    return math.prod(shape)


def check_size(path: Path, kind: str, max_pixels: int) -> None:
    """InputError unless the image file ``path`` (``kind``: "rgb", "tiff" or "pcd", whose size is
    its point count) holds at most ``max_pixels`` pixels, read from its header before decoding."""
    what = "image" if kind == "rgb" else "depth"
    try:
        pixels = {"rgb": _png_pixels, "tiff": _tiff_pixels, "pcd": point_cloud_points}[kind](path)
    except FileNotFoundError:  # (open's messages do not begin with the file)
        raise InputError(f"{path}: no such file", "no such file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or one_line(exc)})", f"unreadable {what}") from None
    except ValueError as exc:
        raise _reader_error(exc, what) from None
    if pixels is not None and pixels > max_pixels:
        what = "points" if kind == "pcd" else "pixels"
        raise InputError(f"{path}: {pixels} {what}, more than the limit of {max_pixels} (--max-pixels)", "too large")


def check_depth(path: Path, depth: np.ndarray, kind: str) -> None:
    """InputError unless ``depth`` (metres, read from ``path``, a ``kind`` file) has at least
    :data:`MIN_VALID_DEPTH_FRACTION` valid pixels and their median is in :data:`TABLETOP_DEPTH_M`."""
    valid = depth[np.isfinite(depth) & (depth > 0)]
    fraction = valid.size / depth.size
    if fraction < MIN_VALID_DEPTH_FRACTION:
        raise InputError(
            f"{path}: only {valid.size} of {depth.size} pixels ({fraction:.1%}) have a depth (finite, > 0), "
            f"fewer than {MIN_VALID_DEPTH_FRACTION:.0%}: too little to find grasps on", "too few depth pixels")
    median = float(np.median(valid))
    low, high = TABLETOP_DEPTH_M
    if low <= median <= high:
        return
    if kind == "tiff" and low <= median / 1000 <= high:
        hint = "; looks like millimetres: divide by 1000"
    elif kind == "pcd" and low <= median * 1000 <= high:
        hint = "; looks like metres, but a PCD file holds millimetres: multiply by 1000"
    else:
        hint = ""
    raise InputError(
        f"{path}: depth median {median:.4g} m (range {valid.min():.4g}-{valid.max():.4g}) after reading the "
        f"{kind.upper()} file, expected metres of a tabletop scene (median {low:g}-{high:g} m){hint}", "depth units")


def read_depth(path: Path, shape: tuple[int, int], rgb_path: Path, max_pixels: int) -> np.ndarray:
    """(H, W) float32 metres from a TIFF or a point cloud, checked (:func:`check_size`,
    :func:`check_depth`), missing pixels filled as the patches stage fills them
    (:func:`~mmdelm.data.cornell.fill_missing_depth`). ``shape``: the RGB image's (H, W),
    which the depth must have."""
    kind = DEPTH_FORMATS.get(path.suffix.lower())
    if kind is None:
        raise InputError(
            f"{path}: unknown depth format {path.suffix!r} (expected {', '.join(DEPTH_FORMATS)})", "unreadable depth"
        )
    check_size(path, kind, max_pixels)
    try:
        depth = read_depth_tiff(path) if kind == "tiff" else read_point_cloud(path, *shape)
    except (OSError, ValueError) as exc:
        raise _reader_error(exc, "depth") from None
    if depth.shape != shape:
        raise InputError(
            f"{path}: depth is {depth.shape[1]} x {depth.shape[0]} px, "
            f"the RGB image {rgb_path} {shape[1]} x {shape[0]} px", "depth of another size"
        )
    check_depth(path, depth, kind)
    return fill_missing_depth(depth)


def read_pair(rgb_path: Path, depth_path: Path, max_pixels: int = DEFAULT_MAX_PIXELS) -> tuple[np.ndarray, np.ndarray]:
    """The (H, W, 3) uint8 RGB image and its (H, W) float32 depth in metres; InputError for an
    image of more than ``max_pixels`` pixels, before it is decoded."""
    check_size(rgb_path, "rgb", max_pixels)
    try:
        rgb = read_rgb(rgb_path)
    except (OSError, ValueError) as exc:
        raise _reader_error(exc, "image") from None
    return rgb, read_depth(depth_path, rgb.shape[:2], rgb_path, max_pixels)


def folder_pairs(folder: Path) -> list[tuple[Path, Path]]:
    """(RGB, depth) of every ``pcdXXXXr.png`` under ``folder`` (Cornell layout, any nesting):
    its TIFF if present, else its point cloud; an image with neither gives its expected TIFF,
    so that predicting it fails naming that file."""
    try:
        samples = find_samples(folder)
    except (OSError, ValueError) as exc:
        raise _reader_error(exc, "folder") from None
    if not samples:
        raise InputError(f"{folder}: no pcdXXXXr.png image found", "no such file")
    return [(s.rgb, s.depth_tiff or s.point_cloud or s.rgb.with_name(s.rgb.name[: -len("r.png")] + "d.tiff"))
            for s in samples]


# --------------------------------------------------------------------------------------------
# outputs


def draw_grasps(rgb: np.ndarray, grasps: Sequence[Grasp]) -> np.ndarray:
    """Copy of ``rgb`` with the grasps drawn, the best (first) in green and thicker, on top."""
    out = np.ascontiguousarray(rgb).copy()
    for rank in range(len(grasps) - 1, -1, -1):
        best = rank == 0
        draw_rectangle(out, grasps[rank].corners, BEST_RGB if best else OTHER_RGB, 2 if best else 1)
    return out


def grasp_document(
    rgb_path: Path, depth_path: Path, shipped: ShippedModel, detection: Detection, top_k: int
) -> dict[str, Any]:
    """The JSON of one prediction: inputs, model summary, ranked grasps, counts and timings."""
    return {
        "rgb": str(rgb_path),
        "depth": str(depth_path),
        "model": shipped.summary(),
        "top_k": top_k,
        "candidates": detection.n_candidates,
        "seconds": {k: round(v, 6) for k, v in detection.timings.items()},
        "grasps": [{"rank": i + 1, **g.to_dict()} for i, g in enumerate(detection.grasps)],
    }


def check_out(out: Path) -> None:
    """InputError unless ``out`` is a writable folder or can be created as one (nothing is
    created here: a run whose every image fails leaves no folder behind)."""
    existing = next(p for p in (out, *out.parents) if p.exists())
    if not existing.is_dir():
        problem = "is not a folder" if existing == out else f"cannot be created: {existing} is not a folder"
        raise InputError(f"{out}: --out {problem}", "cannot write")
    if not os.access(existing, os.W_OK | os.X_OK):
        problem = "is not writable" if existing == out else f"cannot be created: {existing} is not writable"
        raise InputError(f"{out}: --out {problem}", "cannot write")


def _write(path: Path, data: bytes) -> None:
    """``data`` into ``path`` atomically and durably (fsynced, and the folder after the rename)."""
    with atomic_path(path, durable=True) as tmp:
        tmp.write_bytes(data)


def write_outputs(out: Path, stem: str, document: dict[str, Any], picture: np.ndarray) -> tuple[Path, Path]:
    """Write ``<out>/<stem>.png`` and then ``<out>/<stem>.json``, the commit marker: a JSON on
    disk always describes the PNG beside it. Both are encoded first (strict JSON: ValueError
    for NaN or infinity, before anything is touched); then the old JSON, if any, is removed,
    the PNG and then the JSON renamed into place, each fsynced with its folder. A crash leaves
    the old pair, a PNG without its JSON (no prediction), or the new pair. InputError naming
    the file that cannot be written, with nothing of this prediction left behind."""
    text = json.dumps(document, indent=2, allow_nan=False) + "\n"
    ok, png = cv2.imencode(".png", cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"{out / stem}.png: OpenCV could not encode the picture")
    json_path, png_path = out / f"{stem}.json", out / f"{stem}.png"
    failing, wrote_png = json_path, False
    try:
        if json_path.exists() or json_path.is_symlink():  # the stale commit marker first
            json_path.unlink()
            fsync_path(out)
        failing = png_path
        _write(png_path, png.tobytes())
        wrote_png, failing = True, json_path
        _write(json_path, text.encode("utf-8"))
    except OSError as exc:
        if wrote_png:
            png_path.unlink(missing_ok=True)  # this prediction's PNG, without its JSON
        raise InputError(f"{failing}: cannot write the prediction ({exc.strerror or one_line(exc)})",
                         "cannot write") from None
    return json_path, png_path


def predict_image(
    rgb_path: Path, depth_path: Path, shipped: ShippedModel, out: Path, top_k: int,
    max_pixels: int = DEFAULT_MAX_PIXELS,
) -> Path:
    """Detect the ``top_k`` grasps of one image and write its JSON and PNG; the JSON's path.
    InputError (nothing written) for bad input, non-finite scores or unwritable outputs."""
    rgb, depth = read_pair(rgb_path, depth_path, max_pixels)
    try:
        # (an overflow is not warned about: non-finite scores are refused below, in one line)
        with np.errstate(over="ignore", invalid="ignore"):
            detection = detect(rgb, depth, shipped.scorer, shipped.settings, top_k)
    except ValueError as exc:  # the inputs passed the readers, so the model does not fit them
        raise InputError(f"{rgb_path}: cannot detect with {shipped.path}: {one_line(exc)}", "model file") from None
    broken = [g.score for g in detection.grasps if not math.isfinite(g.score)]
    if broken:
        raise InputError(f"{shipped.path}: gives non-finite scores ({broken[0]}) on {rgb_path}: a broken model",
                         "non-finite scores")
    document = grasp_document(rgb_path, depth_path, shipped, detection, top_k)
    return write_outputs(out, rgb_path.stem, document, draw_grasps(rgb, detection.grasps))[0]
