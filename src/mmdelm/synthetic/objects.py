"""Object catalogue of the synthetic Cornell stand-in: shapes as height maps, colours, textures.

Every object is a 2.5-D model on a local table-plane grid (``res`` metres per cell, columns
along the object's long axis ``u``, rows across it ``v``): ``height`` is the top surface above
the table (0 where there is no object; walls are vertical), ``albedo`` its colour (0..1 RGB)
and ``part`` a small integer label (body, cap/head, interior, handle) used for colouring.
A model is built once per object and reused for all its images (pose and light change).

Materials decide how the two sensors see an object:

- ``normal``: coloured, textured, clean depth;
- ``table``: nearly the colour of the table and untextured: its outline is visible mostly in
  depth (the paper's "rims of monochromatic objects");
- ``dark``, ``shiny``, ``transparent``: the depth sensor loses most of the object (holes, heavy
  noise, or the table seen through it); the outline is visible mostly in colour.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass, field

import cv2
import numpy as np

from mmdelm import exactmath as em

RES_M = 0.001  # local grid resolution (about 0.8 px at 0.65 m)
PAD_M = 0.004  # empty border around every model

FAMILIES = (
    "box",
    "cylinder_standing",
    "cylinder_lying",
    "sphere",
    "bowl",
    "cup",
    "tool",
    "flat",
)
MATERIALS = ("normal", "table", "dark", "shiny", "transparent")
BAD_DEPTH_MATERIALS = ("dark", "shiny", "transparent")

# Part labels of the height map.
BODY, SECONDARY, INTERIOR, HANDLE, RIM = 0, 1, 2, 3, 4

# Which bad-depth materials suit a family (fruit is never transparent, ...).
_BAD_DEPTH_CHOICES = {
    "box": ("dark", "shiny", "transparent"),
    "cylinder_standing": ("dark", "shiny", "transparent"),
    "cylinder_lying": ("dark", "shiny", "transparent"),
    "sphere": ("dark", "shiny"),
    "bowl": ("dark", "shiny", "transparent"),
    "cup": ("dark", "shiny", "transparent"),
    "tool": ("dark", "shiny"),
    "flat": ("dark", "shiny"),
}


@dataclass(frozen=True)
class Variant:
    """One kind of object: a Cornell-like description and the ranges of its dimensions (m)."""

    family: str
    name: str
    dims: dict[str, tuple[float, float]]
    patterns: tuple[str, ...] = ("plain",)
    hue: tuple[float, float] | None = None  # None: any colour
    sat: tuple[float, float] = (0.45, 0.95)
    val: tuple[float, float] = (0.35, 0.95)


def _v(family, name, patterns=("plain",), hue=None, sat=(0.45, 0.95), val=(0.35, 0.95), **dims):
    return Variant(family, name, dims, tuple(patterns), hue, sat, val)


# Dimensions: L length (u), W width (v), H height, r radius, t wall thickness, b inner bottom.
CATALOGUE: tuple[Variant, ...] = (
    # boxes
    _v("box", "Remote_Controller", ("buttons",), sat=(0.0, 0.3), val=(0.08, 0.35),
       L=(0.15, 0.20), W=(0.040, 0.055), H=(0.015, 0.025)),
    _v("box", "Calculator", ("buttons",), L=(0.11, 0.15), W=(0.065, 0.080), H=(0.010, 0.020)),
    _v("box", "Deck_of_Cards", ("label", "stripes_u", "plain"), L=(0.085, 0.095), W=(0.058, 0.066),
       H=(0.017, 0.022)),
    _v("box", "Eraser", ("plain", "label"), L=(0.045, 0.065), W=(0.020, 0.030), H=(0.010, 0.016)),
    _v("box", "Candy_Bar", ("label", "stripes_v"), L=(0.11, 0.15), W=(0.025, 0.035), H=(0.008, 0.014)),
    _v("box", "Phone", ("plain", "buttons"), sat=(0.0, 0.5), L=(0.10, 0.14), W=(0.050, 0.070),
       H=(0.009, 0.015)),
    _v("box", "Glasses_Case", ("plain", "speckle"), L=(0.14, 0.17), W=(0.045, 0.060), H=(0.030, 0.040)),
    _v("box", "Toothpaste", ("label", "stripes_u"), L=(0.16, 0.20), W=(0.035, 0.045), H=(0.030, 0.040)),
    _v("box", "Box", ("label", "plain", "stripes_u", "speckle"), L=(0.08, 0.18), W=(0.035, 0.075),
       H=(0.025, 0.070)),
    _v("box", "Stapler", ("plain",), L=(0.13, 0.17), W=(0.035, 0.045), H=(0.045, 0.060)),
    # standing cylinders (optionally with a cap / neck)
    _v("cylinder_standing", "Aluminum_Can", ("label", "stripes_v"), r=(0.032, 0.034), H=(0.115, 0.125)),
    _v("cylinder_standing", "Spices_Bottle", ("label",), r=(0.020, 0.026), H=(0.08, 0.11),
       cap_r=(0.6, 0.9), cap_h=(0.010, 0.018)),
    _v("cylinder_standing", "Deodorant", ("plain", "label"), r=(0.022, 0.028), H=(0.10, 0.14),
       aspect=(1.3, 1.7), cap_r=(0.85, 0.95), cap_h=(0.004, 0.010)),
    _v("cylinder_standing", "Candle", ("plain", "speckle"), r=(0.028, 0.040), H=(0.05, 0.10)),
    _v("cylinder_standing", "Nail_Polish", ("plain",), r=(0.012, 0.017), H=(0.04, 0.055),
       cap_r=(0.55, 0.75), cap_h=(0.015, 0.025)),
    _v("cylinder_standing", "Bug_Spray", ("label", "stripes_v"), r=(0.026, 0.032), H=(0.12, 0.16),
       cap_r=(0.8, 0.95), cap_h=(0.010, 0.020)),
    _v("cylinder_standing", "Shampoo", ("label", "plain"), r=(0.022, 0.030), H=(0.12, 0.17),
       aspect=(1.4, 2.0), cap_r=(0.45, 0.6), cap_h=(0.012, 0.022)),
    _v("cylinder_standing", "Lotion", ("label", "plain"), r=(0.020, 0.028), H=(0.10, 0.15),
       cap_r=(0.5, 0.7), cap_h=(0.015, 0.025)),
    # lying cylinders
    _v("cylinder_lying", "Marker", ("stripes_u", "plain"), r=(0.007, 0.010), L=(0.12, 0.14),
       cap=(0.03, 0.045)),
    _v("cylinder_lying", "Flashlight", ("plain", "stripes_u"), sat=(0.0, 0.6), r=(0.013, 0.022),
       L=(0.14, 0.22), cap=(0.03, 0.05)),
    _v("cylinder_lying", "Rolling_Pin", ("plain", "speckle"), hue=(0.06, 0.11), sat=(0.3, 0.55),
       val=(0.6, 0.85), r=(0.022, 0.030), L=(0.25, 0.32), cap=(0.05, 0.07)),
    _v("cylinder_lying", "Battery", ("stripes_u", "label"), r=(0.007, 0.017), L=(0.045, 0.062),
       cap=(0.004, 0.008)),
    _v("cylinder_lying", "Chalk", ("plain",), sat=(0.0, 0.35), val=(0.75, 0.95), r=(0.005, 0.007),
       L=(0.07, 0.09)),
    _v("cylinder_lying", "Tennis_Can", ("label",), r=(0.036, 0.039), L=(0.20, 0.24), cap=(0.008, 0.015)),
    _v("cylinder_lying", "Glue_Stick", ("label", "plain"), r=(0.010, 0.014), L=(0.08, 0.11),
       cap=(0.02, 0.03)),
    # spheres and fruit (ellipsoids resting on the table)
    _v("sphere", "Apple", ("speckle",), hue=(0.98, 1.04), sat=(0.6, 0.9), val=(0.45, 0.8),
       r=(0.035, 0.042), aspect=(1.0, 1.1), squash=(0.85, 0.95)),
    _v("sphere", "Orange", ("speckle",), hue=(0.06, 0.09), sat=(0.8, 0.95), val=(0.75, 0.95),
       r=(0.034, 0.040), aspect=(1.0, 1.05), squash=(0.92, 1.0)),
    _v("sphere", "Lemon", ("speckle",), hue=(0.13, 0.16), sat=(0.7, 0.9), val=(0.8, 0.95),
       r=(0.026, 0.030), aspect=(1.25, 1.4), squash=(0.9, 1.0)),
    _v("sphere", "Lime", ("speckle",), hue=(0.22, 0.30), sat=(0.6, 0.85), val=(0.45, 0.7),
       r=(0.023, 0.027), aspect=(1.05, 1.15), squash=(0.92, 1.0)),
    _v("sphere", "Plum", ("speckle",), hue=(0.82, 0.92), sat=(0.5, 0.8), val=(0.2, 0.4),
       r=(0.022, 0.028), aspect=(1.0, 1.1), squash=(0.9, 1.0)),
    _v("sphere", "Kiwi", ("speckle",), hue=(0.07, 0.10), sat=(0.45, 0.6), val=(0.3, 0.45),
       r=(0.024, 0.028), aspect=(1.25, 1.4), squash=(0.9, 1.0)),
    _v("sphere", "Tomato", ("speckle",), hue=(0.99, 1.02), sat=(0.75, 0.95), val=(0.6, 0.85),
       r=(0.030, 0.038), aspect=(1.0, 1.05), squash=(0.75, 0.85)),
    _v("sphere", "Potato", ("speckle",), hue=(0.08, 0.11), sat=(0.35, 0.55), val=(0.45, 0.65),
       r=(0.030, 0.036), aspect=(1.35, 1.6), squash=(0.75, 0.9)),
    _v("sphere", "Baseball", ("seams",), sat=(0.0, 0.08), val=(0.85, 0.95), r=(0.036, 0.038),
       aspect=(1.0, 1.0), squash=(1.0, 1.0)),
    _v("sphere", "Onion", ("speckle", "stripes_u"), hue=(0.07, 0.12), sat=(0.3, 0.6),
       val=(0.55, 0.8), r=(0.032, 0.040), aspect=(1.0, 1.1), squash=(0.85, 0.95)),
    # bowls: shallow, curved inside, rim of thickness t
    _v("bowl", "Bowl", ("plain", "stripes_v"), R=(0.055, 0.085), H=(0.040, 0.070), t=(0.003, 0.007),
       b=(0.004, 0.008), p=(1.8, 3.0)),
    _v("bowl", "Flower_Pot", ("plain", "speckle"), hue=(0.03, 0.07), sat=(0.5, 0.75),
       val=(0.45, 0.7), R=(0.045, 0.060), H=(0.070, 0.095), t=(0.005, 0.008), b=(0.010, 0.020),
       p=(6.0, 10.0)),
    _v("bowl", "Frisbee", ("plain",), R=(0.090, 0.100), H=(0.025, 0.032), t=(0.004, 0.008),
       b=(0.002, 0.003), p=(6.0, 12.0), inverted=(1.0, 1.0)),
    # cups: deep, nearly vertical inside walls, flat bottom; mugs have a handle
    _v("cup", "Mug", ("plain", "label"), R=(0.038, 0.045), H=(0.085, 0.105), t=(0.004, 0.007),
       b=(0.006, 0.012), p=(10.0, 16.0), handle=(1.0, 1.0)),
    _v("cup", "Plastic_Cup", ("plain",), R=(0.035, 0.045), H=(0.090, 0.130), t=(0.002, 0.003),
       b=(0.004, 0.008), p=(8.0, 12.0)),
    _v("cup", "Paper_Cup", ("plain", "stripes_v"), R=(0.033, 0.040), H=(0.080, 0.100),
       t=(0.002, 0.003), b=(0.004, 0.008), p=(8.0, 12.0)),
    # tools: a handle along -u and a head at +u
    _v("tool", "Screwdriver", ("two_tone",), L=(0.16, 0.22), Lh=(0.09, 0.11), Wh=(0.022, 0.032),
       Hh=(0.022, 0.032), head=(0.0, 0.0), Wb=(0.005, 0.008), Hb=(0.0, 0.0)),
    _v("tool", "Peeler", ("two_tone",), L=(0.15, 0.19), Lh=(0.09, 0.11), Wh=(0.020, 0.026),
       Hh=(0.015, 0.020), head=(0.0, 0.0), Wb=(0.010, 0.014), Hb=(0.0, 0.0)),
    _v("tool", "Spatula", ("two_tone",), L=(0.25, 0.31), Lh=(0.12, 0.15), Wh=(0.020, 0.028),
       Hh=(0.015, 0.022), head=(1.0, 1.0), Wb=(0.055, 0.075), Hb=(0.003, 0.005)),
    _v("tool", "Squeegee", ("two_tone",), L=(0.18, 0.24), Lh=(0.12, 0.16), Wh=(0.020, 0.026),
       Hh=(0.018, 0.024), head=(1.0, 1.0), Wb=(0.10, 0.14), Hb=(0.020, 0.030), Lb=(0.015, 0.025)),
    _v("tool", "Large_Spoon", ("two_tone", "plain"), L=(0.22, 0.30), Lh=(0.13, 0.18),
       Wh=(0.018, 0.025), Hh=(0.010, 0.016), head=(2.0, 2.0), Wb=(0.040, 0.055), Hb=(0.014, 0.020)),
    _v("tool", "Toothbrush", ("two_tone",), L=(0.17, 0.19), Lh=(0.13, 0.15), Wh=(0.011, 0.015),
       Hh=(0.010, 0.014), head=(3.0, 3.0), Wb=(0.011, 0.014), Hb=(0.018, 0.024)),
    _v("tool", "Hair_Brush", ("two_tone",), L=(0.20, 0.25), Lh=(0.10, 0.12), Wh=(0.022, 0.030),
       Hh=(0.018, 0.025), head=(3.0, 3.0), Wb=(0.050, 0.070), Hb=(0.030, 0.040)),
    _v("tool", "Potato_Masher", ("two_tone",), L=(0.22, 0.27), Lh=(0.12, 0.15), Wh=(0.024, 0.030),
       Hh=(0.022, 0.028), head=(4.0, 4.0), Wb=(0.060, 0.080), Hb=(0.006, 0.010)),
    # flat objects, a few mm tall
    _v("flat", "Mirror", ("plain",), sat=(0.0, 0.5), shape=(0.0, 0.0), L=(0.06, 0.10),
       W=(0.06, 0.10), H=(0.004, 0.008)),
    _v("flat", "Bottle_Opener", ("plain", "two_tone"), shape=(1.0, 1.0), L=(0.09, 0.13),
       W=(0.025, 0.035), H=(0.002, 0.004)),
    _v("flat", "Bag_Clip", ("plain",), shape=(2.0, 2.0), L=(0.07, 0.10), W=(0.012, 0.018),
       H=(0.006, 0.010)),
    _v("flat", "Coaster", ("plain", "speckle", "stripes_u"), shape=(0.0, 0.0), L=(0.085, 0.100),
       W=(0.085, 0.100), H=(0.003, 0.006)),
    _v("flat", "Guitar_Capo", ("plain",), shape=(2.0, 2.0), L=(0.07, 0.09), W=(0.018, 0.025),
       H=(0.008, 0.012)),
    _v("flat", "Photo_Frame", ("label", "speckle"), shape=(2.0, 2.0), L=(0.12, 0.15), W=(0.085, 0.100),
       H=(0.003, 0.006)),
)

VARIANTS_BY_FAMILY: dict[str, tuple[Variant, ...]] = {
    fam: tuple(v for v in CATALOGUE if v.family == fam) for fam in FAMILIES
}


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """A synthetic object: local height map (m), albedo (0..1 RGB), part labels, material."""

    object_id: int
    family: str
    description: str
    material: str
    height: np.ndarray  # (rows v, cols u) float32
    albedo: np.ndarray  # (rows, cols, 3) float32
    part: np.ndarray  # (rows, cols) uint8
    specular: float  # strength of the highlight
    shininess: float  # exponent of the highlight
    opacity: float  # transparent material: base opacity; 1 otherwise
    dims: dict[str, float] = field(default_factory=dict)
    res: float = RES_M

    @property
    def max_height(self) -> float:
        return float(self.height.max())


# --------------------------------------------------------------------------------------------
# shapes: each returns (height, part) on the local grid U, V (metres, float32)
# --------------------------------------------------------------------------------------------


def _grid(half_u: float, half_v: float, res: float = RES_M) -> tuple[np.ndarray, np.ndarray]:
    nu = int(np.ceil((half_u + PAD_M) / res))
    nv = int(np.ceil((half_v + PAD_M) / res))
    u = (np.arange(-nu, nu + 1, dtype=np.float32)) * res
    v = (np.arange(-nv, nv + 1, dtype=np.float32)) * res
    return np.meshgrid(u, v)


def rounded_rect_sdf(U, V, half_u, half_v, radius):
    """Signed distance (m) to a rounded rectangle centred at the origin (negative inside)."""
    radius = min(radius, half_u, half_v)
    qx = np.abs(U) - (half_u - radius)
    qy = np.abs(V) - (half_v - radius)
    outside = em.hypot(np.maximum(qx, 0), np.maximum(qy, 0))
    inside = np.minimum(np.maximum(qx, qy), 0)
    return outside + inside - radius


def _bevelled(sdf, height, bevel):
    """Height of a flat top of ``height`` with edges rounded over ``bevel`` metres."""
    t = np.clip(-sdf / max(bevel, 1e-4), 0.0, 1.0)
    return (height * np.sqrt(t)).astype(np.float32)


def shape_box(U, V, L, W, H, corner=0.004, bevel=0.002):
    h = _bevelled(rounded_rect_sdf(U, V, L / 2, W / 2, corner), H, bevel)
    return h, np.zeros(h.shape, np.uint8)


def shape_cylinder_standing(U, V, r, H, aspect=1.0, cap_r=0.0, cap_h=0.0, bevel=0.002):
    ru, rv = r * aspect, r
    rho = np.sqrt((U / ru) ** 2 + (V / rv) ** 2)
    sdf = (rho - 1.0) * rv
    h = _bevelled(sdf, H, bevel)
    part = np.zeros(h.shape, np.uint8)
    if cap_h > 0:
        rc = em.hypot(U, V) / (rv * cap_r)  # a round cap / neck on top
        cap = _bevelled((rc - 1.0) * rv * cap_r, H + cap_h, 0.002)
        part[cap > H] = SECONDARY
        h = np.maximum(h, cap)
    return h, part


def shape_cylinder_lying(U, V, r, L, cap=0.0):
    """Cylinder of radius r and length L along u, ends rounded by a few mm; a cap at +u."""
    end = min(0.004, r)
    du = np.maximum(np.abs(U) - (L / 2 - end), 0.0)
    # cross-section radius shrinks over the last `end` metres (rounded ends)
    rr = np.sqrt(np.maximum(r * r - np.maximum(du, 0) ** 2 * ((r / end) * (r / end)), 0.0))
    inside = (np.abs(U) <= L / 2) & (np.abs(V) < rr)
    h = np.where(inside, r + np.sqrt(np.maximum(rr**2 - V**2, 0.0)), 0.0).astype(np.float32)
    part = np.zeros(h.shape, np.uint8)
    if cap > 0:
        part[inside & (U > L / 2 - cap)] = SECONDARY
    return h, part


def shape_sphere(U, V, r, aspect=1.0, squash=1.0):
    a, b, c = r * aspect, r, r * squash
    e = (U / a) ** 2 + (V / b) ** 2
    h = np.where(e < 1.0, c * (1.0 + np.sqrt(np.maximum(1.0 - e, 0.0))), 0.0).astype(np.float32)
    part = np.zeros(h.shape, np.uint8)
    part[(e < 0.004) & (h > 0)] = SECONDARY  # stem / navel spot
    return h, part


def shape_bowl(U, V, R, H, t, b, p, handle=0.0, inverted=0.0):
    """Hollow vessel: rim of thickness t at height H, inside rising from b (centre) as r^p."""
    r = em.hypot(U, V)
    r_in = R - t
    inner = b + (H - b) * em.power(np.clip(r / r_in, 0, 1), p)
    rim = _bevelled(r - R, H, 0.0015)
    h = np.where(r <= r_in, np.minimum(inner, H), rim).astype(np.float32)
    part = np.where(r <= r_in, INTERIOR, RIM).astype(np.uint8)
    if inverted:  # a frisbee: a domed top with a lip; grasp at the rim
        dome = H - (H - b * 8) * em.power(np.clip(r / R, 0, 1), p)
        h = np.where(r <= R, np.maximum(dome, rim * 0.9), 0).astype(np.float32)
        part[:] = BODY
    if handle:
        hl, hw = 0.028, 0.011
        sdf = rounded_rect_sdf(U - (R + hl / 2 - 0.004), V, hl / 2, hw / 2, 0.004)
        hh = _bevelled(sdf, 0.85 * H, 0.003)
        part[(hh > h)] = HANDLE
        h = np.maximum(h, hh)
    return h, part


def shape_tool(U, V, L, Lh, Wh, Hh, head, Wb, Hb, Lb=0.0):
    """Handle (rounded bar, u in [-L/2, -L/2+Lh]) and a head towards +u of one of 5 kinds."""
    u0 = -L / 2
    uc = u0 + Lh / 2
    sdf = rounded_rect_sdf(U - uc, V, Lh / 2, Wh / 2, Wh / 2.2)
    # elliptic cross-section: high along the middle, falling to Hh/2 at the sides
    across = np.sqrt(np.clip(1 - (V / (Wh / 2)) ** 2, 0, 1))
    handle = np.where(sdf < 0, Hh * (0.5 + 0.5 * across), 0.0)
    handle = handle * np.sqrt(np.clip(-sdf / 0.002, 0, 1))
    part = np.zeros(U.shape, np.uint8)
    u1 = u0 + Lh
    head = int(round(head))
    if head == 0:  # shaft (screwdriver, peeler): thin cylinder at the handle's axis height
        rs = Wb / 2
        inside = (U > u1 - 0.002) & (U < L / 2) & (np.abs(V) < rs)
        axis = Hh / 2
        hd = np.where(inside, axis + np.sqrt(np.maximum(rs * rs - V**2, 0)), 0.0)
    elif head == 1:  # flat blade (spatula) or a bar across (squeegee)
        Lb = Lb if Lb > 0 else L - Lh - 0.02
        neck = np.where((U > u1 - 0.003) & (U < L / 2 - Lb + 0.003) & (np.abs(V) < 0.006), 0.006, 0.0)
        blade_sdf = rounded_rect_sdf(U - (L / 2 - Lb / 2), V, Lb / 2, Wb / 2, 0.008)
        hd = np.maximum(neck, np.where(blade_sdf < 0, max(Hb, 0.003), 0.0))
    elif head == 2:  # spoon: an elliptic concave bowl
        Lb = L - Lh - 0.03
        neck = np.where((U > u1 - 0.003) & (U < L / 2 - Lb + 0.004) & (np.abs(V) < 0.005), 0.007, 0.0)
        e = ((U - (L / 2 - Lb / 2)) / (Lb / 2)) ** 2 + (V / (Wb / 2)) ** 2
        bowl = np.where(e < 1, Hb - 0.6 * Hb * em.power(np.clip(1 - e, 0, 1), 0.7), 0.0)
        hd = np.maximum(neck, bowl)
    elif head == 3:  # brush head: a block with bristles
        Lb = L - Lh
        sdf_b = rounded_rect_sdf(U - (L / 2 - Lb / 2), V, Lb / 2, Wb / 2, min(0.01, Wb / 3))
        hd = _bevelled(sdf_b, Hb, 0.003)
    else:  # masher: a flat grid of holes
        Lb = L - Lh - 0.04
        neck = np.where((U > u1 - 0.003) & (U < L / 2 - Lb + 0.003) & (np.abs(V) < 0.005), Hh * 0.7, 0.0)
        du, dv = U - (L / 2 - Lb / 2), V
        sdf_b = rounded_rect_sdf(du, dv, Lb / 2, Wb / 2, Wb / 4)
        holes = (em.cos(du * 2 * np.pi / 0.012) * em.cos(dv * 2 * np.pi / 0.012)) > 0.4
        hd = np.maximum(neck, np.where((sdf_b < 0) & ~holes, Hb, 0.0))
    part[(hd > handle)] = SECONDARY
    return np.maximum(handle, hd).astype(np.float32), part


def shape_flat(U, V, L, W, H, shape):
    shape = int(round(shape))
    if shape == 0:  # disc / oval
        rho = np.sqrt((U / (L / 2)) ** 2 + (V / (W / 2)) ** 2)
        sdf = (rho - 1) * (W / 2)
    else:
        sdf = rounded_rect_sdf(U, V, L / 2, W / 2, W / 2.5 if shape == 1 else 0.003)
    h = _bevelled(sdf, H, 0.0015)
    part = np.zeros(h.shape, np.uint8)
    if shape == 1:  # bottle opener: a hole near one end, darker tip
        hole = em.hypot(U - (L / 2 - W / 2), V) < W * 0.28
        h[hole] = 0
        part[U > L / 4] = SECONDARY
    return h, part


_SHAPES = {
    "box": shape_box,
    "cylinder_standing": shape_cylinder_standing,
    "cylinder_lying": shape_cylinder_lying,
    "sphere": shape_sphere,
    "bowl": shape_bowl,
    "cup": shape_bowl,
    "tool": shape_tool,
    "flat": shape_flat,
}


def half_extent(family: str, d: dict[str, float]) -> tuple[float, float]:
    """Half extents (u, v) in metres of a family's footprint."""
    if family in ("box", "flat"):
        return d["L"] / 2, d["W"] / 2
    if family == "cylinder_standing":
        return d["r"] * d.get("aspect", 1.0), d["r"]
    if family == "cylinder_lying":
        return d["L"] / 2, d["r"]
    if family == "sphere":
        return d["r"] * d.get("aspect", 1.0), d["r"]
    if family in ("bowl", "cup"):
        return d["R"] + (0.03 if d.get("handle") else 0.0), d["R"]
    if family == "tool":
        return d["L"] / 2, max(d["Wh"], d["Wb"]) / 2
    raise ValueError(f"unknown family {family!r}")


def build_shape(family: str, dims: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """Height map (m, float32) and part labels of a family with the given dimensions."""
    hu, hv = half_extent(family, dims)
    U, V = _grid(hu, hv)
    h, part = _SHAPES[family](U, V, **dims)
    h = np.where(h > 0, h, 0).astype(np.float32)
    return h, part


# --------------------------------------------------------------------------------------------
# colour and texture
# --------------------------------------------------------------------------------------------


def hsv(h: float, s: float, v: float) -> np.ndarray:
    return np.array(colorsys.hsv_to_rgb(h % 1.0, s, v), dtype=np.float32)


def smooth_noise(rng: np.random.Generator, shape: tuple[int, int], scale: float) -> np.ndarray:
    """Zero-mean, unit-std random field with features about ``scale`` cells wide (float32)."""
    h, w = shape
    sh, sw = max(2, int(np.ceil(h / max(scale, 1.0))) + 2), max(2, int(np.ceil(w / max(scale, 1.0))) + 2)
    small = rng.standard_normal((sh, sw), dtype=np.float32)
    big = em.resize(small, (h, w)).astype(np.float32)
    std = float(big.std())
    return (big - big.mean()) / (std if std > 0 else 1.0)


def _random_colour(rng, variant: Variant) -> np.ndarray:
    hue = rng.uniform(*variant.hue) if variant.hue else rng.random()
    return hsv(hue, rng.uniform(*variant.sat), rng.uniform(*variant.val))


def paint(rng, U, V, part, height, pattern: str, colours: list[np.ndarray], amount: float = 1.0,
          sides_only: bool = False):
    """Albedo (rows, cols, 3) of a model: body pattern, secondary/handle/interior colours.

    ``sides_only``: the pattern is a wrap-around label on the walls of an upright object; seen
    from above it shows only in the outermost ~2.5 mm of the footprint (where the ray cast
    meets the walls), the top stays plain."""
    c0, c1, c2 = colours
    shape = U.shape
    plain = np.broadcast_to(c0, shape + (3,)).astype(np.float32)
    body = plain.copy()
    if pattern == "speckle":
        n = smooth_noise(rng, shape, rng.uniform(2, 6)) * 0.08 + smooth_noise(rng, shape, 1.5) * 0.05
        body *= (1 + amount * n)[..., None]
    elif pattern in ("stripes_u", "stripes_v"):
        coord = U if pattern == "stripes_u" else V
        period = rng.uniform(0.006, 0.03)
        duty = rng.uniform(0.2, 0.6)
        stripe = ((coord / period + rng.random()) % 1.0) < duty
        body[stripe] = c0 + amount * (c1 - c0)
    elif pattern == "label":
        span = float(U.max() - U.min())
        uc = rng.uniform(-0.15, 0.15) * span
        bw = rng.uniform(0.3, 0.6) * span
        band = np.abs(U - uc) < bw / 2
        body[band] = c0 + amount * (c1 - c0)
        # rows of "text": small dark marks inside the band
        pitch = rng.uniform(0.004, 0.008)
        text = (em.sin(U * 2 * np.pi / 0.0035 + 1.7 * np.floor(V / pitch)) > 0.3) & (
            (V / pitch) % 1.0 < 0.45
        ) & band & (np.abs(V) < 0.4 * float(V.max()))
        text &= smooth_noise(rng, shape, 6) > -0.3
        body[text] = c0 + amount * (c2 - c0)
    elif pattern == "buttons":  # remote controls, calculators, phones: a keypad of dots
        pitch = rng.uniform(0.008, 0.012)
        hu, hv = float(U.max()) - PAD_M, float(V.max()) - PAD_M
        cu, cv = (U / pitch) % 1.0 - 0.5, (V / pitch) % 1.0 - 0.5
        dots = (cu**2 + cv**2 < 0.09) & (np.abs(U) < 0.75 * hu) & (np.abs(V) < 0.7 * hv)
        body[dots] = c0 + amount * (c1 - c0)
        if rng.random() < 0.6:  # a red power button at one end
            red = dots & (U > 0.75 * hu - pitch)
            body[red] = c0 + amount * (np.array([0.8, 0.15, 0.1], np.float32) - c0)
    elif pattern == "seams":  # baseball: two red curved seams
        r = float(U.max())
        seam = np.abs(V - 0.45 * r * em.sin(U / r * np.pi * 1.2)) < 0.0012
        seam |= np.abs(U - 0.45 * r * em.sin(V / r * np.pi * 1.2)) < 0.0012
        body[seam & (height > 0)] = c0 + amount * (np.array([0.75, 0.1, 0.1], np.float32) - c0)
    # "plain" and "two_tone": one colour for the body (the second comes from the part map)
    if sides_only:
        # within 2.5 mm of the outline: the background dilated by a disc (an integer max,
        # where cv2.distanceTransform sums floats)
        r = 0.0025 / RES_M
        off = np.arange(-int(r), int(r) + 1)
        disc = (off[:, None] ** 2 + off[None, :] ** 2 < r * r).astype(np.uint8)
        wall = cv2.dilate(np.pad((height <= 0).astype(np.uint8), 1, constant_values=1), disc)[1:-1, 1:-1]
        body = np.where(wall.astype(bool)[..., None], body, plain)
    albedo = body * (1 + 0.015 * rng.standard_normal(shape, dtype=np.float32))[..., None]
    secondary = part == SECONDARY
    albedo[secondary] = (c0 + amount * (c1 - c0)) * (
        1 + 0.01 * rng.standard_normal((int(secondary.sum()), 1), dtype=np.float32)
    )
    albedo[part == INTERIOR] *= 0.85  # insides of vessels darker, rims lighter: the rim reads
    albedo[part == RIM] *= 1.12
    return np.clip(albedo, 0.0, 1.0).astype(np.float32)


def sample_dims(rng: np.random.Generator, variant: Variant) -> dict[str, float]:
    return {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in variant.dims.items()}


def choose_material(
    rng: np.random.Generator, family: str, u: float, table_fraction: float, bad_depth_fraction: float
) -> str:
    """Material from a uniform number ``u`` in [0, 1): ``table`` below ``table_fraction``, a
    bad-depth material suiting the family in the next ``bad_depth_fraction``, else normal."""
    if u < table_fraction:
        return "table"
    if u < table_fraction + bad_depth_fraction:
        choices = _BAD_DEPTH_CHOICES[family]
        weights = np.array([{"dark": 0.4, "shiny": 0.35, "transparent": 0.25}[c] for c in choices])
        return str(choices[rng.choice(len(choices), p=weights / weights.sum())])
    return "normal"


def make_object(
    rng: np.random.Generator,
    object_id: int,
    variant: Variant,
    material: str,
    table_colour: np.ndarray,
) -> ObjectModel:
    """Build one object: dimensions, shape, colours and texture drawn from ``rng``."""
    dims = sample_dims(rng, variant)
    height, part = build_shape(variant.family, dims)
    U, V = _grid(*half_extent(variant.family, dims))
    pattern = str(variant.patterns[rng.integers(len(variant.patterns))])
    c0 = _random_colour(rng, variant)
    c1 = hsv(rng.random(), rng.uniform(0.3, 0.9), rng.uniform(0.2, 0.95))
    c2 = c0 * rng.uniform(0.1, 0.4)
    if variant.family == "tool" and rng.random() < 0.5:  # grey / metal heads are common
        c1 = np.full(3, rng.uniform(0.45, 0.8), np.float32)
    specular, shininess, opacity, amount = 0.05, 8.0, 1.0, 1.0
    if material == "table":
        # nearly the table's colour: a faint tint, faint texture
        c0 = np.clip(table_colour * rng.uniform(0.95, 1.03, size=3).astype(np.float32), 0, 1)
        c1 = np.clip(c0 * rng.uniform(0.9, 1.0), 0, 1)
        c2 = c1
        amount = rng.uniform(0.0, 0.25)
    elif material == "dark":
        v = rng.uniform(0.03, 0.12)
        c0 = hsv(rng.random(), rng.uniform(0.0, 0.5), v)
        c1 = hsv(rng.random(), rng.uniform(0.0, 0.6), rng.uniform(0.05, 0.3))
        c2 = c0 * 0.5
        specular, shininess = 0.08, 12.0
    elif material == "shiny":
        base = rng.uniform(0.45, 0.8)
        tint = hsv(rng.random(), rng.uniform(0.0, 0.35), 1.0)
        c0 = np.clip(base * tint, 0, 1).astype(np.float32)
        specular, shininess = rng.uniform(0.25, 0.6), rng.uniform(40, 120)
    elif material == "transparent":
        c0 = hsv(rng.random(), rng.uniform(0.1, 0.6), rng.uniform(0.6, 0.95))
        c1, c2 = c0, c0
        amount = 0.3
        specular, shininess = rng.uniform(0.15, 0.4), rng.uniform(60, 150)
        opacity = rng.uniform(0.12, 0.3)
    upright = variant.family in ("cylinder_standing", "cup", "bowl") and pattern in ("label", "stripes_v")
    albedo = paint(rng, U, V, part, height, pattern, [c0, c1, c2], amount, sides_only=upright)
    return ObjectModel(
        object_id=object_id,
        family=variant.family,
        description=variant.name,
        material=material,
        height=height,
        albedo=albedo,
        part=part,
        specular=float(specular),
        shininess=float(shininess),
        opacity=float(opacity),
        dims=dims,
    )
