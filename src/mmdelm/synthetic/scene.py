"""Rendering of one synthetic Cornell scene: camera, table backdrop, object, light, sensors.

World frame: ``X`` to the right, ``Y`` away from the robot (up in the image), ``Z`` up, the
table top is the plane ``Z = 0``. The camera (Kinect-like pinhole, Cornell's image size of
:mod:`mmdelm.data.cornell`, f = 525 px) hangs 0.6-0.8 m above the table, looking down with a
slight forward tilt. Rendering works in camera ``z`` (distance along the optical axis); the
depth a :class:`Scene` returns, and the files get, is each pixel's Euclidean distance from the
sensor in metres, which is what the Kaggle TIFFs hold and what
``mmdelm.data.cornell.write_point_cloud`` expects.

A *backdrop* (one per background id, i.e. per recording session) holds everything static: the
camera, the table (foam board, cloth or wood) with its texture and uneven lighting, the floor
and a board behind the table. An object is a 2.5-D height map (:mod:`mmdelm.synthetic.objects`);
it is rotated onto a world-aligned grid and ray cast per pixel: for a stack of heights ``z_k``
each pixel's ray is followed to the plane ``Z = z_k`` and the height grid looked up there; the
first level where the grid is at least that high is the hit, refined by bisection. Shading is
Lambertian from the height-map normals plus ambient light, soft cast shadows from a height-field
shadow test, ambient occlusion at contacts and in cavities, and a highlight on shiny /
transparent objects. Sensor models: RGB blur and noise; depth noise growing with distance,
disparity quantisation, holes at depth discontinuities, the projector's shadow beside objects,
random dropouts, and material-dependent loss over dark, shiny and transparent objects.

Every number here is computed with :mod:`mmdelm.exactmath` (no libm transcendental, BLAS product
or OpenCV float filter), so the files are the same bytes on every machine; OpenCV draws only on
integer paths (``ellipse``, ``dilate`` of uint8 masks).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from mmdelm import exactmath as em
from mmdelm.data.cornell import IMAGE_HEIGHT, IMAGE_WIDTH
from mmdelm.synthetic.objects import ObjectModel, hsv, smooth_noise

FX = FY = 525.0  # Kinect v1 focal length (px)
# Principal point at the image centre; pixel centres are integers, so the centre is (W - 1) / 2.
CX, CY = (IMAGE_WIDTH - 1) / 2, (IMAGE_HEIGHT - 1) / 2
BASELINE_M = 0.075  # Kinect projector - IR camera baseline
DISPARITY_FB = BASELINE_M * FX  # disparity (px) = DISPARITY_FB / depth (m)
DISPARITY_STEP = 1.0 / 8.0  # Kinect sub-pixel disparity quantisation
MIN_RANGE_M = 0.35

TABLE, FLOOR, WALL = 0, 1, 2


# --------------------------------------------------------------------------------------------
# camera
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Camera:
    """Pinhole camera; ``rotation`` maps camera axes to world (columns: x right, y down, z view)."""

    position: np.ndarray
    rotation: np.ndarray
    fx: float = FX
    fy: float = FY
    cx: float = CX
    cy: float = CY
    width: int = IMAGE_WIDTH
    height: int = IMAGE_HEIGHT

    @property
    def k_inv(self) -> np.ndarray:
        return np.array(
            [[1 / self.fx, 0, -self.cx / self.fx], [0, 1 / self.fy, -self.cy / self.fy], [0, 0, 1]]
        )

    @property
    def ray_matrix(self) -> np.ndarray:
        """World direction of pixel (u, v, 1), scaled so that its camera-z component is 1."""
        return em.matmul(self.rotation, self.k_inv)

    def rays(self) -> np.ndarray:
        u, v = np.meshgrid(np.arange(self.width), np.arange(self.height))
        pix = np.stack([u, v, np.ones_like(u)], axis=-1).astype(np.float64)
        return em.matmul(pix, self.ray_matrix.T).astype(np.float32)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (N, 2) and camera z (N,) of world points (N, 3)."""
        cam = em.matmul(np.asarray(points, np.float64) - self.position, self.rotation)
        z = cam[:, 2]
        uv = np.stack([self.fx * cam[:, 0] / z + self.cx, self.fy * cam[:, 1] / z + self.cy], axis=1)
        return uv, z


def make_camera(height_m: float, tilt_deg: float, roll_deg: float = 0.0, yaw_deg: float = 0.0) -> Camera:
    """Camera at (0, 0, height) looking down, tilted forward (+Y) by ``tilt_deg``."""
    (st, sr, sy), (ct, cr, cy) = em.sincos(np.radians([tilt_deg, roll_deg, yaw_deg]))
    z_c = np.array([0.0, st, -ct])
    x_c = np.array([1.0, 0.0, 0.0])
    y_c = np.cross(z_c, x_c)
    x_r = cr * x_c + sr * y_c
    y_r = -sr * x_c + cr * y_c
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    rot = em.matmul(rz, np.stack([x_r, y_r, z_c], axis=1))
    return Camera(position=np.array([0.0, 0.0, height_m]), rotation=rot)


# --------------------------------------------------------------------------------------------
# backdrop (static per background id)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Backdrop:
    background_id: str
    camera: Camera
    rays: np.ndarray  # (H, W, 3) float32 world ray directions (unit camera z)
    range_factor: np.ndarray  # (H, W) float32 |ray|: Euclidean distance / camera z
    depth: np.ndarray  # (H, W) float32 clean camera-z depth of the empty scene
    height: np.ndarray  # (H, W) float32 world Z of the surface seen
    kind: np.ndarray  # (H, W) uint8 TABLE / FLOOR / WALL
    world_xy: np.ndarray  # (H, W, 2) float32 world X, Y of the surface seen
    albedo: np.ndarray  # (H, W, 3) float32 colour 0..1
    illumination: np.ndarray  # (H, W) float32 uneven lighting and vignetting
    table_colour: np.ndarray  # (3,) mean table albedo
    table_rect: tuple[float, float, float, float]  # x_left, x_right, y_near, y_far
    style: str
    white_balance: np.ndarray  # (3,)
    static_holes: np.ndarray  # (H, W) bool: depth-hole candidates of the empty scene


TABLE_STYLES = ("foam", "cloth", "wood")


def _ray_planes(camera: Camera, rays: np.ndarray, rect, floor_drop, wall):
    """Nearest intersection of every ray with the table, floor and back board."""
    c = camera.position
    dx, dy, dz = rays[..., 0], rays[..., 1], rays[..., 2]
    xl, xr, yn, yf = rect
    inf = np.float32(np.inf)
    s_table = (c[2] / -dz).astype(np.float32)
    tx, ty = c[0] + s_table * dx, c[1] + s_table * dy
    on_table = (tx >= xl) & (tx <= xr) & (ty >= yn) & (ty <= yf)
    s_table = np.where(on_table, s_table, inf)
    s_floor = ((c[2] + floor_drop) / -dz).astype(np.float32)
    s_wall = np.full_like(s_table, inf)
    if wall is not None:
        wl, wr, wtop = wall
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(dy > 1e-6, (yf - c[1]) / dy, np.inf).astype(np.float32)
        wx, wz = c[0] + s * dx, c[2] + s * dz
        s_wall = np.where((wx >= wl) & (wx <= wr) & (wz >= -floor_drop) & (wz <= wtop), s, inf)
    stack = np.stack([s_table, s_floor, s_wall])
    kind = np.argmin(stack, axis=0).astype(np.uint8)
    depth = np.min(stack, axis=0).astype(np.float32)
    pts = c[None, None, :] + depth[..., None] * rays
    return depth, kind, pts.astype(np.float32)


def _speckles(rng, img: np.ndarray, n: int, strength: float, size: tuple[float, float]):
    """Small greyish scuffs and marks (like the real foam board)."""
    mask = np.zeros(img.shape[:2], np.float32)
    for _ in range(n):
        cx, cy = int(rng.integers(0, img.shape[1])), int(rng.integers(0, img.shape[0]))
        a, b = rng.uniform(*size), rng.uniform(0.6, 2.0)
        cv2.ellipse(mask, (cx, cy), (max(1, int(a)), max(1, int(b))), float(rng.uniform(0, 180)), 0,
                    360, float(rng.uniform(0.3, 1.0)), -1)
    mask = em.gaussian_blur(mask, 0.8)
    return img * (1 - strength * mask)[..., None]


def _table_texture(rng, style: str, shape) -> tuple[np.ndarray, np.ndarray]:
    h, w = shape
    if style == "foam":
        base = hsv(rng.uniform(0.05, 0.15), rng.uniform(0.0, 0.04), rng.uniform(0.9, 0.97))
        img = np.broadcast_to(base, (h, w, 3)).astype(np.float32)
        var = 1 + 0.01 * smooth_noise(rng, shape, 200) + 0.006 * smooth_noise(rng, shape, 2)
        img = img * var[..., None]
        img = _speckles(rng, img, int(rng.integers(8, 30)), rng.uniform(0.08, 0.2), (2, 9))
    elif style == "cloth":
        base = hsv(rng.random(), rng.uniform(0.04, 0.18), rng.uniform(0.75, 0.92))
        img = np.broadcast_to(base, (h, w, 3)).astype(np.float32)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        period = rng.uniform(2.2, 3.5)
        sa, ca = em.sincos(rng.uniform(0, np.pi))
        a = ca * xx + sa * yy
        b = -sa * xx + ca * yy
        weave = em.sin(2 * np.pi * a / period) * em.sin(2 * np.pi * b / period)
        # soft folds: stretched along one direction
        small = smooth_noise(rng, (max(4, h // 25), max(4, w // 100)), 2)
        folds = em.resize(small, (h, w))
        if rng.random() < 0.5:
            folds = em.resize(smooth_noise(rng, (max(4, h // 100), max(4, w // 25)), 2), (h, w))
        var = 1 + 0.02 * weave + 0.025 * folds + 0.015 * smooth_noise(rng, shape, 1.5)
        img = img * var[..., None]
    else:  # wood
        base = hsv(rng.uniform(0.07, 0.11), rng.uniform(0.3, 0.5), rng.uniform(0.65, 0.85))
        img = np.broadcast_to(base, (h, w, 3)).astype(np.float32)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        sa, ca = em.sincos(rng.uniform(-0.2, 0.2))
        a = -sa * xx + ca * yy
        warp = 0.5 * smooth_noise(rng, shape, 120) + 0.15 * smooth_noise(rng, shape, 25)
        grain = em.sin(2 * np.pi * (a / rng.uniform(3, 7) + warp))
        # streaks along the grain (x): noise stretched 30x along x
        streaks = em.resize(smooth_noise(rng, (max(4, h // 2), max(4, w // 60)), 1), (h, w))
        var = (1 + 0.03 * grain + 0.03 * streaks + 0.02 * smooth_noise(rng, shape, 60)
               + 0.01 * smooth_noise(rng, shape, 1.5))
        img = img * var[..., None]
    return np.clip(img, 0, 1).astype(np.float32), base


def _carpet(rng, shape) -> np.ndarray:
    base = hsv(rng.uniform(0.05, 0.12), rng.uniform(0.05, 0.25), rng.uniform(0.22, 0.4))
    var = (1 + 0.12 * smooth_noise(rng, shape, 1.2) + 0.05 * smooth_noise(rng, shape, 3)
           + 0.03 * smooth_noise(rng, shape, 40))
    return np.clip(base * var[..., None], 0, 1).astype(np.float32)


def depth_edge_holes(depth: np.ndarray, rel_threshold: float = 0.02) -> np.ndarray:
    """Pixels next to a depth discontinuity (neighbour step > 1 cm + 2 % of the depth)."""
    d = np.nan_to_num(depth, nan=0.0)
    jump = np.zeros(d.shape, bool)
    thr = 0.01 + rel_threshold * d
    dx = np.abs(np.diff(d, axis=1)) > np.minimum(thr[:, 1:], thr[:, :-1])
    dy = np.abs(np.diff(d, axis=0)) > np.minimum(thr[1:, :], thr[:-1, :])
    jump[:, 1:] |= dx
    jump[:, :-1] |= dx
    jump[1:, :] |= dy
    jump[:-1, :] |= dy
    return jump


def projector_shadow(depth: np.ndarray, max_shift: int = 40) -> np.ndarray:
    """Pixels the Kinect projector cannot light: a point at column x is hidden when a point
    k columns to its right has a disparity larger by more than k (shadow left of objects)."""
    disp = DISPARITY_FB / np.where(depth > 0, depth, np.inf)
    span = float(np.nanmax(disp) - np.nanmin(disp)) if disp.size else 0.0
    k_max = int(min(max_shift, np.ceil(span)))
    shadow = np.zeros(depth.shape, bool)
    for k in range(1, k_max + 1):
        shadow[:, :-k] |= (disp[:, k:] - disp[:, :-k]) > k
    return shadow


def build_backdrop(
    rng: np.random.Generator,
    background_id: str,
    camera_height_m: tuple[float, float] = (0.62, 0.76),
    camera_tilt_deg: tuple[float, float] = (0.0, 14.0),
    style: str | None = None,
) -> Backdrop:
    """Draw one recording session: camera pose, table, floor, board, textures, lighting field.

    ``style`` is the table's look (``foam``, ``cloth`` or ``wood``); None draws one."""
    cam = make_camera(
        rng.uniform(*camera_height_m),
        rng.uniform(*camera_tilt_deg),
        rng.uniform(-3, 3),
        rng.uniform(-5, 5),
    )
    rays = cam.rays()
    shape = (cam.height, cam.width)
    h = cam.position[2]
    # where the image centre hits the table, and the table's extent around it
    centre = rays[cam.height // 2, cam.width // 2]
    s = h / -centre[2]
    xc, yc = cam.position[0] + s * centre[0], cam.position[1] + s * centre[1]
    rect = (
        xc - rng.uniform(0.3, 0.65),
        xc + rng.uniform(0.3, 0.65),
        yc - 3.0,
        yc + rng.uniform(0.13, 0.4),
    )
    floor_drop = rng.uniform(0.05, 0.5)
    wall = None
    if rng.random() < 0.85:  # the board standing behind the table in most Cornell images
        wall = (xc - rng.uniform(0.25, 0.6), xc + rng.uniform(0.25, 0.6), rng.uniform(0.4, 0.7))
    depth, kind, pts = _ray_planes(cam, rays, rect, floor_drop, wall)
    if style is None:
        style = TABLE_STYLES[int(rng.integers(3))]
    elif style not in TABLE_STYLES:
        raise ValueError(f"unknown table style {style!r}")
    table_img, table_base = _table_texture(rng, style, shape)
    albedo = table_img
    carpet = _carpet(rng, shape)
    albedo = np.where((kind == FLOOR)[..., None], carpet, albedo)
    wall_col = hsv(rng.uniform(0, 0.15), rng.uniform(0, 0.05), rng.uniform(0.88, 0.97))
    wall_img = wall_col * (1 + 0.01 * smooth_noise(rng, shape, 3) + 0.02 * smooth_noise(rng, shape, 80))[..., None]
    albedo = np.where((kind == WALL)[..., None], wall_img, albedo).astype(np.float32)
    # lighting: smooth uneven field, a gradient, vignetting
    yy, xx = np.mgrid[0 : cam.height, 0 : cam.width].astype(np.float32)
    nx, ny = (xx - CX) / CX, (yy - CY) / CY
    g = rng.normal(0, 0.05, size=2)
    illum = 1 + 0.02 * smooth_noise(rng, shape, 260) + g[0] * nx + g[1] * ny
    illum -= rng.uniform(0.05, 0.15) * (nx**2 + ny**2) / 2
    illum = np.where(kind == WALL, illum * rng.uniform(0.95, 1.03), illum).astype(np.float32)
    wb = (1 + rng.normal(0, 0.012, size=3)).astype(np.float32)
    wb[0] += 0.01  # the real images are slightly warm
    static = depth_edge_holes(depth) | projector_shadow(depth)
    table_colour = table_img[kind == TABLE].mean(axis=0) if np.any(kind == TABLE) else table_base
    return Backdrop(
        background_id=background_id,
        camera=cam,
        rays=rays,
        range_factor=np.linalg.norm(rays, axis=-1).astype(np.float32),
        depth=depth,
        height=pts[..., 2],
        kind=kind,
        world_xy=pts[..., :2],
        albedo=albedo,
        illumination=illum,
        table_colour=np.asarray(table_colour, np.float32),
        table_rect=tuple(float(v) for v in rect),
        style=style,
        white_balance=wb,
        static_holes=static,
    )


# --------------------------------------------------------------------------------------------
# light and pose (per image)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Lighting:
    azimuth: float  # radians
    elevation: float  # radians above the table
    ambient: float  # fraction of the light that is diffuse (no shadow)
    gain: float  # exposure
    softness_m: float  # blur of the cast shadows
    gradient: tuple[float, float] = (0.0, 0.0)

    @property
    def direction(self) -> np.ndarray:
        (se, sa), (ce, ca) = em.sincos([self.elevation, self.azimuth])
        return np.array([ce * ca, ce * sa, se])


def sample_lighting(rng: np.random.Generator) -> Lighting:
    return Lighting(
        azimuth=float(rng.uniform(0, 2 * np.pi)),
        elevation=float(np.radians(rng.uniform(55, 85))),
        ambient=float(rng.uniform(0.55, 0.8)),
        gain=float(rng.uniform(0.93, 1.07)),
        softness_m=float(rng.uniform(0.002, 0.007)),
        gradient=(float(rng.normal(0, 0.02)), float(rng.normal(0, 0.02))),
    )


@dataclass(frozen=True)
class Pose:
    x: float
    y: float
    yaw: float  # radians, the object's u axis against world X


def sample_pose(rng: np.random.Generator, backdrop: Backdrop, obj: ObjectModel) -> Pose:
    """Object near the image centre, fully on the table, fully in view."""
    cam = backdrop.camera
    nv, nu = obj.height.shape
    radius = 0.5 * em.hypot(nu, nv) * obj.res
    xl, xr, yn, yf = backdrop.table_rect
    fallback = None
    for attempt in range(30):
        spread = 0.2 if attempt < 20 else 0.05
        u = rng.uniform(0.5 - spread, 0.5 + spread) * cam.width
        v = rng.uniform(0.5 - spread, 0.5 + spread * 1.1) * cam.height
        d = em.matmul(cam.ray_matrix, np.array([u, v, 1.0]))
        s = cam.position[2] / -d[2]
        x, y = cam.position[0] + s * d[0], cam.position[1] + s * d[1]
        yaw = float(rng.uniform(-np.pi, np.pi))
        pose = Pose(float(x), float(y), yaw)
        fallback = fallback or pose
        if not (xl + radius + 0.02 < x < xr - radius - 0.02 and yn < y < yf - radius - 0.03):
            continue
        corners = np.array(
            [[x + a * radius, y + b * radius, z] for a in (-1, 1) for b in (-1, 1) for z in (0, obj.max_height)]
        )
        uv, _ = cam.project(corners)
        in_view_x = uv[:, 0].min() > 40 and uv[:, 0].max() < cam.width - 40
        if in_view_x and uv[:, 1].min() > 30 and uv[:, 1].max() < cam.height - 30:
            return pose
    return fallback


# --------------------------------------------------------------------------------------------
# object on a world grid
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class WorldGrid:
    x0: float  # world X of column 0
    y0: float  # world Y of row 0
    res: float
    height: np.ndarray  # (ny, nx) float32
    albedo: np.ndarray  # (ny, nx, 3) float32
    normal: np.ndarray  # (ny, nx, 3) float32 unit
    shadow: np.ndarray  # (ny, nx) float32 0 lit .. 1 in shadow
    ao: np.ndarray  # (ny, nx) float32 ambient occlusion factor (1 = open)
    core: tuple[float, float, float, float]  # x_min, x_max, y_min, y_max of the object itself


def place_on_grid(obj: ObjectModel, pose: Pose, light: Lighting) -> WorldGrid:
    """Rotate the object's local grids by ``pose.yaw`` onto a world-aligned grid around it,
    with room for its shadow; compute normals, soft shadow and ambient occlusion there."""
    res = obj.res
    nv, nu = obj.height.shape
    hmax = max(obj.max_height, 1e-4)
    radius = 0.5 * em.hypot(nu, nv) * res
    tan_e = em.tan(light.elevation)
    reach = min(hmax / tan_e, 0.15)
    pad = reach + 3 * light.softness_m + 0.01
    half = radius + pad
    n = int(np.ceil(2 * half / res)) + 1
    x0 = pose.x - (n - 1) / 2 * res
    y0 = pose.y - (n - 1) / 2 * res
    s, c = em.sincos(pose.yaw)
    ox, oy = (x0 - pose.x) / res, (y0 - pose.y) / res
    m = np.array(
        [[c, s, c * ox + s * oy + (nu - 1) / 2], [-s, c, -s * ox + c * oy + (nv - 1) / 2]],
        dtype=np.float64,
    )
    height = em.warp_affine_linear(obj.height, m, (n, n))
    albedo = em.warp_affine_linear(obj.albedo, m, (n, n))
    foot = height > 3e-4
    height = np.where(foot, height, 0).astype(np.float32)
    # normals from the lightly smoothed height field (walls come out nearly horizontal)
    hs = em.gaussian_blur(height, 0.8)
    gx = em.sobel(hs, 1) / (8 * res)
    gy = em.sobel(hs, 0) / (8 * res)
    normal = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    shadow = _cast_shadow(height, res, light, reach)
    # ambient occlusion: contact shadow on the table, darker cavities (cup insides)
    fp = em.gaussian_blur(foot.astype(np.float32), 0.004 / res)
    cav = np.clip((em.gaussian_blur(height, 0.008 / res) - height) / 0.03, 0, 1)
    ao = np.where(foot, 1 - 0.45 * cav, 1 - 0.3 * fp).astype(np.float32)
    core = (pose.x - radius, pose.x + radius, pose.y - radius, pose.y + radius)
    return WorldGrid(x0, y0, res, height, albedo.astype(np.float32), normal.astype(np.float32),
                     shadow, ao, core)


def _cast_shadow(height: np.ndarray, res: float, light: Lighting, reach: float) -> np.ndarray:
    """Soft shadow (0..1) of a height field: a cell is shadowed when the terrain towards the
    light rises above the ray to the light. Tested on a 2x coarser grid, then blurred."""
    f = 2
    ny, nx = height.shape
    ny2, nx2 = -(-ny // f), -(-nx // f)
    hp = np.zeros((ny2 * f, nx2 * f), np.float32)
    hp[:ny, :nx] = height
    h2 = hp.reshape(ny2, f, nx2, f).max(axis=(1, 3))
    step = f * res
    n_steps = int(np.ceil(reach / step))
    sa, ca = em.sincos(light.azimuth)
    tan_e = em.tan(light.elevation)
    r = n_steps + 1
    padded = np.pad(h2, r)
    shadow = np.zeros(h2.shape, bool)
    for k in range(1, n_steps + 1):
        dx, dy = int(round(k * ca)), int(round(k * sa))
        shifted = padded[r + dy : r + dy + ny2, r + dx : r + dx + nx2]
        shadow |= shifted > h2 + k * step * tan_e + 5e-4
    full = em.resize(shadow, (ny2 * f, nx2 * f), cubic=False)[:ny, :nx].astype(np.float32)
    sigma = max(light.softness_m / res, 0.5)
    return em.gaussian_blur(full, sigma)


# --------------------------------------------------------------------------------------------
# ray casting
# --------------------------------------------------------------------------------------------


def _bbox(cam: Camera, xs, ys, zs, margin: int = 2) -> tuple[int, int, int, int] | None:
    pts = np.array([[x, y, z] for x in xs for y in ys for z in zs], dtype=np.float64)
    uv, _ = cam.project(pts)
    u0 = max(int(np.floor(uv[:, 0].min())) - margin, 0)
    u1 = min(int(np.ceil(uv[:, 0].max())) + margin + 1, cam.width)
    v0 = max(int(np.floor(uv[:, 1].min())) - margin, 0)
    v1 = min(int(np.ceil(uv[:, 1].max())) + margin + 1, cam.height)
    if u1 <= u0 or v1 <= v0:
        return None
    return u0, u1, v0, v1


def _sample(grid_arr: np.ndarray, grid: WorldGrid, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Nearest-cell lookup of a grid array at world (x, y); 0 outside."""
    j = np.rint((x - grid.x0) / grid.res).astype(np.intp)
    i = np.rint((y - grid.y0) / grid.res).astype(np.intp)
    ny, nx = grid_arr.shape[:2]
    ok = (i >= 0) & (i < ny) & (j >= 0) & (j < nx)
    out = np.zeros(x.shape + grid_arr.shape[2:], grid_arr.dtype)
    out[ok] = grid_arr[i[ok], j[ok]]
    return out


@dataclass(frozen=True, eq=False)
class Hits:
    bbox: tuple[int, int, int, int]
    mask: np.ndarray  # (bh, bw) bool: the ray hits the object
    z: np.ndarray  # (bh, bw) float32 world Z of the hit (0 elsewhere)
    depth: np.ndarray  # (bh, bw) float32 camera z of the hit (0 elsewhere)
    x: np.ndarray  # world X, Y of the hit
    y: np.ndarray


def ray_cast(cam: Camera, rays: np.ndarray, grid: WorldGrid) -> Hits | None:
    """First intersection of each pixel ray with the object's height field."""
    hmax = float(grid.height.max())
    if hmax <= 3e-4:
        return None
    xa, xb, ya, yb = grid.core
    bbox = _bbox(cam, (xa, xb), (ya, yb), (0.0, hmax))
    if bbox is None:
        return None
    u0, u1, v0, v1 = bbox
    bw, bh = u1 - u0, v1 - v0
    n_levels = int(np.clip(np.ceil(hmax / 0.0015), 8, 140))
    dz_level = hmax / n_levels
    c = cam.position
    box = rays[v0:v1, u0:u1].astype(np.float64)
    # where each ray crosses the plane Z = z: c + (c_z - z) * t, t = ray / -ray_z
    tx, ty = box[..., 0] / -box[..., 2], box[..., 1] / -box[..., 2]
    level = np.full((bh, bw), -1, np.int32)
    for k in range(n_levels):
        z = hmax - k * dz_level
        open_ = np.flatnonzero(level < 0)  # rays without a hit yet
        hk = _sample(grid.height, grid, c[0] + (c[2] - z) * tx.flat[open_], c[1] + (c[2] - z) * ty.flat[open_])
        level.flat[open_[(hk >= z - 1e-7) & (hk > 3e-4)]] = k
    mask = level >= 0
    vi, ui = np.nonzero(mask)
    r = box[vi, ui]
    lo = hmax - level[vi, ui] * dz_level
    hi = np.where(level[vi, ui] > 0, lo + dz_level, lo)
    for _ in range(6):  # bisection between the last miss (hi) and the first hit (lo)
        mid = 0.5 * (lo + hi)
        s = (c[2] - mid) / -r[:, 2]
        hit = _sample(grid.height, grid, c[0] + s * r[:, 0], c[1] + s * r[:, 1]) >= mid - 1e-7
        lo = np.where(hit, mid, lo)
        hi = np.where(hit, hi, mid)
    s = (c[2] - lo) / -r[:, 2]
    zmap = np.zeros((bh, bw), np.float32)
    dmap = np.zeros((bh, bw), np.float32)
    xmap = np.zeros((bh, bw), np.float64)
    ymap = np.zeros((bh, bw), np.float64)
    zmap[vi, ui] = lo
    dmap[vi, ui] = s  # rays have unit camera-z, so the ray parameter is the depth
    xmap[vi, ui] = c[0] + s * r[:, 0]
    ymap[vi, ui] = c[1] + s * r[:, 1]
    return Hits(bbox, mask, zmap, dmap, xmap, ymap)


# --------------------------------------------------------------------------------------------
# the scene
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SensorNoise:
    rgb_sigma: float = 2.0  # RGB noise std (grey levels)
    rgb_blur: float = 0.7  # optical blur (px)
    depth_scale: float = 1.0  # multiplies the Kinect depth-noise model
    dropout_fraction: float = 0.002  # random blob holes over the frame
    edge_hole_probability: float = 0.7  # chance that a pixel at a depth edge is missing
    bad_depth_severity: float = 1.0  # scales the loss over dark / shiny / transparent objects


@dataclass(frozen=True, eq=False)
class Scene:
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 distance from the sensor (m), NaN where it saw nothing
    clean_depth: np.ndarray  # (H, W) float32 noiseless distance from the sensor (m)
    height: np.ndarray  # (H, W) float32 true height of the seen surface above the table (m)
    mask: np.ndarray  # (H, W) bool: the pixel sees the object
    bbox: tuple[int, int, int, int] | None


def _shade_table(backdrop: Backdrop, light: Lighting) -> np.ndarray:
    """Per-pixel light factor of the empty scene (before shadows)."""
    cam = backdrop.camera
    yy, xx = np.mgrid[0 : cam.height, 0 : cam.width].astype(np.float32)
    g = 1 + light.gradient[0] * (xx - CX) / CX + light.gradient[1] * (yy - CY) / CY
    return (backdrop.illumination * g * light.gain).astype(np.float32)


def render_backdrop_rgb(backdrop: Backdrop, light: Lighting, rng: np.random.Generator,
                        noise: SensorNoise = SensorNoise()) -> np.ndarray:
    """The empty table as the camera sees it (the ``backgrounds/pcdb_XXXXr.png`` image)."""
    lin = backdrop.albedo * _shade_table(backdrop, light)[..., None]
    return _rgb_sensor(lin, backdrop.white_balance, rng, noise)


def _rgb_sensor(lin: np.ndarray, wb: np.ndarray, rng, noise: SensorNoise) -> np.ndarray:
    img = lin * (255.0 * wb)
    if noise.rgb_blur > 0:
        img = em.gaussian_blur(img, noise.rgb_blur)
    n = rng.standard_normal(img.shape, dtype=np.float32) * noise.rgb_sigma
    n += rng.standard_normal(img.shape[:2], dtype=np.float32)[..., None] * (0.6 * noise.rgb_sigma)
    return np.clip(img + n + 0.5, 0, 255).astype(np.uint8)


def _blobs(rng, shape, fraction: float, scale: float) -> np.ndarray:
    """Random blobby mask covering ``fraction`` of ``shape``: a smooth field above its own
    quantile (a sorted value, exact, where a Gaussian quantile would need libm's ``log``)."""
    if fraction <= 0:
        return np.zeros(shape, bool)
    if fraction >= 1:
        return np.ones(shape, bool)
    field = smooth_noise(rng, shape, scale)
    k = min(int(round((1 - fraction) * field.size)), field.size - 1)
    return field > np.partition(field.ravel(), k)[k]


def render_scene(
    backdrop: Backdrop,
    obj: ObjectModel,
    pose: Pose,
    light: Lighting,
    rng: np.random.Generator,
    noise: SensorNoise = SensorNoise(),
) -> Scene:
    """Render one RGB-D frame of ``obj`` at ``pose`` on ``backdrop`` under ``light``."""
    cam = backdrop.camera
    grid = place_on_grid(obj, pose, light)
    hits = ray_cast(cam, backdrop.rays, grid)
    shade = _shade_table(backdrop, light)
    ambient = light.ambient
    ldir = light.direction
    sin_e = em.sin(light.elevation)

    # the empty scene with the object's shadow and contact occlusion on the table
    xs, ys = (grid.x0, grid.x0 + grid.res * (grid.height.shape[1] - 1)), (
        grid.y0, grid.y0 + grid.res * (grid.height.shape[0] - 1))
    sb = _bbox(cam, xs, ys, (0.0,))
    table_factor = np.ones(backdrop.depth.shape, np.float32)
    if sb is not None:
        a0, a1, b0, b1 = sb
        wx = backdrop.world_xy[b0:b1, a0:a1, 0].astype(np.float64)
        wy = backdrop.world_xy[b0:b1, a0:a1, 1].astype(np.float64)
        on_table = backdrop.kind[b0:b1, a0:a1] == TABLE
        sh = _sample(grid.shadow, grid, wx, wy)
        ao = _sample(grid.ao, grid, wx, wy)
        ao = np.where(ao > 0, ao, 1.0)
        strength = 0.25 if obj.material == "transparent" else 1.0
        f = (ambient + (1 - ambient) * (1 - strength * sh)) * (1 - strength * (1 - ao))
        table_factor[b0:b1, a0:a1] = np.where(on_table, f, 1.0)
    lin = backdrop.albedo * (shade * table_factor)[..., None]

    clean = backdrop.depth.copy()
    height = np.where(backdrop.kind == TABLE, 0.0, backdrop.height).astype(np.float32)
    mask = np.zeros(clean.shape, bool)
    ndotv = np.ones(clean.shape, np.float32)
    spec_map = np.zeros(clean.shape, np.float32)
    if hits is not None:
        u0, u1, v0, v1 = hits.bbox
        vi, ui = np.nonzero(hits.mask)
        gv, gu = vi + v0, ui + u0
        px, py = hits.x[vi, ui], hits.y[vi, ui]
        n = _sample(grid.normal, grid, px, py).astype(np.float64)
        alb = _sample(grid.albedo, grid, px, py).astype(np.float64)
        sh = _sample(grid.shadow, grid, px, py).astype(np.float64)
        ao = _sample(grid.ao, grid, px, py).astype(np.float64)
        ao = np.where(ao > 0, ao, 1.0)
        r = backdrop.rays[gv, gu].astype(np.float64)
        view = -r / np.linalg.norm(r, axis=1, keepdims=True)
        ndl = np.clip(em.matmul(n, ldir), 0, None) / sin_e
        diffuse = ambient + (1 - ambient) * np.minimum(ndl, 1.6) * (1 - sh)
        half = view + ldir
        half /= np.linalg.norm(half, axis=1, keepdims=True)
        spec = obj.specular * em.power(np.clip(np.sum(n * half, axis=1), 0, 1), obj.shininess) * (1 - sh)
        nv = np.abs(np.sum(n * view, axis=1))
        colour = alb * (diffuse * ao)[:, None]
        if obj.material == "transparent":
            # the table seen through (slightly refracted), more opaque at grazing angles
            off = np.clip(np.rint(n[:, :2] * 8), -8, 8).astype(int)
            bu = np.clip(gu + off[:, 0], 0, cam.width - 1)
            bv = np.clip(gv - off[:, 1], 0, cam.height - 1)
            behind = lin[bv, bu] / np.maximum(shade[bv, bu], 1e-3)[:, None]
            alpha = obj.opacity + (1 - obj.opacity) * (1 - nv) ** 2
            colour = behind * (1 - alpha)[:, None] * (0.7 + 0.3 * alb) + alpha[:, None] * colour
        colour = colour + spec[:, None]
        lin[gv, gu] = colour * shade[gv, gu][:, None]
        clean[gv, gu] = hits.depth[vi, ui]
        height[gv, gu] = hits.z[vi, ui]
        mask[gv, gu] = True
        ndotv[gv, gu] = nv
        spec_map[gv, gu] = spec
    rgb = _rgb_sensor(lin, backdrop.white_balance, rng, noise)
    depth = _depth_sensor(backdrop, obj, clean, mask, ndotv, spec_map, hits, rng, noise)
    rf = backdrop.range_factor
    return Scene(rgb=rgb, depth=depth * rf, clean_depth=clean * rf, height=height, mask=mask,
                 bbox=None if hits is None else hits.bbox)


def _depth_sensor(backdrop: Backdrop, obj: ObjectModel, clean: np.ndarray, mask: np.ndarray,
                  ndotv: np.ndarray, spec: np.ndarray, hits: Hits | None, rng,
                  noise: SensorNoise) -> np.ndarray:
    shape = clean.shape
    z = clean.astype(np.float32).copy()
    mat = obj.material
    sev = noise.bad_depth_severity
    if mat == "transparent" and mask.any():
        see_through = mask & (rng.random(shape) < min(1.0, 0.8 * sev)) & (ndotv > 0.35)
        z[see_through] = backdrop.depth[see_through]
    # Kinect axial noise (Nguyen et al. 2012), part white, part spatially correlated
    sigma = (0.0012 + 0.0019 * (z - 0.4) ** 2) * noise.depth_scale
    graze = np.where(mask, 1.0 / np.sqrt(np.maximum(ndotv, 0.25)), 1.0)
    mult = {"dark": 5.0, "shiny": 3.0, "transparent": 4.0}.get(mat, 1.0)
    if mult != 1.0:
        graze = np.where(mask, graze * (1 + (mult - 1) * sev), graze)
    pert = 0.6 * rng.standard_normal(shape, dtype=np.float32) + 0.8 * smooth_noise(rng, shape, 3)
    z = z + (sigma * graze * pert).astype(np.float32)
    if mat == "shiny" and mask.any():  # multipath: some points pushed away
        far = mask & (rng.random(shape) < 0.06 * sev)
        z[far] += rng.uniform(0.01, 0.05, size=int(far.sum())).astype(np.float32)
    # disparity quantisation
    disp = DISPARITY_FB / np.maximum(z, 1e-3)
    z = (DISPARITY_FB / (np.rint(disp / DISPARITY_STEP) * DISPARITY_STEP)).astype(np.float32)

    holes = backdrop.static_holes & (rng.random(shape) < noise.edge_hole_probability)
    holes |= _blobs(rng, shape, noise.dropout_fraction, 5.0)
    if hits is not None:
        u0, u1, v0, v1 = hits.bbox
        a0, a1 = max(u0 - 40, 0), min(u1 + 4, shape[1])
        b0, b1 = max(v0 - 3, 0), min(v1 + 3, shape[0])
        region = clean[b0:b1, a0:a1]
        edge = depth_edge_holes(region)
        edge = cv2.dilate(edge.astype(np.uint8), np.ones((2, 2), np.uint8)).astype(bool)
        edge &= rng.random(edge.shape) < noise.edge_hole_probability
        holes[b0:b1, a0:a1] |= edge | projector_shadow(region)
        frac = {"dark": rng.uniform(0.4, 0.9), "shiny": rng.uniform(0.25, 0.6),
                "transparent": rng.uniform(0.2, 0.5)}.get(mat, 0.0) * sev
        if frac > 0:
            holes |= mask & _blobs(rng, shape, min(frac, 1.0), 4.0)
        if mat == "shiny":  # saturated where the surface mirrors the light
            holes |= mask & (spec > 0.4 * obj.specular) & (rng.random(shape) < 0.7)
        graze_holes = mask & (ndotv < 0.2) & (rng.random(shape) < 0.5)
        holes |= graze_holes
    holes |= clean < MIN_RANGE_M
    z[holes] = np.nan
    return z
