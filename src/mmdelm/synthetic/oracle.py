"""The generator's own grasp judge, for any rectangle of a generated image.

A rectangle of a synthetic image is labelled by :func:`mmdelm.synthetic.grasps.label_grasp`
from the scene's true geometry, which the Cornell files do not keep. So
:func:`~mmdelm.synthetic.dataset.generate_dataset` also writes, per image, a *scene file*
``scenes/pcdXXXXscene.npz`` (beside ``backgrounds/``; the Cornell readers look for
``pcdXXXXr.png`` and its companions only). :func:`load_scene` reads it back and :func:`judge`
applies the same rule, with the same :class:`~mmdelm.synthetic.grasps.GraspRules`, to any
rectangle: a detected grasp can be judged truly graspable or not, beside the rectangle metric.

A scene file is a deflate-compressed ``.npz`` of plain arrays (no pickles):

========================  ============  ==================================================
key                       dtype, shape  meaning
========================  ============  ==================================================
``format_version``        int64, ()     :data:`FORMAT_VERSION`
``image_id``              int64, ()     the image's id (``pcdXXXX``)
``height_delta``          uint8, 4xHxW  the height, losslessly packed (:func:`pack_height`)
``mask``                  bool, HxW     the pixel sees the object
``cpos_flipped``          bool, (P,)    per rectangle of ``pcdXXXXcpos.txt``, in file order:
                                        its label was flipped by label noise
``cneg_flipped``          bool, (N,)    the same for ``pcdXXXXcneg.txt``
``rule_<field>``          float64, ()   each field of :class:`GraspRules`
========================  ============  ==================================================

The height (true height of the seen surface above the table, m) is kept bit for bit as the
renderer's float32, so that the judge's comparisons are exactly the generator's: a written
rectangle is judged as it was labelled before label noise, i.e. positive iff it is in ``cpos``
and not flipped, or in ``cneg`` and flipped. Most of it is the table, exactly 0; the board
behind the table and the floor vary smoothly pixel by pixel, which plain deflate compresses
poorly (about 150 kB per image) but row differences of the bit patterns well: 47 kB per image
on average (15-116 kB), 49 MB for the 1034 images of ``data=synthetic`` (2.8 % of its Cornell
files).
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from mmdelm.data.cornell import stem
from mmdelm.io import atomic_path
from mmdelm.synthetic.grasps import GraspRules, GraspVerdict, label_grasp

#: Version of the scene file layout; a file of another version is refused.
FORMAT_VERSION = 1
#: Folder of the scene files, relative to the dataset root.
SCENE_FOLDER = "scenes"
# Fixed member timestamp (the zip format's earliest), so that a scene file's bytes depend on
# its arrays only: the generator promises byte-identical files for one seed.
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


class SceneFileError(ValueError):
    """A scene file is malformed or inconsistent; the message begins with its path."""


@dataclass(frozen=True, eq=False)
class SceneGeometry:
    """What :func:`label_grasp` needs to judge any rectangle of one image, and the label noise."""

    image_id: int
    height: np.ndarray  # (H, W) float32 true height of the seen surface above the table (m)
    mask: np.ndarray  # (H, W) bool: the pixel sees the object
    rules: GraspRules
    cpos_flipped: np.ndarray  # (P,) bool per cpos rectangle (file order): label noise flipped it
    cneg_flipped: np.ndarray  # (N,) bool per cneg rectangle (file order)


def scene_relpath(image_id: int) -> str:
    """Posix path of an image's scene file relative to the dataset root: 7 -> ``scenes/pcd0007scene.npz``."""
    return f"{SCENE_FOLDER}/{stem(image_id)}scene.npz"


def pack_height(height: np.ndarray) -> np.ndarray:
    """(H, W) float32 -> (4, H, W) uint8, lossless: the byte planes (least significant first)
    of each row's differences (mod 2**32) of the float32 bit patterns.

    A smooth surface has small, similar differences, so the high planes are nearly constant
    and deflate well. :func:`unpack_height` inverts it bit for bit."""
    bits = np.ascontiguousarray(height, "<f4").view("<u4")
    delta = np.diff(bits, axis=1, prepend=np.zeros((bits.shape[0], 1), "<u4"))  # wraps mod 2**32
    return np.ascontiguousarray(delta.view(np.uint8).reshape(*bits.shape, 4).transpose(2, 0, 1))


def unpack_height(planes: np.ndarray) -> np.ndarray:
    """(4, H, W) uint8 of :func:`pack_height` -> the (H, W) float32 height."""
    delta = np.ascontiguousarray(planes.transpose(1, 2, 0)).view("<u4")[..., 0]
    return np.cumsum(delta, axis=1, dtype="<u4").view("<f4").astype(np.float32, copy=False)  # wraps too


def write_scene(path: Path, scene: SceneGeometry) -> None:
    """Write ``scene`` to ``path`` (the format of the module docstring), atomically.

    Not :func:`numpy.savez_compressed`: it stamps each member with the current time.
    """
    arrays = {
        "format_version": np.int64(FORMAT_VERSION),
        "image_id": np.int64(scene.image_id),
        "height_delta": pack_height(scene.height),
        "mask": np.asarray(scene.mask, bool),
        "cpos_flipped": np.asarray(scene.cpos_flipped, bool).reshape(-1),
        "cneg_flipped": np.asarray(scene.cneg_flipped, bool).reshape(-1),
        **{f"rule_{f.name}": np.float64(getattr(scene.rules, f.name)) for f in fields(GraspRules)},
    }
    with atomic_path(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, array in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            with zf.open(info, "w") as fh:
                np.lib.format.write_array(fh, array, allow_pickle=False)


def _field(path: Path, npz: np.lib.npyio.NpzFile, key: str, dtype: type, ndim: int) -> np.ndarray:
    """Array ``key`` of an open scene file, checked for dtype and number of dimensions."""
    if key not in npz.files:
        raise SceneFileError(f"{path}: no {key!r} array (has {sorted(npz.files)})")
    array = npz[key]
    if array.dtype != dtype or array.ndim != ndim:
        raise SceneFileError(
            f"{path}: {key!r} is {array.dtype} with {array.ndim} dimensions, "
            f"expected {np.dtype(dtype)} with {ndim}"
        )
    return array


def read_scene(path: Path) -> SceneGeometry:
    """Read the scene file at ``path``.

    FileNotFoundError when it does not exist, :class:`SceneFileError` (naming the file) when
    it is not a scene file of :data:`FORMAT_VERSION` or its arrays disagree.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: no scene file (only the synthetic generator writes them, into "
            f"{SCENE_FOLDER}/ of the dataset root)"
        )
    try:
        npz = np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise SceneFileError(f"{path}: not a scene file (.npz): {exc}") from None
    if not isinstance(npz, np.lib.npyio.NpzFile):  # a bare .npy array
        raise SceneFileError(f"{path}: not a scene file (a single array, not an .npz archive)")
    with npz:
        version = int(_field(path, npz, "format_version", np.int64, 0))
        if version != FORMAT_VERSION:
            raise SceneFileError(f"{path}: scene format version {version}, this code reads {FORMAT_VERSION}")
        packed = _field(path, npz, "height_delta", np.uint8, 3)
        if packed.shape[0] != 4:
            raise SceneFileError(f"{path}: 'height_delta' has {packed.shape[0]} byte planes, expected 4")
        height = unpack_height(packed)
        mask = _field(path, npz, "mask", np.bool_, 2)
        if mask.shape != height.shape:
            raise SceneFileError(f"{path}: mask {mask.shape} and height {height.shape} differ in shape")
        rules = GraspRules(**{f.name: float(_field(path, npz, f"rule_{f.name}", np.float64, 0))
                              for f in fields(GraspRules)})
        return SceneGeometry(
            image_id=int(_field(path, npz, "image_id", np.int64, 0)),
            height=height,
            mask=mask,
            rules=rules,
            cpos_flipped=_field(path, npz, "cpos_flipped", np.bool_, 1),
            cneg_flipped=_field(path, npz, "cneg_flipped", np.bool_, 1),
        )


def load_scene(raw_dir: Path, image_id: int) -> SceneGeometry:
    """The scene of image ``image_id`` in the dataset at ``raw_dir`` (generator output or the
    prepared ``data/raw``). Errors as :func:`read_scene`; :class:`SceneFileError` also when the
    file holds another image."""
    path = Path(raw_dir) / scene_relpath(image_id)
    scene = read_scene(path)
    if scene.image_id != image_id:
        raise SceneFileError(f"{path}: holds image {scene.image_id:04d}, not {image_id:04d}")
    return scene


def judge(scene: SceneGeometry, corners: np.ndarray) -> GraspVerdict:
    """The generator's verdict on one rectangle: ``corners`` (4, 2) pixels ``x, y`` in the
    Cornell order (p0->p1 the closing direction), as in a ``cpos``/``cneg`` file.

    Exactly :func:`label_grasp` with the scene's rules: positive or not, and the reason
    (``"ok"``, ``"centre_off_object"``, ...). ValueError for another shape."""
    corners = np.asarray(corners, np.float64)
    if corners.shape != (4, 2):
        raise ValueError(f"image {scene.image_id:04d}: corners must have shape (4, 2), got {corners.shape}")
    return label_grasp(scene.height, scene.mask, corners, scene.rules)
