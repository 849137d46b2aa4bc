"""Cornell Grasping Dataset file formats: writers (used by the synthetic generator) and readers.

Conventions (checked on the real files in shared/cornell-real, see its SOURCES.md):
- images are 640 x 480; pixel coordinates are ``x`` to the right, ``y`` down;
- a rectangle is 4 corners ``p0..p3``; the edge p0->p1 runs along the gripper's closing
  direction, the plates sit on p1->p2 and p3->p0;
- depth is float32 metres in ``pcdXXXXd.tiff``; point clouds ``pcdXXXX.txt`` are PCD v.7 ASCII
  with ``FIELDS x y z rgb index`` in millimetres, pixel row = index // 640, col = index % 640.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import cv2
import numpy as np
import tifffile

from mmdelm.io import atomic_path, write_text

IMAGE_HEIGHT = 480
IMAGE_WIDTH = 640

PathLike = str | os.PathLike[str]


def image_folder(image_id: int) -> str:
    """Folder of an image id in the original layout: 0100 -> ``01``, 1034 -> ``10``."""
    return f"{image_id // 100:02d}"


def stem(image_id: int) -> str:
    """File stem of an image id: 100 -> ``pcd0100``."""
    return f"pcd{image_id:04d}"


# --------------------------------------------------------------------------------------------
# writers
# --------------------------------------------------------------------------------------------


def write_rgb(path: PathLike, rgb: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 RGB image as PNG (stored BGR on disk, as OpenCV does)."""
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"{path}: expected (H, W, 3) uint8 RGB, got {rgb.shape} {rgb.dtype}")
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
            raise OSError(f"{path}: OpenCV could not write the PNG")


def write_depth_tiff(path: PathLike, depth_m: np.ndarray) -> None:
    """Write an (H, W) depth map in metres as a float32 TIFF (Kaggle re-release format)."""
    with atomic_path(path) as tmp:
        tifffile.imwrite(tmp, np.asarray(depth_m, dtype=np.float32))


def write_point_cloud(
    path: PathLike,
    depth_m: np.ndarray,
    rgb: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
) -> None:
    """Write a PCD v.7 ASCII point cloud (mm) with one point per finite, positive depth pixel.

    ``depth_m``: (H, W) metres, NaN or <= 0 where the sensor saw nothing (those pixels get no
    point, as in the real release). ``rgb``: (H, W, 3) uint8, packed into the ``rgb`` float the
    way PCL does (0x00RRGGBB reinterpreted as float32). x, y come from the pinhole model.
    """
    h, w = depth_m.shape
    valid = np.isfinite(depth_m) & (depth_m > 0)
    index = np.flatnonzero(valid.ravel())
    rows, cols = np.divmod(index, w)
    z_mm = depth_m.ravel()[index].astype(np.float64) * 1000.0
    x_mm = (cols - cx) * z_mm / fx
    y_mm = (rows - cy) * z_mm / fy
    rgb_flat = rgb.reshape(-1, 3)[index].astype(np.uint32)
    packed = (rgb_flat[:, 0] << 16) | (rgb_flat[:, 1] << 8) | rgb_flat[:, 2]
    rgb_float = packed.view(np.float32).astype(np.float64)
    n = index.size
    header = (
        "# .PCD v.7 - Point Cloud Data file format\n"
        "FIELDS x y z rgb index\n"
        "SIZE 4 4 4 4 4\n"
        "TYPE F F F F U\n"
        "COUNT 1 1 1 1 1\n"
        f"WIDTH {n}\n"
        "HEIGHT 1\n"
        "VIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {n}\n"
        "DATA ascii\n"
    )
    table = np.column_stack([x_mm, y_mm, z_mm, rgb_float, index.astype(np.float64)])
    with atomic_path(path) as tmp, open(tmp, "w", encoding="ascii") as fh:
        fh.write(header)
        np.savetxt(fh, table, fmt=["%.4f", "%.4f", "%.4f", "%.7g", "%d"], delimiter=" ")


def format_rectangles(corners: np.ndarray) -> str:
    """Text of a ``cpos``/``cneg`` file: 4 lines ``x y`` per rectangle, LF endings."""
    corners = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
    return "".join(f"{x:.2f} {y:.2f}\n" for rect in corners for x, y in rect)


def write_rectangles(path: PathLike, corners: np.ndarray) -> None:
    """Write (R, 4, 2) rectangle corners (x, y pixels) as a Cornell rectangle file."""
    write_text(path, format_rectangles(corners))


def write_z_txt(path: PathLike, rows: Iterable[tuple[int, int, str, str]]) -> None:
    """Write ``z.txt``: one line ``<image id> <object id> <description> <background id>`` per
    labelled rectangle (``rows`` gives one tuple per rectangle, in rectangle order)."""
    lines = []
    for image_id, object_id, description, background in rows:
        if any(c.isspace() for c in description):
            raise ValueError(f"{path}: description {description!r} must not contain spaces")
        lines.append(f"{image_id:04d} {object_id} {description} {background}\n")
    write_text(path, "".join(lines))


def write_background_mapping(path: PathLike, mapping: Sequence[tuple[int, str]]) -> None:
    """Write ``backgroundMapping.txt``: ``pcdXXXXr.png <background>r.png`` per image."""
    write_text(path, "".join(f"{stem(i)}r.png {bg}r.png\n" for i, bg in mapping))
