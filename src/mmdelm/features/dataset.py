"""The patch artifact: every labelled rectangle of a Cornell-layout folder as feature rows."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mmdelm.data.cornell import (
    MissingDepthError,
    find_samples,
    image_objects,
    load_sample,
    read_z_txt,
)
from mmdelm.features.patches import PatchSettings, extract_patch, rgb_to_yuv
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

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> "PatchSet":
        """Read a patch artifact written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as data:
            missing = {f.name for f in fields(cls)} - set(data.files)
            if missing:
                raise ValueError(f"{path}: not a patch artifact (missing {sorted(missing)})")
            return cls(**{f.name: data[f.name] for f in fields(cls)})


def extract_patches(
    root: str | os.PathLike[str],
    settings: PatchSettings = PatchSettings(),
    depth_source: str = "auto",
    on_missing_depth: str = "skip",
    progress: bool = True,
) -> tuple[PatchSet, dict]:
    """Cut every labelled rectangle of the Cornell-layout folder ``root`` into patches.

    Object ids come from ``root/z.txt``. Images without depth are skipped with a warning
    (``on_missing_depth="skip"``) or raise :class:`MissingDepthError` (``"error"``).
    Returns the patch set and a summary (counts, skipped images).
    """
    if on_missing_depth not in ("skip", "error"):
        raise ValueError(f"on_missing_depth must be 'skip' or 'error', got {on_missing_depth!r}")
    root = Path(root)
    z_path = root / "z.txt"
    if not z_path.exists():
        raise FileNotFoundError(f"{z_path}: missing (image id -> object id map)")
    objects = image_objects(read_z_txt(z_path))
    samples = find_samples(root)
    if not samples:
        raise FileNotFoundError(f"{root}: no pcdXXXXr.png images found")

    s = settings.size
    rows: dict[str, list] = {k: [] for k in ("rgb", "depth", "mask", "label", "image", "corners")}
    skipped: list[int] = []
    for files in tqdm(samples, desc="patches", unit="image", disable=not progress):
        if files.image_id not in objects:
            raise ValueError(f"{z_path}: image {files.image_id:04d} has no object id")
        try:
            sample = load_sample(files, depth_source=depth_source, require_depth=True)
        except MissingDepthError:
            if on_missing_depth == "error":
                raise
            skipped.append(files.image_id)
            continue
        yuv = rgb_to_yuv(sample.rgb)
        for label, rects in ((1, sample.positives), (0, sample.negatives)):
            for corners in rects:
                colour, depth, mask = extract_patch(yuv, sample.depth, corners, settings)
                rows["rgb"].append(colour)
                rows["depth"].append(depth)
                rows["mask"].append(mask)
                rows["label"].append(label)
                rows["image"].append(files.image_id)
                rows["corners"].append(corners)
    if skipped:
        log.warning(
            "%d image(s) without depth skipped: %s", len(skipped), ", ".join(f"{i:04d}" for i in skipped)
        )
    if not rows["label"]:
        raise ValueError(f"{root}: no labelled rectangle with depth found")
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
    summary = {
        "rectangles": len(patches),
        "positives": int(patches.label.sum()),
        "negatives": int(len(patches) - patches.label.sum()),
        "images": int(np.unique(image_id).size),
        "objects": int(np.unique(patches.object_id).size),
        "skipped_images_without_depth": skipped,
        "features_rgb": int(patches.x_rgb.shape[1]),
        "features_depth": int(patches.x_depth.shape[1]),
        "patch_size": s,
    }
    return patches, summary
