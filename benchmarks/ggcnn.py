"""GG-CNN, the generative grasping CNN of Morrison, Corke and Leitner ("Closing the Loop for
Robotic Grasping: A Real-time, Generative Grasp Synthesis Approach", RSS 2018), as the reference
detector of Table 2 (issue 18): its network, its input, its training maps and the decoding of
its output maps into grasp rectangles in this project's Cornell convention (:mod:`mmdelm.geometry`).

The net sees a square :class:`Window` of the depth image, :data:`CROP_PX` image px around the
image centre resized to :data:`INPUT_PX` (the public code's 300 px crop around the labelled
grasps would use the labels at test time; a 300 px centre crop holds no labelled positive
entirely in 4 % of this data's images, 400 px in none). Its four output maps have the input's
size: grasp quality, cos 2 theta, sin 2 theta and the opening over :data:`WIDTH_NORM_PX`, theta
the angle of the closing edge p0->p1 (radians, image axes, y down). Points are (x, y) px with
pixel centres at integers, in the image frame or the input frame (:meth:`Window.to_input`).

Needs torch (pyproject.toml's optional extra ``ggcnn``); nothing in src/ or stages/ imports it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from scipy.ndimage import gaussian_filter, maximum_filter
from torch import nn

from mmdelm.geometry import rectangle_corners, rectangle_geometry

#: Side (image px) of the square window around the image centre that the net sees.
CROP_PX = 400
#: Side (px) of the net's input, the window resized: a multiple of 12, so that the output maps
#: have exactly the input's size (strides 3, 2, 2 down and up). 192, not the paper's 300: the
#: training budget of these 2 shared cores (benchmarks/results_ggcnn.md).
INPUT_PX = 192
#: The input is depth minus its mean, clipped to +-1 m as in the public code, times this: in
#: decimetres, so that an object's few centimetres are of the order of the initial weights and
#: the few hundred Adam steps this budget allows can learn them (the public code's 50 000 steps
#: on metres do without).
DEPTH_SCALE = 10.0
#: The width map holds the opening (input px) over this, as in the public code (its 150 px).
WIDTH_NORM_PX = 150.0
#: Gaussian filter sigmas (input px) of the output maps before decoding: quality (the public
#: code's 2), and cos 2 theta, sin 2 theta and width (1; filtering cos and sin, not the angle
#: itself, keeps the filter away from the jump at +-90 degrees).
QUALITY_SIGMA_PX = 2.0
MAP_SIGMA_PX = 1.0
#: Peaks of the quality map are at least this far apart (input px, Chebyshev distance) and from
#: the border: the public code's 20 px at its 300 px input, scaled to INPUT_PX.
PEAK_DISTANCE_PX = 13
#: Shortest decoded opening (image px): the plate is half the opening, and a side near 1 px
#: would be a degenerate rectangle (mmdelm.geometry.MIN_SIDE_PX).
MIN_OPENING_PX = 4.0


@dataclass(frozen=True)
class Window:
    """The square of an image the net sees: top-left pixel (``x0``, ``y0``) and ``side`` in
    image px, resized to ``size`` input px."""

    x0: int
    y0: int
    side: int
    size: int = INPUT_PX

    @property
    def scale(self) -> float:
        """Image px per input px."""
        return self.side / self.size

    def to_input(self, points: np.ndarray) -> np.ndarray:
        """(..., 2) image px -> input px (pixel centres map as cv2.resize maps them)."""
        return (np.asarray(points, np.float64) - (self.x0, self.y0) + 0.5) / self.scale - 0.5

    def to_image(self, points: np.ndarray) -> np.ndarray:
        """(..., 2) input px -> image px, the inverse of :meth:`to_input`."""
        return (np.asarray(points, np.float64) + 0.5) * self.scale - 0.5 + (self.x0, self.y0)


def centre_window(height: int, width: int, side: int = CROP_PX) -> Window:
    """The :class:`Window` of ``side`` px around the centre of a ``height`` x ``width`` image;
    ValueError for an image smaller than that."""
    if min(height, width) < side:
        raise ValueError(f"image {width} x {height} px is smaller than GG-CNN's {side} px window")
    return Window((width - side) // 2, (height - side) // 2, side)


def depth_input(depth: np.ndarray, window: Window) -> np.ndarray:
    """The net's input (size, size) float32 from a depth map (H, W) in metres: the window,
    resized (area average), minus its mean and clipped to +-1 m, as the public code does, times
    :data:`DEPTH_SCALE`."""
    crop = depth[window.y0:window.y0 + window.side, window.x0:window.x0 + window.side]
    resized = cv2.resize(crop.astype(np.float32), (window.size, window.size), interpolation=cv2.INTER_AREA)
    return (DEPTH_SCALE * np.clip(resized - resized.mean(), -1.0, 1.0)).astype(np.float32)


def grasp_maps(corners: np.ndarray, size: int = INPUT_PX) -> np.ndarray:
    """The training targets (4, size, size) float32 of positive rectangles ``corners`` (R, 4, 2)
    in input px: quality 1, cos 2 theta, sin 2 theta and opening / WIDTH_NORM_PX drawn over the
    middle third of each rectangle along its closing edge, full plate length (the public code's
    ``draw``; where rectangles overlap, the later one's values); 0 elsewhere."""
    maps = np.zeros((4, size, size), np.float32)
    shift = 4  # fractional bits: fillPoly takes integer points, the corners are sub-pixel
    for rectangle in corners:
        g = rectangle_geometry(rectangle)
        middle = rectangle_corners(g.centre, g.angle, g.opening / 3, g.plate_length)
        polygon = [np.round(middle * (1 << shift)).astype(np.int32)]
        values = (1.0, np.cos(2 * g.angle), np.sin(2 * g.angle), g.opening / WIDTH_NORM_PX)
        for plane, value in zip(maps, values):
            cv2.fillPoly(plane, polygon, float(value), cv2.LINE_8, shift)
    return maps


def rotate_flip(image: np.ndarray, corners: np.ndarray, quarter_turns: int, flip: bool) -> tuple[np.ndarray, np.ndarray]:
    """Training augmentation of a square input ``image`` (S, S) and its rectangles ``corners``
    (R, 4, 2) input px alike: ``quarter_turns`` counter-clockwise turns on screen (np.rot90),
    then a left-right flip if ``flip``. Returns both, the image contiguous."""
    last = image.shape[0] - 1
    points = np.asarray(corners, np.float64)
    for _ in range(quarter_turns % 4):
        points = np.stack([points[..., 1], last - points[..., 0]], axis=-1)  # rot90: (x, y) -> (y, S-1-x)
    image = np.rot90(image, quarter_turns)
    if flip:
        image = image[:, ::-1]
        points = np.stack([last - points[..., 0], points[..., 1]], axis=-1)
    return np.ascontiguousarray(image), points


class GGCNN(nn.Module):
    """The paper's network: convolutions 9x9/3 -> 32, 5x5/2 -> 16, 3x3/2 -> 8, transposed
    convolutions 3x3/2 -> 8, 5x5/2 -> 16, 9x9/3 -> 32 (ReLU after each; paddings of the public
    code), four 2x2 linear heads. (B, 1, S, S) depth input -> (B, 4, S, S) maps, S a multiple
    of 12: quality, cos 2 theta, sin 2 theta, width (:func:`grasp_maps`)."""

    def __init__(self) -> None:
        super().__init__()
        self.layers = nn.ModuleList([
            nn.Conv2d(1, 32, 9, stride=3, padding=3),
            nn.Conv2d(32, 16, 5, stride=2, padding=2),
            nn.Conv2d(16, 8, 3, stride=2, padding=1),
            nn.ConvTranspose2d(8, 8, 3, stride=2, padding=1, output_padding=1),
            nn.ConvTranspose2d(8, 16, 5, stride=2, padding=2, output_padding=1),
            nn.ConvTranspose2d(16, 32, 9, stride=3, padding=3, output_padding=1),
        ])
        self.heads = nn.ModuleList([nn.Conv2d(32, 1, 2) for _ in range(4)])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for layer in self.layers:
            x = F.relu(layer(x))
        return torch.cat([head(x) for head in self.heads], dim=1)


def map_loss(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The public code's loss: the sum over the four maps of each one's mean squared error."""
    return sum(F.mse_loss(predicted[:, k], target[:, k]) for k in range(predicted.shape[1]))


@dataclass(frozen=True)
class Grasp:
    """One decoded grasp in image px: ``corners`` (4, 2) in the Cornell order (plate length =
    opening / 2, GG-CNN's evaluation convention), centre (x, y), angle of p0->p1 (radians, in
    [-pi/2, pi/2]), opening, and the filtered quality at its pixel."""

    corners: np.ndarray
    centre: tuple[float, float]
    angle: float
    opening: float
    quality: float


def quality_peaks(quality: np.ndarray, k: int, distance: int = PEAK_DISTANCE_PX) -> list[tuple[int, int]]:
    """The (row, col) of the ``k`` highest local maxima of ``quality`` (S, S), best first, each
    more than ``distance`` px (Chebyshev) from a better one and at least ``distance`` px from
    the border (as skimage's ``peak_local_max``, without a threshold: a map always has one)."""
    inner = np.full(quality.shape, -np.inf)
    inner[distance:-distance, distance:-distance] = quality[distance:-distance, distance:-distance]
    is_peak = (inner == maximum_filter(inner, size=2 * distance + 1, mode="nearest")) & np.isfinite(inner)
    rows, cols = np.nonzero(is_peak)
    order = np.argsort(-inner[rows, cols], kind="stable")
    kept: list[tuple[int, int]] = []
    for r, c in zip(rows[order].tolist(), cols[order].tolist()):
        if all(max(abs(r - r2), abs(c - c2)) > distance for r2, c2 in kept):
            kept.append((r, c))
            if len(kept) == k:
                break
    return kept


def decode(maps: np.ndarray, window: Window, k: int) -> list[Grasp]:
    """The ``k`` best grasps (best first) in image px from output maps (4, S, S) in the input
    frame of ``window``: filtered maps (:data:`QUALITY_SIGMA_PX`, :data:`MAP_SIGMA_PX`), the
    quality's :func:`quality_peaks`, at each the angle 0.5 atan2(sin, cos) and the width."""
    quality = gaussian_filter(maps[0], QUALITY_SIGMA_PX, mode="nearest")
    cos, sin, width = (gaussian_filter(m, MAP_SIGMA_PX, mode="nearest") for m in maps[1:])
    grasps = []
    for r, c in quality_peaks(quality, k):
        angle = 0.5 * float(np.arctan2(sin[r, c], cos[r, c]))
        opening = max(float(width[r, c]) * WIDTH_NORM_PX * window.scale, MIN_OPENING_PX)
        centre = window.to_image(np.array([c, r], np.float64))
        grasps.append(Grasp(rectangle_corners(centre, angle, opening, opening / 2),
                            (float(centre[0]), float(centre[1])), angle, opening, float(quality[r, c])))
    return grasps
