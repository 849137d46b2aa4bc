"""Grasp rectangles of the synthetic dataset: geometry, the labelling rule, candidate sampling.

A rectangle has 4 corners ``p0..p3`` in pixels (x right, y down). As in the real Cornell
files, p0->p1 (and p2->p3) runs along the gripper's closing direction, across the object; its
length is the *opening*. The plates sit on p1->p2 and p3->p0; their length is the *plate
length*. Corners and geometry convert with :func:`mmdelm.geometry.rectangle_corners`
and :func:`~mmdelm.geometry.rectangle_geometry`, as the patch extractor does.

Labels come from the true (noise-free) height of the seen surface above the table, per pixel,
and the object mask (:func:`label_grasp`): a rectangle is positive when

1. its centre is on the object,
2. there is something to grasp between the plates (the highest point inside the opening, the
   section's *top*, is at least ``min_object_height_m`` above the table),
3. both plate zones (a band ``plate_thickness_px`` outside each plate edge through
   ``margin_px`` inside it, along the whole plate) are *low*: below
   ``max(top - grasp_depth_m, low_fraction * top)``. So the object's cross-section fits inside
   the opening with a margin, and the plates come down on the table or well below the top
   (e.g. inside a bowl, next to its rim), not on the object;
4. the contacts are stable: where each closing plate first touches the object's high part, the
   outline is not steeper than 45 degrees against the plate at the plate's very end (it would
   squeeze the object out sideways), and the two contacts face each other within the friction
   cone (``friction_deg``): a box held by two opposite corners, or a pen crossed at a steep
   angle, would turn in the gripper.

Failures get a reason: ``outside_image``, ``centre_off_object``, ``nothing_to_grasp``,
``opening_too_narrow`` (the object's section through the centre reaches a plate zone),
``plate_on_object`` (a plate zone is high elsewhere, e.g. on another part) or
``unstable_contact``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from mmdelm import exactmath as em
from mmdelm.geometry import rectangle_corners, rectangle_geometry


@dataclass(frozen=True)
class GraspRules:
    """Parameters of the geometric labelling rule (pixels and metres)."""

    margin_px: float = 3.0  # clearance required between the object and each plate
    plate_thickness_px: float = 3.0  # width of the plate itself, outside the rectangle
    low_fraction: float = 0.4  # a plate zone below this fraction of the top is always low
    grasp_depth_m: float = 0.015  # ... and so is one this far below the top
    min_object_height_m: float = 0.001  # the top must be at least this high
    friction_deg: float = 30.0  # half-angle of the friction cone at the plates


@dataclass(frozen=True)
class GraspVerdict:
    """The label of one rectangle, the reason for it and the heights it was decided on (m)."""

    positive: bool
    reason: str  # "ok" or the failure
    top_m: float = 0.0  # highest point inside the opening
    plate_m: float = 0.0  # highest point in the two plate zones


def _lookup(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, bool]:
    xi, yi = np.rint(x).astype(np.intp), np.rint(y).astype(np.intp)
    h, w = img.shape[:2]
    ok = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    if not ok.all():
        return np.zeros(x.shape, img.dtype), False
    return img[yi, xi], True


def label_grasp(
    height: np.ndarray, mask: np.ndarray, corners: np.ndarray, rules: GraspRules = GraspRules()
) -> GraspVerdict:
    """Label one rectangle from the true surface height above the table (m) and object mask."""
    geometry = rectangle_geometry(corners)
    centre, opening, plate_length = geometry.centre, geometry.opening, geometry.plate_length
    p = np.asarray(corners, np.float64).reshape(4, 2)
    # closing (p0->p1) and plate (p1->p2, whichever handedness) directions from the corners
    # themselves: a division, where cos/sin of the angle would need libm
    a = (p[1] - p[0]) / opening
    b = (p[2] - p[1]) / max(plate_length, 1e-9)
    hw = opening / 2
    s = np.arange(-hw - rules.plate_thickness_px, hw + rules.plate_thickness_px + 1e-9, 1.0)
    q = np.linspace(-plate_length / 2, plate_length / 2, max(2, int(np.ceil(plate_length)) + 1))
    ss, qq = np.meshgrid(s, q)
    x = centre[0] + ss * a[0] + qq * b[0]
    y = centre[1] + ss * a[1] + qq * b[1]
    h, inside = _lookup(height, x, y)
    if not inside:
        return GraspVerdict(False, "outside_image")
    cm, _ = _lookup(mask, np.array([centre[0]]), np.array([centre[1]]))
    if not bool(cm[0]):
        return GraspVerdict(False, "centre_off_object")
    interior = np.abs(ss) < hw - rules.margin_px
    top = float(h[interior].max()) if interior.any() else 0.0
    if top < rules.min_object_height_m:
        return GraspVerdict(False, "nothing_to_grasp", top)
    low = max(top - rules.grasp_depth_m, rules.low_fraction * top)
    zones = ~interior
    plate = float(h[zones].max())
    if plate <= low:
        if _stable_contacts(h > low, interior, s, q, plate_length, rules):
            return GraspVerdict(True, "ok", top, plate)
        return GraspVerdict(False, "unstable_contact", top, plate)
    # why: does the section through the centre itself run into a plate zone?
    line = h[len(q) // 2]
    high = line > low
    mid = int(np.argmin(np.abs(s)))
    run = high[mid]
    if run:
        left = mid
        while left > 0 and high[left - 1]:
            left -= 1
        right = mid
        while right < len(s) - 1 and high[right + 1]:
            right += 1
        if s[left] <= -(hw - rules.margin_px) or s[right] >= hw - rules.margin_px:
            return GraspVerdict(False, "opening_too_narrow", top, plate)
    return GraspVerdict(False, "plate_on_object", top, plate)


def _stable_contacts(high, interior, s, q, plate_length, rules: GraspRules) -> bool:
    """Contact test of :func:`label_grasp` on the rectangle-frame samples (rows q, columns s)."""
    high = high & interior
    cols = np.flatnonzero(high.any(axis=0))
    if cols.size == 0:
        return False
    s_lo, s_hi = s[cols[0]], s[cols[-1]]
    left = q[high[:, s <= s_lo + 1.5].any(axis=1)]  # rows touched first by the left plate
    right = q[high[:, s >= s_hi - 1.5].any(axis=1)]
    end = plate_length / 2 - 1.5
    if (np.abs(left) >= end).all() or (np.abs(right) >= end).all():
        return False
    slack = (s_hi - s_lo) * em.tan(math.radians(rules.friction_deg))
    return bool(left.max() + slack >= right.min() and right.max() + slack >= left.min())


# --------------------------------------------------------------------------------------------
# candidate sampling
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RectangleSampling:
    """Ranges (px) of the candidate rectangles, and how many candidates each wanted one may take."""

    opening_px: tuple[float, float] = (20.0, 110.0)
    plate_length_px: tuple[float, float] = (12.0, 32.0)
    tries_per_rectangle: int = 40
    border_px: float = 2.0  # corners keep this far inside the image


#: Candidates whose centres are within 4 px, openings within 6 px and closing lines within this
#: cosine (12 degrees) of an accepted one are near duplicates.
_DUPLICATE_COS = em.cos(math.radians(12))


def _principal_axes(mask: np.ndarray) -> tuple[float, float]:
    """Angle (radians, image coords, in (-pi/2, pi/2]) of the mask's major axis and its
    elongation (>= 1), from the pixel covariance in closed form (no BLAS, no LAPACK)."""
    ys, xs = np.nonzero(mask)
    if xs.size < 5:
        return 0.0, 1.0
    dx, dy = xs - xs.mean(), ys - ys.mean()
    n = xs.size - 1
    cxx, cyy, cxy = np.sum(dx * dx) / n, np.sum(dy * dy) / n, np.sum(dx * dy) / n
    half_diff = (cxx - cyy) / 2
    root = np.sqrt(half_diff * half_diff + cxy * cxy)
    major, minor = (cxx + cyy) / 2 + root, (cxx + cyy) / 2 - root
    return em.atan2(2 * cxy, cxx - cyy) / 2, float(np.sqrt(max(major, 1e-9) / max(minor, 1e-9)))


def _section_run(height, mask, centre, a, rules: GraspRules, span: float = 70.0):
    """Extent (s_left, s_right) along direction ``a`` of the object's section through
    ``centre``: the run of high pixels around it, or of mask pixels if the centre is low."""
    s = np.arange(-span, span + 1.0)
    x, y = centre[0] + s * a[0], centre[1] + s * a[1]
    hh, w_ = height.shape
    ok = (x >= 0) & (x <= w_ - 1) & (y >= 0) & (y <= hh - 1)
    xi = np.clip(np.rint(x).astype(int), 0, w_ - 1)
    yi = np.clip(np.rint(y).astype(int), 0, hh - 1)
    line = np.where(ok, height[yi, xi], 0.0)
    on = np.where(ok, mask[yi, xi], False)
    top = float(line.max())
    low = max(top - rules.grasp_depth_m, rules.low_fraction * top)
    mid = len(s) // 2
    high = line > low
    sel = high if high[mid] else on
    if not sel[mid]:
        return 0.0, 0.0
    left = mid
    while left > 0 and sel[left - 1]:
        left -= 1
    right = mid
    while right < len(s) - 1 and sel[right + 1]:
        right += 1
    return float(s[left]), float(s[right])


def _inside(corners: np.ndarray, shape, border: float) -> bool:
    h, w = shape
    return bool(
        (corners[:, 0] >= border).all() and (corners[:, 0] <= w - 1 - border).all()
        and (corners[:, 1] >= border).all() and (corners[:, 1] <= h - 1 - border).all()
    )


def propose(rng, height, mask, obj_pixels, ring_pixels, axis, elong, want_positive: bool,
            rules: GraspRules, sampling: RectangleSampling):
    """One candidate rectangle (4, 2) and the name of the strategy that made it."""
    o_lo, o_hi = sampling.opening_px
    plate = rng.uniform(*sampling.plate_length_px)
    round_obj = elong < 1.25
    kinds = ("across", "any_angle") if want_positive else (
        "narrow", "long_axis", "shifted", "off_object", "random", "across")
    weights = (0.65, 0.35) if want_positive else (0.25, 0.15, 0.2, 0.12, 0.18, 0.10)
    kind = kinds[rng.choice(len(kinds), p=np.asarray(weights) / np.sum(weights))]
    centre = obj_pixels[rng.integers(len(obj_pixels))].astype(np.float64) + rng.uniform(-0.5, 0.5, 2)
    if kind in ("across", "narrow", "shifted"):
        angle = axis + np.pi / 2 + rng.normal(0, np.radians(12))
        if round_obj:
            angle = rng.uniform(0, np.pi)
    elif kind == "long_axis":
        angle = axis + rng.normal(0, np.radians(10))
    else:
        angle = rng.uniform(0, np.pi)
    if rng.random() < 0.5:
        angle += np.pi  # either corner order along the closing line
    sin, cos = em.sincos(angle)
    a = np.array([cos, sin])
    if kind == "off_object" and len(ring_pixels):
        centre = ring_pixels[rng.integers(len(ring_pixels))].astype(np.float64)
        opening = rng.uniform(o_lo, o_hi)
    elif kind in ("random", "long_axis"):
        opening = rng.uniform(o_lo, o_hi)
    else:
        sl, sr = _section_run(height, mask, centre, a, rules)
        width = sr - sl + 1
        centre = centre + a * (sl + sr) / 2
        if kind == "narrow":
            opening = width * rng.uniform(0.45, 0.97)
        else:
            opening = width + 2 * rules.margin_px + rng.uniform(2.0, 40.0)
        if kind == "shifted":  # one plate pushed onto the object
            shift = (opening / 2 - rng.uniform(0.1, 0.6) * width / 2) * (1 if rng.random() < 0.5 else -1)
            centre = centre + a * shift
    opening = float(np.clip(opening, o_lo, o_hi))
    return rectangle_corners(centre, angle, opening, plate), kind


def sample_rectangles(
    rng: np.random.Generator,
    height: np.ndarray,
    mask: np.ndarray,
    n_positive: int,
    n_negative: int,
    rules: GraspRules = GraspRules(),
    sampling: RectangleSampling = RectangleSampling(),
) -> tuple[list[np.ndarray], list[np.ndarray], list[str]]:
    """Draw candidates until ``n_positive`` geometric positives and ``n_negative`` negatives
    are found (or the try budget runs out). Returns positives, negatives, negative reasons."""
    pos: list[np.ndarray] = []
    neg: list[np.ndarray] = []
    reasons: list[str] = []
    obj_pixels = np.argwhere(mask)[:, ::-1]  # (x, y)
    if len(obj_pixels) == 0:
        return pos, neg, reasons
    ring = cv2.dilate(mask.astype(np.uint8), np.ones((31, 31), np.uint8)).astype(bool) & ~mask
    ring_pixels = np.argwhere(ring)[:, ::-1]
    axis, elong = _principal_axes(mask)
    budget = sampling.tries_per_rectangle * max(n_positive + n_negative, 1)
    accepted: list[tuple[np.ndarray, np.ndarray, float]] = []  # centre, closing direction, opening
    for _ in range(budget):
        need_pos, need_neg = len(pos) < n_positive, len(neg) < n_negative
        if not (need_pos or need_neg):
            break
        want_positive = need_pos and (not need_neg or rng.random() < 0.6)
        corners, _kind = propose(rng, height, mask, obj_pixels, ring_pixels, axis, elong,
                                 want_positive, rules, sampling)
        corners = np.round(corners, 2)  # as written to the files
        if not _inside(corners, mask.shape, sampling.border_px):
            continue
        geometry = rectangle_geometry(corners)
        c, op = np.asarray(geometry.centre), geometry.opening
        d = (corners[1] - corners[0]) / op
        # closing lines within 12 degrees: |cos| of the angle between them above cos(12 deg)
        if any(np.sum((c - c2) ** 2) < 16 and abs(op - op2) < 6 and abs(np.sum(d * d2)) > _DUPLICATE_COS
               for c2, d2, op2 in accepted):
            continue  # near duplicate
        verdict = label_grasp(height, mask, corners, rules)
        if verdict.positive and need_pos:
            pos.append(corners)
        elif not verdict.positive and need_neg and verdict.reason != "outside_image":
            neg.append(corners)
            reasons.append(verdict.reason)
        else:
            continue
        accepted.append((c, d, op))
    return pos, neg, reasons
