"""Cornell Grasping Dataset file formats: writers (used by the synthetic generator) and readers.

Conventions (checked on the real files vendored in tests/data/cornell-real, see its SOURCES.md):
- images are 640 x 480; pixel coordinates are ``x`` to the right, ``y`` down;
- a rectangle is 4 corners ``p0..p3``; the edge p0->p1 runs along the gripper's closing
  direction, the plates sit on p1->p2 and p3->p0;
- depth is float32 metres in ``pcdXXXXd.tiff``; point clouds ``pcdXXXX.txt`` are PCD v.7 ASCII
  with ``FIELDS x y z rgb index`` in millimetres, pixel row = index // 640, col = index % 640;
- the depth of a pixel is the Euclidean distance of its point from the sensor,
  ``sqrt(x^2 + y^2 + z^2) / 1000`` m: that is what the Kaggle tiffs hold (ggcnn's conversion;
  checked to float32 precision on pcd0100 against published rows of the real pcd0100.txt).
  The real clouds use a frame with ``x`` forward, ``y`` left, ``z`` up, so ``z`` alone is not
  a depth (it is about -0.12 m at the top right of pcd0100).

Readers raise :class:`CornellFormatError` (a ValueError) whose message begins with the
offending file's path (``<path>: line N: ...`` for a bad line); a missing file is a
FileNotFoundError naming it. Numbers in text files are decimals or NaN (:data:`NAN_SPELLINGS`).
Rectangles are returned as written, and a rectangle that cannot be read as a
:class:`FormatProblem` (:func:`read_rectangle_file`); which of them can be used is the validity
rule of :func:`mmdelm.geometry.rectangle_problem`.
"""

from __future__ import annotations

import csv
import itertools
import logging
import os
import re
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import cv2
import numpy as np
import pandas as pd
import tifffile

from mmdelm.config import DEPTH_SOURCES
from mmdelm.io import atomic_path, write_text

log = logging.getLogger(__name__)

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

    ``depth_m``: (H, W) metres, the quantity :func:`read_depth_tiff` and :func:`read_point_cloud`
    return (the point's distance from the sensor), NaN or <= 0 where the sensor saw nothing
    (those pixels get no point, as in the real release). ``rgb``: (H, W, 3) uint8, packed into
    the ``rgb`` float the way PCL does (0x00RRGGBB reinterpreted as float32).

    Each point lies on its pixel's pinhole ray (fx, fy, cx, cy in pixels) at distance
    ``depth_m``, written in the real files' frame (x forward, y left, z up), so that
    ``read_point_cloud`` returns ``depth_m`` and a reader that took ``z`` as depth fails here
    as it would on the real files.
    """
    h, w = depth_m.shape
    valid = np.isfinite(depth_m) & (depth_m > 0)
    index = np.flatnonzero(valid.ravel())
    rows, cols = np.divmod(index, w)
    range_mm = depth_m.ravel()[index].astype(np.float64) * 1000.0
    # Unit ray in the camera frame (right, down, forward), scaled to the measured distance.
    ray = np.column_stack([(cols - cx) / fx, (rows - cy) / fy, np.ones(index.size)])
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    right, down, forward = (ray * range_mm[:, None]).T
    x_mm, y_mm, z_mm = forward, -right, -down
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
        np.savetxt(fh, table, fmt=["%.4f", "%.4f", "%.4f", "%.9g", "%d"], delimiter=" ")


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
        # z.txt is split on whitespace: an empty or spaced field would shift the columns.
        for name, value in (("description", description), ("background", background)):
            if not value or any(c.isspace() for c in value):
                raise ValueError(f"{path}: {name} {value!r} must be non-empty without spaces")
        lines.append(f"{image_id:04d} {object_id} {description} {background}\n")
    write_text(path, "".join(lines))


def write_background_mapping(path: PathLike, mapping: Sequence[tuple[int, str]]) -> None:
    """Write ``backgroundMapping.txt``: ``pcdXXXXr.png <background>r.png`` per image."""
    write_text(path, "".join(f"{stem(i)}r.png {bg}r.png\n" for i, bg in mapping))


# --------------------------------------------------------------------------------------------
# errors
# --------------------------------------------------------------------------------------------


class CornellFormatError(ValueError):
    """A Cornell file is missing a part, malformed or inconsistent.

    The message always begins with the offending file's path, then says what is wrong.
    """


class MissingDepthError(CornellFormatError):
    """A sample has neither ``pcdXXXXd.tiff`` nor ``pcdXXXX.txt`` (or not the requested one)."""


def _fail(path: PathLike, problem: str) -> CornellFormatError:
    """Build the error for ``path`` so that every message has the same ``<path>: <problem>`` shape."""
    return CornellFormatError(f"{path}: {problem}")


def _require_file(path: PathLike) -> Path:
    """``path`` as a Path; FileNotFoundError naming it when it is not an existing file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    return path


def _read_text(path: Path) -> str:
    """Whole text file; ``utf-8-sig`` so a BOM written by a Windows editor is not a parse error."""
    try:
        return path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise _fail(path, f"not a text file ({exc.reason} at byte {exc.start})") from None


# --------------------------------------------------------------------------------------------
# numbers and rectangles
# --------------------------------------------------------------------------------------------

#: How the data files spell a missing value: PCL writes ``nan``, the rectangle files ``NaN``.
NAN_SPELLINGS = ("nan", "NaN", "NAN")
# A decimal number (optional sign, digits with an optional fraction, optional exponent) or NaN:
# stricter than float(), which also takes '3_00', 'inf', 'infinity' and non-ASCII digits.
_NUMBER = re.compile(
    rb"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|" + b"|".join(s.encode() for s in NAN_SPELLINGS)
)


def _line_problem(raw: bytes, tokens: list[bytes], expected: int, names: str) -> str | None:
    """Why the data line ``raw`` (split into ``tokens``) is not ``expected`` numbers named
    ``names`` (e.g. ``'x y'``); None when it is."""
    try:
        shown = raw.decode("utf-8").strip()
    except UnicodeDecodeError as exc:
        shown = raw.decode("utf-8", "backslashreplace").strip()
        return f"not UTF-8 text ({exc.reason} at byte {exc.start + 1} of the line): {shown!r}"
    if len(tokens) != expected:
        return f"expected {expected} values {names}, got {len(tokens)}: {shown!r}"
    for token in tokens:
        if not _NUMBER.fullmatch(token):
            return f"{token.decode()!r} is not a number (a decimal like -12.5 or 1e3, or NaN) in {shown!r}"
    return None


def _data_lines(lines: Iterable[bytes], first: int) -> Iterator[tuple[int, bytes, list[bytes]]]:
    """(1-based line number, line, its whitespace-separated tokens) of every non-blank line;
    ``first``: the number of the first line."""
    for number, raw in enumerate(lines, start=first):
        tokens = raw.split()  # ASCII whitespace: a non-ASCII space is not a separator
        if tokens:
            yield number, raw, tokens


#: Kinds of :class:`FormatProblem`: a line that is not two numbers, and a last rectangle of
#: fewer than 4 corner lines.
FORMAT_PROBLEM_KINDS = ("malformed_line", "incomplete")
_CORNERS = 4


@dataclass(frozen=True)
class FormatProblem:
    """A rectangle of a ``cpos``/``cneg`` file that cannot be read: the 1-based ``line`` at
    fault, the ``kind`` (one of :data:`FORMAT_PROBLEM_KINDS`) and what is wrong (``detail``)."""

    line: int
    kind: str
    detail: str


@dataclass(frozen=True)
class RectangleFile:
    """What a ``cpos``/``cneg`` file holds, in file order: ``corners`` (R, 4, 2) float64
    ``x, y`` pixels as written and ``lines`` (R,) int64 the line of each one's first corner,
    for the rectangles that could be read; ``problems`` one per rectangle that could not."""

    corners: np.ndarray
    lines: np.ndarray
    problems: tuple[FormatProblem, ...]

    def __len__(self) -> int:
        """Rectangles in the file, the unreadable ones included."""
        return len(self.lines) + len(self.problems)

    @classmethod
    def empty(cls) -> "RectangleFile":
        return cls(np.zeros((0, _CORNERS, 2), dtype=np.float64), np.zeros(0, dtype=np.int64), ())


def _rectangle_problem(group: list[tuple[int, bytes, list[bytes]]]) -> FormatProblem | None:
    """The problem of one rectangle's (at most 4) corner lines, the first bad line's; None if readable."""
    for number, raw, tokens in group:
        detail = _line_problem(raw, tokens, 2, "'x y'")
        if detail is not None:
            return FormatProblem(number, "malformed_line", detail)
    if len(group) < _CORNERS:
        return FormatProblem(
            group[0][0], "incomplete",
            f"incomplete rectangle: the file ends after {len(group)} of its {_CORNERS} corner lines",
        )
    return None


def read_rectangle_file(path: PathLike) -> RectangleFile:
    """Read a ``cpos``/``cneg`` file: every 4 non-blank lines ``x y`` are one rectangle.

    Accepts LF, CRLF and mixed line endings (the real pcd0312cpos.txt mixes them), a UTF-8
    BOM, trailing spaces and blank lines; an empty file holds no rectangle. Numbers are
    decimals or NaN (the ``NaN`` rectangles of some releases are returned as written: whether
    a rectangle can be used is the validity rule of
    :func:`mmdelm.geometry.rectangle_problem`). A line that is not two numbers spoils
    its own rectangle only, and so does a last rectangle of fewer than 4 lines: each is a
    :class:`FormatProblem` naming its line, for the caller to skip or raise.
    """
    path = _require_file(path)
    data = path.read_bytes().removeprefix(b"\xef\xbb\xbf")
    # bytes.splitlines() splits at \n, \r\n and a lone \r only: the line numbers an editor shows.
    lines = list(_data_lines(data.splitlines(), 1))
    values: list[list[tuple[float, float]]] = []
    numbers: list[int] = []
    problems: list[FormatProblem] = []
    for start in range(0, len(lines), _CORNERS):
        group = lines[start : start + _CORNERS]
        problem = _rectangle_problem(group)
        if problem is not None:
            problems.append(problem)
            continue
        values.append([(float(tokens[0]), float(tokens[1])) for _, _, tokens in group])
        numbers.append(group[0][0])
    corners = np.asarray(values, dtype=np.float64).reshape(-1, _CORNERS, 2)
    return RectangleFile(corners, np.asarray(numbers, dtype=np.int64), tuple(problems))


def read_rectangles_with_lines(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """The corners (R, 4, 2) and first-corner lines (R,) of :func:`read_rectangle_file`, strictly:
    CornellFormatError ``<path>: line N: ...`` at the first rectangle that cannot be read."""
    rectangles = read_rectangle_file(path)
    if rectangles.problems:
        first = rectangles.problems[0]
        raise _fail(path, f"line {first.line}: {first.detail}")
    return rectangles.corners, rectangles.lines


def read_rectangles(path: PathLike) -> np.ndarray:
    """The (R, 4, 2) float64 corners of :func:`read_rectangles_with_lines`, without line numbers."""
    return read_rectangles_with_lines(path)[0]


# --------------------------------------------------------------------------------------------
# RGB
# --------------------------------------------------------------------------------------------

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _check_png_chunks(path: Path, data: bytes) -> None:
    """Walk the PNG chunk list up to ``IEND``.

    Decoders are lenient with truncated files (libpng may hand back a partly grey image with
    only a warning), so completeness is checked on the container itself: every chunk must fit
    in the file and the last one must be ``IEND``.
    """
    if not data.startswith(_PNG_SIGNATURE):
        raise _fail(path, "not a PNG file (bad signature)")
    pos = len(_PNG_SIGNATURE)
    while True:
        if pos + 8 > len(data):
            raise _fail(path, f"truncated PNG: file ends at byte {len(data)} before the IEND chunk")
        length = int.from_bytes(data[pos : pos + 4], "big")
        kind = data[pos + 4 : pos + 8]
        end = pos + 12 + length  # length, type, data, CRC
        if end > len(data):
            raise _fail(
                path,
                f"truncated PNG: chunk {kind!r} at byte {pos} needs {end} bytes, file has {len(data)}"
                " (no IEND chunk)",
            )
        if kind == b"IEND":
            return
        pos = end


def read_rgb(path: PathLike) -> np.ndarray:
    """Read ``pcdXXXXr.png``: (H, W, 3) uint8 in RGB order (OpenCV's BGR is swapped here)."""
    path = _require_file(path)
    data = path.read_bytes()
    _check_png_chunks(path, data)
    # imdecode on the bytes already read: one read, and non-ASCII paths work on every platform.
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise _fail(path, "corrupt PNG: OpenCV could not decode it")
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise _fail(path, f"expected an 8-bit 3-channel colour PNG, got shape {image.shape} {image.dtype}")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


# --------------------------------------------------------------------------------------------
# depth
# --------------------------------------------------------------------------------------------


def read_depth_tiff(path: PathLike) -> np.ndarray:
    """Read ``pcdXXXXd.tiff`` (Kaggle re-release): (H, W) float32 metres.

    The Kaggle files hold the Euclidean distance of each pixel's point from the sensor
    (ggcnn's ``DepthImage.from_pcd``), already inpainted: no NaN. NaN or <= 0 values, if a
    file has them, are returned as they are (missing pixels for :func:`fill_missing_depth`).
    """
    path = _require_file(path)
    try:
        depth = tifffile.imread(path)
    except Exception as exc:  # tifffile raises many types (TiffFileError, ValueError, struct.error ...)
        raise _fail(path, f"unreadable TIFF ({type(exc).__name__}: {exc})") from None
    depth = np.asarray(depth)
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[:, :, 0]
    if depth.ndim != 2:
        raise _fail(path, f"expected a single-channel depth image, got shape {depth.shape}")
    if depth.dtype.kind != "f":
        # An integer TIFF would most likely be millimetres; guessing the unit silently is worse
        # than refusing.
        raise _fail(path, f"expected float depth in metres, got dtype {depth.dtype}")
    return depth.astype(np.float32, copy=False)


# PCD header keywords in the order of the v.7 spec; VERSION is optional (Cornell omits it).
_PCD_KEYWORDS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")
_PCD_MAX_HEADER_LINES = 64


def _read_pcd_header(path: Path, fh: BinaryIO) -> tuple[dict[str, list[str]], int]:
    """Read header lines up to and including ``DATA``; ``fh`` is left at the first data row.

    Returns keyword -> its values, and the 1-based line number of the first data row. Strict:
    unknown or repeated keywords are errors, because a header we do not understand means
    columns we might misread.
    """
    header: dict[str, list[str]] = {}
    for number in range(1, _PCD_MAX_HEADER_LINES + 1):
        raw = fh.readline()
        if not raw:
            raise _fail(path, "PCD header has no DATA line (file ended in the header)")
        try:
            line = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            raise _fail(path, f"PCD header line {number} is not ASCII") from None
        if not line or line.startswith("#"):
            continue
        keyword, *values = line.split()
        if keyword[0] in "+-.0123456789n":
            # A number where a keyword should be: the data started without a DATA line.
            raise _fail(path, f"PCD header has no DATA line (line {number} is already a data row)")
        if keyword not in _PCD_KEYWORDS:
            raise _fail(path, f"PCD header line {number}: unknown keyword {keyword!r} before DATA")
        if keyword in header:
            raise _fail(path, f"PCD header line {number}: {keyword} given twice")
        header[keyword] = values
        if keyword == "DATA":
            return header, number + 1
    raise _fail(path, f"PCD header has no DATA line in its first {_PCD_MAX_HEADER_LINES} lines")


def _header_int(path: Path, header: dict[str, list[str]], key: str) -> int | None:
    """Single non-negative integer header value, None when the keyword is absent."""
    if key not in header:
        return None
    values = header[key]
    if len(values) != 1 or not values[0].isdigit():
        raise _fail(path, f"PCD header: {key} must be one non-negative integer, got {' '.join(values)!r}")
    return int(values[0])


def _check_pcd_header(path: Path, header: dict[str, list[str]]) -> tuple[list[str], int]:
    """Validate a parsed header; return the field names and the declared point count."""
    fields = header.get("FIELDS")
    if not fields:
        raise _fail(path, "PCD header has no FIELDS line")
    missing = [f for f in ("x", "y", "z", "index") if f not in fields]
    if missing:
        raise _fail(path, f"PCD header: FIELDS {' '.join(fields)!r} lacks {', '.join(missing)}")
    if len(set(fields)) != len(fields):
        raise _fail(path, f"PCD header: FIELDS {' '.join(fields)!r} repeats a name")
    for key in ("SIZE", "TYPE", "COUNT"):
        if key in header and len(header[key]) != len(fields):
            raise _fail(path, f"PCD header: {key} has {len(header[key])} entries for {len(fields)} FIELDS")
    if any(c != "1" for c in header.get("COUNT", [])):
        # COUNT > 1 would spread one field over several columns; Cornell never does that.
        raise _fail(path, f"PCD header: COUNT {' '.join(header['COUNT'])!r} not supported (all must be 1)")
    data = header["DATA"]
    if data != ["ascii"]:
        raise _fail(path, f"PCD header: DATA {' '.join(data)!r} not supported (only 'ascii')")
    points = _header_int(path, header, "POINTS")
    if points is None:
        raise _fail(path, "PCD header has no POINTS line")
    width, height = _header_int(path, header, "WIDTH"), _header_int(path, header, "HEIGHT")
    if width is not None and height is not None and width * height != points:
        raise _fail(path, f"PCD header: WIDTH {width} x HEIGHT {height} != POINTS {points}")
    return fields, points


@dataclass(frozen=True)
class _PcdData:
    """Where a point cloud's data rows are: the open file, the byte offset and the 1-based line
    number of the first one, and the FIELDS they hold."""

    path: Path
    fh: BinaryIO
    offset: int
    first_line: int
    fields: list[str]

    def lines(self) -> Iterator[tuple[int, bytes, list[bytes]]]:
        """(line number, line, tokens) of every non-blank data row, from the first."""
        self.fh.seek(self.offset)
        # splitlines(), as pandas, also ends a line at a lone \r
        return _data_lines(self.fh.read().splitlines(), self.first_line)

    def line_of(self, row: int) -> int:
        """Line number of the 0-based data row ``row`` (blank lines are not rows)."""
        number, _, _ = next(itertools.islice(self.lines(), row, None))
        return number


def _parse_pcd_rows(data: _PcdData) -> np.ndarray:
    """The data rows parsed line by line: the definition of a valid row (as many numbers as
    FIELDS, each a decimal or NaN); CornellFormatError naming the first line that is not."""
    rows = []
    for number, raw, tokens in data.lines():
        problem = _line_problem(raw, tokens, len(data.fields), repr(" ".join(data.fields)))
        if problem is not None:
            raise _fail(data.path, f"line {number}: {problem}")
        rows.append([float(t) for t in tokens])
    return np.asarray(rows, dtype=np.float64).reshape(-1, len(data.fields))


def _read_pcd_rows(data: _PcdData) -> np.ndarray:
    """Data rows as an (N, n_fields) float64 table, by :func:`_parse_pcd_rows`'s rule.

    Fast path: pandas' C parser (about 200 MB/s; ``\\s+`` absorbs trailing spaces and CRLF,
    only :data:`NAN_SPELLINGS` are NaN, so a short row fails too; no quoting). Where it fails,
    or its result may hide a row the rule refuses (a wrong column count, an ``inf``, which it
    accepts), the rows are parsed again line by line, which names the line.
    """
    data.fh.seek(data.offset)
    try:
        table = pd.read_csv(data.fh, sep=r"\s+", header=None, engine="c", dtype=np.float64,
                            keep_default_na=False, na_values=list(NAN_SPELLINGS), quoting=csv.QUOTE_NONE)
    except pd.errors.EmptyDataError:
        return np.empty((0, len(data.fields)), dtype=np.float64)
    except (ValueError, pd.errors.ParserError):  # UnicodeDecodeError is a ValueError
        return _parse_pcd_rows(data)
    values = table.to_numpy()
    if values.shape[1] != len(data.fields) or np.isinf(values).any():
        return _parse_pcd_rows(data)
    return values


def read_point_cloud(path: PathLike, height: int = IMAGE_HEIGHT, width: int = IMAGE_WIDTH) -> np.ndarray:
    """Read ``pcdXXXX.txt`` (PCD v.7 ASCII, millimetres) into an (H, W) float32 depth map in metres.

    The depth of a pixel is the point's Euclidean distance from the sensor,
    ``sqrt(x^2 + y^2 + z^2) / 1000``, NaN where no point (or a NaN/zero point) falls. This is
    what the Kaggle ``pcdXXXXd.tiff`` files hold, to float32 precision (checked on pcd0100: the
    tiff equals the norm of the published pcd0100.txt rows). It is NOT ``z``: the real files use
    a frame with ``x`` forward (x ~ 1900 mm, z ~ -120 mm near the top right of pcd0100), so ``z``
    alone would be a height, often negative.

    Pixel of a point: row = index // width, col = index % width. If several points share an
    index the last one wins (as in ggcnn's loader) and a warning counts them. A data row that
    is not as many numbers as FIELDS, or whose index is not a pixel, is a CornellFormatError
    naming its line.
    """
    path = _require_file(path)
    with open(path, "rb") as fh:
        header, first_line = _read_pcd_header(path, fh)
        fields, points = _check_pcd_header(path, header)
        data = _PcdData(path, fh, fh.tell(), first_line, fields)
        table = _read_pcd_rows(data)
        if len(table) != points:
            raise _fail(path, f"PCD header says POINTS {points} but the file holds {len(table)} data rows")
        index_int = _pixel_indices(data, table[:, fields.index("index")], height * width)
    xyz = table[:, [fields.index("x"), fields.index("y"), fields.index("z")]]
    depth = np.full(height * width, np.nan, dtype=np.float32)
    range_m = np.sqrt(np.einsum("ij,ij->i", xyz, xyz)) / 1000.0
    # NaN, 0 (a point at the sensor) and a range beyond float32 (from a row like 1e300) are "no measurement"
    range_m[~((range_m > 0) & (range_m <= np.finfo(np.float32).max))] = np.nan
    depth[index_int] = range_m
    return depth.reshape(height, width)


def _pixel_indices(data: _PcdData, index: np.ndarray, n_pixels: int) -> np.ndarray:
    """Check the ``index`` column: integers in [0, n_pixels); warn about duplicates.

    An error names the line of the first offending row (found by a second pass over the file).
    """
    def fail(bad: np.ndarray, problem: str) -> CornellFormatError:
        count = int(bad.sum())
        more = f" ({count} such rows)" if count > 1 else ""
        return _fail(data.path, f"line {data.line_of(int(np.flatnonzero(bad)[0]))}: {problem}{more}")

    missing = np.isnan(index)
    if missing.any():
        raise fail(missing, "point index is NaN")
    fractional = index != np.floor(index)
    if fractional.any():
        raise fail(fractional, f"point index {float(index[fractional][0]):g} is not an integer")
    out = (index < 0) | (index >= n_pixels)
    if out.any():
        raise fail(out, f"point index {float(index[out][0]):g} outside [0, {n_pixels}) (wrong image size?)")
    index_int = index.astype(np.int64)
    # bincount, not np.unique: a linear pass instead of a sort/hash (0.1 s on 250k points).
    duplicates = index_int.size - int(np.count_nonzero(np.bincount(index_int, minlength=n_pixels)))
    if duplicates:
        log.warning(
            "%s: %d point(s) share a pixel index with an earlier point; the last one is kept", data.path, duplicates
        )
    return index_int


# cv2.inpaint's Telea mode misbehaves on float images with values around 1 (in this cv2 5.1 it
# returned -0.8..3.6 m for a 0.8..2.0 m scene); Navier-Stokes is fine there, but both behave at
# the scale of millimetres. Depth is therefore rescaled so the median valid value is 1000.
_INPAINT_TARGET_MEDIAN = 1000.0
_INPAINT_RADIUS_PX = 3


def fill_missing_depth(depth: np.ndarray) -> np.ndarray:
    """Fill missing pixels (NaN, inf or <= 0) of an (H, W) depth map by inpainting.

    Returns a new (H, W) float32 array in the input's unit with no missing pixel left.
    Uses ``cv2.inpaint`` (Navier-Stokes, radius 3 px) on a copy rescaled to a median of 1000,
    then clips the filled pixels to the range of the valid ones, so an overshoot can never
    create a non-positive depth. Valid pixels are returned unchanged. All-missing: ValueError.
    """
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"expected an (H, W) depth map, got shape {depth.shape}")
    missing = ~(np.isfinite(depth) & (depth > 0))
    if not missing.any():
        return depth.copy()
    valid = depth[~missing]
    if valid.size == 0:
        raise ValueError(f"depth map {depth.shape} has no valid pixel to inpaint from")
    scale = _INPAINT_TARGET_MEDIAN / float(np.median(valid))
    scaled = np.where(missing, 0.0, depth * scale).astype(np.float32)
    filled = cv2.inpaint(scaled, missing.astype(np.uint8), _INPAINT_RADIUS_PX, cv2.INPAINT_NS)
    filled = np.clip(filled / scale, valid.min(), valid.max()).astype(np.float32)
    out = depth.copy()
    out[missing] = filled[missing]
    return out


def point_cloud_points(path: PathLike) -> int:
    """The POINTS of a PCD file's header, read without its data rows (to bound a read)."""
    path = _require_file(path)
    with open(path, "rb") as fh:
        header, _ = _read_pcd_header(path, fh)
    return _check_pcd_header(path, header)[1]


# --------------------------------------------------------------------------------------------
# samples
# --------------------------------------------------------------------------------------------

_RGB_NAME = re.compile(r"pcd(\d{4,})r\.png")


@dataclass(frozen=True)
class SampleFiles:
    """Files of one image; a companion file that does not exist is None."""

    image_id: int
    rgb: Path
    depth_tiff: Path | None
    point_cloud: Path | None
    cpos: Path | None
    cneg: Path | None


@dataclass(frozen=True)
class Sample:
    """One loaded image.

    rgb (H, W, 3) uint8; depth (H, W) float32 metres (missing pixels filled unless
    ``fill_depth=False``, None when the sample has no depth); positives (P, 4, 2) and
    negatives (Q, 4, 2) float64 corners in pixels, as written (see
    :func:`read_rectangle_file`); positive_lines (P,) and negative_lines (Q,) the line of
    each rectangle's first corner in its ``cpos``/``cneg`` file; positive_problems and
    negative_problems the rectangles of those files that could not be read.
    """

    image_id: int
    rgb: np.ndarray
    depth: np.ndarray | None
    positives: np.ndarray
    negatives: np.ndarray
    positive_lines: np.ndarray
    negative_lines: np.ndarray
    positive_problems: tuple[FormatProblem, ...]
    negative_problems: tuple[FormatProblem, ...]


def _companion(rgb: Path, suffix: str) -> Path:
    """``pcd0100r.png`` + ``cpos.txt`` -> ``pcd0100cpos.txt`` in the same folder."""
    return rgb.with_name(rgb.name[: -len("r.png")] + suffix)


def _existing(path: Path) -> Path | None:
    return path if path.is_file() else None


def find_samples(root: PathLike) -> list[SampleFiles]:
    """Every ``pcdXXXXr.png`` under ``root`` at any depth, sorted by image id.

    Works for the original layout (folders 01..10), a flat folder, or any nesting; companion
    files are looked up beside the PNG. Background images (``pcdb_XXXXr.png``) and hidden
    temporaries of atomic writes (``.pcd0100r.*.tmp.png``) do not match. A duplicate image id
    raises CornellFormatError naming both paths.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such folder")
    found: dict[int, SampleFiles] = {}
    for rgb in sorted(root.rglob("pcd*r.png")):
        match = _RGB_NAME.fullmatch(rgb.name)
        if match is None or not rgb.is_file():
            continue
        image_id = int(match.group(1))
        if image_id in found:
            raise _fail(rgb, f"duplicate image id {image_id:04d}: also {found[image_id].rgb}")
        found[image_id] = SampleFiles(
            image_id=image_id,
            rgb=rgb,
            depth_tiff=_existing(_companion(rgb, "d.tiff")),
            point_cloud=_existing(_companion(rgb, ".txt")),
            cpos=_existing(_companion(rgb, "cpos.txt")),
            cneg=_existing(_companion(rgb, "cneg.txt")),
        )
    if not found:
        log.warning("%s: no pcdXXXXr.png image found", root)
    return [found[i] for i in sorted(found)]




def _depth_path(files: SampleFiles, depth_source: str) -> Path | None:
    """The depth file to read for ``depth_source``, None if that file is absent."""
    if depth_source == "tiff":
        return files.depth_tiff
    if depth_source == "pcd":
        return files.point_cloud
    return files.depth_tiff or files.point_cloud


def _expected_depth_files(files: SampleFiles, depth_source: str) -> list[Path]:
    names = {"tiff": ["d.tiff"], "pcd": [".txt"], "auto": ["d.tiff", ".txt"]}[depth_source]
    return [_companion(files.rgb, suffix) for suffix in names]


def read_sample_rectangles(files: SampleFiles) -> tuple[RectangleFile, RectangleFile]:
    """The sample's positive (``cpos``) and negative (``cneg``) rectangles; an absent file has none."""
    def read(path: Path | None) -> RectangleFile:
        return RectangleFile.empty() if path is None else read_rectangle_file(path)

    return read(files.cpos), read(files.cneg)


def load_sample(
    files: SampleFiles,
    depth_source: str = "auto",
    require_depth: bool = False,
    fill_depth: bool = True,
) -> Sample:
    """Load one sample's image, depth and rectangles.

    ``depth_source``: "auto" (the tiff if present, else the point cloud), "tiff" or "pcd".
    Without the chosen depth file: MissingDepthError if ``require_depth``, else depth None.
    An absent cpos/cneg file means zero rectangles of that class; a rectangle that cannot be
    read is returned as a :class:`FormatProblem`, not raised. The depth map must have the
    RGB image's (H, W); the point cloud is read at that size.
    """
    if depth_source not in DEPTH_SOURCES:
        raise ValueError(f"depth_source must be one of {DEPTH_SOURCES}, got {depth_source!r}")
    rgb = read_rgb(files.rgb)
    height, width = rgb.shape[:2]
    depth_path = _depth_path(files, depth_source)
    depth: np.ndarray | None = None
    if depth_path is None:
        expected = _expected_depth_files(files, depth_source)
        if require_depth:
            raise MissingDepthError(
                f"{expected[0]}: image {files.image_id:04d} has no depth "
                f"(none of {', '.join(str(p) for p in expected)} exists)"
            )
    else:
        if depth_path == files.depth_tiff:
            depth = read_depth_tiff(depth_path)
        else:
            depth = read_point_cloud(depth_path, height=height, width=width)
        if depth.shape != (height, width):
            raise _fail(depth_path, f"depth shape {depth.shape} != RGB shape {(height, width)} of {files.rgb}")
        if fill_depth:
            try:
                depth = fill_missing_depth(depth)
            except ValueError:
                raise _fail(depth_path, "depth map has no valid pixel") from None
    positives, negatives = read_sample_rectangles(files)
    return Sample(files.image_id, rgb, depth, positives.corners, negatives.corners, positives.lines,
                  negatives.lines, positives.problems, negatives.problems)


# --------------------------------------------------------------------------------------------
# processedData: z.txt, backgroundMapping.txt
# --------------------------------------------------------------------------------------------

_Z_COLUMNS = ("image_id", "object_id", "description", "background")


def _content_lines(path: Path) -> list[tuple[int, str]]:
    """(line number, text) of every line up to the last non-blank one.

    Trailing blank lines are tolerated; a blank line in the middle is kept (and rejected by the
    callers) because in z.txt the line number IS the rectangle number.
    """
    lines = _read_text(path).splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise _fail(path, "empty file")
    return list(enumerate(lines, start=1))


def _parse_id(path: Path, number: int, token: str, what: str) -> int:
    if not token.isdigit():
        raise _fail(path, f"line {number}: {what} {token!r} is not a non-negative integer")
    return int(token)


def read_z_txt(path: PathLike) -> pd.DataFrame:
    """Read ``z.txt``: one row per line (= per labelled rectangle of the 7037-rectangle release).

    Columns: image_id (int64), object_id (int64), description (str), background (str, e.g.
    ``pcdb_0002``). The source path is kept in ``df.attrs["source"]`` for later messages.
    """
    path = _require_file(path)
    rows = []
    for number, line in _content_lines(path):
        tokens = line.split()
        if len(tokens) != 4:
            raise _fail(
                path,
                f"line {number}: expected 4 fields '<image id> <object id> <description> <background>', "
                f"got {len(tokens)}: {line.strip()!r}",
            )
        image_id = _parse_id(path, number, tokens[0], "image id")
        object_id = _parse_id(path, number, tokens[1], "object id")
        rows.append((image_id, object_id, tokens[2], tokens[3]))
    z = pd.DataFrame(rows, columns=list(_Z_COLUMNS))
    z = z.astype({"image_id": np.int64, "object_id": np.int64, "description": str, "background": str})
    z.attrs["source"] = str(path)
    return z


def image_objects(z: pd.DataFrame) -> dict[int, int]:
    """Image id -> object id from a :func:`read_z_txt` table; an image with two objects is an error."""
    source = z.attrs.get("source", "<z table>")
    pairs = z[["image_id", "object_id"]].drop_duplicates()
    counts = pairs["image_id"].value_counts()
    conflicts = counts[counts > 1].index
    if len(conflicts):
        first = int(sorted(conflicts)[0])
        objects = sorted(int(o) for o in pairs.loc[pairs["image_id"] == first, "object_id"])
        raise CornellFormatError(
            f"{source}: {len(conflicts)} image(s) map to several objects, e.g. image {first:04d} -> {objects}"
        )
    return {int(i): int(o) for i, o in zip(pairs["image_id"], pairs["object_id"])}


_MAPPING_IMAGE = re.compile(r"pcd(\d{4,})r\.png")
_MAPPING_BACKGROUND = re.compile(r"(\S+)r\.png")


def read_background_mapping(path: PathLike) -> dict[int, str]:
    """Read ``backgroundMapping.txt`` (``pcd0000r.png pcdb_0002r.png`` per line): image id -> ``pcdb_0002``."""
    path = _require_file(path)
    mapping: dict[int, str] = {}
    for number, line in _content_lines(path):
        tokens = line.split()
        image = _MAPPING_IMAGE.fullmatch(tokens[0]) if len(tokens) == 2 else None
        background = _MAPPING_BACKGROUND.fullmatch(tokens[1]) if image else None
        if background is None:
            raise _fail(path, f"line {number}: expected 'pcdXXXXr.png <background>r.png', got {line.strip()!r}")
        image_id = int(image.group(1))
        if image_id in mapping:
            raise _fail(path, f"line {number}: image {image_id:04d} mapped twice")
        mapping[image_id] = background.group(1)
    return mapping
