"""Find calibration targets in images and videos.

Chessboards are found with OpenCV's sector-based detector (``findChessboardCornersSB``, after
Duda and Frese [1]_) and, when it misses a board, the classic ``findChessboardCorners``; every
corner is then refined at full resolution with ``cornerSubPix`` (a Förstner-type [2]_ gradient fit)
using a search window sized from the **local square size in pixels** (a fixed 11 x 11 window reaches
the neighbouring corner where squares are small and misplaces corners by up to 7.7 px on OpenCV's
left02.jpg, measured against ``findChessboardCornersSB``: squares there are 21-60 px, and the 23 x
23 px window reaches the next corner).
Big images are searched on a reduced copy and refined at full resolution. ChArUco boards use
``cv2.aruco.CharucoDetector`` (OpenCV >= 4.7 API [3]_); mirrored frames and boards printed white on
black are detected automatically. Each image runs under a time bound, so an image without a board
(or one that sends a detector into a long search, opencv/opencv#23558) cannot hang a batch.

Many inputs go through :func:`camoptics.core.batch.run_batch` (processes, progress bar, Dask);
results are cached beside the images, keyed by file content, board and detector settings.

References
----------
.. [1] D. Duda, U. Frese, "Accurate Detection and Localization of Checkerboard Corners for
   Calibration", BMVC 2018 (the sector-based detector ``findChessboardCornersSB``).
.. [2] W. Förstner, E. Gülch, "A fast operator for detection and precise location of distinct
   points, corners and centres of circular features", 1987 (the gradient-orthogonality corner
   refinement behind ``cornerSubPix``).
.. [3] OpenCV 5.x documentation, objdetect module: ``CharucoDetector::detectBoard``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from camoptics.calibration.targets import Board, Charuco, Chessboard, CircleGrid, parse_board
from camoptics.core.bounded import TimeLimitError

__all__ = [
    "VIDEO_SUFFIXES",
    "Detection",
    "DetectionSettings",
    "SourceDetections",
    "detect",
    "detect_sources",
    "diagnose_no_board",
    "local_spacing_px",
    "read_grey",
    "refine_corners",
]

#: File suffixes read as videos (frames sampled with cv2.VideoCapture).
VIDEO_SUFFIXES = {".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm"}
_CACHE_VERSION = 3  # 3: entries carry the file hash and a checksum


@dataclass(frozen=True)
class DetectionSettings:
    """How targets are searched for.

    Attributes
    ----------
    detector : {"auto", "sb", "classic"}
        Chessboards: ``"auto"`` tries the sector-based detector, then the classic one.
    refine : {"adaptive", "opencv", "none"}
        ``"adaptive"`` refines every corner with a cornerSubPix window of ``window_fraction``
        times the local square size (px), clipped to [2, ``max_window_px``] half-width.
        ``"opencv"``: the OpenCV tutorial's fixed ``cornerSubPix`` (window 11 x 11, i.e.
        half-width 5 px, criteria EPS + MAX_ITER, 30, 1e-3) on chessboards, the corners of
        OpenCV's calibration tutorial (``calibrateCamera`` on them gives RMS 0.409 px on
        left*.jpg, and so does mrcal told to behave like OpenCV); it misplaces corners of small
        squares (up to 7.7 px on left02.jpg), so it is only for reproducing published figures.
    window_fraction : float
        Half-width of the refinement window as a fraction of the local square size. 0.3 keeps
        the (2 w + 1) window inside the square around the corner; measured on left*.jpg:
        0.25-0.35 give RMS 0.18 px, 0.45 reaches the next corner and gives 0.96 px.
    max_window_px : int
        Largest refinement half-width, px.
    max_side_px : int
        Images whose longer side exceeds this are searched on a reduced copy, px.
    coarse_side_px : int
        Chessboards in such images are first searched on a coarser copy, reduced by a whole
        factor to at most this longer side (``findChessboardCornersSB`` costs 37 ms at 750 x 500
        against 150 ms at 1280 x 853, one thread); the ``max_side_px`` copy is searched only when
        the coarse one has no board. ``0`` turns the coarse pass off.
    timeout_s : float or None
        Time bound per image (the search runs in a forked child that is killed when late);
        ``None`` searches in-process without a bound.
    auto_flip : bool
        ChArUco: when no marker decodes, retry on the inverted and the mirrored image.
    min_corners : int
        ChArUco: fewest corners a view needs to be kept.
    video_max_frames : int
        Frames sampled evenly from each video.
    """

    detector: str = "auto"
    refine: str = "adaptive"
    window_fraction: float = 0.3
    max_window_px: int = 40
    max_side_px: int = 1280
    coarse_side_px: int = 800
    timeout_s: float | None = 30.0
    auto_flip: bool = True
    min_corners: int = 6
    video_max_frames: int = 60

    def __post_init__(self) -> None:
        if self.detector not in {"auto", "sb", "classic"}:
            raise ValueError(f"detector must be auto, sb or classic, got {self.detector!r}")
        if self.refine not in {"adaptive", "opencv", "none"}:
            raise ValueError(f"refine must be adaptive, opencv or none, got {self.refine!r}")
        if self.coarse_side_px < 0:
            raise ValueError(f"coarse_side_px must be >= 0 (0: no coarse pass), got {self.coarse_side_px}")
        if not 0.05 <= self.window_fraction <= 0.45:
            raise ValueError(f"window_fraction must be in [0.05, 0.45], got {self.window_fraction}")

    def key(self) -> str:
        """A stable text of the settings that change detections (for the corner cache)."""
        d = asdict(self)
        d.pop("timeout_s")
        return json.dumps(d, sort_keys=True)


@dataclass(frozen=True)
class Detection:
    """One view of the board.

    Attributes
    ----------
    source : str
        The image or video path.
    frame : int or None
        Video frame index (None for a still image).
    image_size : tuple of int
        ``(width, height)`` in pixels.
    image_points : ndarray, shape (N, 2)
        Detected points, px, in the image as stored (pixel-centre (0, 0) convention).
    object_points : ndarray, shape (N, 3)
        The matching board points, metres (mirrored in board x for a mirrored image, so that
        image and object points describe a physically possible view of the stored frame).
    ids : ndarray, shape (N,)
        Index of each point in ``board.object_points()``.
    detector : str
        ``"sb"``, ``"classic"``, ``"charuco"`` or ``"circles"``, plus ``"+adaptive"`` when refined.
    mirrored, inverted : bool
        Whether the image had to be mirrored / inverted to decode the board.
    scale : float
        Reduction used for the search (1 = full resolution).
    """

    source: str
    frame: int | None
    image_size: tuple[int, int]
    image_points: NDArray[np.float64]
    object_points: NDArray[np.float64]
    ids: NDArray[np.int64]
    detector: str
    mirrored: bool = False
    inverted: bool = False
    scale: float = 1.0

    @property
    def name(self) -> str:
        """Short label: the file name, with ``#frame`` for videos."""
        base = os.path.basename(self.source)
        return base if self.frame is None else f"{base}#{self.frame}"

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (inverse: :meth:`from_dict`)."""
        return {
            "source": self.source,
            "frame": self.frame,
            "image_size": list(self.image_size),
            "image_points": self.image_points.tolist(),
            "object_points": self.object_points.tolist(),
            "ids": self.ids.tolist(),
            "detector": self.detector,
            "mirrored": self.mirrored,
            "inverted": self.inverted,
            "scale": self.scale,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Detection:
        """Rebuild from :meth:`to_dict` output."""
        return cls(
            source=str(d["source"]),
            frame=d.get("frame"),
            image_size=(int(d["image_size"][0]), int(d["image_size"][1])),
            image_points=np.asarray(d["image_points"], np.float64).reshape(-1, 2),
            object_points=np.asarray(d["object_points"], np.float64).reshape(-1, 3),
            ids=np.asarray(d["ids"], np.int64).reshape(-1),
            detector=str(d["detector"]),
            mirrored=bool(d.get("mirrored", False)),
            inverted=bool(d.get("inverted", False)),
            scale=float(d.get("scale", 1.0)),
        )


@dataclass(frozen=True)
class SourceDetections:
    """What one input (image or video) gave."""

    source: str
    image_size: tuple[int, int]
    frames_tried: int
    detections: tuple[Detection, ...] = ()
    timeouts: int = 0
    cached: bool = False

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain JSON-able dict."""
        return {
            "source": self.source,
            "image_size": list(self.image_size),
            "frames_tried": self.frames_tried,
            "timeouts": self.timeouts,
            "detections": [d.to_dict() for d in self.detections],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], cached: bool = False) -> SourceDetections:
        """Inverse of :meth:`to_dict`."""
        return cls(
            source=str(d["source"]),
            image_size=tuple(d["image_size"]),
            frames_tried=int(d["frames_tried"]),
            timeouts=int(d.get("timeouts", 0)),
            detections=tuple(Detection.from_dict(x) for x in d["detections"]),
            cached=cached,
        )


# -- image helpers ------------------------------------------------------------------------------


def _to_grey_u8(img: NDArray[Any]) -> NDArray[np.uint8]:
    import cv2

    a = np.asarray(img)
    if a.ndim == 3:
        a = cv2.cvtColor(np.ascontiguousarray(a[..., :3]), cv2.COLOR_RGB2GRAY)
    if a.dtype != np.uint8:
        a = a.astype(np.float64)
        hi = float(np.percentile(a, 99.9)) or 1.0
        a = np.clip(a * (255.0 / hi), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(a)


def read_grey(path: str | os.PathLike[str]) -> NDArray[np.uint8]:
    """Read an image file as 8-bit grey (16-bit and float images are scaled to their 99.9 %).

    JPEG files are decoded straight to grey (libjpeg-turbo's grey output, through imagecodecs,
    else ``cv2.IMREAD_GRAYSCALE``): libjpeg then returns its luma plane and skips the chroma
    upsampling and colour conversion, 3x faster than decoding to colour and converting (53 ms
    against 157 ms for a 24-MP camera JPEG); the grey levels are the same BT.601 luma within
    JPEG's rounding. 8-bit PNG files are decoded by :func:`camoptics.core.png.read_png_u8`
    (libdeflate and a C unfilter: 100 ms against OpenCV's 240 ms for a 24-MP grey PNG, the same
    pixels). Other formats are decoded with their bit depth
    (:func:`camoptics.core.io.read_image`) and converted with ``cv2.cvtColor``.
    """
    import cv2

    from camoptics.core.io import check_image_file, read_image
    from camoptics.core.png import read_png_u8

    p = Path(path)
    if p.suffix.lower() == ".png" and p.is_file():
        check_image_file(p)  # a size over the pixel limit: refused undecoded
        img = read_png_u8(p)
        if img is not None:
            if img.ndim == 3:  # grey + alpha: the grey; colour: BT.601 luma, as cv2.cvtColor
                # cast: OpenCV's stubs type arrays as MatLike, without the dtype
                img = img[..., 0] if img.shape[2] == 2 else cast("NDArray[np.uint8]",
                                                                 cv2.cvtColor(img[..., :3].copy(), cv2.COLOR_RGB2GRAY))
            return np.ascontiguousarray(img)
    if p.suffix.lower() in {".jpg", ".jpeg"} and p.is_file():
        check_image_file(p)  # a raw file named .jpg, a size over the pixel limit: refused undecoded
        buf = np.fromfile(p, dtype=np.uint8)
        if buf.size:
            grey: NDArray[Any] | None
            try:  # imagecodecs' libjpeg-turbo: 15 % faster than cv2.imdecode here, same pixels
                import imagecodecs

                # cast: imagecodecs' stubs say bytes; it decodes any buffer, as here a uint8 array
                grey = np.asarray(imagecodecs.jpeg8_decode(cast(bytes, buf), outcolorspace="GRAY"))
                if grey.ndim == 3 and grey.shape[2] == 1:
                    grey = grey[..., 0]
            except Exception:  # CMYK, 12-bit or unusual JPEGs: OpenCV's decoder
                grey = cast("NDArray[Any] | None", cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE))  # stubs: MatLike
            if grey is not None and grey.ndim == 2 and grey.dtype == np.uint8:
                return np.ascontiguousarray(grey)
    return _to_grey_u8(read_image(path))  # other formats, and the errors for unreadable files


def local_spacing_px(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance from each point to its nearest other point, px: the local square size.

    Parameters
    ----------
    points : ndarray, shape (N, 2)
        Corner positions (a grid or part of one), px.
    """
    from scipy.spatial import cKDTree

    p = np.asarray(points, np.float64).reshape(-1, 2)
    if len(p) < 2:
        return np.full(len(p), np.inf)
    d, _ = cKDTree(p).query(p, k=2)
    return d[:, 1]


def refine_corners(
    grey: NDArray[np.uint8],
    points: NDArray[np.float64],
    *,
    window_fraction: float = 0.3,
    max_window_px: int = 40,
    spacing_px: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Refine corner positions with ``cv2.cornerSubPix``, the window sized per corner.

    Parameters
    ----------
    grey : ndarray, shape (H, W), uint8
        The full-resolution image.
    points : ndarray, shape (N, 2)
        Initial corners, px.
    window_fraction : float
        Half-width of the search window as a fraction of the local square size.
    max_window_px : int
        Largest half-width, px.
    spacing_px : ndarray, shape (N,), optional
        Local square size per corner, px (default: nearest-neighbour distance).

    Returns
    -------
    ndarray, shape (N, 2)
        Refined corners, px. A corner that the refinement moves by more than its window is left
        where it was (the refinement slid onto another edge).
    """
    import cv2

    p0 = np.asarray(points, np.float64).reshape(-1, 2)
    d = local_spacing_px(p0) if spacing_px is None else np.asarray(spacing_px, np.float64)
    w = np.clip(np.floor(window_fraction * d), 2, max_window_px).astype(int)
    out = p0.astype(np.float32).copy()
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
    h, wd = grey.shape[:2]
    for ww in np.unique(w):
        m = w == ww
        if 2 * ww + 5 >= min(h, wd):
            continue
        out[m] = cv2.cornerSubPix(
            grey, out[m].reshape(-1, 1, 2), (int(ww), int(ww)), (-1, -1), crit
        ).reshape(-1, 2)
    res = out.astype(np.float64)
    moved = np.linalg.norm(res - p0, axis=1) > w
    res[moved] = p0[moved]
    return res


def _reduced(grey: NDArray[np.uint8], max_side: int) -> tuple[NDArray[np.uint8], float]:
    import cv2

    h, w = grey.shape[:2]
    s = min(1.0, max_side / max(h, w))
    if s >= 1.0:
        return grey, 1.0
    small = cast("NDArray[np.uint8]", cv2.resize(  # cast: OpenCV's stubs type arrays as MatLike
        grey, (max(1, round(w * s)), max(1, round(h * s))), interpolation=cv2.INTER_AREA
    ))
    # the exact scale of the resized grid, per axis averaged (they differ by < 1 px)
    return small, 0.5 * (small.shape[1] / w + small.shape[0] / h)


def _up(points: NDArray[Any], s: float) -> NDArray[np.float64]:
    # pixel-centre convention: x_full = (x_small + 0.5) / s - 0.5
    return (np.asarray(points, np.float64).reshape(-1, 2) + 0.5) / s - 0.5


# -- detectors per board type -----------------------------------------------------------------


def _coarse(grey: NDArray[np.uint8], max_side: int) -> tuple[NDArray[np.uint8], float] | None:
    """A copy reduced by a whole factor to at most ``max_side`` (INTER_AREA's fast path), or None."""
    import cv2

    h, w = grey.shape[:2]
    f = math.ceil(max(h, w) / max_side)
    if f < 2 or min(h, w) // f < 16:
        return None
    # cast: OpenCV's stubs type arrays as MatLike, without the dtype
    small = cast("NDArray[np.uint8]", cv2.resize(grey, (w // f, h // f), interpolation=cv2.INTER_AREA))
    return small, 1.0 / f


def _sb_copies(grey: NDArray[np.uint8], st: DetectionSettings) -> Iterator[tuple[NDArray[np.uint8], float]]:
    """The copies the SB detector searches, coarsest first; each is made only when reached."""
    if st.coarse_side_px > 0 and max(grey.shape[:2]) > st.max_side_px:
        coarse = _coarse(grey, min(st.coarse_side_px, st.max_side_px))
        if coarse is not None:
            yield coarse
    yield _reduced(grey, st.max_side_px)


def _find_chessboard(
    grey: NDArray[np.uint8], board: Chessboard, st: DetectionSettings
) -> tuple[NDArray[np.float64], NDArray[np.int64], str, float] | None:
    import cv2

    found = None
    name = ""
    if st.detector in ("auto", "sb"):
        for copy in _sb_copies(grey, st):  # ends on the max_side_px copy the classic one uses
            small, s = copy
            ok, c = cv2.findChessboardCornersSB(
                small, board.pattern_size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE
            )
            if ok:
                found, name = c, "sb"
                break
    else:
        small, s = _reduced(grey, st.max_side_px)
    if found is None and st.detector in ("auto", "classic"):
        flags = (
            cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
        )
        ok, c = cv2.findChessboardCorners(small, board.pattern_size, flags=flags)
        if ok:
            found, name = c, "classic"
    if found is None:
        return None
    pts = _up(found, s)
    if st.refine == "opencv":
        # the tutorial's refinement (tutorial_py_calibration; samples/cpp/calibration.cpp)
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
        c = cv2.cornerSubPix(grey, pts.reshape(-1, 1, 2).astype(np.float32), (11, 11), (-1, -1), crit)
        return c.reshape(-1, 2).astype(np.float64), np.arange(board.n_corners), name + "+cornersubpix11", s
    if st.refine == "adaptive" or s < 1.0 or name == "classic":
        # the square size in px from the grid neighbours (more robust than nearest neighbour)
        g = pts.reshape(board.rows, board.columns, 2)
        d = np.full((board.rows, board.columns), np.inf)
        dx = np.linalg.norm(np.diff(g, axis=1), axis=2)
        dy = np.linalg.norm(np.diff(g, axis=0), axis=2)
        d[:, :-1] = np.minimum(d[:, :-1], dx)
        d[:, 1:] = np.minimum(d[:, 1:], dx)
        d[:-1, :] = np.minimum(d[:-1, :], dy)
        d[1:, :] = np.minimum(d[1:, :], dy)
        pts = refine_corners(
            grey,
            pts,
            window_fraction=st.window_fraction,
            max_window_px=st.max_window_px,
            spacing_px=d.ravel(),
        )
        name += "+adaptive"
    return pts, np.arange(board.n_corners), name, s


def _find_circles(
    grey: NDArray[np.uint8], board: CircleGrid, st: DetectionSettings
) -> tuple[NDArray[np.float64], NDArray[np.int64], str, float] | None:
    import cv2

    small, s = _reduced(grey, st.max_side_px)
    flags = cv2.CALIB_CB_ASYMMETRIC_GRID if board.asymmetric else cv2.CALIB_CB_SYMMETRIC_GRID
    ok, c = cv2.findCirclesGrid(small, board.pattern_size, flags=flags)
    if not ok:
        return None
    return _up(c, s), np.arange(board.n_corners), "circles", s


_DETECTORS: dict[str, Any] = {}


def _charuco_detector(board: Charuco) -> Any:
    """The ``cv2.aruco.CharucoDetector`` of a board, made once per process and board."""
    import cv2

    det = _DETECTORS.get(board.spec)
    if det is None:
        det = _DETECTORS[board.spec] = cv2.aruco.CharucoDetector(board.cv_board())
    return det


def _find_charuco(
    grey: NDArray[np.uint8], board: Charuco, st: DetectionSettings
) -> tuple[NDArray[np.float64], NDArray[np.int64], str, float] | None:
    small, s = _reduced(grey, st.max_side_px)
    det = _charuco_detector(board)
    corners, ids, _, _ = det.detectBoard(small)
    if ids is None or len(ids) < st.min_corners:
        return None
    ids = ids.ravel().astype(np.int64)
    pts = _up(corners, s)
    if s < 1.0:
        # the markers sit (square - marker) / 2 inside each square: keep the window off them
        frac = min(
            st.window_fraction, 0.8 * (board.square_m - board.marker_m) / (2 * board.square_m)
        )
        pts = refine_corners(grey, pts, window_fraction=frac, max_window_px=st.max_window_px)
    if not _spans_plane(board.object_points()[ids]):
        return None
    return pts, ids, "charuco", s


def _spans_plane(obj: NDArray[np.float64]) -> bool:
    """False when the points are (nearly) collinear: no homography, no pose."""
    c = obj[:, :2] - obj[:, :2].mean(axis=0)
    sv = np.linalg.svd(c, compute_uv=False)
    return bool(len(sv) == 2 and sv[1] > 1e-3 * max(sv[0], 1e-12))


def _variants(
    board: Board, st: DetectionSettings, first: tuple[bool, bool] | None
) -> list[tuple[bool, bool]]:
    """(mirrored, inverted) combinations to try, the last one that worked first."""
    inv = board.inverted
    if not (st.auto_flip and isinstance(board, Charuco)):
        return [(False, inv)]
    order = [(False, inv), (False, not inv), (True, inv), (True, not inv)]
    if first in order:
        order.remove(first)
        order.insert(0, first)
    return order


def detect(
    image: NDArray[Any],
    board: Board,
    settings: DetectionSettings | None = None,
    *,
    source: str = "<array>",
    frame: int | None = None,
    prefer: tuple[bool, bool] | None = None,
) -> Detection | None:
    """Find the board in one image.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
        Grey or RGB image (8- or 16-bit, or float).
    board : Chessboard, Charuco or CircleGrid
        The target.
    settings : DetectionSettings, optional
        Detector choices (defaults: SB then classic, adaptive refinement).
    source, frame : optional
        Recorded in the result.
    prefer : (bool, bool), optional
        ``(mirrored, inverted)`` to try first (ChArUco).

    Returns
    -------
    Detection or None
        ``None`` when the board is not found. No time bound here; see :func:`detect_sources`.
    """
    st = settings or DetectionSettings()
    grey = _to_grey_u8(image)
    h, w = grey.shape[:2]
    for mirrored, inverted in _variants(board, st, prefer):
        g = grey
        if inverted:
            g = 255 - g
        if mirrored:
            g = np.ascontiguousarray(g[:, ::-1])
        if isinstance(board, Chessboard):
            r = _find_chessboard(g, board, st)
        elif isinstance(board, Charuco):
            r = _find_charuco(g, board, st)
        else:
            r = _find_circles(g, board, st)
        if r is None:
            continue
        pts, ids, name, s = r
        obj = board.object_points()[ids]
        if mirrored:
            pts = pts.copy()
            pts[:, 0] = (w - 1) - pts[:, 0]
            obj = obj.copy()
            obj[:, 0] = board.size_m[0] - obj[:, 0]  # the mirror image of the board
        return Detection(
            source=source,
            frame=frame,
            image_size=(w, h),
            image_points=pts,
            object_points=obj,
            ids=ids,
            detector=name,
            mirrored=mirrored,
            inverted=inverted,
            scale=s,
        )
    return None


# -- time bound --------------------------------------------------------------------------------


# the time bound is camoptics.core.bounded's: a forked child when that is safe, else a helper process
_DetectTimeoutError = TimeLimitError


def _call_with_time_limit(fn: Callable[..., Any], seconds: float | None, *args: Any, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)`` in a child process killed after ``seconds``
    (:func:`camoptics.core.bounded.call_with_time_limit`); ``_DetectTimeoutError`` when late.

    OpenCV's detectors cannot be interrupted from Python (a signal handler only runs when the C
    call returns), so the bound is a child process. A threaded process (a Dask worker with
    several threads) or one holding an open video capture never forks: the call runs in a
    helper interpreter instead, so ``fn`` must be a module-level function there.
    """
    from camoptics.core.bounded import call_with_time_limit

    return call_with_time_limit(fn, seconds, *args, **kwargs)


# -- sources: images, videos, cache ------------------------------------------------------------


def _file_hash(path: Path) -> str:
    h = hashlib.sha1()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 22), b""):
            h.update(chunk)
    return h.hexdigest()


def _cache_file(
    path: Path, board: Board, st: DetectionSettings, cache_dir: Path | None, file_sha1: str | None = None
) -> Path:
    key = hashlib.sha1(f"{_CACHE_VERSION}|{board.spec}|{st.key()}".encode()).hexdigest()[:12]
    folder = cache_dir if cache_dir is not None else path.parent / ".camoptics-corners"
    return folder / f"{path.name}.{(file_sha1 or _file_hash(path))[:16]}.{key}.json"


def _entry_checksum(d: dict[str, Any]) -> str:
    body = {k: v for k, v in d.items() if k != "checksum"}
    return hashlib.sha1(json.dumps(body, sort_keys=True).encode()).hexdigest()


def _read_cache(
    p: Path,
    board: Board | None = None,
    file_sha1: str | None = None,
    source: Path | None = None,
    min_corners: int = 1,
) -> SourceDetections | None:
    """A cache entry that passes :func:`_cache_problem`, or ``None`` (then it is recomputed)."""
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
        if not isinstance(d, dict):
            return None
        hit = SourceDetections.from_dict(d, cached=True)
    except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError):
        return None
    if board is not None and _cache_problem(d, hit, board, file_sha1, source, min_corners) is not None:
        return None
    return hit


def _cache_problem(
    d: dict[str, Any],
    hit: SourceDetections,
    board: Board,
    file_sha1: str | None,
    source: Path | None,
    min_corners: int = 1,
) -> str | None:
    """Why a corner-cache entry cannot be trusted, or ``None``.

    It must be of this file (its recorded content hash), unmodified since it was written (its
    checksum), and make sense for the board and the image: sizes positive (and the image's, from
    its header), at most the board's points, ids unique and of the board, as many image as object
    points, object points the board's (mirrored when the view is), every coordinate finite and
    inside the image.
    """
    if file_sha1 is not None and d.get("file_sha1") != file_sha1:
        return "recorded for other content"
    if d.get("checksum") != _entry_checksum(d):
        return "changed since it was written"
    w, h = hit.image_size
    if min(w, h) < 1 or hit.frames_tried < len(hit.detections) or hit.timeouts < 0:
        return "bad counts"
    if source is not None and source.suffix.lower() not in VIDEO_SUFFIXES:
        from camoptics.core.limits import image_size

        hdr = image_size(source)
        if hdr is not None and (hdr[0], hdr[1]) != (w, h):
            return f"image size {w}x{h} is not the file's {hdr[0]}x{hdr[1]}"
    ref = board.object_points()
    frames = [x.frame for x in hit.detections]
    if len(set(frames)) != len(frames):
        return "a frame twice"
    for x in hit.detections:
        n = len(x.ids)
        if x.image_size != hit.image_size or not 0 < n <= board.n_corners:
            return "bad point count"
        if n != board.n_corners and not isinstance(board, Charuco):  # only ChArUco views are partial
            return f"{n} of the board's {board.n_corners} points"
        if isinstance(board, Charuco) and n < min_corners:
            return f"{n} points, fewer than {min_corners}"
        if len(x.image_points) != n or len(x.object_points) != n or len(set(x.ids.tolist())) != n:
            return "bad point count"
        if x.ids.min() < 0 or x.ids.max() >= board.n_corners:
            return "ids not of this board"
        pts = x.image_points
        if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(x.object_points))):
            return "points not finite"
        if pts[:, 0].min() < -0.5 or pts[:, 1].min() < -0.5 or pts[:, 0].max() > w - 0.5 or pts[:, 1].max() > h - 0.5:
            return "points outside the image"
        want = ref[x.ids].copy()
        if x.mirrored:
            want[:, 0] = board.size_m[0] - want[:, 0]
        if not np.allclose(x.object_points, want, rtol=0, atol=1e-9):
            return "object points not the board's"
    return None


def _writable_folder(folder: Path) -> bool:
    """True when ``folder`` (or its nearest existing parent) may be written: the permission bits
    are checked too, because ``os.access`` says yes to root even for a read-only data folder."""
    p = folder
    while not p.exists():
        if p.parent == p:
            return False
        p = p.parent
    try:
        return bool(os.stat(p).st_mode & 0o200) and os.access(p, os.W_OK)
    except OSError:
        return False


def _write_cache(p: Path, result: SourceDetections, file_sha1: str | None = None) -> None:
    from camoptics.core.io import to_jsonable, write_json

    if not _writable_folder(p.parent):  # a read-only image folder just means no cache
        return
    d = json.loads(json.dumps(to_jsonable({**result.to_dict(), "file_sha1": file_sha1})))
    d["checksum"] = _entry_checksum(d)
    with contextlib.suppress(OSError):
        write_json(p, d)


def _video_frames(path: Path, max_frames: int) -> Any:
    """Yield (index, grey frame) for about ``max_frames`` frames spread evenly over the video.

    The frame size the container states is checked against the pixel limit
    (:func:`camoptics.core.limits.check_pixels`) before a frame is decoded. While the capture is
    open (:func:`camoptics.core.bounded.capture_open`) no bounded search forks.
    """
    import cv2

    from camoptics.core.bounded import capture_open
    from camoptics.core.limits import check_pixels

    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise ValueError(f"{path}: expected a readable video, OpenCV cannot open it")
    with capture_open():
        try:
            w, h = cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT)
            if w > 0 and h > 0:
                check_pixels(w, h, f"{path}: video frame")
            n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) or 0
            step = max(1, math.ceil(n / max_frames)) if n > 0 else 1
            i = 0
            taken = 0
            while taken < max_frames:
                ok = cap.grab()
                if not ok:
                    break
                if i % step == 0:
                    ok, frame = cap.retrieve()
                    if ok and frame is not None:
                        taken += 1
                        yield i, frame if frame.ndim == 2 else cv2.cvtColor(frame[..., :3], cv2.COLOR_BGR2GRAY)
                i += 1
        finally:
            cap.release()


def _sb_in_process(board: Board, st: DetectionSettings) -> bool:
    """Whether the search starts with SB in this process (see :func:`_bounded_detect`)."""
    return isinstance(board, Chessboard) and st.detector in ("auto", "sb")


def _detect_spec(
    grey: NDArray[np.uint8],
    spec: str,
    st: DetectionSettings,
    source: str = "<array>",
    frame: int | None = None,
    prefer: tuple[bool, bool] | None = None,
) -> Detection | None:
    """:func:`detect` with the board given by its spec (module level: it runs in helper processes)."""
    return detect(grey, parse_board(spec), st, source=source, frame=frame, prefer=prefer)


def _bounded_detect(
    grey: NDArray[np.uint8],
    board: Board,
    st: DetectionSettings,
    *,
    source: str,
    frame: int | None = None,
    prefer: tuple[bool, bool] | None = None,
) -> Detection | None:
    """:func:`detect` with the time bound around the detectors that can run away.

    ``findChessboardCornersSB`` searches the reduced copies, so its time is bounded by their size
    (the worst measured: 0.76 s at 1280 x 853 on a texture of many small boards; 0.1-0.2 s on
    clutter, noise or a black frame): it runs in this process. The classic detector (minutes on
    a cluttered 24-MP frame, opencv#23558), ChArUco and circle grids run in a child process that
    is killed when late (:func:`_call_with_time_limit`): forking a process that holds a 24-MP
    image costs about 0.1 s of system time, more than the SB search itself, so only the
    fallbacks pay it.

    Raises
    ------
    _DetectTimeoutError
        When the bounded part is late.
    """
    if _sb_in_process(board, st):
        d = detect(grey, board, replace(st, detector="sb"), source=source, frame=frame)
        if d is not None or st.detector == "sb":
            return d
        st = replace(st, detector="classic")
    return _call_with_time_limit(_detect_spec, st.timeout_s, grey, board.spec, st, source, frame, prefer)


def _read_and_detect(path: Path, spec: str, st: DetectionSettings) -> tuple[tuple[int, int], Detection | None]:
    grey = read_grey(path)
    return (grey.shape[1], grey.shape[0]), detect(grey, parse_board(spec), st, source=str(path))


def _grey_shape(path: Path) -> tuple[int, ...]:
    return tuple(read_grey(path).shape[:2])


def _bounded_size(path: Path, seconds: float | None) -> tuple[int, int]:
    """The size of an image whose search ran out of time (decoding it once more, bounded too)."""
    try:
        h, w = _call_with_time_limit(_grey_shape, seconds, path)
    except _DetectTimeoutError:
        raise ValueError(f"{path}: expected an image that decodes within {seconds:g} s, it did not") from None
    return int(w), int(h)


def _detect_one_source(item: tuple[str, str, dict[str, Any], str | None, bool]) -> SourceDetections:
    """Batch worker: all detections of one image or video (module level, so it pickles)."""
    # No cv2.setNumThreads here: after a fork from a parent whose OpenCV thread pool has run
    # (e.g. calibrateCamera), setNumThreads blocks forever joining threads the child lacks.
    source, spec, st_dict, cache_dir, use_cache = item
    board = parse_board(spec)
    st = DetectionSettings(**st_dict)
    path = Path(source)
    if not path.is_file():
        raise FileNotFoundError(f"input not found: {path}")
    file_sha1 = _file_hash(path) if use_cache else None
    cache_path = (
        _cache_file(path, board, st, Path(cache_dir) if cache_dir else None, file_sha1) if use_cache else None
    )
    if cache_path is not None and cache_path.is_file():
        # an entry that fails a check (another file's, edited, NaN or too few corners, points
        # outside the image) is recomputed and written again
        hit = _read_cache(cache_path, board, file_sha1, path, st.min_corners)
        if hit is not None:
            # the entry is keyed by content: it stays valid when the folder moves, but the path it
            # recorded is the old one, so it is reported under this file's name
            return replace(hit, source=str(path),
                           detections=tuple(replace(d, source=str(path)) for d in hit.detections))
    found: list[Detection] = []
    timeouts = 0
    if path.suffix.lower() in VIDEO_SUFFIXES:
        prefer: tuple[bool, bool] | None = None
        size = (0, 0)
        tried = 0
        # every sampled frame is decoded before any search: the capture (and FFmpeg's decoding
        # threads) is closed again when the bounded searches fork (camoptics.core.bounded)
        frames = list(_video_frames(path, st.video_max_frames))
        for idx, grey in frames:
            tried += 1
            size = (grey.shape[1], grey.shape[0])
            try:
                d = _bounded_detect(grey, board, st, source=str(path), frame=idx, prefer=prefer)
            except _DetectTimeoutError:
                timeouts += 1
                continue
            if d is not None:
                prefer = (d.mirrored, d.inverted)
                found.append(d)
        if tried == 0:
            raise ValueError(f"{path}: expected video frames, got none")
    else:
        tried = 1
        size = None
        try:
            if _sb_in_process(board, st):
                grey = read_grey(path)
                size = (grey.shape[1], grey.shape[0])
                d = _bounded_detect(grey, board, st, source=str(path))
            else:
                # read inside the bounded call: a worker that forks while it holds a decoded
                # 24-MP image pays for it in copy-on-write faults (120 ms of system time)
                size, d = _call_with_time_limit(_read_and_detect, st.timeout_s, path, board.spec, st)
        except _DetectTimeoutError:
            timeouts = 1
            d = None
            if size is None:
                size = _bounded_size(path, st.timeout_s)
        if d is not None:
            found.append(d)
    assert size is not None  # every branch above measured it
    result = SourceDetections(
        source=str(path),
        image_size=size,
        frames_tried=tried,
        detections=tuple(found),
        timeouts=timeouts,
    )
    if cache_path is not None and timeouts == 0:
        _write_cache(cache_path, result, file_sha1)
    return result


@dataclass(frozen=True)
class DetectionReport:
    """Everything :func:`detect_sources` found, and what it could not read."""

    board: Board
    sources: tuple[SourceDetections, ...]
    failed: tuple[tuple[str, str], ...] = field(default=())
    #: Inputs dropped because their content is that of an earlier input
    #: (:class:`camoptics.core.inputs.Duplicate`): a copy would count as an independent view.
    duplicates: tuple[Any, ...] = field(default=())

    @property
    def detections(self) -> list[Detection]:
        """All views, in input order."""
        return [d for s in self.sources for d in s.detections]

    @property
    def frames_tried(self) -> int:
        """Images and video frames searched."""
        return sum(s.frames_tried for s in self.sources)

    @property
    def mirrored_sources(self) -> list[str]:
        """Sources in which the board was found in the mirrored image (a mirrored camera or video)."""
        return [s.source for s in self.sources if any(d.mirrored for d in s.detections)]

    @property
    def inverted_sources(self) -> list[str]:
        """Sources in which the board is printed white on black."""
        return [s.source for s in self.sources if any(d.inverted for d in s.detections)]

    @property
    def timeouts(self) -> list[tuple[str, int]]:
        """``(source, frames)`` of the sources whose search ran out of time on some frames."""
        return [(s.source, s.timeouts) for s in self.sources if s.timeouts]


def detect_sources(
    sources: Sequence[str | os.PathLike[str]],
    board: Board | str,
    settings: DetectionSettings | None = None,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    cache: bool = True,
    cache_dir: str | os.PathLike[str] | None = None,
) -> DetectionReport:
    """Detect the board in many images and videos.

    Parameters
    ----------
    sources : sequence of path
        Image files and video files (``.mp4`` ...; frames sampled evenly, at most
        ``settings.video_max_frames`` each).
    board : board or spec string
    settings : DetectionSettings, optional
    workers, scheduler, progress
        Passed to :func:`camoptics.core.batch.run_batch`.
    cache : bool
        Reuse and write corner caches (``.camoptics-corners/`` beside the images, or
        ``cache_dir``), keyed by file content hash, board spec and detector settings.

    Returns
    -------
    DetectionReport
        Per-source detections; unreadable inputs are listed in ``failed`` with the reason, and
        inputs whose content repeats an earlier input's in ``duplicates`` (not detected: a copy
        would count as a second independent view and shrink the error bars).
    """
    from camoptics.core.batch import run_batch
    from camoptics.core.inputs import drop_duplicates

    b = parse_board(board) if isinstance(board, str) else board
    st = settings or DetectionSettings()
    unique, duplicates = drop_duplicates(list(sources))
    items = [
        (s, b.spec, asdict(st), os.fspath(cache_dir) if cache_dir else None, cache)
        for s in unique
    ]
    results = run_batch(
        _detect_one_source,
        items,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        description="detecting",
        label=lambda it: it[0],
    )
    ok = tuple(r.value for r in results if r.ok and r.value is not None)
    failed = tuple((r.item[0], r.error or "") for r in results if not r.ok)
    return DetectionReport(board=b, sources=ok, failed=failed, duplicates=tuple(duplicates))


# -- no board anywhere: why? -------------------------------------------------------------------


def _neighbour_boards(board: Board) -> list[tuple[Board, str]]:
    if isinstance(board, Chessboard):
        c, r = board.columns, board.rows
        cands = [
            ((c - 1, r - 1), "squares counted instead of inner corners"),
            ((c + 1, r + 1), "the outer corners counted too"),
            ((c - 1, r), "one count off"),
            ((c, r - 1), "one count off"),
            ((c + 1, r), "one count off"),
            ((c, r + 1), "one count off"),
        ]
    elif isinstance(board, Charuco):
        c, r = board.squares_x, board.squares_y
        cands = [
            ((c + 1, r + 1), "inner corners counted instead of squares"),
            ((c - 1, r - 1), "one square too many on each side"),
            ((r, c), "columns and rows swapped"),
        ]
    else:
        c, r = board.columns, board.rows
        cands = [
            ((r, c), "columns and rows swapped"),
            ((c - 1, r), "one count off"),
            ((c, r - 1), "one count off"),
            ((c + 1, r), "one count off"),
            ((c, r + 1), "one count off"),
        ]
    out = []
    for (cc, rr), why in cands:
        if min(cc, rr) >= 2 and (cc, rr) != (c, r):
            with contextlib.suppress(ValueError):
                out.append((board.with_size(cc, rr), why))
    return out


def diagnose_no_board(
    sources: Sequence[str | os.PathLike[str]],
    board: Board,
    settings: DetectionSettings | None = None,
    *,
    max_images: int = 3,
) -> str:
    """Explain why ``board`` was found nowhere: try neighbouring sizes, mirroring, inversion.

    Returns one line, e.g. ``"board chessboard:10x7:25mm not found in any of 13 images; found
    as chessboard:9x6:25mm in 3/3 tried (squares counted instead of inner corners?): use --board
    chessboard:9x6:25mm"``.
    """
    st = settings or DetectionSettings()
    st = replace(st, max_side_px=min(st.max_side_px, 1000), detector="auto")
    images: list[tuple[str, NDArray[np.uint8]]] = []
    for s in sources:
        p = Path(s)
        try:
            if p.suffix.lower() in VIDEO_SUFFIXES:
                frames = list(_video_frames(p, 8))
                images.extend((f"{p.name}#{i}", g) for i, g in frames[::3][:2])
            else:
                images.append((p.name, read_grey(p)))
        except (OSError, ValueError):
            continue
        if len(images) >= max_images:
            break
    head = f"board {board.spec} not found in any of {len(sources)} input(s)"
    if not images:
        return head + "; none of them could be read"

    def hits(b: Board, flip: bool = False, invert: bool = False) -> int:
        n = 0
        for _, g in images:
            gg = 255 - g if invert else g
            gg = np.ascontiguousarray(gg[:, ::-1]) if flip else gg
            try:
                if _call_with_time_limit(_detect_spec, st.timeout_s, gg, b.spec, st) is not None:
                    n += 1
            except _DetectTimeoutError:
                pass
        return n

    k = len(images)
    for cand, why in _neighbour_boards(board):
        n = hits(cand)
        if n:
            return (
                f"{head}; found as {cand.spec} in {n}/{k} tried ({why}?): use --board {cand.spec}"
            )
    if not isinstance(board, Charuco):  # ChArUco already tries these by itself
        n = hits(replace(board, inverted=not board.inverted))
        if n:
            flag = "remove :inverted from" if board.inverted else "add :inverted to"
            return f"{head}; found in {n}/{k} tried with the image inverted: {flag} the board spec"
    else:
        import cv2

        d = cv2.aruco.ArucoDetector(board.cv_board().getDictionary())
        n_markers = max(
            len(d.detectMarkers(g)[1] if d.detectMarkers(g)[1] is not None else [])
            for _, g in images
        )
        if n_markers == 0:
            return (
                f"{head}; no {board.dictionary} marker decoded (also tried mirrored and "
                "inverted): check the dictionary"
            )
        return (
            f"{head}; {n_markers} markers decode but fewer than {st.min_corners} corners "
            "interpolate: check the square/marker sizes and the :legacy flag"
        )
    return (
        f"{head} (also tried neighbouring sizes and an inverted image): check the board spec "
        "and that the board is fully visible"
    )
