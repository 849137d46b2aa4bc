"""Synthetic Cornell stand-in: file layout and format, determinism, label statistics, the
geometric labelling rule on hand-made scenes, and the modality-specific materials.

Files are read back with cv2 / tifffile directly (not through the Cornell readers)."""

from __future__ import annotations

import hashlib
import re
from collections import Counter, defaultdict
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile

from mmdelm.geometry import rectangle_corners, rectangle_geometry, rectangle_problem
from mmdelm.synthetic import SyntheticConfig, generate_dataset
from mmdelm.synthetic.dataset import make_backdrop, make_object_model, plan_dataset, render_image
from mmdelm.synthetic.grasps import GraspRules, label_grasp
from mmdelm.synthetic.objects import CATALOGUE, FAMILIES, VARIANTS_BY_FAMILY, make_object
from mmdelm.synthetic.scene import Lighting, Pose, render_scene

TINY = SyntheticConfig(n_objects=3, images_per_object=2.0, seed=11)


def _digests(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def _rects(path: Path) -> np.ndarray:
    vals = [tuple(map(float, line.split())) for line in path.read_text().splitlines() if line.strip()]
    assert len(vals) % 4 == 0, path
    return np.asarray(vals, np.float64).reshape(-1, 4, 2)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("synthetic") / "raw"
    return out, generate_dataset(out, TINY, progress=False)


# --------------------------------------------------------------------------------------------
# files
# --------------------------------------------------------------------------------------------


def test_same_seed_same_bytes_other_seed_other_bytes(tiny, tmp_path: Path) -> None:
    out, _ = tiny  # written by one process
    again = tmp_path / "again"
    generate_dataset(again, TINY, progress=False, workers=2)  # the same bytes from two
    first, second = _digests(out), _digests(again)
    assert first == second
    other = tmp_path / "other"
    generate_dataset(other, SyntheticConfig(n_objects=1, images_per_object=2.0, seed=12), progress=False)
    theirs = _digests(other)
    for name in ("00/pcd0000r.png", "00/pcd0000d.tiff", "00/pcd0000cpos.txt"):
        assert theirs[name] != first[name]


def test_layout_is_cornell(tiny) -> None:
    out, summary = tiny
    n = summary["images"]
    assert n == 6  # 3 objects x exactly 2 images
    expected = {"z.txt", "backgroundMapping.txt"}
    for i in range(n):
        for suffix in ("r.png", "d.tiff", "cpos.txt", "cneg.txt"):
            expected.add(f"{i // 100:02d}/pcd{i:04d}{suffix}")
        expected.add(f"scenes/pcd{i:04d}scene.npz")  # the oracle's geometry, outside the Cornell folders
    expected |= {f"backgrounds/pcdb_{s:04d}r.png" for s in range(summary["backgrounds"])}
    found = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()}
    assert found == expected  # nothing else (no temporary files, no point clouds)
    mapping = (out / "backgroundMapping.txt").read_text().splitlines()
    assert len(mapping) == n
    for i, line in enumerate(mapping):
        assert re.fullmatch(rf"pcd{i:04d}r\.png pcdb_\d{{4}}r\.png", line)


def test_z_txt_matches_rectangles_and_objects(tiny) -> None:
    out, summary = tiny
    lines = (out / "z.txt").read_text().splitlines()
    counts = Counter()
    objects: dict[int, set] = defaultdict(set)
    descriptions: dict[int, set] = defaultdict(set)
    backgrounds = dict(line.split() for line in (out / "backgroundMapping.txt").read_text().splitlines())
    for line in lines:
        m = re.fullmatch(r"(\d{4}) (\d+) ([A-Za-z_]+) (pcdb_\d{4})", line)
        assert m, line
        image, obj = int(m[1]), int(m[2])
        counts[image] += 1
        objects[image].add(obj)
        descriptions[obj].add(m[3])
        assert backgrounds[f"pcd{image:04d}r.png"] == f"{m[4]}r.png"
    total = 0
    for i in range(summary["images"]):
        pos = _rects(out / f"00/pcd{i:04d}cpos.txt")
        neg = _rects(out / f"00/pcd{i:04d}cneg.txt")
        assert counts[i] == len(pos) + len(neg)
        assert len(objects[i]) == 1
        total += len(pos) + len(neg)
    assert len(lines) == total == summary["rectangles"] == summary["positives"] + summary["negatives"]
    assert all(len(d) == 1 for d in descriptions.values())
    per_object = Counter(next(iter(o)) for o in objects.values())
    assert sorted(per_object) == [0, 1, 2] and set(per_object.values()) == {2}
    # z.txt lists positives, then negatives, image by image
    assert [int(line[:4]) for line in lines] == sorted(int(line[:4]) for line in lines)


def test_rgb_and_depth_images(tiny) -> None:
    out, summary = tiny
    for i in range(summary["images"]):
        bgr = cv2.imread(str(out / f"00/pcd{i:04d}r.png"), cv2.IMREAD_UNCHANGED)
        assert bgr.shape == (480, 640, 3) and bgr.dtype == np.uint8
        assert 150 < np.median(bgr) < 255  # a bright table, not noise
        depth = tifffile.imread(out / f"00/pcd{i:04d}d.tiff")
        assert depth.shape == (480, 640) and depth.dtype == np.float32
        finite = np.isfinite(depth)
        assert 0.0 < 1 - finite.mean() < 0.2  # some holes, not many
        assert depth[finite].min() > 0.35 and depth[finite].max() < 3.0
        assert 0.55 < np.median(depth[finite]) < 1.0  # the table, 0.6-0.8 m below the camera
    bg = cv2.imread(str(out / "backgrounds/pcdb_0000r.png"))
    assert bg.shape == (480, 640, 3)


def test_point_cloud_option(tmp_path: Path) -> None:
    out = tmp_path / "raw"
    cfg = SyntheticConfig(n_objects=1, images_per_object=1.0, seed=3, depth_format="both")
    generate_dataset(out, cfg, progress=False)
    lines = (out / "00/pcd0000.txt").read_text().splitlines()
    assert lines[0].startswith("# .PCD v.7")
    assert lines[1] == "FIELDS x y z rgb index"
    header = dict(line.split(" ", 1) for line in lines[1:10])
    assert header["DATA"] == "ascii"
    n = int(header["POINTS"])
    depth = tifffile.imread(out / "00/pcd0000d.tiff")
    valid = np.flatnonzero(np.isfinite(depth).ravel())
    assert n == len(lines) - 10 == valid.size
    table = np.loadtxt(lines[10:], dtype=np.float64)
    assert np.array_equal(table[:, 4].astype(np.int64), valid)
    # millimetres; the distance of each point is the TIFF's depth
    dist_m = np.linalg.norm(table[:, :3], axis=1) / 1000
    assert np.allclose(dist_m, depth.ravel()[valid], atol=1e-3)
    only_pcd = tmp_path / "pcd"
    generate_dataset(only_pcd, SyntheticConfig(n_objects=1, images_per_object=1.0, seed=3, depth_format="pcd"),
                     progress=False)
    assert (only_pcd / "00/pcd0000.txt").exists() and not (only_pcd / "00/pcd0000d.tiff").exists()


def test_every_rectangle_passes_the_patch_validity_rule(tiny) -> None:
    out, summary = tiny
    rects = [r for p in sorted(out.glob("00/pcd*c*.txt")) for r in _rects(p)]
    assert len(rects) == summary["rectangles"]
    assert all(rectangle_problem(r, (480, 640)) is None for r in rects)


# Spheres are at least 30 px wide, so a 20 px opening cannot grasp one: a draw asked for
# positives only finds no rectangle at all.
UNGRASPABLE = dict(family_weights={"sphere": 1.0}, opening_min_px=20.0, opening_max_px=20.0,
                   label_noise=0.0, images_per_object=2.0, tries_per_rectangle=5)


def test_an_image_whose_draw_finds_no_rectangle_is_redrawn(tmp_path: Path) -> None:
    # 1..3 rectangles, 80 % asked positive: about half the draws ask for positives only.
    cfg = SyntheticConfig(n_objects=3, seed=1, positive_fraction=0.8, rectangles_per_image=2.0, **UNGRASPABLE)
    summary = generate_dataset(tmp_path, cfg, progress=False)
    assert summary["redrawn_images"] > 0 and summary["positives"] == 0
    z_images = Counter(int(line[:4]) for line in (tmp_path / "z.txt").read_text().splitlines())
    assert sorted(z_images) == list(range(summary["images"]))  # every image has a z.txt line
    for i in range(summary["images"]):
        assert _rects(tmp_path / f"00/pcd{i:04d}cneg.txt").shape[0] == z_images[i]


def test_a_config_that_cannot_give_an_image_a_rectangle_is_refused(tmp_path: Path) -> None:
    cfg = SyntheticConfig(n_objects=1, positive_fraction=1.0, rectangles_per_image=1.0, **UNGRASPABLE)
    with pytest.raises(ValueError, match=r"image 0000 \(object 0, \w+\): no grasp rectangle found in 10 draws"):
        generate_dataset(tmp_path / "raw", cfg, progress=False)


def test_refuses_a_non_empty_folder_and_bad_config(tmp_path: Path) -> None:
    (tmp_path / "keep.txt").write_text("mine")
    with pytest.raises(ValueError, match="not empty"):
        generate_dataset(tmp_path, TINY, progress=False)
    assert (tmp_path / "keep.txt").read_text() == "mine"
    with pytest.raises(ValueError):
        SyntheticConfig(depth_format="png")
    with pytest.raises(ValueError):
        SyntheticConfig(table_coloured_fraction=0.7, bad_depth_fraction=0.5)
    with pytest.raises(ValueError):
        SyntheticConfig(family_weights={"teapot": 1.0})


# --------------------------------------------------------------------------------------------
# plan and statistics
# --------------------------------------------------------------------------------------------


def test_plan_covers_families_and_image_counts() -> None:
    cfg = SyntheticConfig(n_objects=282, images_per_object=3.67)
    objects, images = plan_dataset(cfg)
    assert {o.family for o in objects} == set(FAMILIES)
    counts = [o.n_images for o in objects]
    assert min(counts) >= 2 and max(counts) <= 6
    assert abs(np.mean(counts) - 3.67) < 0.25
    assert [i.image_id for i in images] == list(range(len(images)))
    materials = Counter(o.material for o in objects)
    assert abs(materials["table"] / 282 - 0.2) < 0.07
    assert abs(sum(materials[m] for m in ("dark", "shiny", "transparent")) / 282 - 0.2) < 0.07
    assert all(re.fullmatch(r"[A-Za-z_]+", v.name) for v in CATALOGUE)
    assert len({(v.family, v.name) for v in CATALOGUE}) == len(CATALOGUE)


def _label_stats(cfg: SyntheticConfig, n_images: int) -> tuple[float, float, list]:
    objects, images = plan_dataset(cfg)
    by_id = {o.object_id: o for o in objects}
    pos = neg = 0
    widths = {True: [], False: []}
    backdrops = {}
    for image in images[:n_images]:
        if image.session not in backdrops:
            backdrops[image.session] = make_backdrop(cfg, image.session)
        backdrop = backdrops[image.session]
        r = render_image(cfg, image, backdrop, make_object_model(cfg, by_id[image.object_id], backdrop))
        pos += len(r.positives)
        neg += len(r.negatives)
        for label, rects in ((True, r.positives), (False, r.negatives)):
            widths[label] += [rectangle_geometry(c).opening for c in rects]
    return pos / (pos + neg), (pos + neg) / n_images, widths


def test_positive_fraction_and_rectangles_per_image() -> None:
    # ~300 rectangles: binomial sd of the fraction ~0.03, the bounds allow 2.5 sd
    frac, per_image, widths = _label_stats(SyntheticConfig(n_objects=40, seed=7, label_noise=0.0), 36)
    assert abs(frac - 0.64) < 0.08
    assert abs(per_image - 8.0) < 1.2
    # no trivial size shortcut: the opening ranges of the classes overlap widely
    p_lo, p_hi = np.percentile(widths[True], [10, 90])
    n_lo, n_hi = np.percentile(widths[False], [10, 90])
    assert n_hi > p_lo + 20 and p_hi > n_lo + 20
    frac2, per_image2, _ = _label_stats(
        SyntheticConfig(n_objects=40, seed=7, positive_fraction=0.4, rectangles_per_image=5.0, label_noise=0.0), 36)
    assert abs(frac2 - 0.4) < 0.1
    assert abs(per_image2 - 5.0) < 1.0


# --------------------------------------------------------------------------------------------
# the labelling rule on hand-made scenes
# --------------------------------------------------------------------------------------------


def _box_scene(x0=300, x1=340, y0=200, y1=280, h=0.05):
    height = np.zeros((480, 640), np.float32)
    height[y0:y1, x0:x1] = h
    return height, height > 0


def test_box_across_the_narrow_side() -> None:
    height, mask = _box_scene()  # 40 px wide (x), 80 px long (y), 5 cm tall
    ok = label_grasp(height, mask, rectangle_corners((320, 240), 0.0, 60, 20))
    assert ok.positive and ok.reason == "ok"
    # the same with the corners listed from the other side of the closing line
    assert label_grasp(height, mask, rectangle_corners((320, 240), np.pi, 60, 20)).positive
    narrow = label_grasp(height, mask, rectangle_corners((320, 240), 0.0, 30, 20))
    assert not narrow.positive and narrow.reason == "opening_too_narrow"
    # needs the margin too: 42 px leaves 1 px each side
    assert not label_grasp(height, mask, rectangle_corners((320, 240), 0.0, 42, 20)).positive


def test_plate_on_top_and_centre_off_object() -> None:
    height, mask = _box_scene()
    on_top = label_grasp(height, mask, rectangle_corners((331, 240), 0.0, 60, 20))  # left plate at x=301
    assert not on_top.positive and on_top.reason in ("plate_on_object", "opening_too_narrow")
    off = label_grasp(height, mask, rectangle_corners((400, 240), 0.0, 60, 20))
    assert not off.positive and off.reason == "centre_off_object"
    outside = label_grasp(height, mask, rectangle_corners((630, 240), 0.0, 60, 20))
    assert not outside.positive and outside.reason == "outside_image"


def test_wrong_orientation_and_corner_order() -> None:
    height, mask = _box_scene(y0=180, y1=300)  # 120 px long: longer than any opening
    assert label_grasp(height, mask, rectangle_corners((320, 240), 0.0, 60, 20)).positive
    along = label_grasp(height, mask, rectangle_corners((320, 240), np.pi / 2, 100, 20))
    assert not along.positive
    # corner order matters: rolling the corners makes p0->p1 the 20 px plate edge
    rolled = np.roll(rectangle_corners((320, 240), 0.0, 60, 20), -1, axis=0)
    assert rectangle_geometry(rolled).opening == pytest.approx(20)
    assert not label_grasp(height, mask, rolled).positive


def test_rim_of_a_hollow_vessel_and_a_flat_object() -> None:
    yy, xx = np.mgrid[0:480, 0:640]
    r = np.hypot(xx - 320, yy - 240)
    height = np.where(r <= 45, 0.005, 0.0).astype(np.float32)  # inner bottom 5 mm
    height[(r > 40) & (r <= 45)] = 0.06  # a 5 px rim, 6 cm tall
    mask = r <= 45
    # across the rim wall, one plate inside the vessel, one on the table
    assert label_grasp(height, mask, rectangle_corners((362.5, 240), 0.0, 24, 16)).positive
    # both plates inside, on the bottom: nothing between them
    inside = label_grasp(height, mask, rectangle_corners((320, 240), 0.0, 30, 16))
    assert not inside.positive
    # a flat object 4 mm thick: a plate landing on it fails, plates beside it pass
    flat = np.zeros((480, 640), np.float32)
    flat[220:260, 300:340] = 0.004
    assert label_grasp(flat, flat > 0, rectangle_corners((320, 240), 0.0, 56, 16)).positive
    assert not label_grasp(flat, flat > 0, rectangle_corners((335, 240), 0.0, 56, 16)).positive


def test_rules_thresholds() -> None:
    height, mask = _box_scene()
    strict = GraspRules(margin_px=12.0)
    assert label_grasp(height, mask, rectangle_corners((320, 240), 0.0, 60, 20)).positive
    assert not label_grasp(height, mask, rectangle_corners((320, 240), 0.0, 60, 20), strict).positive




# --------------------------------------------------------------------------------------------
# both modalities matter
# --------------------------------------------------------------------------------------------


def _render(material: str, seed: int = 0):
    cfg = SyntheticConfig(seed=seed)
    backdrop = make_backdrop(cfg, 0)
    variant = next(v for v in VARIANTS_BY_FAMILY["box"] if v.name == "Box")
    obj = make_object(np.random.default_rng(seed), 0, variant, material, backdrop.table_colour)
    cam = backdrop.camera
    d = cam.ray_matrix @ np.array([320.0, 240.0, 1.0])
    s = cam.position[2] / -d[2]
    pose = Pose(cam.position[0] + s * d[0], cam.position[1] + s * d[1], 0.4)
    light = Lighting(azimuth=1.0, elevation=np.radians(70), ambient=0.65, gain=1.0, softness_m=0.004)
    return render_scene(backdrop, obj, pose, light, np.random.default_rng(seed)), backdrop


def test_table_coloured_objects_show_in_depth_more_than_in_colour() -> None:
    for material, rgb_min in (("normal", 25.0), ("table", None)):
        scene, backdrop = _render(material)
        inner = cv2.erode(scene.mask.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
        ring = cv2.dilate(scene.mask.astype(np.uint8), np.ones((25, 25), np.uint8)).astype(bool) & ~cv2.dilate(
            scene.mask.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
        rgb = scene.rgb.astype(np.float64)
        contrast = np.abs(np.median(rgb[inner], axis=0) - np.median(rgb[ring], axis=0)).max()
        depth_step = np.nanmedian(scene.depth[ring]) - np.nanmedian(scene.depth[inner])
        assert depth_step > 0.02  # the box top is clearly nearer in depth
        if rgb_min is not None:
            assert contrast > rgb_min
        else:
            assert contrast < 20  # the top of a table-coloured box barely differs in colour


@pytest.mark.parametrize("material", ["dark", "shiny", "transparent"])
def test_bad_depth_materials_lose_depth_over_the_object(material: str) -> None:
    normal, _ = _render("normal")
    scene, backdrop = _render(material)
    inner = cv2.erode(scene.mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    missing = ~np.isfinite(scene.depth[inner])
    # either missing, or far from the true surface (e.g. the table seen through it)
    wrong = missing | (np.abs(np.nan_to_num(scene.depth[inner]) - scene.clean_depth[inner]) > 0.01)
    normal_inner = cv2.erode(normal.mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    normal_wrong = ~np.isfinite(normal.depth[normal_inner])
    assert wrong.mean() > 0.2 > normal_wrong.mean()
    # ... while the colour image still shows the object
    rgb = scene.rgb.astype(np.float64)
    ring = cv2.dilate(scene.mask.astype(np.uint8), np.ones((25, 25), np.uint8)).astype(bool) & ~cv2.dilate(
        scene.mask.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    edge = cv2.morphologyEx(scene.mask.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)).astype(bool)
    assert np.abs(rgb[edge].mean(axis=0) - rgb[ring].mean(axis=0)).max() > 8 or \
        np.abs(rgb[inner].mean(axis=0) - rgb[ring].mean(axis=0)).max() > 8
