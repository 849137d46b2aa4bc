"""What the synthetic generator makes: :class:`SyntheticConfig`, one field per knob.

``conf/data/synthetic*.yaml`` set these fields (``data.synthetic``); the dataclass defaults are
the small set of ``conf/data/synthetic_small.yaml``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from mmdelm.synthetic.grasps import GraspRules, RectangleSampling
from mmdelm.synthetic.objects import FAMILIES
from mmdelm.synthetic.scene import SensorNoise

DEPTH_FORMATS = ("tiff", "pcd", "both")

#: Relative frequency of the object families (Cornell has many boxes, bottles and tools).
DEFAULT_FAMILY_WEIGHTS: dict[str, float] = {
    "box": 1.5,
    "cylinder_standing": 1.2,
    "cylinder_lying": 1.0,
    "sphere": 1.0,
    "bowl": 0.6,
    "cup": 0.8,
    "tool": 1.2,
    "flat": 0.7,
}


@dataclass(frozen=True)
class SyntheticConfig:
    """What to generate; ValueError on an out-of-range field. The defaults are the small set."""

    n_objects: int = 60
    """Number of distinct objects (the real set: 282 objects, 1035 images)."""
    images_per_object: float = 4.0
    """Mean images per object; each object gets 2..6 (the real set: ~3.7)."""
    seed: int = 0
    """Seed of everything: the same seed writes byte-identical files."""
    depth_format: str = "tiff"
    """``tiff`` (Kaggle ``pcdXXXXd.tiff``, metres), ``pcd`` (original ``pcdXXXX.txt``, mm) or ``both``."""
    rectangles_per_image: float = 8.0
    """Mean labelled rectangles per image (each image gets 4..12 for the default)."""
    positive_fraction: float = 0.64
    """Expected fraction of positive rectangles (before label noise)."""
    label_noise: float = 0.03
    """Fraction of rectangle labels flipped after the geometric labelling."""
    table_coloured_fraction: float = 0.2
    """Objects nearly the colour of the table, untextured: their shape is mostly in depth."""
    bad_depth_fraction: float = 0.2
    """Dark, shiny or transparent objects: depth mostly missing or very noisy over them."""
    objects_per_background: int = 25
    """Objects recorded per session; a session has one background id, camera pose and table."""
    camera_height_min_m: float = 0.62
    """Lowest camera height above the table (m)."""
    camera_height_max_m: float = 0.76
    """Highest camera height above the table (m)."""
    camera_tilt_max_deg: float = 14.0
    """Largest forward tilt of the camera from straight down (degrees)."""
    foam_table_fraction: float = 0.65
    """Sessions on a white foam board (as in most Cornell images); the rest: cloth or wood."""
    rgb_noise: float = 2.0
    """Standard deviation of the RGB sensor noise (grey levels)."""
    depth_noise: float = 1.0
    """Multiplier of the Kinect depth-noise model (about 1.4 mm at 0.7 m)."""
    dropout_fraction: float = 0.002
    """Fraction of the frame lost to random blob-shaped depth holes."""
    edge_hole_probability: float = 0.7
    """Chance that a pixel at a depth discontinuity (or in the projector's shadow) is missing."""
    bad_depth_severity: float = 1.0
    """Scales how much depth dark / shiny / transparent objects lose (0: none)."""
    family_weights: Mapping[str, float] | None = None
    """Relative frequency of each family; ``None``: :data:`DEFAULT_FAMILY_WEIGHTS`."""
    grasp_margin_px: float = 3.0
    """Clearance a positive grasp needs between the object and each plate (px)."""
    grasp_depth_m: float = 0.015
    """A plate zone this far below the section's top counts as reachable (m)."""
    opening_min_px: float = 20.0
    """Smallest rectangle opening |p0p1| (px); real ones are typically 30-80."""
    opening_max_px: float = 110.0
    """Largest rectangle opening (px)."""
    plate_length_min_px: float = 12.0
    """Shortest plate edge |p1p2| (px); real ones are ~15-30."""
    plate_length_max_px: float = 32.0
    """Longest plate edge (px)."""
    tries_per_rectangle: int = 40
    """Candidate budget per wanted rectangle before an image settles for fewer."""
    inpaint_tiff: bool = False
    """Write the TIFFs already inpainted (no NaN), as the Kaggle files are; False keeps the
    sensor's holes as NaN (point clouds never have points there either way)."""

    def __post_init__(self) -> None:
        if self.depth_format not in DEPTH_FORMATS:
            raise ValueError(f"depth_format must be one of {DEPTH_FORMATS}, got {self.depth_format!r}")
        if self.n_objects < 1:
            raise ValueError("n_objects must be >= 1")
        if not 1.0 <= self.images_per_object <= 6.0:
            raise ValueError("images_per_object must be in [1, 6]")
        if self.rectangles_per_image < 1:
            raise ValueError("rectangles_per_image must be >= 1")
        for name in ("positive_fraction", "label_noise", "table_coloured_fraction",
                     "bad_depth_fraction", "foam_table_fraction", "dropout_fraction",
                     "edge_hole_probability"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1]")
        if self.table_coloured_fraction + self.bad_depth_fraction > 1.0:
            raise ValueError("table_coloured_fraction + bad_depth_fraction must be <= 1")
        if self.objects_per_background < 1:
            raise ValueError("objects_per_background must be >= 1")
        if not 0 < self.camera_height_min_m <= self.camera_height_max_m:
            raise ValueError("need 0 < camera_height_min_m <= camera_height_max_m")
        if not 0 < self.opening_min_px <= self.opening_max_px:
            raise ValueError("need 0 < opening_min_px <= opening_max_px")
        if not 0 < self.plate_length_min_px <= self.plate_length_max_px:
            raise ValueError("need 0 < plate_length_min_px <= plate_length_max_px")
        weights = self.weights()
        unknown = set(weights) - set(FAMILIES)
        if unknown:
            raise ValueError(f"unknown families {sorted(unknown)}; known: {FAMILIES}")
        if sum(weights.values()) <= 0 or any(w < 0 for w in weights.values()):
            raise ValueError("family_weights must be >= 0 and not all 0")

    def weights(self) -> dict[str, float]:
        """Family -> relative frequency, every family of :data:`FAMILIES` present (0 if unlisted)."""
        w = dict(DEFAULT_FAMILY_WEIGHTS if self.family_weights is None else self.family_weights)
        return {f: float(w.get(f, 0.0)) for f in FAMILIES} | {k: float(v) for k, v in w.items()}

    @property
    def rules(self) -> GraspRules:
        """The labelling rule's thresholds."""
        return GraspRules(margin_px=self.grasp_margin_px, grasp_depth_m=self.grasp_depth_m)

    @property
    def sampling(self) -> RectangleSampling:
        """Ranges and try budget of the candidate rectangles."""
        return RectangleSampling(
            opening_px=(self.opening_min_px, self.opening_max_px),
            plate_length_px=(self.plate_length_min_px, self.plate_length_max_px),
            tries_per_rectangle=self.tries_per_rectangle,
        )

    @property
    def sensor_noise(self) -> SensorNoise:
        """The RGB and depth sensor models' parameters."""
        return SensorNoise(
            rgb_sigma=self.rgb_noise,
            depth_scale=self.depth_noise,
            dropout_fraction=self.dropout_fraction,
            edge_hole_probability=self.edge_hole_probability,
            bad_depth_severity=self.bad_depth_severity,
        )
