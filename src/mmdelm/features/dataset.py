"""The patch artifact: every valid labelled rectangle of a Cornell-layout folder as feature rows."""

from __future__ import annotations

import logging
import os
from collections import Counter
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mmdelm.data.cornell import (
    FORMAT_PROBLEM_KINDS,
    CornellFormatError,
    MissingDepthError,
    Sample,
    SampleFiles,
    find_samples,
    image_objects,
    load_sample,
    read_sample_rectangles,
    read_z_txt,
)
from mmdelm.config import ON_PROBLEM
from mmdelm.features.patches import PatchSettings, extract_patch, rgb_to_yuv
from mmdelm.geometry import PROBLEM_KINDS, rectangle_problem
from mmdelm.io import write_npz

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PatchSet:
    """N labelled rectangles.

    x_rgb (N, 3*s*s) float32 YUV, x_depth (N, s*s) float32, mask (N, s*s) bool (False = padding),
    label (N,) int8 (1 graspable, 0 not), image_id (N,) int32, object_id (N,) int32,
    corners (N, 4, 2) float32 pixels.
    """

    x_rgb: np.ndarray
    x_depth: np.ndarray
    mask: np.ndarray
    label: np.ndarray
    image_id: np.ndarray
    object_id: np.ndarray
    corners: np.ndarray

    def __len__(self) -> int:
        return int(self.label.shape[0])

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write all arrays to one ``.npz`` atomically."""
        write_npz(path, **{f.name: getattr(self, f.name) for f in fields(self)})

    def subset(self, rows: np.ndarray) -> "PatchSet":
        """The rectangles ``rows`` (indices or a boolean mask), in that order."""
        return PatchSet(**{f.name: getattr(self, f.name)[rows] for f in fields(self)})

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> "PatchSet":
        """Read a patch artifact written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as data:
            missing = {f.name for f in fields(cls)} - set(data.files)
            if missing:
                raise ValueError(f"{path}: not a patch artifact (missing {sorted(missing)})")
            return cls(**{f.name: data[f.name] for f in fields(cls)})


#: Why a rectangle is left out, as counted in the summary: the validity rule's kinds, then the
#: rectangle file's (a line that is not two numbers, an incomplete last rectangle).
REJECTED_KINDS = PROBLEM_KINDS + FORMAT_PROBLEM_KINDS


@dataclass
class _Tally:
    """What :func:`extract_patches` left out, for its summary."""

    without_depth: list[int] = field(default_factory=list)
    without_rectangles: list[int] = field(default_factory=list)
    invalid: Counter = field(default_factory=Counter)


def _valid_rectangles(
    files: SampleFiles, sample: Sample, on_invalid_rectangle: str, tally: _Tally
) -> list[tuple[int, np.ndarray]]:
    """(label, (4, 2) corners) of the sample's rectangles that pass the validity rule of
    :func:`mmdelm.geometry.rectangle_problem`, positives first.

    A rectangle its file could not give (a malformed line, an incomplete last rectangle) or that
    fails the rule raises CornellFormatError naming its file and line at the first such one in
    file order (``on_invalid_rectangle="error"``), or is skipped with a warning saying the same
    and counted in ``tally`` by kind (``"skip"``).
    """
    kept = []
    classes = ((1, files.cpos, sample.positives, sample.positive_lines, sample.positive_problems),
               (0, files.cneg, sample.negatives, sample.negative_lines, sample.negative_problems))
    for label, path, rectangles, lines, unreadable in classes:
        problems = [(p.line, p.kind, p.detail) for p in unreadable]
        for corners, line in zip(rectangles, lines):
            problem = rectangle_problem(corners, sample.rgb.shape[:2])
            if problem is None:
                kept.append((label, corners))
            else:
                problems.append((int(line), problem.kind, problem.detail))
        for line, kind, detail in sorted(problems):
            message = f"{path}: line {line}: {detail}"
            if on_invalid_rectangle == "error":
                raise CornellFormatError(message)
            log.warning("%s; rectangle skipped", message)
            tally.invalid[kind] += 1
    return kept


def _check_option(name: str, value: str) -> None:
    """ValueError unless ``value`` is one of :data:`ON_PROBLEM`."""
    if value not in ON_PROBLEM:
        raise ValueError(f"{name} must be one of {ON_PROBLEM}, got {value!r}")


def extract_patches(
    root: str | os.PathLike[str],
    settings: PatchSettings = PatchSettings(),
    depth_source: str = "auto",
    on_missing_depth: str = "skip",
    on_invalid_rectangle: str = "skip",
    progress: bool = True,
) -> tuple[PatchSet, dict]:
    """Cut every valid labelled rectangle of the Cornell-layout folder ``root`` into patches.

    Object ids come from ``root/z.txt``; an image that contributes a patch must have one there.
    An image without rectangles (no ``cpos``/``cneg`` file, or empty ones: it has no ``z.txt``
    line either) contributes nothing and is counted. Images without depth are skipped with a warning
    (``on_missing_depth="skip"``) or raise :class:`MissingDepthError` (``"error"``). Every
    rectangle is checked by :func:`mmdelm.geometry.rectangle_problem` before its patch is
    cut; a failing one, and one its file could not give, is skipped with a warning naming its
    file and line and counted (``on_invalid_rectangle="skip"``), or raises CornellFormatError
    saying the same (``"error"``).
    Returns the patch set and a summary: counts of what was cut and of what was left out.
    """
    _check_option("on_missing_depth", on_missing_depth)
    _check_option("on_invalid_rectangle", on_invalid_rectangle)
    root = Path(root)
    z_path = root / "z.txt"
    if not z_path.exists():
        raise FileNotFoundError(f"{z_path}: missing (image id -> object id map)")
    objects = image_objects(read_z_txt(z_path))
    samples = find_samples(root)
    if not samples:
        raise FileNotFoundError(f"{root}: no pcdXXXXr.png images found")

    rows: dict[str, list] = {k: [] for k in ("rgb", "depth", "mask", "label", "image", "corners")}
    tally = _Tally()
    for files in tqdm(samples, desc="patches", unit="image", disable=not progress):
        if not any(len(rectangles) for rectangles in read_sample_rectangles(files)):
            tally.without_rectangles.append(files.image_id)
            continue  # nothing to cut: not even its depth is read (load_sample reads the small files again)
        try:
            sample = load_sample(files, depth_source=depth_source, require_depth=True)
        except MissingDepthError:
            if on_missing_depth == "error":
                raise
            tally.without_depth.append(files.image_id)
            continue
        rectangles = _valid_rectangles(files, sample, on_invalid_rectangle, tally)
        if rectangles and files.image_id not in objects:
            raise CornellFormatError(
                f"{z_path}: image {files.image_id:04d} has no object id, "
                f"but rectangles in {files.cpos or files.cneg}"
            )
        yuv = rgb_to_yuv(sample.rgb)
        for label, corners in rectangles:
            colour, depth, mask = extract_patch(yuv, sample.depth, corners, settings)
            rows["rgb"].append(colour)
            rows["depth"].append(depth)
            rows["mask"].append(mask)
            rows["label"].append(label)
            rows["image"].append(files.image_id)
            rows["corners"].append(corners)
    _log_left_out(tally)
    if not rows["label"]:
        raise ValueError(f"{root}: no valid labelled rectangle with depth found")
    image_id = np.asarray(rows["image"], dtype=np.int32)
    patches = PatchSet(
        x_rgb=np.stack(rows["rgb"]).astype(np.float32),
        x_depth=np.stack(rows["depth"]).astype(np.float32),
        mask=np.stack(rows["mask"]),
        label=np.asarray(rows["label"], dtype=np.int8),
        image_id=image_id,
        object_id=np.asarray([objects[i] for i in image_id], dtype=np.int32),
        corners=np.asarray(rows["corners"], dtype=np.float32).reshape(-1, 4, 2),
    )
    return patches, _summary(patches, settings, len(samples), tally)


def _log_left_out(tally: _Tally) -> None:
    """One warning per kind of image left out, listing their ids."""
    for ids, what in ((tally.without_depth, "without depth skipped"),
                      (tally.without_rectangles, "without rectangles contribute nothing")):
        if ids:
            log.warning("%d image(s) %s: %s", len(ids), what, ", ".join(f"{i:04d}" for i in ids))


def _summary(patches: PatchSet, settings: PatchSettings, n_found: int, tally: _Tally) -> dict:
    """Counts of the patch set and of what was left out (the stage's metrics/patches.json).

    ``images_found`` = ``images`` (contributing a patch) + ``images_without_rectangles`` + the
    ``skipped_images_without_depth`` + images whose every rectangle was invalid.
    """
    return {
        "rectangles": len(patches),
        "positives": int(patches.label.sum()),
        "negatives": int(len(patches) - patches.label.sum()),
        "images": int(np.unique(patches.image_id).size),
        "objects": int(np.unique(patches.object_id).size),
        "images_found": n_found,
        "images_without_rectangles": len(tally.without_rectangles),
        "skipped_images_without_depth": tally.without_depth,
        "invalid_rectangles": int(sum(tally.invalid.values())),
        "invalid_rectangles_by_kind": {kind: int(tally.invalid[kind]) for kind in REJECTED_KINDS},
        "features_rgb": int(patches.x_rgb.shape[1]),
        "features_depth": int(patches.x_depth.shape[1]),
        "patch_size": settings.size,
    }
