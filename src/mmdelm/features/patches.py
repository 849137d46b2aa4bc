"""Gripper-aligned grasp-rectangle patches (paper section 5.1, after Lenz et al. 2015).

A rectangle's corners p0..p3 are rotated so that the closing edge p0->p1 is horizontal (p0 on the
left), cropped to the rectangle, and scaled to ``size x size`` keeping the aspect ratio: the longer
side becomes ``size`` pixels, the other is centred and padded, and the padding is masked.

Features per rectangle, channel-major (each channel's ``size*size`` block is contiguous):
- colour: Y, U, V in [0, 1] -> ``3 * size * size`` values (1728 at size 24);
- depth: ``size * size`` values (576), normalised per rectangle (see :func:`normalise_depth`).

A rectangle's geometry and the rule it must pass before its patch is cut are
:mod:`mmdelm.geometry` (:func:`~mmdelm.geometry.rectangle_geometry`,
:func:`~mmdelm.geometry.rectangle_problem`).

Nothing here looks at more than one rectangle: statistics over many rectangles (per-feature means
and stds) belong to model fitting on training folds only.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from mmdelm.geometry import RectangleGeometry, rectangle_geometry


def crop_affine(geometry: RectangleGeometry) -> tuple[np.ndarray, int, int]:
    """Affine (2, 3) that maps the image onto the rectangle's upright crop, and its (width, height).

    In the crop, x runs along p0->p1 (so the closing edge is horizontal, p0 on the left) and the
    rectangle fills the whole ``width x height`` crop, at the image's own resolution. Whatever
    the corners' winding, p0 lands top-left, p1 top-right, p2 bottom-right of the crop.
    """
    width = max(1, int(round(geometry.opening)))
    height = max(1, int(round(geometry.plate_length)))
    cos, sin = np.cos(geometry.angle), np.sin(geometry.angle)
    cx, cy = geometry.centre
    # Rows are the crop's unit axes expressed in image coordinates: u along p0->p1, v along p1->p2.
    v_sign = -1.0 if geometry.mirrored else 1.0
    rotation = np.array([[cos, sin], [-sin * v_sign, cos * v_sign]])
    offset = np.array([width / 2.0, height / 2.0]) - rotation @ np.array([cx, cy])
    # Pixel centres: crop pixel (i + 0.5) sits at distance i + 0.5 from the edge.
    affine = np.hstack([rotation, (offset - 0.5)[:, None]])
    return affine, width, height


@dataclass(frozen=True)
class SquarePlacement:
    """Where :func:`fit_to_square` puts an (h, w) crop: scaled to ``new_w`` x ``new_h`` pixels by
    ``interpolation`` (an OpenCV flag), its top-left corner at (``left``, ``top``) of the canvas."""

    new_w: int
    new_h: int
    top: int
    left: int
    interpolation: int


def square_placement(h: int, w: int, size: int) -> SquarePlacement:
    """The :class:`SquarePlacement` of an (h, w) crop on a ``size`` x ``size`` canvas: its longer
    side scaled to ``size``, centred."""
    scale = size / max(h, w)
    new_w = min(size, max(1, int(round(w * scale))))
    new_h = min(size, max(1, int(round(h * scale))))
    # INTER_AREA averages when shrinking (no aliasing); bilinear when the crop is enlarged.
    interpolation = cv2.INTER_AREA if scale < 1.0 else cv2.INTER_LINEAR
    return SquarePlacement(new_w, new_h, (size - new_h) // 2, (size - new_w) // 2, interpolation)


def fit_to_square(crop: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Scale a (h, w[, c]) crop so its longer side is ``size``, centre it on a ``size x size``
    canvas and return (canvas float32, mask bool (size, size)) with the padding masked out
    (:func:`square_placement`)."""
    place = square_placement(crop.shape[0], crop.shape[1], size)
    resized = cv2.resize(crop, (place.new_w, place.new_h), interpolation=place.interpolation)
    if resized.ndim == 2 and crop.ndim == 3:
        resized = resized[:, :, None]
    canvas = np.zeros((size, size) + crop.shape[2:], dtype=np.float32)
    mask = np.zeros((size, size), dtype=bool)
    rows, cols = slice(place.top, place.top + place.new_h), slice(place.left, place.left + place.new_w)
    canvas[rows, cols] = resized
    mask[rows, cols] = True
    return canvas, mask


def normalise_depth(
    depth: np.ndarray, mask: np.ndarray, outlier_sigma: float = 4.0, std_floor: float = 0.005
) -> np.ndarray:
    """Per-rectangle depth normalisation of Lenz et al. 2015.

    Subtract the masked mean, drop (zero) values more than ``outlier_sigma`` stds from it, then
    recompute mean and std on the inliers and divide by ``max(std, std_floor)`` (metres), so a
    flat patch is not blown up to unit variance. Masked-out and dropped pixels become 0.
    ``depth``: (s, s) metres, ``mask``: (s, s) bool. Returns float32 (s, s).
    """
    values = depth[mask]
    if values.size == 0:
        return np.zeros_like(depth, dtype=np.float32)
    inlier = np.abs(values - values.mean()) <= outlier_sigma * values.std()
    kept = values[inlier]
    mean, std = kept.mean(), kept.std()
    out = np.zeros(depth.shape, dtype=np.float32)
    normalised = (values - mean) / max(std, std_floor)
    out[mask] = np.where(inlier, normalised, 0.0)
    return out


def rgb_to_yuv(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (H, W, 3) float32 YUV in [0, 1] (OpenCV's BT.601 YUV)."""
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2YUV).astype(np.float32) / 255.0


@dataclass(frozen=True)
class PatchSettings:
    """Patch size (pixels) and the depth normalisation's outlier bound (stds) and floor (metres)."""

    size: int = 24
    depth_outlier_sigma: float = 4.0
    depth_std_floor: float = 0.005

    @classmethod
    def from_config(cls, patches: Mapping[str, Any]) -> "PatchSettings":
        """The settings in the ``patches`` config group (its other keys are the stage's)."""
        return cls(**{f.name: patches[f.name] for f in dataclasses.fields(cls)})


def extract_patch(
    yuv: np.ndarray,
    depth: np.ndarray | None,
    corners: np.ndarray,
    settings: PatchSettings = PatchSettings(),
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Features of one rectangle.

    ``yuv``: (H, W, 3) float32 image (:func:`rgb_to_yuv`); ``depth``: (H, W) float32 metres with
    no missing values, or None; ``corners``: (4, 2) x, y pixels.
    Returns (colour (3*s*s,) float32 channel-major, depth (s*s,) float32 or None, mask (s*s,) bool).
    """
    affine, width, height = crop_affine(rectangle_geometry(corners))
    # Bilinear warp at native resolution, then an area-averaging resize: sharper and less
    # aliased than warping straight to 24x24. Borders replicate so edge rectangles stay finite.
    colour_crop = cv2.warpAffine(
        yuv, affine, (width, height), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    colour, mask = fit_to_square(colour_crop, settings.size)
    colour_features = np.ascontiguousarray(colour.transpose(2, 0, 1)).reshape(-1)
    depth_features = None
    if depth is not None:
        depth_crop = cv2.warpAffine(
            depth, affine, (width, height), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        depth_patch, _ = fit_to_square(depth_crop, settings.size)
        depth_features = normalise_depth(
            depth_patch, mask, settings.depth_outlier_sigma, settings.depth_std_floor
        ).reshape(-1)
    return colour_features, depth_features, mask.reshape(-1)
