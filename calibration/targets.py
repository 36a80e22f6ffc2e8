"""Calibration targets: chessboards, ChArUco boards and circle grids.

A target knows its geometry (object points in metres, in the board frame), its compact spec
string, and how to draw itself (a texture for the synthetic renderer, a printable PNG/PDF).

Board frame (docs/conventions.md, "Boards"): x along the first count, y along the second,
z = 0 on the board and pointing into it. Chessboards are counted in **inner corners**
(``chessboard:9x6:25mm`` has 9 x 6 inner corners, the first corner at the origin); ChArUco boards
[2]_ in **squares** (``charuco:5x7:40mm:30mm:DICT_5X5_100[:legacy]``, origin at the outer corner of
the board, as ``cv2.aruco.CharucoBoard``); circle grids in circles
(``circles:4x11:20mm``, ``acircles:4x11:20mm``, OpenCV's [1]_ ``findCirclesGrid`` layouts).

Examples
--------
>>> b = parse_board("chessboard:9x6:25mm")
>>> b.object_points().shape, b.spec
((54, 3), 'chessboard:9x6:25mm')
>>> parse_board("charuco:4x5:54mm:40.5mm:DICT_4X4_1000:inverted").n_corners
12

References
----------
.. [1] OpenCV, "Camera calibration with OpenCV" and "Detection of ChArUco Boards" tutorials,
   docs.opencv.org 4.x / 5.x (object point layouts of findChessboardCorners, findCirclesGrid and
   CharucoBoard).
.. [2] S. Garrido-Jurado et al., "Automatic generation and detection of highly reliable fiducial
   markers under occlusion", Pattern Recognition 47(6), 2014 (ArUco).
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar, cast

import numpy as np
from numpy.typing import NDArray

from camoptics.optics.units import format_length, parse_length

__all__ = [
    "Board",
    "Charuco",
    "Chessboard",
    "CircleGrid",
    "Texture",
    "board_from_dict",
    "parse_board",
    "render_board_image",
    "save_board_figure",
]


def _mm(metres: float) -> str:
    """A length as a compact spec token: ``0.025 -> '25mm'``."""
    return f"{metres * 1e3:.6g}mm"


#: The most points a board may have along a side: far beyond any printed target (OpenCV's own
#: samples use 9 x 6; a 1000 x 1000 board of 1 mm squares is a metre wide), and a bound on the
#: object points a spec can ask for (a 100000 x 100000 spec would be 10^10 of them).
MAX_COUNT = 1000


def _check_counts(what: str, a: int, b: int) -> None:
    if a > MAX_COUNT or b > MAX_COUNT:
        raise ValueError(f"expected at most {MAX_COUNT} {what} along a side, got {a}x{b}")


def _round_lengths(obj: object, *names: str) -> None:
    """Round lengths to 1 pm so that specs and files written in other units compare equal."""
    for n in names:
        object.__setattr__(obj, n, round(float(getattr(obj, n)), 12))


@dataclass(frozen=True)
class Texture:
    """A raster drawing of a board with the map from board metres to texture pixels.

    Attributes
    ----------
    image : ndarray, shape (H, W), uint8
        The drawing, 0 = black, 255 = white (already inverted for an inverted board).
    origin_px : tuple of float
        Texture pixel coordinates ``(u, v)`` of the board-frame origin (pixel-centre convention:
        the centre of the top-left texture pixel is (0, 0)).
    px_per_m : float
        Texture pixels per metre on the board.
    """

    image: NDArray[np.uint8]
    origin_px: tuple[float, float]
    px_per_m: float

    def board_to_texture(self, xy_board_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """Board-frame points ``(..., 2)`` in metres to texture pixel coordinates ``(..., 2)``."""
        xy = np.asarray(xy_board_m, dtype=np.float64)
        return xy * self.px_per_m + np.asarray(self.origin_px)


@dataclass(frozen=True)
class _BoardBase:
    inverted: bool = field(default=False, kw_only=True)

    kind: ClassVar[str] = ""

    # -- what every board provides -------------------------------------------------------------
    def object_points(self) -> NDArray[np.float64]:
        """All detectable points of the board, ``(N, 3)`` in metres in the board frame."""
        raise NotImplementedError

    @property
    def n_corners(self) -> int:
        """Number of detectable points."""
        return int(self.object_points().shape[0])

    @property
    def spec(self) -> str:
        """The compact spec string (``parse_board(b.spec) == b``)."""
        raise NotImplementedError

    @property
    def size_m(self) -> tuple[float, float]:
        """Printed pattern size (width, height) in metres, without margin."""
        raise NotImplementedError

    def texture(self, px_per_unit: int = 64, margin_units: float = 1.0) -> Texture:
        """Draw the board (see :class:`Texture`); ``px_per_unit`` pixels per square/spacing."""
        raise NotImplementedError

    def with_size(self, columns: int, rows: int) -> _BoardBase:
        """The same board with other counts (used by the wrong-size diagnosis)."""
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON description (``board_from_dict`` inverts it)."""
        raise NotImplementedError

    def __str__(self) -> str:
        return self.spec


@dataclass(frozen=True)
class Chessboard(_BoardBase):
    """A chessboard counted in inner corners.

    Parameters
    ----------
    columns, rows : int
        Inner corners along board x and y (OpenCV's ``patternSize = (columns, rows)``).
    square_m : float
        Side of one square, metres.
    inverted : bool
        Printed white on black (the margin is black).
    """

    columns: int = 9
    rows: int = 6
    square_m: float = 0.025

    kind: ClassVar[str] = "chessboard"

    def __post_init__(self) -> None:
        _round_lengths(self, "square_m")
        if self.columns < 2 or self.rows < 2:
            raise ValueError(
                f"chessboard needs at least 2x2 inner corners, got {self.columns}x{self.rows}"
            )
        _check_counts("chessboard inner corners", self.columns, self.rows)
        if not (self.square_m > 0 and math.isfinite(self.square_m)):
            raise ValueError(
                f"square size must be a positive length in metres, got {self.square_m}"
            )

    @property
    def pattern_size(self) -> tuple[int, int]:
        """OpenCV's ``patternSize`` (points per row, points per column)."""
        return (self.columns, self.rows)

    def object_points(self) -> NDArray[np.float64]:
        """Inner corners in OpenCV's order (rows of ``columns`` points), ``(N, 3)`` metres."""
        j, i = np.mgrid[0 : self.rows, 0 : self.columns]
        pts = np.stack([i.ravel(), j.ravel(), np.zeros(i.size)], axis=1).astype(np.float64)
        return pts * self.square_m

    @property
    def spec(self) -> str:
        """The compact spec string (``chessboard:9x6:25mm``)."""
        s = f"chessboard:{self.columns}x{self.rows}:{_mm(self.square_m)}"
        return s + (":inverted" if self.inverted else "")

    @property
    def size_m(self) -> tuple[float, float]:
        """Board extent (width, height) in metres."""
        return ((self.columns + 1) * self.square_m, (self.rows + 1) * self.square_m)

    def texture(self, px_per_unit: int = 64, margin_units: float = 1.0) -> Texture:
        """The board's printable texture."""
        p = int(px_per_unit)
        margin = round(margin_units * p)
        nx, ny = self.columns + 1, self.rows + 1
        sq_y, sq_x = np.mgrid[0:ny, 0:nx]
        # OpenCV's convention: the top-left square is black.
        squares = np.where((sq_x + sq_y) % 2 == 0, 0, 255).astype(np.uint8)
        img = np.kron(squares, np.ones((p, p), dtype=np.uint8))
        img = np.pad(img, margin, constant_values=255)
        if self.inverted:
            img = 255 - img
        o = margin + p - 0.5  # first inner corner sits on the edge between pixels
        return Texture(image=img, origin_px=(o, o), px_per_m=p / self.square_m)

    def with_size(self, columns: int, rows: int) -> Chessboard:
        """The same board with other counts (used to try neighbouring sizes)."""
        return replace(self, columns=columns, rows=rows)

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain JSON-able dict."""
        return {
            "type": "chessboard",
            "columns": self.columns,
            "rows": self.rows,
            "square_m": self.square_m,
            "inverted": self.inverted,
        }


_DICT_NAMES = None


def _aruco_dictionaries() -> dict[str, int]:
    global _DICT_NAMES
    if _DICT_NAMES is None:
        import cv2

        _DICT_NAMES = {n: getattr(cv2.aruco, n) for n in dir(cv2.aruco) if n.startswith("DICT_")}
    return _DICT_NAMES


@dataclass(frozen=True)
class Charuco(_BoardBase):
    """A ChArUco board counted in squares.

    Parameters
    ----------
    squares_x, squares_y : int
        Squares along board x and y.
    square_m, marker_m : float
        Square side and marker side, metres (marker < square).
    dictionary : str
        An OpenCV predefined dictionary name, e.g. ``"DICT_5X5_100"``.
    legacy : bool
        OpenCV < 4.6 layout for boards with an even number of rows (``setLegacyPattern``);
        calib.io and older printed boards need it (opencv/opencv#23152).
    inverted : bool
        Printed white on black: the grey image is inverted before detection.
    """

    squares_x: int = 5
    squares_y: int = 7
    square_m: float = 0.04
    marker_m: float = 0.03
    dictionary: str = "DICT_5X5_100"
    legacy: bool = False

    kind: ClassVar[str] = "charuco"

    def __post_init__(self) -> None:
        _round_lengths(self, "square_m", "marker_m")
        if self.squares_x < 2 or self.squares_y < 2:
            raise ValueError(
                f"ChArUco board needs at least 2x2 squares, got {self.squares_x}x{self.squares_y}"
            )
        _check_counts("ChArUco squares", self.squares_x, self.squares_y)
        if not (0 < self.marker_m < self.square_m):
            raise ValueError(
                f"marker size must be positive and smaller than the square, got marker "
                f"{format_length(self.marker_m)} for square {format_length(self.square_m)}"
            )
        names = _aruco_dictionaries()
        if self.dictionary not in names:
            raise ValueError(
                f"unknown ArUco dictionary {self.dictionary!r}; expected one of "
                f"{', '.join(sorted(n for n in names if not n.startswith('DICT_APRIL')))}, ..."
            )
        import cv2

        d = cv2.aruco.getPredefinedDictionary(names[self.dictionary])
        need = (self.squares_x * self.squares_y) // 2
        if d.bytesList.shape[0] < need:
            raise ValueError(
                f"{self.dictionary} has {d.bytesList.shape[0]} markers, a "
                f"{self.squares_x}x{self.squares_y} board needs {need}"
            )

    def cv_board(self) -> Any:
        """The ``cv2.aruco.CharucoBoard`` (legacy pattern set when asked)."""
        import cv2

        d = cv2.aruco.getPredefinedDictionary(_aruco_dictionaries()[self.dictionary])
        b = cv2.aruco.CharucoBoard(
            (self.squares_x, self.squares_y), self.square_m, self.marker_m, d
        )
        if self.legacy:
            b.setLegacyPattern(True)
        return b

    def object_points(self) -> NDArray[np.float64]:
        """ChArUco corners (ids 0..N-1), ``(N, 3)`` metres from the outer board corner."""
        j, i = np.mgrid[1 : self.squares_y, 1 : self.squares_x]
        pts = np.stack([i.ravel(), j.ravel(), np.zeros(i.size)], axis=1).astype(np.float64)
        return pts * self.square_m

    @property
    def spec(self) -> str:
        """The compact spec string (``charuco:5x7:40mm:30mm:DICT_5X5_100``)."""
        s = (
            f"charuco:{self.squares_x}x{self.squares_y}:{_mm(self.square_m)}:{_mm(self.marker_m)}:"
            f"{self.dictionary}"
        )
        return s + (":legacy" if self.legacy else "") + (":inverted" if self.inverted else "")

    @property
    def size_m(self) -> tuple[float, float]:
        """Board extent (width, height) in metres."""
        return (self.squares_x * self.square_m, self.squares_y * self.square_m)

    def texture(self, px_per_unit: int = 64, margin_units: float = 1.0) -> Texture:
        """The board's printable texture."""
        p = int(px_per_unit)
        margin = round(margin_units * p)
        size = (self.squares_x * p + 2 * margin, self.squares_y * p + 2 * margin)
        img = self.cv_board().generateImage(size, marginSize=margin, borderBits=1)
        img = np.asarray(img, dtype=np.uint8)
        if self.inverted:
            img = 255 - img
        o = margin - 0.5
        return Texture(image=img, origin_px=(o, o), px_per_m=p / self.square_m)

    def with_size(self, columns: int, rows: int) -> Charuco:
        """The same board with other counts (used to try neighbouring sizes)."""
        return replace(self, squares_x=columns, squares_y=rows)

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain JSON-able dict."""
        return {
            "type": "charuco",
            "squares_x": self.squares_x,
            "squares_y": self.squares_y,
            "square_m": self.square_m,
            "marker_m": self.marker_m,
            "dictionary": self.dictionary,
            "legacy": self.legacy,
            "inverted": self.inverted,
        }


@dataclass(frozen=True)
class CircleGrid(_BoardBase):
    """A symmetric or asymmetric grid of dark circles on white (``cv2.findCirclesGrid``).

    Parameters
    ----------
    columns, rows : int
        OpenCV's ``patternSize``: circles per row and number of rows (for the asymmetric grid
        ``(4, 11)`` is the classic pattern).
    spacing_m : float
        Centre spacing, metres (asymmetric: the distance between neighbouring rows' offsets,
        OpenCV's ``(2 j + i % 2) * s, i * s`` layout).
    diameter_m : float, optional
        Circle diameter, metres; default half the spacing (symmetric) or 0.7 x spacing (asymmetric).
    asymmetric : bool
        Asymmetric (staggered) layout.
    """

    columns: int = 4
    rows: int = 11
    spacing_m: float = 0.02
    diameter_m: float = 0.0
    asymmetric: bool = False

    kind: ClassVar[str] = "circles"

    def __post_init__(self) -> None:
        _round_lengths(self, "spacing_m", "diameter_m")
        if self.columns < 2 or self.rows < 2:
            raise ValueError(
                f"circle grid needs at least 2x2 circles, got {self.columns}x{self.rows}"
            )
        _check_counts("circles", self.columns, self.rows)
        if not self.spacing_m > 0:
            raise ValueError(f"circle spacing must be a positive length, got {self.spacing_m}")
        if self.diameter_m == 0.0:
            object.__setattr__(
                self, "diameter_m", round(self.spacing_m * (0.7 if self.asymmetric else 0.5), 12)
            )

    @property
    def pattern_size(self) -> tuple[int, int]:
        """OpenCV's pattern size (columns, rows) of circle centres."""
        return (self.columns, self.rows)

    def object_points(self) -> NDArray[np.float64]:
        """Circle centres in the board frame, metres, shape (N, 3)."""
        i, j = np.mgrid[0 : self.rows, 0 : self.columns]
        i, j = i.ravel(), j.ravel()
        x = (2 * j + i % 2) if self.asymmetric else j
        pts = np.stack([x, i, np.zeros(i.size)], axis=1).astype(np.float64)
        return pts * self.spacing_m

    @property
    def spec(self) -> str:
        """The compact spec string (``circles:4x11:20mm``)."""
        kind = "acircles" if self.asymmetric else "circles"
        s = f"{kind}:{self.columns}x{self.rows}:{_mm(self.spacing_m)}:{_mm(self.diameter_m)}"
        return s + (":inverted" if self.inverted else "")

    @property
    def size_m(self) -> tuple[float, float]:
        """Board extent (width, height) in metres."""
        pts = self.object_points()
        return (float(pts[:, 0].max()) + self.spacing_m, float(pts[:, 1].max()) + self.spacing_m)

    def texture(self, px_per_unit: int = 64, margin_units: float = 1.0) -> Texture:
        """The board's printable texture."""
        import cv2

        p = int(px_per_unit)
        margin = round(margin_units * p)
        w, h = self.size_m
        ppm = p / self.spacing_m
        W = round(w * ppm) + 2 * margin
        H = round(h * ppm) + 2 * margin
        o = margin + p / 2 - 0.5
        shift = 4  # cv2.circle sub-pixel bits: exact centres and radii
        img = np.full((H, W), 255, np.uint8)
        for x, y, _ in self.object_points() * ppm:
            cv2.circle(
                img,
                (round((x + o) * (1 << shift)), round((y + o) * (1 << shift))),
                round(self.diameter_m * ppm / 2 * (1 << shift)),
                0,
                -1,
                cv2.LINE_AA,
                shift,
            )
        if self.inverted:
            img = 255 - img
        return Texture(image=img, origin_px=(o, o), px_per_m=ppm)

    def with_size(self, columns: int, rows: int) -> CircleGrid:
        """The same board with other counts (used to try neighbouring sizes)."""
        return replace(self, columns=columns, rows=rows)

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain JSON-able dict."""
        return {
            "type": "acircles" if self.asymmetric else "circles",
            "columns": self.columns,
            "rows": self.rows,
            "spacing_m": self.spacing_m,
            "diameter_m": self.diameter_m,
            "inverted": self.inverted,
        }


Board = Chessboard | Charuco | CircleGrid

_SIZE = re.compile(r"^(\d+)\s*[xX×]\s*(\d+)$")
_FLAGS = {"legacy", "inverted"}


def _split_flags(tokens: list[str], spec: str) -> tuple[list[str], set[str]]:
    flags = {t.lower() for t in tokens if t.lower() in _FLAGS}
    rest = [t for t in tokens if t.lower() not in _FLAGS]
    return rest, flags


def _counts(token: str, spec: str) -> tuple[int, int]:
    m = _SIZE.match(token.strip())
    if not m:
        raise ValueError(f"expected a board size like 9x6 in {spec!r}, got {token!r}")
    return int(m[1]), int(m[2])


def parse_board(spec: str | os.PathLike[str]) -> Board:
    """Parse a board spec string or read a board file.

    Parameters
    ----------
    spec : str or path
        ``"chessboard:9x6:25mm[:inverted]"`` (inner corners),
        ``"charuco:5x7:40mm:30mm:DICT_5X5_100[:legacy][:inverted]"`` (squares, square, marker),
        ``"circles:4x11:20mm[:10mm]"`` / ``"acircles:4x11:20mm[:14mm]"`` (spacing[, diameter]),
        or the path of a YAML/JSON file holding ``to_dict()`` keys (lengths as numbers in
        metres or strings with units), or a caliscope ``charuco.toml``.

    Returns
    -------
    Chessboard, Charuco or CircleGrid

    Raises
    ------
    ValueError
        With the expected form and what was given.
    """
    text = os.fspath(spec)
    p = Path(text)
    if p.suffix.lower() in {".yaml", ".yml", ".json", ".toml"}:
        if not p.is_file():
            raise FileNotFoundError(f"board file not found: {p}")
        return _read_board_file(p)
    tokens = [t.strip() for t in text.strip().split(":")]
    kind = tokens[0].lower()
    rest, flags = _split_flags(tokens[1:], text)
    inverted = "inverted" in flags
    if kind in {"chessboard", "checkerboard", "chess"}:
        if len(rest) != 2 or "legacy" in flags:
            raise ValueError(
                f"expected chessboard:COLSxROWS:SQUARE[:inverted] (inner corners), got {text!r}"
            )
        c, r = _counts(rest[0], text)
        return Chessboard(c, r, parse_length(rest[1]), inverted=inverted)
    if kind == "charuco":
        if len(rest) != 4:
            raise ValueError(
                "expected charuco:SQUARESxSQUARES:SQUARE:MARKER:DICT[:legacy][:inverted], "
                f"got {text!r}"
            )
        c, r = _counts(rest[0], text)
        return Charuco(
            c,
            r,
            parse_length(rest[1]),
            parse_length(rest[2]),
            rest[3].upper(),
            legacy="legacy" in flags,
            inverted=inverted,
        )
    if kind in {"circles", "acircles"}:
        if len(rest) not in (2, 3) or "legacy" in flags:
            raise ValueError(
                f"expected {kind}:COLSxROWS:SPACING[:DIAMETER][:inverted], got {text!r}"
            )
        c, r = _counts(rest[0], text)
        d = parse_length(rest[2]) if len(rest) == 3 else 0.0
        return CircleGrid(
            c, r, parse_length(rest[1]), d, asymmetric=kind == "acircles", inverted=inverted
        )
    raise ValueError(
        f"expected a board spec starting with chessboard:, charuco:, circles: or acircles:, "
        f"or a .yaml/.json board file, got {text!r}"
    )


def _length(d: dict[str, Any], *keys: str) -> float:
    for k in keys:
        if k in d:
            v = d[k]
            return float(v) if isinstance(v, (int, float)) else parse_length(str(v))
    raise ValueError(
        f"board file: expected one of the keys {', '.join(keys)}, got {', '.join(d) or 'none'}"
    )


def board_from_dict(d: dict[str, Any]) -> Board:
    """Build a board from ``to_dict()`` output (lengths in metres or strings with units)."""
    if "spec" in d:
        return parse_board(str(d["spec"]))
    kind = str(d.get("type", "")).lower()
    inv = bool(d.get("inverted", False))
    if kind == "chessboard":
        return Chessboard(
            int(d["columns"]), int(d["rows"]), _length(d, "square_m", "square"), inverted=inv
        )
    if kind == "charuco":
        return Charuco(
            int(d["squares_x"] if "squares_x" in d else d["columns"]),  # a missing key: KeyError, reported
            int(d["squares_y"] if "squares_y" in d else d["rows"]),
            _length(d, "square_m", "square"),
            _length(d, "marker_m", "marker"),
            str(d["dictionary"]).upper(),
            legacy=bool(d.get("legacy", False)),
            inverted=inv,
        )
    if kind in {"circles", "acircles"}:
        diam = (
            _length(d, "diameter_m", "diameter") if ("diameter_m" in d or "diameter" in d) else 0.0
        )
        return CircleGrid(
            int(d["columns"]),
            int(d["rows"]),
            _length(d, "spacing_m", "spacing"),
            diam,
            asymmetric=kind == "acircles",
            inverted=inv,
        )
    raise ValueError(
        f"board file: expected type chessboard, charuco, circles or acircles, got {kind!r}"
    )


def _read_board_file(p: Path) -> Board:
    from camoptics.core.errors import reading

    with reading(p, "a board description (.yaml, .json or .toml)"):
        return _board_file(p)


def _board_file(p: Path) -> Board:
    suffix = p.suffix.lower()
    text = p.read_text(encoding="utf-8")
    try:
        if suffix == ".json":
            d = json.loads(text)
        elif suffix == ".toml":
            import tomllib

            d = tomllib.loads(text)
            d = d.get("charuco", d)
            if "aruco_scale" in d:  # caliscope's charuco.toml
                sq = (
                    float(d["square_size_override_cm"]) / 100
                    if d.get("square_size_override_cm")
                    else None
                )
                if sq is None:
                    raise ValueError(f"{p}: caliscope board without square_size_override_cm")
                d = {
                    "type": "charuco",
                    "squares_x": d["columns"],
                    "squares_y": d["rows"],
                    "square_m": sq,
                    "marker_m": sq * float(d["aruco_scale"]),
                    "dictionary": d["dictionary"],
                    "inverted": d.get("inverted", False),
                    "legacy": d.get("legacy_pattern", False),
                }
        else:
            from camoptics.core.io import load_yaml

            d = load_yaml(text, source=str(p))  # aliases bounded: an alias bomb is refused
    except (ValueError, TypeError) as exc:  # json/toml/yaml decode errors are ValueError subclasses
        if isinstance(exc, ValueError) and str(p) in str(exc):
            raise
        raise ValueError(
            f"{p}: expected a board description, got {type(exc).__name__}: {exc}"
        ) from None
    except Exception as exc:  # yaml.YAMLError
        raise ValueError(f"{p}: expected a board description, got {type(exc).__name__}") from None
    if not isinstance(d, dict):
        raise ValueError(f"{p}: expected a mapping of board keys, got {type(d).__name__}")
    d = d.get("board", d)
    from camoptics.core.errors import reading

    with reading(p, "a board description (type, counts and sizes)"):
        try:
            return board_from_dict(d)
        except KeyError as exc:
            raise ValueError(f"{p}: board file misses the key {exc}") from None


# -- printable boards -------------------------------------------------------------------------

_INCH = 0.0254


def render_board_image(
    board: Board, dpi: float = 300.0, margin_m: float = 0.01
) -> NDArray[np.uint8]:
    """The board at print scale: ``dpi`` pixels per inch, ``margin_m`` white border.

    The pattern is drawn at an integer number of pixels per square when the DPI allows,
    otherwise drawn finer and reduced with area averaging, so that printed lengths are exact to
    within half a pixel.
    """
    import cv2

    ppm = dpi / _INCH
    unit = board.spacing_m if isinstance(board, CircleGrid) else board.square_m
    px_unit = unit * ppm
    if px_unit < 4:
        raise ValueError(
            f"expected at least 4 pixels per square at {dpi:g} dpi, got {px_unit:.2f}; raise --dpi"
        )
    margin_units = margin_m / unit
    from camoptics.core.limits import check_pixels

    w_m, h_m = board.size_m
    exact = abs(px_unit - round(px_unit)) < 1e-6
    # the image's size before it is drawn: a --dpi of 1e6 would otherwise ask for terabytes (the
    # finer drawing reduced to it below has at most (4 + 4 / px_unit)^2 times its pixels)
    check_pixels(
        math.ceil((w_m / unit + 2 + 2 * margin_units) * px_unit),
        math.ceil((h_m / unit + 2 + 2 * margin_units) * px_unit),
        f"board {board.spec} at {dpi:g} dpi",
        hint="lower --dpi, or raise the limit with --max-pixels",
    )
    if exact:
        return board.texture(round(px_unit), margin_units).image
    fine = math.ceil(px_unit) * 4
    tex = board.texture(fine, margin_units).image
    scale = px_unit / fine
    size = (round(tex.shape[1] * scale), round(tex.shape[0] * scale))
    return cast("NDArray[np.uint8]", cv2.resize(tex, size, interpolation=cv2.INTER_AREA))  # stubs: MatLike


def save_board_figure(
    path: str | os.PathLike[str], board: Board, *, dpi: float = 300.0, margin_m: float = 0.015
) -> Path:
    """Write a printable board (PNG or PDF, from the suffix) with its spec in the margin.

    The page is exactly the pattern plus ``margin_m`` on each side, so printing at 100 % scale
    gives squares of the nominal size (check with a ruler: the margin text says the square size).
    Written atomically.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from camoptics.core.io import atomic_path

    out = Path(path)
    fmt = out.suffix.lower().lstrip(".")
    if fmt not in {"png", "pdf"}:
        raise ValueError(f"expected a .png or .pdf output, got {out.name!r}")
    img = render_board_image(board, dpi=dpi, margin_m=0.0)
    ppm = dpi / _INCH
    w_m, h_m = img.shape[1] / ppm, img.shape[0] / ppm
    W, H = w_m + 2 * margin_m, h_m + 2 * margin_m
    fig = Figure(figsize=(W / _INCH, H / _INCH), dpi=dpi)
    ax = fig.add_axes((margin_m / W, margin_m / H, w_m / W, h_m / H))
    face = "black" if board.inverted else "white"
    ax.imshow(img, cmap="gray", vmin=0, vmax=255, interpolation="nearest", aspect="auto")
    ax.set_axis_off()
    unit = board.spacing_m if isinstance(board, CircleGrid) else board.square_m
    label = f"{board.spec}    (square/spacing {format_length(unit)}; print at 100 % scale)"
    fig.text(
        0.5,
        (margin_m * 0.35) / H,
        label,
        ha="center",
        va="center",
        fontsize=max(5.0, min(9.0, margin_m / _INCH * 72 * 0.4)),
        family="monospace",
        color="white" if board.inverted else "black",
    )
    fig.patch.set_facecolor(face)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi, facecolor=face)
    return out
