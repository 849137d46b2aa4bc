"""Synthetic stand-in for the Cornell Grasping Dataset, written in the exact Cornell file format.

Until the real data is brought in, this is what the pipeline trains on, so it imitates the real
set where it matters for grasp recognition from 24x24 gripper-aligned RGB-D patches:

- scenes like Cornell's: one object near the middle of a white foam board (sometimes cloth or
  wood), a board behind the table and carpet beyond it, seen by a Kinect-like camera
  (640 x 480, f = 525 px) 0.6-0.8 m above the table, looking down with a slight tilt;
- 8 object families (boxes, standing and lying cylinders, fruit-like ellipsoids, bowls and cups
  with rims, tools with handles, flat objects), several images per object (new pose, position,
  light), Cornell-like descriptions, one object id per physical object in ``z.txt``;
- Lambertian shading from the height-map normals, soft cast shadows, sensor noise in both
  modalities, depth holes at edges / in the projector's shadow / at random;
- both modalities matter: some objects are nearly the colour of the table (visible mostly in
  depth), some are dark, shiny or transparent (depth lost or very noisy over them);
- labels from geometry (:mod:`mmdelm.data.synthetic_grasps`), with some label noise.

Modules: ``synthetic_objects`` (shapes, colours, textures), ``synthetic_scene`` (camera,
backdrop, ray casting, shading, sensors), ``synthetic_grasps`` (rectangles and labels).

Randomness: every object, background and image draws from its own generator
``default_rng(SeedSequence(seed, spawn_key=(kind, index...)))``, so the files are a pure function
of the config (same seed: byte-identical files) and image ``j`` of object ``k`` does not depend
on the images before it.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mmdelm.data.cornell import (
    fill_missing_depth,
    image_folder,
    stem,
    write_background_mapping,
    write_depth_tiff,
    write_point_cloud,
    write_rectangles,
    write_rgb,
    write_z_txt,
)
from mmdelm.data.synthetic_grasps import (
    GraspRules,
    GraspVerdict,
    RectangleSampling,
    label_grasp,
    rectangle_corners,
    rectangle_params,
    sample_rectangles,
)
from mmdelm.data.synthetic_objects import (
    FAMILIES,
    MATERIALS,
    VARIANTS_BY_FAMILY,
    ObjectModel,
    choose_material,
    make_object,
)
from mmdelm.data.synthetic_scene import (
    CX,
    CY,
    FX,
    FY,
    Backdrop,
    Lighting,
    Pose,
    Scene,
    SensorNoise,
    build_backdrop,
    render_backdrop_rgb,
    render_scene,
    sample_lighting,
    sample_pose,
)

__all__ = [
    "DEFAULT_FAMILY_WEIGHTS",
    "GraspRules",
    "GraspVerdict",
    "ImagePlan",
    "ObjectPlan",
    "SyntheticConfig",
    "generate_dataset",
    "label_grasp",
    "plan_dataset",
    "rectangle_corners",
    "rectangle_params",
    "render_image",
    "render_scene",
]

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

# spawn-key tags of the random generators
_PLAN, _OBJECT, _BACKDROP, _IMAGE, _BACKGROUND_IMAGE, _MATERIALS = 0, 1, 2, 3, 4, 5
_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class SyntheticConfig:
    """What to generate. Defaults give a small set for a fast ``make repro``."""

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
        w = dict(DEFAULT_FAMILY_WEIGHTS if self.family_weights is None else self.family_weights)
        return {f: float(w.get(f, 0.0)) for f in FAMILIES} | {k: float(v) for k, v in w.items()}

    @property
    def rules(self) -> GraspRules:
        return GraspRules(margin_px=self.grasp_margin_px, grasp_depth_m=self.grasp_depth_m)

    @property
    def sampling(self) -> RectangleSampling:
        return RectangleSampling(
            opening_px=(self.opening_min_px, self.opening_max_px),
            plate_length_px=(self.plate_length_min_px, self.plate_length_max_px),
            tries_per_rectangle=self.tries_per_rectangle,
        )

    @property
    def sensor_noise(self) -> SensorNoise:
        return SensorNoise(
            rgb_sigma=self.rgb_noise,
            depth_scale=self.depth_noise,
            dropout_fraction=self.dropout_fraction,
            edge_hole_probability=self.edge_hole_probability,
            bad_depth_severity=self.bad_depth_severity,
        )


def _rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=tuple(int(k) for k in key)))


@dataclass(frozen=True)
class ObjectPlan:
    object_id: int
    family: str
    variant_index: int
    material: str
    session: int
    n_images: int


@dataclass(frozen=True)
class ImagePlan:
    image_id: int
    object_id: int
    index: int  # j-th image of its object
    session: int


def background_id(session: int) -> str:
    return f"pcdb_{session:04d}"


def _images_for(rng: np.random.Generator, mean: float) -> int:
    """2..6 images with the given mean (1..2 when the mean is below 2)."""
    if mean >= 2.0:
        return 2 + int(rng.binomial(4, (mean - 2.0) / 4.0))
    return 1 + int(rng.binomial(1, mean - 1.0))


def _rectangle_count(rng: np.random.Generator, mean: float) -> int:
    lo, hi = max(1, int(round(mean / 2))), max(1, int(round(1.5 * mean)))
    return int(np.clip(rng.poisson(mean), lo, hi))


def plan_dataset(config: SyntheticConfig) -> tuple[list[ObjectPlan], list[ImagePlan]]:
    """Objects (family, variant, material, session, image count) and consecutive image ids."""
    weights = config.weights()
    fams = [f for f in FAMILIES if weights.get(f, 0) > 0]
    p = np.array([weights[f] for f in fams])
    p = p / p.sum()
    objects, images = [], []
    image_id = 0
    # materials from a low-discrepancy sequence: the configured fractions hold even in small sets
    offset = _rng(config.seed, _MATERIALS).random()
    for k in range(config.n_objects):
        rng = _rng(config.seed, _PLAN, k)
        family = fams[int(rng.choice(len(fams), p=p))]
        variant = int(rng.integers(len(VARIANTS_BY_FAMILY[family])))
        u = (offset + k * _GOLDEN) % 1.0
        material = choose_material(rng, family, u, config.table_coloured_fraction, config.bad_depth_fraction)
        n = _images_for(rng, config.images_per_object)
        session = k // config.objects_per_background
        objects.append(ObjectPlan(k, family, variant, material, session, n))
        for j in range(n):
            images.append(ImagePlan(image_id, k, j, session))
            image_id += 1
    return objects, images


def table_style(config: SyntheticConfig, session: int) -> str:
    """Foam board for a ``foam_table_fraction`` of the sessions, spread evenly (session 0 is
    always foam, like most Cornell images); the others alternate cloth / wood."""
    if (session * _GOLDEN) % 1.0 < config.foam_table_fraction:
        return "foam"
    return "cloth" if _rng(config.seed, _BACKDROP, session, 1).random() < 0.6 else "wood"


def make_backdrop(config: SyntheticConfig, session: int) -> Backdrop:
    return build_backdrop(
        _rng(config.seed, _BACKDROP, session),
        background_id(session),
        camera_height_m=(config.camera_height_min_m, config.camera_height_max_m),
        camera_tilt_deg=(0.0, config.camera_tilt_max_deg),
        style=table_style(config, session),
    )


def make_object_model(config: SyntheticConfig, plan: ObjectPlan, backdrop: Backdrop) -> ObjectModel:
    variant = VARIANTS_BY_FAMILY[plan.family][plan.variant_index]
    return make_object(_rng(config.seed, _OBJECT, plan.object_id), plan.object_id, variant,
                       plan.material, backdrop.table_colour)


@dataclass(frozen=True, eq=False)
class RenderedImage:
    scene: Scene
    positives: np.ndarray  # (P, 4, 2) after label noise
    negatives: np.ndarray  # (N, 4, 2)
    noisy: int  # labels flipped
    wanted: int  # rectangles asked for
    reasons: list[str]  # reasons of the geometric negatives
    pose: Pose
    light: Lighting


def render_image(config: SyntheticConfig, image: ImagePlan, backdrop: Backdrop, obj: ObjectModel) -> RenderedImage:
    """Render one image of ``obj`` and draw its labelled rectangles."""
    rng = _rng(config.seed, _IMAGE, image.object_id, image.index)
    light = sample_lighting(rng)
    pose = sample_pose(rng, backdrop, obj)
    scene = render_scene(backdrop, obj, pose, light, rng, config.sensor_noise)
    n = _rectangle_count(rng, config.rectangles_per_image)
    n_pos = int(rng.binomial(n, config.positive_fraction))
    pos, neg, reasons = sample_rectangles(rng, scene.height, scene.mask, n_pos, n - n_pos,
                                          config.rules, config.sampling)
    flip_p = rng.random(len(pos)) < config.label_noise
    flip_n = rng.random(len(neg)) < config.label_noise
    final_pos = [r for r, f in zip(pos, flip_p) if not f] + [r for r, f in zip(neg, flip_n) if f]
    final_neg = [r for r, f in zip(neg, flip_n) if not f] + [r for r, f in zip(pos, flip_p) if f]
    as_array = lambda rs: np.asarray(rs, np.float64).reshape(-1, 4, 2)  # noqa: E731
    return RenderedImage(scene, as_array(final_pos), as_array(final_neg),
                         int(flip_p.sum() + flip_n.sum()), n, reasons, pose, light)


def _write_image(out: Path, config: SyntheticConfig, image_id: int, r: RenderedImage) -> None:
    folder = out / image_folder(image_id)
    name = stem(image_id)
    write_rgb(folder / f"{name}r.png", r.scene.rgb)
    if config.depth_format in ("tiff", "both"):
        depth = fill_missing_depth(r.scene.depth) if config.inpaint_tiff else r.scene.depth
        write_depth_tiff(folder / f"{name}d.tiff", depth)
    if config.depth_format in ("pcd", "both"):
        write_point_cloud(folder / f"{name}.txt", r.scene.depth, r.scene.rgb, FX, FY, CX, CY)
    # An image without rectangles of a class has no file for it, as pcd0100 has no cneg file in
    # the real release (an empty rectangle file is malformed input to the reader).
    for suffix, rects in (("cpos", r.positives), ("cneg", r.negatives)):
        if len(rects):
            write_rectangles(folder / f"{name}{suffix}.txt", rects)


def generate_dataset(out_dir: Path, config: SyntheticConfig = SyntheticConfig(), progress: bool = True) -> dict:
    """Write a synthetic dataset in the original Cornell layout into ``out_dir`` (created if
    missing; must be empty) and return a summary.

    Files: ``<folder>/pcdXXXXr.png``, ``pcdXXXXd.tiff`` and/or ``pcdXXXX.txt``,
    ``pcdXXXXcpos.txt``, ``pcdXXXXcneg.txt`` (folder = first two digits of the id), ``z.txt``
    (one line per labelled rectangle: positives then negatives of each image),
    ``backgroundMapping.txt`` and ``backgrounds/pcdb_XXXXr.png``.
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"{out} is not empty; the synthetic dataset is written into an empty folder")
    out.mkdir(parents=True, exist_ok=True)
    objects, images = plan_dataset(config)
    by_id = {o.object_id: o for o in objects}
    backdrops: dict[int, Backdrop] = {}
    models: dict[int, ObjectModel] = {}
    z_rows: list[tuple[int, int, str, str]] = []
    mapping: list[tuple[int, str]] = []
    fam = {f: Counter() for f in FAMILIES}
    materials: Counter = Counter()
    reasons: Counter = Counter()
    totals = Counter()
    for o in objects:
        fam[o.family]["objects"] += 1
        materials[o.material] += 1
    for image in tqdm(images, desc="synthetic images", unit="img", disable=not progress):
        if image.session not in backdrops:
            backdrops.clear()  # sessions are consecutive: keep one backdrop in memory
            backdrops[image.session] = make_backdrop(config, image.session)
        backdrop = backdrops[image.session]
        plan = by_id[image.object_id]
        if plan.object_id not in models:
            models.clear()
            models[plan.object_id] = make_object_model(config, plan, backdrop)
        obj = models[plan.object_id]
        r = render_image(config, image, backdrop, obj)
        _write_image(out, config, image.image_id, r)
        bg = background_id(image.session)
        z_rows += [(image.image_id, obj.object_id, obj.description, bg)] * (len(r.positives) + len(r.negatives))
        mapping.append((image.image_id, bg))
        fam[plan.family]["images"] += 1
        fam[plan.family]["positives"] += len(r.positives)
        fam[plan.family]["negatives"] += len(r.negatives)
        reasons.update(r.reasons)
        totals["positives"] += len(r.positives)
        totals["negatives"] += len(r.negatives)
        totals["noisy"] += r.noisy
        totals["shortfall"] += r.wanted - (len(r.positives) + len(r.negatives))
    sessions = sorted({i.session for i in images})
    for s in sessions:
        backdrop = make_backdrop(config, s)
        rng = _rng(config.seed, _BACKGROUND_IMAGE, s)
        write_rgb(out / "backgrounds" / f"{background_id(s)}r.png",
                  render_backdrop_rgb(backdrop, sample_lighting(rng), rng, config.sensor_noise))
    write_z_txt(out / "z.txt", z_rows)
    write_background_mapping(out / "backgroundMapping.txt", mapping)
    n_rect = totals["positives"] + totals["negatives"]
    return {
        "images": len(images),
        "objects": len(objects),
        "backgrounds": len(sessions),
        "rectangles": n_rect,
        "positives": totals["positives"],
        "negatives": totals["negatives"],
        "positive_fraction": round(totals["positives"] / n_rect, 4) if n_rect else 0.0,
        "rectangles_per_image": round(n_rect / len(images), 3) if images else 0.0,
        "noisy_labels": totals["noisy"],
        "rectangle_shortfall": totals["shortfall"],
        "families": {f: {k: int(c[k]) for k in ("objects", "images", "positives", "negatives")}
                     for f, c in fam.items() if c["objects"]},
        "materials": {m: int(materials[m]) for m in MATERIALS if materials[m]},
        "negative_reasons": dict(sorted(reasons.items())),
        "depth_format": config.depth_format,
        "seed": config.seed,
        "seconds": round(time.perf_counter() - t0, 3),
    }
