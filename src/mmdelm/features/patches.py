"""Gripper-aligned grasp-rectangle patches (paper section 5.1, after Lenz et al. 2015).

A rectangle's corners p0..p3 are rotated so that the closing edge p0->p1 is horizontal (p0 on the
left), cropped to the rectangle, and scaled to ``size x size`` keeping the aspect ratio: the longer
side becomes ``size`` pixels, the other is centred and padded, and the padding is masked.

Features per rectangle, channel-major (each channel's ``size*size`` block is contiguous):
- colour: Y, U, V in [0, 1] -> ``3 * size * size`` values (1728 at size 24);
- depth: ``size * size`` values (576), normalised per rectangle (see :func:`normalise_depth`).

This module is the one definition of a rectangle's geometry (:func:`rectangle_geometry` and its
inverse :func:`rectangle_corners`; the synthetic generator uses them too) and of the rule a
rectangle must pass before its patch is cut (:func:`rectangle_problem`). A rectangle is *valid*
when

1. all 8 corner coordinates are finite (some releases write ``NaN`` rectangles);
2. it is not degenerate: the opening |p0p1| and the plate length |p1p2| are both at least
   :data:`MIN_SIDE_PX` (1 px), and the quadrilateral's area (shoelace formula) is at least
   :data:`MIN_AREA_PX2` (1 px^2), so its corners are not all on one line;
3. every corner lies on the image: ``-0.5 <= x <= W - 0.5`` and ``-0.5 <= y <= H - 0.5`` for a
   ``W x H`` image. Pixel centres are at integer coordinates, so these bounds are the outer edges
   of the border pixels (:data:`IMAGE_EDGE_TOLERANCE_PX` = 0.5 px beyond the outermost centres).

Nothing here looks at more than one rectangle: statistics over many rectangles (per-feature means
and stds) belong to model fitting on training folds only.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from mmdelm import exactmath as em

#: Shortest allowed side of a rectangle (px): a thinner one has no pixel to sample across it.
MIN_SIDE_PX = 1.0
#: Smallest allowed area (px^2) of the corner quadrilateral: below it the corners are collinear.
MIN_AREA_PX2 = 1.0
#: How far (px) a corner may lie beyond the outermost pixel centres: half a pixel, the image edge.
IMAGE_EDGE_TOLERANCE_PX = 0.5
#: Kinds of :class:`RectangleProblem`, one per condition of the validity rule.
PROBLEM_KINDS = ("non_finite", "degenerate", "outside_image")


@dataclass(frozen=True)
class RectangleProblem:
    """Why a rectangle fails the validity rule: ``kind`` (one of :data:`PROBLEM_KINDS`) and a
    human-readable ``detail`` with the offending values."""

    kind: str
    detail: str


def _shoelace_area(corners: np.ndarray) -> float:
    """Unsigned area (px^2) of the quadrilateral with (4, 2) corners in order."""
    x, y = corners[:, 0], corners[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def rectangle_problem(
    corners: np.ndarray, image_size: tuple[int, int] | None = None
) -> RectangleProblem | None:
    """Check one rectangle against the validity rule of this module's docstring.

    ``corners``: (4, 2) x, y pixels; ``image_size``: (height, width) in pixels of the image it
    belongs to, or None to skip the inside-the-image condition. Returns the first failed
    condition, or None when the rectangle is valid.
    """
    corners = np.asarray(corners, dtype=np.float64)
    if corners.shape != (4, 2):
        raise ValueError(f"expected (4, 2) corners, got shape {corners.shape}")
    if not np.isfinite(corners).all():
        return RectangleProblem("non_finite", f"non-finite corner coordinates {corners.tolist()}")
    opening = float(em.hypot(*(corners[1] - corners[0])))
    plate_length = float(em.hypot(*(corners[2] - corners[1])))
    if min(opening, plate_length) < MIN_SIDE_PX:
        return RectangleProblem(
            "degenerate",
            f"degenerate rectangle: sides |p0p1| = {opening:.3g} px, |p1p2| = {plate_length:.3g} px "
            f"(each must be >= {MIN_SIDE_PX:g} px)",
        )
    area = _shoelace_area(corners)
    if area < MIN_AREA_PX2:
        return RectangleProblem(
            "degenerate",
            f"degenerate rectangle: area {area:.3g} px^2 < {MIN_AREA_PX2:g} px^2 (corners on one line)",
        )
    if image_size is not None:
        height, width = image_size
        low = -IMAGE_EDGE_TOLERANCE_PX
        x_high, y_high = width - 1 + IMAGE_EDGE_TOLERANCE_PX, height - 1 + IMAGE_EDGE_TOLERANCE_PX
        x, y = corners[:, 0], corners[:, 1]
        outside = (x < low) | (x > x_high) | (y < low) | (y > y_high)
        if outside.any():
            k = int(np.flatnonzero(outside)[0])
            return RectangleProblem(
                "outside_image",
                f"corner p{k} ({corners[k, 0]:g}, {corners[k, 1]:g}) outside the {width} x {height} image "
                f"(x in [{low:g}, {x_high:g}], y in [{low:g}, {y_high:g}])",
            )
    return None


@dataclass(frozen=True)
class RectangleGeometry:
    """Centre (x, y) in pixels, closing-direction angle in radians (image axes, y down),
    opening = |p0->p1| and plate length = |p1->p2| in pixels; ``mirrored`` when p1->p2 turns
    counter-clockwise from p0->p1 on screen (the corners are wound the other way)."""

    centre: tuple[float, float]
    angle: float
    opening: float
    plate_length: float
    mirrored: bool = False


def rectangle_geometry(corners: np.ndarray) -> RectangleGeometry:
    """Geometry of one rectangle from its (4, 2) corners ``p0..p3`` (x, y pixels).

    ValueError (saying what is wrong) for a non-finite or degenerate rectangle, by the rule of
    :func:`rectangle_problem`.
    """
    corners = np.asarray(corners, dtype=np.float64)
    problem = rectangle_problem(corners)
    if problem is not None:
        raise ValueError(problem.detail)
    closing = corners[1] - corners[0]
    plate = corners[2] - corners[1]
    centre = corners.mean(axis=0)
    return RectangleGeometry(
        mirrored=bool(closing[0] * plate[1] - closing[1] * plate[0] < 0),
        centre=(float(centre[0]), float(centre[1])),
        angle=float(np.arctan2(closing[1], closing[0])),
        opening=float(em.hypot(*closing)),
        plate_length=float(em.hypot(*plate)),
    )


def rectangle_corners(
    centre: Sequence[float], angle: float, opening: float, plate_length: float, mirrored: bool = False
) -> np.ndarray:
    """(4, 2) float64 corners ``p0..p3`` of the rectangle with that geometry: the inverse of
    :func:`rectangle_geometry`. ``centre`` (x, y) px, ``angle`` of p0->p1 in radians,
    ``opening`` |p0p1| and ``plate_length`` |p1p2| in px; p1->p2 turns clockwise on screen
    from p0->p1 (counter-clockwise when ``mirrored``)."""
    c = np.asarray(centre, dtype=np.float64)
    sin, cos = em.sincos(angle)  # reproducible: the synthetic generator writes these corners
    along = np.array([cos, sin])
    # +90 degrees in image axes (y down) is a clockwise turn on screen.
    across = np.array([-along[1], along[0]]) * (-1.0 if mirrored else 1.0)
    half_open, half_plate = opening / 2, plate_length / 2
    return np.stack([
        c - half_open * along - half_plate * across,
        c + half_open * along - half_plate * across,
        c + half_open * along + half_plate * across,
        c - half_open * along + half_plate * across,
    ])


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


def fit_to_square(crop: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Scale a (h, w[, c]) crop so its longer side is ``size``, centre it on a ``size x size``
    canvas and return (canvas float32, mask bool (size, size)) with the padding masked out."""
    h, w = crop.shape[:2]
    scale = size / max(h, w)
    new_w = min(size, max(1, int(round(w * scale))))
    new_h = min(size, max(1, int(round(h * scale))))
    # INTER_AREA averages when shrinking (no aliasing); bilinear when the crop is enlarged.
    interpolation = cv2.INTER_AREA if scale < 1.0 else cv2.INTER_LINEAR
    resized = cv2.resize(crop, (new_w, new_h), interpolation=interpolation)
    if resized.ndim == 2 and crop.ndim == 3:
        resized = resized[:, :, None]
    canvas = np.zeros((size, size) + crop.shape[2:], dtype=np.float32)
    mask = np.zeros((size, size), dtype=bool)
    top, left = (size - new_h) // 2, (size - new_w) // 2
    canvas[top : top + new_h, left : left + new_w] = resized
    mask[top : top + new_h, left : left + new_w] = True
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
