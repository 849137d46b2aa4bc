"""Where the object is: the pixels in front of the table, optionally confirmed by a background image.

Method (all parameters in :class:`~mmdelm.detection.settings.DetectionSettings`):

1. **Table surface.** The table's depth is modelled as a polynomial of degree
   ``surface_degree`` in the pixel coordinates. A plane through back-projected 3-D points does
   not fit real Cornell depth: with the nominal Kinect intrinsics (f = 525 px) the table of
   pcd0100 deviates from its best plane by up to 7.7 cm (1.9 cm rms), while a cubic in pixel
   coordinates fits it to 1.1 mm (robust std; a quadratic: 4.3 mm, with 2 cm at the corners).
   The fit is robust: RANSAC of a quadratic (6 pixels per trial) on ``surface_sample_px``
   sampled pixels finds the largest consensus within ``ransac_threshold_m`` (the table, not the
   board behind it or the floor beside it), then least squares at full degree, refitted
   :data:`REFINE_ITERATIONS` times on the pixels within :data:`REFINE_SIGMAS` robust stds (at
   least :data:`REFINE_FLOOR_M`), so the object's own pixels do not pull the surface up.
2. **Height.** A pixel's height is the fitted table depth minus its depth (m): how far in
   front of the table it is along its line of sight, about its height above the table for a
   camera looking down. Pixels higher than ``min_height_m`` are candidates for the object.
3. **Components.** A morphological opening (``despeckle_px``) removes speckles; of the
   8-connected components, those touching the image border (with ``drop_border_components``)
   or smaller than ``min_component_px`` are dropped, and the ``max_components`` best remain:
   where an image of the empty scene exists (Cornell's ``pcdb_XXXXr.png``), those whose colour
   differs from it (by more than ``background_threshold`` in at least :data:`CONFIRM_FRACTION`
   of their pixels) first, then the largest. Colour only confirms: it removes no pixel of a
   depth component (removing them lost most of the object in 19 of 100 images, issue 18).
4. **Low parts** (with a background image). Pixels higher than ``low_height_m`` whose colour
   changed join the component they touch (the flat end of a spatula); where nothing is higher
   than ``min_height_m`` (the generator makes objects from 1 mm high), their components are the
   candidates. Not by depth alone: the table's own bumps after the fit are as high (99th
   percentile of the synthetic tables: 3.6 mm).

What it misses: objects whose depth the sensor lost (transparent, shiny), and objects lower than
``min_height_m`` without a background image or of the table's colour.
"""

from __future__ import annotations

import cv2
import numpy as np

from mmdelm.detection.settings import DetectionSettings

#: Least-squares refits of the table surface after RANSAC.
REFINE_ITERATIONS = 3
#: A refit keeps pixels within this many robust stds (1.4826 MAD) of the previous surface ...
REFINE_SIGMAS = 3.0
#: ... and never a tighter band than this (m): Kinect depth is quantised in steps of a few mm.
REFINE_FLOOR_M = 0.003
#: Degree of the RANSAC trial surface: a quadratic needs only 6 pixels per trial.
RANSAC_DEGREE = 2
#: Where nothing is found, components of the pixels found before the opening are tried down to
#: ``min_component_px`` divided by this.
SMALL_DIVISOR = 4
#: Side (px) of the Gaussian blur applied to both images before background subtraction.
BACKGROUND_BLUR_PX = 5
#: A component is colour-confirmed when at least this fraction of its pixels differ from the
#: background image (low: in image 203 of the synthetic set, 12 % of the object's pixels do).
CONFIRM_FRACTION = 0.1


def _powers(values: np.ndarray, degree: int) -> np.ndarray:
    """(n, degree + 1) powers 0..degree of ``values`` (n,)."""
    return values[:, None] ** np.arange(degree + 1)


def _normalised_coordinates(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Pixel columns and rows (W,), (H,) centred and scaled by W / 2, for a well-conditioned fit."""
    height, width = shape
    scale = width / 2.0
    return (np.arange(width) - (width - 1) / 2.0) / scale, (np.arange(height) - (height - 1) / 2.0) / scale


def _terms(degree: int) -> list[tuple[int, int]]:
    """Exponents (i, j) of the monomials x^i y^j of total degree <= ``degree``."""
    return [(i, j) for i in range(degree + 1) for j in range(degree + 1 - i)]


def _design(x: np.ndarray, y: np.ndarray, degree: int) -> np.ndarray:
    """(n, n_terms) monomials of the sample coordinates ``x``, ``y`` (n,)."""
    px, py = _powers(x, degree), _powers(y, degree)
    return np.stack([px[:, i] * py[:, j] for i, j in _terms(degree)], axis=1)


def _ransac(design: np.ndarray, z: np.ndarray, settings: DetectionSettings, rng: np.random.Generator) -> np.ndarray:
    """Inlier flags (n,) of the trial surface with the largest consensus; all trials at once."""
    n, k = design.shape
    picks = rng.integers(n, size=(settings.ransac_iterations, k))
    systems = design[picks]
    # A pixel picked twice, or collinear picks, make a singular system: such trials are skipped.
    usable = np.linalg.cond(systems) < 1e8
    if not usable.any():
        raise ValueError("table surface: every RANSAC sample was degenerate (is the depth map constant?)")
    coefficients = np.linalg.solve(systems[usable], z[picks[usable]][..., None])[..., 0]
    # einsum, not @: multi-threaded OpenBLAS makes these thin products 10x slower on a busy machine.
    support = np.abs(np.einsum("tk,nk->tn", coefficients, design) - z) < settings.ransac_threshold_m
    return support[int(np.argmax(support.sum(axis=1)))]


def _fit_table(depth: np.ndarray, settings: DetectionSettings) -> np.ndarray:
    """Coefficients (n_terms,) of the table's depth polynomial, in the order of :func:`_terms`."""
    valid = np.flatnonzero(np.isfinite(depth) & (depth > 0))
    n_terms = len(_terms(settings.surface_degree))
    if valid.size < max(settings.surface_sample_px // 10, 4 * n_terms):
        raise ValueError(f"depth map {depth.shape}: only {valid.size} valid pixels, too few to fit the table")
    rng = np.random.default_rng(settings.seed)
    sample = rng.choice(valid, size=min(settings.surface_sample_px, valid.size), replace=False)
    rows, cols = np.divmod(sample, depth.shape[1])
    xs, ys = _normalised_coordinates(depth.shape)
    x, y, z = xs[cols], ys[rows], depth.ravel()[sample].astype(np.float64)
    inliers = _ransac(_design(x, y, min(RANSAC_DEGREE, settings.surface_degree)), z, settings, rng)
    design = _design(x, y, settings.surface_degree)
    for _ in range(REFINE_ITERATIONS):
        if inliers.sum() < 2 * n_terms:
            raise ValueError(f"depth map {depth.shape}: no table surface found ({inliers.sum()} supporting pixels)")
        # Normal equations: with coordinates in [-1, 1] their condition stays small in float64,
        # and they take 0.2 ms where LAPACK's lstsq took 40 ms on this 2-core machine.
        a = design[inliers]
        coefficients = np.linalg.solve(a.T @ a, a.T @ z[inliers])
        residual = z - design @ coefficients
        sigma = 1.4826 * float(np.median(np.abs(residual[inliers])))
        inliers = np.abs(residual) < max(REFINE_SIGMAS * sigma, REFINE_FLOOR_M)
    return coefficients


def height_above_table(depth: np.ndarray, settings: DetectionSettings = DetectionSettings()) -> np.ndarray:
    """(H, W) float32 metres each pixel lies in front of the fitted table surface (step 1-2 of
    the module docstring); ``depth``: (H, W) metres. Positive on objects, about 0 on the table."""
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"expected an (H, W) depth map, got shape {depth.shape}")
    coefficients = _fit_table(depth, settings)
    degree = settings.surface_degree
    # The surface on the whole grid as Y C X^T: (H, d+1) (d+1, d+1) (d+1, W), no (H*W, n) design.
    matrix = np.zeros((degree + 1, degree + 1))
    for (i, j), c in zip(_terms(degree), coefficients):
        matrix[j, i] = c
    xs, ys = _normalised_coordinates(depth.shape)
    surface = np.einsum("hj,wj->hw", _powers(ys, degree) @ matrix, _powers(xs, degree))
    return (surface - depth).astype(np.float32)


def background_mask(rgb: np.ndarray, background: np.ndarray, threshold: float) -> np.ndarray:
    """(H, W) bool: pixels of ``rgb`` whose colour differs from ``background`` (both (H, W, 3)
    uint8) by more than ``threshold`` grey levels in some channel, after a light blur of both
    (sensor noise and a sub-pixel shake are not foreground)."""
    if background.shape != rgb.shape or background.dtype != np.uint8:
        raise ValueError(
            f"background image must be {rgb.shape} uint8 like the image, got {background.shape} {background.dtype}"
        )
    kernel = (BACKGROUND_BLUR_PX, BACKGROUND_BLUR_PX)
    a = cv2.GaussianBlur(rgb, kernel, 0).astype(np.int16)
    b = cv2.GaussianBlur(background, kernel, 0).astype(np.int16)
    return np.abs(a - b).max(axis=2) > threshold


def _components(
    mask: np.ndarray, settings: DetectionSettings, colour: np.ndarray | None, min_px: int | None = None
) -> np.ndarray:
    """The ``max_components`` best admissible 8-connected components of ``mask`` (at least
    ``min_px`` pixels, default ``settings.min_component_px``), as a mask:
    colour-confirmed ones (at least :data:`CONFIRM_FRACTION` of their pixels differ from the
    background image ``colour``, where given) first, then the largest. Colour only orders whole
    components: it never removes a pixel of one."""
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    height, width = mask.shape
    changed = np.bincount(labels.ravel(), weights=colour.ravel(), minlength=count) if colour is not None else None
    kept = []
    for label in range(1, count):  # 0 is the background
        x, y, w, h, area = stats[label]
        on_border = x == 0 or y == 0 or x + w == width or y + h == height
        if area >= (settings.min_component_px if min_px is None else min_px) and not (
            settings.drop_border_components and on_border
        ):
            confirmed = changed is None or changed[label] >= CONFIRM_FRACTION * area
            kept.append((confirmed, area, label))
    chosen = np.zeros(count, dtype=bool)
    chosen[[label for *_, label in sorted(kept, reverse=True)[: settings.max_components]]] = True
    return chosen[labels]


def _despeckled(mask: np.ndarray, settings: DetectionSettings) -> np.ndarray:
    """``mask`` after the morphological opening of side ``despeckle_px`` (none for 0 or 1)."""
    if settings.despeckle_px <= 1:
        return mask
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (settings.despeckle_px, settings.despeckle_px))
    return cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, kernel).astype(bool)


def object_region(
    depth: np.ndarray,
    settings: DetectionSettings = DetectionSettings(),
    rgb: np.ndarray | None = None,
    background: np.ndarray | None = None,
) -> np.ndarray:
    """(H, W) bool mask of the object (the module docstring's method).

    ``depth``: (H, W) metres; ``rgb`` and ``background``: (H, W, 3) uint8 image and empty-scene
    image, both or neither. The mask is empty when nothing qualifies.
    """
    if (rgb is None) != (background is None):
        raise ValueError("background subtraction needs both the image (rgb) and the background image")
    height = height_above_table(depth, settings)
    colour = None if background is None else background_mask(rgb, background, settings.background_threshold)
    high = height > settings.min_height_m
    found, opened = high, _despeckled(high, settings)
    region = _components(opened, settings, colour)
    if colour is not None and settings.low_height_m < settings.min_height_m:
        # Or low where the colour changed too: below min_height_m, the table's own bumps after
        # the fit are as high as a flat object, and depth alone cannot tell them apart.
        found = high | ((height > settings.low_height_m) & colour)
        opened = _despeckled(found, settings)
    if region.any():
        # The object's low parts connected to it join it (a handle, the flat end of a spatula).
        _, labels = cv2.connectedComponents((opened | region).astype(np.uint8), connectivity=8)
        return np.isin(labels, np.unique(labels[region]))
    region = _components(opened, settings, colour)
    if region.any():
        return region
    # Small thin objects (400 px, 15 px across) lose most of their speckled depth to the opening.
    return _components(found, settings, colour, settings.min_component_px // SMALL_DIVISOR)
