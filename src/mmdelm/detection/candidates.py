"""Candidate grasp rectangles and their patches, many at a time (after Lenz et al. 2015).

For each orientation the image is rotated **once** (:func:`rotate_views`): colour, depth and
object mask are warped by the same affine that :func:`mmdelm.features.patches.crop_affine` uses
for a rectangle of that orientation, onto a canvas covering the object region. In that canvas
every rectangle of the orientation is axis-aligned, so:

- candidates are laid on a grid of the canvas (``stride_px``), for every opening and plate
  length, and their fraction of pixels on the object is read from the rotated mask's integral
  image in O(1) each (:func:`find_candidates`);
- a candidate's crop is a slice of the canvas, which is then scaled to the patch square and
  normalised as :mod:`mmdelm.features.patches` does, all crops of one size at a time
  (:func:`cut_patches`).

Why the features equal :func:`~mmdelm.features.patches.extract_patch`'s for the same corners:
the canvas is placed so that every crop starts at a whole canvas pixel and the rectangle's
sides are whole pixels. ``extract_patch`` warps with the rectangle's crop affine ``[R | t]``;
the canvas warp is ``[R | t + o]`` for an integer offset ``o``, and OpenCV's warp of a shifted
matrix samples exactly the shifted pixels (tests/detection/test_detection.py checks it on the real
pcd0100). The only difference is that each candidate's ``R`` and ``t`` are recomputed from its
corners (float64 rounding, ~1e-13 px), far below the resolution of OpenCV's interpolation; the
test measures the largest difference (0 on pcd0100) and allows 1e-6 (float32 rounding).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from mmdelm.detection.settings import DetectionSettings
from mmdelm.features.patches import (
    PatchSettings,
    SquarePlacement,
    crop_affine,
    square_placement,
)
from mmdelm.geometry import IMAGE_EDGE_TOLERANCE_PX, RectangleGeometry, rectangle_corners

#: Modalities :func:`cut_patches` can compute, named as in ``ModelSpec.inputs``.
MODALITIES = ("rgb", "depth")
#: On a region smaller than the smallest rectangle, candidates holding this share of it count.
SMALL_REGION_SHARE = 0.5


@dataclass(frozen=True, eq=False)
class RotatedView:
    """The image rotated for one orientation, on a canvas covering the object region.

    angle_deg : orientation of the closing edge p0->p1 (degrees)
    affine : (2, 3) float64, image pixel (x, y) -> canvas pixel; its (2, 2) part is the rotation
        of :func:`~mmdelm.features.patches.crop_affine` for that angle
    yuv : (Hc, Wc, 3) float32 YUV canvas; depth : (Hc, Wc) float32 metres
    mask_integral : (Hc + 1, Wc + 1) int32 integral image of the rotated object mask
    """

    angle_deg: float
    affine: np.ndarray
    yuv: np.ndarray
    depth: np.ndarray
    mask_integral: np.ndarray


@dataclass(frozen=True, eq=False)
class Candidates:
    """N candidate rectangles; arrays of length N.

    view : (N,) int index of the candidate's :class:`RotatedView`
    offset : (N, 2) int canvas pixel (x, y) of the crop's top-left corner
    size : (N, 2) int opening |p0p1| and plate length |p1p2| (px)
    angle_deg : (N,) float64 orientation of p0->p1 (degrees, image axes, y down)
    centre : (N, 2) float64 image pixels (x, y)
    corners : (N, 4, 2) float64 image pixels, Cornell order
    on_object : (N,) float64 fraction of the crop's pixels on the object region (each crop pixel
        counted by its nearest image pixel)
    """

    view: np.ndarray
    offset: np.ndarray
    size: np.ndarray
    angle_deg: np.ndarray
    centre: np.ndarray
    corners: np.ndarray
    on_object: np.ndarray

    def __len__(self) -> int:
        return int(self.view.shape[0])


@dataclass(frozen=True, eq=False)
class CandidatePatches:
    """Features of some candidates, laid out as a :class:`~mmdelm.features.dataset.PatchSet` row.

    rows : (M,) int indices into the :class:`Candidates` they were cut from
    x_rgb : (M, 3*s*s) float32 YUV, or None when not computed
    x_depth : (M, s*s) float32 normalised depth, or None when not computed
    """

    rows: np.ndarray
    x_rgb: np.ndarray | None
    x_depth: np.ndarray | None

    def __len__(self) -> int:
        return int(self.rows.shape[0])

    def modality(self, name: str) -> np.ndarray:
        """The feature matrix of modality ``name`` (``rgb`` or ``depth``); ValueError if not cut."""
        if name not in MODALITIES:
            raise ValueError(f"unknown modality {name!r}; candidates have {', '.join(MODALITIES)}")
        array = self.x_rgb if name == "rgb" else self.x_depth
        if array is None:
            raise ValueError(f"the {name} features of these candidates were not computed")
        return array


def stack_patches(parts: Sequence[CandidatePatches]) -> CandidatePatches:
    """The candidates of every part in turn, as one :class:`CandidatePatches` (``rows``: each
    part's own candidate indices, concatenated). The parts must have the same modalities."""
    if not parts:
        raise ValueError("stack_patches: no parts")
    arrays = {}
    for name in ("x_rgb", "x_depth"):
        values = [getattr(p, name) for p in parts]
        computed = [v is not None for v in values]
        if any(computed) and not all(computed):
            raise ValueError(f"stack_patches: {name} is computed in some parts, not in others")
        arrays[name] = np.concatenate(values) if all(computed) else None
    return CandidatePatches(rows=np.concatenate([p.rows for p in parts]), **arrays)


def feature_widths(side: int) -> dict[str, int]:
    """Features per modality of a ``side`` x ``side`` patch: YUV colour 3 * side**2, depth side**2."""
    return {"rgb": 3 * side * side, "depth": side * side}


def rotation(angle_deg: float) -> np.ndarray:
    """(2, 2) rotation that makes a closing edge of ``angle_deg`` horizontal, taken from
    :func:`~mmdelm.features.patches.crop_affine` so that both paths share one convention."""
    geometry = RectangleGeometry(centre=(0.0, 0.0), angle=float(np.radians(angle_deg)), opening=1.0, plate_length=1.0)
    return crop_affine(geometry)[0][:, :2]


def _margin_px(settings: DetectionSettings) -> int:
    """How far (px) a candidate can reach beyond the object's bounding box: half the largest
    rectangle's diagonal, plus a grid step and a pixel for rounding."""
    half_diagonal = 0.5 * np.hypot(max(settings.openings_px), max(settings.plate_lengths_px))
    return int(np.ceil(half_diagonal)) + settings.stride_px + 1


def _canvas_affine(angle_deg: float, box: tuple[float, float, float, float]) -> tuple[np.ndarray, int, int]:
    """Affine (2, 3) image -> canvas for one orientation, and the canvas (width, height), so that
    the image box (x0, y0, x1, y1) rotated lies inside the canvas."""
    r = rotation(angle_deg)
    x0, y0, x1, y1 = box
    rotated = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]) @ r.T
    low, high = np.floor(rotated.min(axis=0)), np.ceil(rotated.max(axis=0))
    width, height = (high - low).astype(int) + 1
    return np.hstack([r, -low[:, None]]), int(width), int(height)


def rotate_views(
    yuv: np.ndarray, depth: np.ndarray, region: np.ndarray, settings: DetectionSettings
) -> list[RotatedView]:
    """One :class:`RotatedView` per orientation of ``settings.angles_deg``: 3 warps each.

    ``yuv``: (H, W, 3) float32 (:func:`~mmdelm.features.patches.rgb_to_yuv`); ``depth``: (H, W)
    float32 metres, no missing values; ``region``: (H, W) bool object mask, not empty.
    """
    rows, cols = np.nonzero(region)
    if rows.size == 0:
        raise ValueError("the object region is empty: there is nothing to place candidates on")
    margin = _margin_px(settings)
    box = (cols.min() - margin, rows.min() - margin, cols.max() + margin, rows.max() + margin)
    mask = region.astype(np.uint8)
    views = []
    for angle in settings.angles_deg:
        affine, width, height = _canvas_affine(angle, box)
        size = (width, height)
        # Exactly extract_patch's warp (bilinear, replicated border), so crops equal its crops.
        warp = dict(flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        rotated_mask = cv2.warpAffine(mask, affine, size, flags=cv2.INTER_NEAREST, borderValue=0)
        views.append(RotatedView(
            angle_deg=float(angle),
            affine=affine,
            yuv=cv2.warpAffine(yuv, affine, size, **warp),
            depth=cv2.warpAffine(depth, affine, size, **warp),
            mask_integral=cv2.integral(rotated_mask, sdepth=cv2.CV_32S),
        ))
    return views


def _inside_image(corners: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """(N,) bool: every corner of (N, 4, 2) on the image, by the rule of
    :func:`~mmdelm.geometry.rectangle_problem` (the rule the training patches passed)."""
    height, width = image_size
    low = -IMAGE_EDGE_TOLERANCE_PX
    x, y = corners[..., 0], corners[..., 1]
    x_high, y_high = width - 1 + IMAGE_EDGE_TOLERANCE_PX, height - 1 + IMAGE_EDGE_TOLERANCE_PX
    inside = (x >= low) & (x <= x_high) & (y >= low) & (y <= y_high)
    return inside.all(axis=1)


def _grid(low: int, high: int, stride: int) -> np.ndarray:
    """Multiples of ``stride`` in [low, high]."""
    return np.arange(-(-low // stride) * stride, high + 1, stride)


@functools.lru_cache(maxsize=4096)
def _template(angle_deg: float, opening: int, plate: int) -> np.ndarray:
    """(4, 2) float64 corners of the rectangle of that orientation (degrees) and size (px)
    centred on the origin, read-only; cached: every image searches the same few (12 angles x
    ~12 sizes), and the reproducible sine and cosine cost more than the rest of a view's grid."""
    template = rectangle_corners((0.0, 0.0), float(np.radians(angle_deg)), float(opening), float(plate))
    template.setflags(write=False)
    return template


def _view_candidates(
    index: int, view: RotatedView, opening: int, plate: int, settings: DetectionSettings, image_size: tuple[int, int]
) -> dict[str, np.ndarray]:
    """The candidates of one view and one size (fields of :class:`Candidates`)."""
    canvas_h, canvas_w = view.yuv.shape[:2]
    stride = settings.stride_px
    # Grid points (multiples of the stride, the same for every size) are crop centres; a side of
    # even length centres its crop half a pixel before the grid point, so the crop starts on a
    # whole pixel. Only crops wholly on the canvas count.
    gx = _grid(opening // 2, canvas_w - (opening - opening // 2), stride)
    gy = _grid(plate // 2, canvas_h - (plate - plate // 2), stride)
    ox, oy = [a.ravel() for a in np.meshgrid(gx - opening // 2, gy - plate // 2)]
    s = view.mask_integral
    on = s[oy + plate, ox + opening] - s[oy, ox + opening] - s[oy + plate, ox] + s[oy, ox]
    on_object = on / float(opening * plate)
    keep = on_object >= settings.min_on_object
    ox, oy, on_object = ox[keep], oy[keep], on_object[keep]
    # Crop pixel (0, 0) is canvas pixel (ox, oy), so the crop centre (w - 1) / 2, (h - 1) / 2 maps
    # back through the canvas affine to the rectangle's centre in the image.
    canvas_centre = np.stack([ox + (opening - 1) / 2.0, oy + (plate - 1) / 2.0], axis=1)
    r, t = view.affine[:, :2], view.affine[:, 2]
    centre = (canvas_centre - t) @ r  # r is orthonormal: its inverse is its transpose
    corners = centre[:, None, :] + _template(view.angle_deg, opening, plate)[None]
    inside = _inside_image(corners, image_size)
    n = int(inside.sum())
    return dict(
        view=np.full(n, index, dtype=np.int32),
        offset=np.stack([ox, oy], axis=1)[inside].astype(np.int32),
        size=np.tile(np.array([opening, plate], dtype=np.int32), (n, 1)),
        angle_deg=np.full(n, view.angle_deg),
        centre=centre[inside],
        corners=corners[inside],
        on_object=on_object[inside],
    )


def least_on_object(settings: DetectionSettings, region_px: int) -> float:
    """The on-object fraction a candidate needs on a region of ``region_px`` pixels:
    ``settings.min_on_object``, or for a region smaller than the smallest rectangle, less where
    that rectangle holds :data:`SMALL_REGION_SHARE` of the region (a 50 px region, 17 % of a
    20 x 15 px rectangle, has candidates too)."""
    smallest = min(settings.openings_px) * min(settings.plate_lengths_px)
    if region_px >= smallest:
        return settings.min_on_object
    return min(settings.min_on_object, SMALL_REGION_SHARE * region_px / smallest)


def find_candidates(
    views: Sequence[RotatedView], settings: DetectionSettings, image_size: tuple[int, int]
) -> Candidates:
    """Every grid position x orientation x opening x plate length with at least
    ``settings.min_on_object`` of its pixels on the object and all corners on the image of
    ``image_size`` (height, width)."""
    parts = [
        _view_candidates(i, view, int(opening), int(plate), settings, image_size)
        for i, view in enumerate(views)
        for opening in settings.openings_px
        for plate in settings.plate_lengths_px
    ]
    return Candidates(**{name: np.concatenate([p[name] for p in parts]) for name in parts[0]})


def _size_groups(sizes: np.ndarray) -> list[tuple[int, int, np.ndarray]]:
    """Each distinct crop size (w, h) of ``sizes`` (M, 2) int px, with the (n,) positions of its
    rows in increasing order."""
    # One int64 key per size: np.unique over rows (axis=0) costs ~10x more.
    keys = (sizes[:, 0].astype(np.int64) << 32) | sizes[:, 1].astype(np.int64)
    unique, inverse = np.unique(keys, return_inverse=True)
    order = np.argsort(inverse, kind="stable")
    members = np.split(order, np.cumsum(np.bincount(inverse, minlength=unique.size))[:-1])
    return [(int(key >> 32), int(key & 0xFFFFFFFF), m) for key, m in zip(unique.tolist(), members)]


def _normalise_depth_rows(values: np.ndarray, outlier_sigma: float, std_floor: float) -> np.ndarray:
    """:func:`~mmdelm.features.patches.normalise_depth` of n patches that share one mask, at once.

    ``values``: (n, k) float32 metres, C-contiguous, each row the k unmasked pixels of one patch
    in row-major order (its ``depth[mask]``; k >= 1, as a placement is never empty).
    Returns (n, k) float32, outliers 0.

    Equal bit for bit to ``normalise_depth``: numpy reduces each row of a C-contiguous float32
    array pairwise in the same order as the 1-D ``depth[mask]`` (a mean one float32 ulp off
    would show as ~1e-5 after the division by the 5 mm floor).
    """
    mean = values.mean(axis=1, keepdims=True)
    std = values.std(axis=1, keepdims=True)
    centred = values - mean
    bound = outlier_sigma * std
    outlying = np.flatnonzero(np.abs(centred).max(axis=1) > bound[:, 0])
    inlier = np.abs(centred[outlying]) <= bound[outlying]
    kept = inlier.sum(axis=1)
    # Rows with as many inliers compact to one (m, count) array, each row in its own order, so
    # their inlier mean and std are those of normalise_depth's kept values.
    for count in np.unique(kept).tolist():
        group = kept == count
        rows = outlying[group]
        inliers = values[rows][inlier[group]].reshape(rows.size, count)
        std[rows] = inliers.std(axis=1, keepdims=True)
        centred[rows] = np.where(inlier[group], values[rows] - inliers.mean(axis=1, keepdims=True), 0.0)
    return centred / np.maximum(std, std_floor)


def _scaled_crops(
    canvases: Sequence[np.ndarray], view: np.ndarray, offset: np.ndarray, w: int, h: int, place: SquarePlacement
) -> np.ndarray:
    """(n, new_h, new_w[, c]) float32: the (h, w) crops at ``offset`` (n, 2) canvas px of the
    canvases ``canvases[view[i]]`` ((H, W[, c]) float32 each), each scaled as
    :func:`~mmdelm.features.patches.fit_to_square` does (``place``), written straight into one block."""
    scaled = np.empty((len(view), place.new_h, place.new_w) + canvases[0].shape[2:], np.float32)
    size = (place.new_w, place.new_h)
    # Plain ints: indexing numpy arrays element by element costs more than the slicing itself.
    for out, v, (x, y) in zip(scaled, view.tolist(), offset.tolist()):
        cv2.resize(canvases[v][y : y + h, x : x + w], size, dst=out, interpolation=place.interpolation)
    return scaled


def cut_patches(
    views: Sequence[RotatedView],
    candidates: Candidates,
    patch_settings: PatchSettings,
    modalities: Sequence[str] = MODALITIES,
    rows: np.ndarray | None = None,
) -> CandidatePatches:
    """Features of the candidates ``rows`` (default: all), for the ``modalities`` asked only.

    Each crop is a slice of its view's canvas; scaling and depth normalisation are those of
    ``extract_patch``, done for all crops of one size at a time: the same ``cv2.resize`` at their
    shared :func:`~mmdelm.features.patches.square_placement`, and
    :func:`~mmdelm.features.patches.normalise_depth` over the whole group
    (:func:`_normalise_depth_rows`), so the rows equal ``extract_patch``'s.
    """
    unknown = sorted(set(modalities) - set(MODALITIES))
    if unknown:
        raise ValueError(f"unknown modalities {unknown}; candidates have {', '.join(MODALITIES)}")
    rows = np.arange(len(candidates)) if rows is None else np.asarray(rows, dtype=np.int64)
    side = patch_settings.size
    # Zeroed (M, s, s[, 3]) canvases that the scaled crops are written into, one placement per crop
    # size: the per-candidate canvases and masks of fit_to_square cost more than the scaling.
    colour = np.zeros((rows.size, side, side, 3), np.float32) if "rgb" in modalities else None
    depth = np.zeros((rows.size, side, side), np.float32) if "depth" in modalities else None
    view, offset = candidates.view[rows], candidates.offset[rows]
    yuv, depths = [v.yuv for v in views], [v.depth for v in views]
    sigma, floor = patch_settings.depth_outlier_sigma, patch_settings.depth_std_floor
    for w, h, members in _size_groups(candidates.size[rows]):
        place = square_placement(h, w, side)
        square = (slice(place.top, place.top + place.new_h), slice(place.left, place.left + place.new_w))
        if colour is not None:
            colour[(members, *square)] = _scaled_crops(yuv, view[members], offset[members], w, h, place)
        if depth is not None:
            scaled = _scaled_crops(depths, view[members], offset[members], w, h, place).reshape(members.size, -1)
            normalised = _normalise_depth_rows(scaled, sigma, floor)
            depth[(members, *square)] = normalised.reshape(members.size, place.new_h, place.new_w)
    # Channel-major rows, as extract_patch lays out a colour patch.
    x_rgb = None if colour is None else colour.transpose(0, 3, 1, 2).reshape(rows.size, -1)
    x_depth = None if depth is None else depth.reshape(rows.size, -1)
    return CandidatePatches(rows=rows, x_rgb=x_rgb, x_depth=x_depth)
