"""Grasp-rectangle geometry: the one definition of the corner convention, the validity rule,
centre / angle / sides, corners from them, the rotated-rectangle IoU, and the drawing.

Convention (that of the Cornell files, :mod:`mmdelm.data.cornell`): a rectangle is (4, 2)
corners ``p0..p3`` in pixels (x right, y down). The *closing edges* p0->p1 and p2->p3
(:data:`CLOSING_EDGES`) run along the direction the gripper closes, their length is the
*opening*; the *plate edges* p1->p2 and p3->p0 (:data:`PLATE_EDGES`) are where the two
gripper plates sit, their length is the *plate length*. The rectangle's angle is that of
p0->p1. Drawn, plate edges are twice as wide as closing edges (:data:`PLATE_WIDTH_RATIO`) so a
reader can check the convention by eye: the thick bars should lie on either side of the
object, parallel to it.

A rectangle is *valid* (:func:`rectangle_problem`; the patches stage cuts only valid ones) when

1. all 8 corner coordinates are finite (some releases write ``NaN`` rectangles);
2. it is not degenerate: the opening |p0p1| and the plate length |p1p2| are both at least
   :data:`MIN_SIDE_PX` (1 px), and the quadrilateral's area (shoelace formula) is at least
   :data:`MIN_AREA_PX2` (1 px^2), so its corners are not all on one line;
3. every corner lies on the image: ``-0.5 <= x <= W - 0.5`` and ``-0.5 <= y <= H - 0.5`` for a
   ``W x H`` image. Pixel centres are at integer coordinates, so these bounds are the outer edges
   of the border pixels (:data:`IMAGE_EDGE_TOLERANCE_PX` = 0.5 px beyond the outermost centres).

:func:`rectangle_iou` is the exact polygon intersection of OpenCV
(``cv2.intersectConvexConvex``), computed in float32 as OpenCV requires: relative error about
1e-6 for images of Cornell's size.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from mmdelm import exactmath as em

#: (start corner, end corner) of each edge kind.
CLOSING_EDGES = ((0, 1), (2, 3))
PLATE_EDGES = ((1, 2), (3, 0))
#: Width of a drawn plate edge over that of a closing edge (raster: :func:`plate_thickness`).
PLATE_WIDTH_RATIO = 2

# cv2.line takes integer points; `shift` fractional bits keep sub-pixel corners (253, 319.7).
_SHIFT_BITS = 4
_SCALE = 1 << _SHIFT_BITS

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


#: Each corner's successor around a rectangle (np.roll's result, at a fraction of its cost:
#: rectangle_iou runs on every candidate near a labelled grasp).
_NEXT_CORNER = np.array([1, 2, 3, 0])


def _polygon(corners: np.ndarray, name: str) -> np.ndarray:
    """(4, 2) float32 corners of a rectangle, checked: finite, and in polygon order.

    Polygon order: consecutive edges all turn the same way (or not at all, for a degenerate
    rectangle). A self-intersecting order such as p0, p2, p1, p3 (a bow tie) has no meaningful
    area: ValueError naming it.
    """
    polygon = np.asarray(corners, dtype=np.float64)
    if polygon.shape != (4, 2):
        raise ValueError(f"{name}: expected (4, 2) corners, got shape {polygon.shape}")
    if not np.isfinite(polygon).all():
        raise ValueError(f"{name}: non-finite corner coordinates {polygon.tolist()}")
    edges = polygon[_NEXT_CORNER] - polygon
    following = edges[_NEXT_CORNER]
    turns = edges[:, 0] * following[:, 1] - edges[:, 1] * following[:, 0]
    # Turns of a nearly degenerate rectangle are float noise around 0: only clear signs count.
    tolerance = 1e-9 * float(np.abs(turns).max(initial=0.0))
    if (turns > tolerance).any() and (turns < -tolerance).any():
        raise ValueError(f"{name}: corners {polygon.tolist()} are not in polygon order (edges cross)")
    return polygon.astype(np.float32)


def rectangle_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union (in [0, 1]) of two rectangles, each (4, 2) corners in Cornell order.

    Exact for the rotated quadrilaterals (up to float32 rounding). A degenerate rectangle (zero
    area) has IoU 0 with everything, itself included. ValueError for non-finite corners or a
    corner order that is not a convex polygon.
    """
    pa, pb = _polygon(a, "a"), _polygon(b, "b")
    area_a, area_b = float(cv2.contourArea(pa)), float(cv2.contourArea(pb))
    if area_a <= 0.0 or area_b <= 0.0:
        return 0.0
    intersection, _ = cv2.intersectConvexConvex(pa, pb)
    # float32 rounding can make the intersection a hair larger than the smaller rectangle.
    intersection = min(float(intersection), area_a, area_b)
    return intersection / (area_a + area_b - intersection)


def closing_angle_deg(corners: np.ndarray) -> float:
    """Angle (degrees, in (-180, 180]) of the closing edge p0->p1, in image axes (y down)."""
    return float(np.degrees(rectangle_geometry(corners).angle))


def plate_thickness(thickness: int) -> int:
    """Raster line width (px) of the plate edges for a closing-edge width ``thickness`` px:
    :data:`PLATE_WIDTH_RATIO` times it, plus one (OpenCV draws an even width as the odd one
    above it: 4 px as 5)."""
    return PLATE_WIDTH_RATIO * thickness + 1


def draw_rectangle(image: np.ndarray, corners: np.ndarray, colour: tuple[int, int, int], thickness: int) -> None:
    """Draw one rectangle (4, 2) corners into ``image`` (H, W, 3) uint8, in place: closing edges
    ``thickness`` px wide, plate edges :func:`plate_thickness` px, plates first. LINE_8 (not
    anti-aliased) so the drawn pixels carry exactly ``colour``."""
    points = np.round(np.asarray(corners) * _SCALE).astype(np.int64).tolist()
    for edges, width in ((PLATE_EDGES, plate_thickness(thickness)), (CLOSING_EDGES, thickness)):
        for start, end in edges:
            cv2.line(image, tuple(points[start]), tuple(points[end]), colour, width, cv2.LINE_8, _SHIFT_BITS)


def edge_segments(corners: np.ndarray, width: float) -> list[tuple[np.ndarray, float]]:
    """The edges of one rectangle (4, 2) as (segment (2, 2) x, y rows, line width) for a vector
    plot (matplotlib ``linewidth`` units): plate edges first, :data:`PLATE_WIDTH_RATIO` times
    ``width``, then the closing edges ``width``, as :func:`draw_rectangle` draws them."""
    corners = np.asarray(corners)
    widths = ((PLATE_EDGES, PLATE_WIDTH_RATIO * width), (CLOSING_EDGES, width))
    return [(corners[[a, b]], w) for edges, w in widths for a, b in edges]
