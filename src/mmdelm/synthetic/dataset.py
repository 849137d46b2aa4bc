"""Plan, render and write a synthetic dataset in the original Cornell layout.

:func:`plan_dataset` fixes the objects (family, variant, material, session) and the image ids;
:func:`render_image` renders one image and draws its labelled rectangles;
:func:`generate_dataset` writes every file.

Randomness: every object, background and image draws from its own generator
``default_rng(SeedSequence(seed, spawn_key=(kind, index...)))``, so the files are a pure function
of the config (same seed: byte-identical files, on every machine, by the arithmetic rule of
docs/method.md section 4: :mod:`mmdelm.exactmath`) and image ``j`` of object ``k`` does not
depend on the images before it.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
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
from mmdelm.synthetic.config import SyntheticConfig
from mmdelm.synthetic.grasps import sample_rectangles
from mmdelm.synthetic.objects import (
    FAMILIES,
    MATERIALS,
    VARIANTS_BY_FAMILY,
    ObjectModel,
    choose_material,
    make_object,
)
from mmdelm.synthetic.oracle import SceneGeometry, scene_relpath, write_scene
from mmdelm.synthetic.scene import (
    CX,
    CY,
    FX,
    FY,
    Backdrop,
    Lighting,
    Pose,
    Scene,
    build_backdrop,
    render_backdrop_rgb,
    render_scene,
    sample_lighting,
    sample_pose,
)

# spawn-key tags of the random generators
_PLAN, _OBJECT, _BACKDROP, _IMAGE, _BACKGROUND_IMAGE, _MATERIALS = 0, 1, 2, 3, 4, 5
_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0


#: Draws of one image (pose, light, rectangles) before the generator gives up on finding a rectangle.
MAX_DRAWS_PER_IMAGE = 10


def _rng(seed: int, *key: int) -> np.random.Generator:
    """The generator of spawn key ``key`` under ``seed``: independent of every other key."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=tuple(int(k) for k in key)))


@dataclass(frozen=True)
class ObjectPlan:
    """One physical object: its family, catalogue variant, material, session and image count."""

    object_id: int
    family: str
    variant_index: int
    material: str
    session: int
    n_images: int


@dataclass(frozen=True)
class ImagePlan:
    """One image: its id, object, index among that object's images and session."""

    image_id: int
    object_id: int
    index: int  # j-th image of its object
    session: int


def background_id(session: int) -> str:
    """Background id of a session, as in ``backgroundMapping.txt``: 2 -> ``pcdb_0002``."""
    return f"pcdb_{session:04d}"


def _images_for(rng: np.random.Generator, mean: float) -> int:
    """2..6 images with the given mean (1..2 when the mean is below 2)."""
    if mean >= 2.0:
        return 2 + int(rng.binomial(4, (mean - 2.0) / 4.0))
    return 1 + int(rng.binomial(1, mean - 1.0))


def _rectangle_count(rng: np.random.Generator, mean: float) -> int:
    """Poisson count with the given mean, clipped to [mean / 2, 1.5 mean] and at least 1."""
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
    """The static scene (camera, table, floor, wall) of one session."""
    return build_backdrop(
        _rng(config.seed, _BACKDROP, session),
        background_id(session),
        camera_height_m=(config.camera_height_min_m, config.camera_height_max_m),
        camera_tilt_deg=(0.0, config.camera_tilt_max_deg),
        style=table_style(config, session),
    )


def make_object_model(config: SyntheticConfig, plan: ObjectPlan, backdrop: Backdrop) -> ObjectModel:
    """The object of ``plan``, built once and reused for all its images."""
    variant = VARIANTS_BY_FAMILY[plan.family][plan.variant_index]
    return make_object(_rng(config.seed, _OBJECT, plan.object_id), plan.object_id, variant,
                       plan.material, backdrop.table_colour)


@dataclass(frozen=True, eq=False)
class RenderedImage:
    """One rendered image, its labelled rectangles and how they were drawn."""

    scene: Scene
    positives: np.ndarray  # (P, 4, 2) after label noise
    negatives: np.ndarray  # (N, 4, 2)
    positives_flipped: np.ndarray  # (P,) bool: label noise made this geometric negative positive
    negatives_flipped: np.ndarray  # (N,) bool: ... this geometric positive negative
    wanted: int  # rectangles asked for
    reasons: list[str]  # reasons of the geometric negatives
    pose: Pose
    light: Lighting
    draws: int = 1  # draws it took to find at least one rectangle

    @property
    def noisy(self) -> int:
        """Labels flipped by label noise."""
        return int(self.positives_flipped.sum() + self.negatives_flipped.sum())


def _as_corners(rectangles: list[np.ndarray]) -> np.ndarray:
    """(R, 4, 2) float64 corners of a list of (4, 2) rectangles; (0, 4, 2) for none."""
    return np.asarray(rectangles, np.float64).reshape(-1, 4, 2)


def render_image(
    config: SyntheticConfig, image: ImagePlan, backdrop: Backdrop, obj: ObjectModel
) -> RenderedImage:
    """Render one image of ``obj`` and draw its labelled rectangles, at least one.

    A draw can find none: a Frisbee wider than the largest opening, asked for positives only,
    gets neither. Such an image is drawn again (new light, pose and rectangles) from the next
    generator, because an image without rectangles has no line in ``z.txt`` and teaches
    nothing. After :data:`MAX_DRAWS_PER_IMAGE` empty draws the config cannot fit this object:
    ValueError naming the image and object.
    """
    for draw in range(MAX_DRAWS_PER_IMAGE):
        # The first draw uses the image's own key; a redraw appends its number to it.
        key = (image.object_id, image.index) + ((draw,) if draw else ())
        rendered = _draw_image(config, _rng(config.seed, _IMAGE, *key), backdrop, obj, draw + 1)
        if len(rendered.positives) + len(rendered.negatives):
            return rendered
    raise ValueError(
        f"image {image.image_id:04d} (object {obj.object_id}, {obj.description}): no grasp rectangle found "
        f"in {MAX_DRAWS_PER_IMAGE} draws; widen opening_min_px..opening_max_px or "
        "plate_length_min_px..plate_length_max_px, or raise tries_per_rectangle"
    )


def _draw_image(
    config: SyntheticConfig, rng: np.random.Generator, backdrop: Backdrop, obj: ObjectModel, draws: int
) -> RenderedImage:
    """One draw of :func:`render_image` from ``rng``; ``draws`` is recorded in the result."""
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
    # in the order of final_pos / final_neg: the unflipped ones first, then the flipped
    pos_flipped = np.arange(len(final_pos)) >= len(pos) - int(flip_p.sum())
    neg_flipped = np.arange(len(final_neg)) >= len(neg) - int(flip_n.sum())
    return RenderedImage(scene, _as_corners(final_pos), _as_corners(final_neg), pos_flipped, neg_flipped,
                         n, reasons, pose, light, draws)


def _write_image(out: Path, config: SyntheticConfig, image_id: int, r: RenderedImage) -> None:
    """Write one image's RGB, depth and rectangle files into its Cornell folder under ``out``,
    and its scene file (:mod:`mmdelm.synthetic.oracle`)."""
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
    write_scene(out / scene_relpath(image_id), SceneGeometry(
        image_id, r.scene.height, r.scene.mask, config.rules, r.positives_flipped, r.negatives_flipped))


@dataclass(frozen=True)
class _Written:
    """What :func:`generate_dataset` tallies of one written image."""

    image_id: int
    object_id: int
    description: str
    session: int
    positives: int
    negatives: int
    noisy: int
    shortfall: int
    redrawn: bool
    reasons: tuple[str, ...]


def _render_and_write(out: Path, config: SyntheticConfig, objects: dict[int, ObjectPlan],
                      images: list[ImagePlan]) -> list[_Written]:
    """Render and write ``images`` (consecutive: an object's and a session's images are
    adjacent, so one backdrop and one object model are kept at a time)."""
    backdrop: tuple[int, Backdrop] | None = None
    model: tuple[int, ObjectModel] | None = None
    written = []
    for image in images:
        if backdrop is None or backdrop[0] != image.session:
            backdrop = (image.session, make_backdrop(config, image.session))
        plan = objects[image.object_id]
        if model is None or model[0] != plan.object_id:
            model = (plan.object_id, make_object_model(config, plan, backdrop[1]))
        obj = model[1]
        r = render_image(config, image, backdrop[1], obj)
        _write_image(out, config, image.image_id, r)
        n = len(r.positives) + len(r.negatives)
        written.append(_Written(image.image_id, obj.object_id, obj.description, image.session, len(r.positives),
                                len(r.negatives), r.noisy, r.wanted - n, r.draws > 1, tuple(r.reasons)))
    return written


def _chunks(images: list[ImagePlan], n: int) -> list[list[ImagePlan]]:
    """``images`` cut into about ``n`` consecutive runs, only between objects."""
    size = max(1, -(-len(images) // n))
    chunks: list[list[ImagePlan]] = [[]]
    for image in images:
        if len(chunks[-1]) >= size and image.object_id != chunks[-1][-1].object_id:
            chunks.append([])
        chunks[-1].append(image)
    return [c for c in chunks if c]


#: From this many images on, :func:`generate_dataset` renders in parallel by default.
PARALLEL_MIN_IMAGES = 64


def default_workers() -> int:
    """Processes for :func:`generate_dataset`: the CPUs this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def generate_dataset(out_dir: Path, config: SyntheticConfig = SyntheticConfig(), progress: bool = True,
                     workers: int | None = None) -> dict:
    """Write a synthetic dataset in the original Cornell layout into ``out_dir`` (created if
    missing; must be empty) and return a summary.

    Files: ``<folder>/pcdXXXXr.png``, ``pcdXXXXd.tiff`` and/or ``pcdXXXX.txt``,
    ``pcdXXXXcpos.txt``, ``pcdXXXXcneg.txt`` (folder = first two digits of the id), ``z.txt``
    (one line per labelled rectangle: positives then negatives of each image),
    ``backgroundMapping.txt`` and ``backgrounds/pcdb_XXXXr.png``; beside them, for the
    generator's own grasp judge, ``scenes/pcdXXXXscene.npz`` (:mod:`mmdelm.synthetic.oracle`).

    ``workers`` processes render runs of consecutive images (default: :func:`default_workers`
    from :data:`PARALLEL_MIN_IMAGES` images on, one below, where starting processes costs more
    than it saves; the workers are spawned, so a script calling this needs the usual
    ``if __name__ == "__main__":`` guard); every file is a pure function of the config, so the
    files are the same bytes whatever the number of workers.
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"{out} is not empty; the synthetic dataset is written into an empty folder")
    out.mkdir(parents=True, exist_ok=True)
    objects, images = plan_dataset(config)
    by_id = {o.object_id: o for o in objects}
    if workers is None:
        workers = default_workers() if len(images) >= PARALLEL_MIN_IMAGES else 1
    bar = tqdm(total=len(images), desc="synthetic images", unit="img", disable=not progress)
    if workers <= 1:
        written = []
        for chunk in _chunks(images, max(1, len(images) // 8)):
            written += _render_and_write(out, config, by_id, chunk)
            bar.update(len(chunk))
    else:
        # several runs per worker balance the load; spawn: no forked BLAS or tqdm state
        chunks = _chunks(images, 4 * workers)
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(_render_and_write, out, config, by_id, chunk) for chunk in chunks]
            for future in as_completed(futures):
                bar.update(len(future.result()))
        written = [w for future in futures for w in future.result()]
    bar.close()
    fam = {f: Counter() for f in FAMILIES}
    materials: Counter = Counter()
    reasons: Counter = Counter()
    totals: Counter = Counter()
    for o in objects:
        fam[o.family]["objects"] += 1
        materials[o.material] += 1
    z_rows: list[tuple[int, int, str, str]] = []
    mapping: list[tuple[int, str]] = []
    for w in written:
        bg = background_id(w.session)
        z_rows += [(w.image_id, w.object_id, w.description, bg)] * (w.positives + w.negatives)
        mapping.append((w.image_id, bg))
        family = by_id[w.object_id].family
        fam[family]["images"] += 1
        fam[family]["positives"] += w.positives
        fam[family]["negatives"] += w.negatives
        reasons.update(w.reasons)
        totals.update(positives=w.positives, negatives=w.negatives, noisy=w.noisy, shortfall=w.shortfall,
                      redrawn=int(w.redrawn))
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
        "redrawn_images": totals["redrawn"],
        "families": {f: {k: int(c[k]) for k in ("objects", "images", "positives", "negatives")}
                     for f, c in fam.items() if c["objects"]},
        "materials": {m: int(materials[m]) for m in MATERIALS if materials[m]},
        "negative_reasons": dict(sorted(reasons.items())),
        "depth_format": config.depth_format,
        "seed": config.seed,
        "seconds": round(time.perf_counter() - t0, 3),
    }
