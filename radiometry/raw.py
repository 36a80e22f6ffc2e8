"""Raw decoding to linear camera RGB: black = 0, white (saturation) = 1, float32.

The decode is written out step by step instead of trusting one ``rawpy.postprocess`` call,
because three of LibRaw's defaults break linearity or colour on real files (measured on public
test files: syoyo/tinydng's colorchart.dng, imageio/test_images' Blackmagic.dng and
Nikon_uncompressed.nef, letmaik/rawpy's RAW_KODAK_DC50.KDC; see also the LibRaw issues of [2]_):

- LibRaw rescales by the frame's own maximum unless ``adjust_maximum_thr=0`` (colorchart.dng
  came out x1.285); here the scale is always ``(raw - black) / (white - black)`` with the
  per-channel black levels and the file's (or a measured) white level;
- ``rgb_xyz_matrix`` is all zero for every DNG; the camera matrix is taken from
  ``color_matrix`` (LibRaw's rgb_cam) or, when that is zero too, from the DNG ColorMatrix tags;
- the Nikon film-scanner NEF is a 3/4-plane stack with a stated white level of 255 but 16-bit
  data: the default decode clips 87.5 % of it. Non-CFA files are recognised, and a white level
  below the data maximum is replaced by the full range of the data's bit depth.

The scaling and the camera matrix follow dcraw [1]_ and the DNG colour mapping [3]_. Steps:
read the mosaic -> subtract black (or a dark frame) -> scale by white -> demosaic
(``half``: one pixel per CFA quad; ``bilinear``/``ea``: OpenCV on the scaled mosaic, the fast
path; ``vng``/``ppg``/``ahd``/``dcb``/``dht``/``aahd``: LibRaw with the linear recipe) -> white
balance -> colour (camera RGB, CIE XYZ or linear sRGB).

References
----------
.. [1] D. Coffin, dcraw.c (``scale_colors``, ``cam_xyz_coeff``), https://www.dechifro.org/dcraw/
.. [2] LibRaw API notes, ``adjust_maximum_thr``; LibRaw issues #189, #425, #619, #751.
.. [3] Adobe, Digital Negative (DNG) Specification 1.6, chapter 6 "Mapping Camera Color Space
   to CIE XYZ Space" (ColorMatrix, AsShotNeutral).
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.core.errors import reading
from camoptics.core.limits import check_pixels
from camoptics.radiometry.dng import camera_from_srgb, merged_tags, read_dng_mosaic
from camoptics.radiometry.kdc import read_kdc_mosaic

# LibRaw's OpenMP thread pool does not survive fork(): a process that ran a LibRaw demosaic
# (AHD, VNG, ...) on several OpenMP threads and then forks batch workers deadlocks in them
# (measured here; rawpy warns about it). Every LibRaw call of this module therefore runs with one
# OpenMP thread (_libraw_threads, threadpoolctl's limit, restored afterwards): no pool is ever
# made, batches parallelise over processes, and nothing changes for the rest of the process (this
# was OMP_NUM_THREADS=1 set at import, which also reached every other OpenMP library).
_OPENMP: Any = None


@contextlib.contextmanager
def _libraw_threads() -> Iterator[None]:
    """One OpenMP thread for LibRaw (rawpy's libgomp) inside the block, this thread only."""
    global _OPENMP
    import warnings

    import rawpy  # noqa: F401  (loads the libgomp that the limit must see)

    if _OPENMP is None:
        from threadpoolctl import ThreadpoolController

        _OPENMP = ThreadpoolController()
    with _OPENMP.limit(limits=1, user_api="openmp"), warnings.catch_warnings():
        # rawpy warns about OpenMP in every forked batch worker; with one thread there is no pool
        warnings.filterwarnings("ignore", message="rawpy is being used in a process created by multiprocessing")
        yield

__all__ = [
    "DEMOSAIC_METHODS",
    "LIBRAW_DEMOSAIC",
    "OPENCV_DEMOSAIC",
    "DecodedRaw",
    "Exif",
    "Mosaic",
    "RawInfo",
    "apply_white_balance",
    "camera_to_colour",
    "colour_matrix",
    "decode_raw",
    "demosaic",
    "half_size",
    "load_dark",
    "raw_image_size",
    "read_mosaic",
    "read_raw_info",
    "read_raw_tags",
    "white_balance_multipliers",
]

#: Demosaic methods done by OpenCV on the mosaic we scaled ourselves (the fast path).
OPENCV_DEMOSAIC = ("bilinear", "ea")
#: Demosaic methods done by LibRaw (16-bit, linear recipe with ``adjust_maximum_thr=0``).
#: ``vng`` is LibRaw's because OpenCV's VNG accepts 8-bit input only (measured in 5.1).
LIBRAW_DEMOSAIC = ("vng", "ppg", "ahd", "dcb", "dht", "aahd", "linear")
DEMOSAIC_METHODS = ("half", *OPENCV_DEMOSAIC, *LIBRAW_DEMOSAIC)
COLOURS = ("camera", "xyz", "xyz-d50", "srgb-linear")

@dataclass(frozen=True)
class Exif:
    """Exposure metadata of a capture (SI units; ``None`` when the file does not say).

    Attributes
    ----------
    exposure_s : float or None
        Exposure time in seconds.
    iso : float or None
        ISO speed (ISO 12232 sensitivity as the camera records it).
    f_number : float or None
        Aperture f-number N = f / D.
    focal_length_m : float or None
        Focal length in metres.
    timestamp : str or None
        Capture time as the file records it (ISO 8601 when rawpy parsed it).
    """

    exposure_s: float | None = None
    iso: float | None = None
    f_number: float | None = None
    focal_length_m: float | None = None
    timestamp: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain dict with the unit in every key."""
        return {
            "exposure_s": self.exposure_s,
            "iso": self.iso,
            "f_number": self.f_number,
            "focal_length_m": self.focal_length_m,
            "timestamp": self.timestamp,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Exif:
        """Inverse of :meth:`to_dict`."""
        return cls(**{k: d.get(k) for k in ("exposure_s", "iso", "f_number", "focal_length_m", "timestamp")})


#: JSON keys carry the unit (docs/conventions.md): raw levels in DN, sizes in pixels.
_UNIT_KEYS = {"black_levels": "black_levels_dn", "white_level": "white_level_dn", "size": "size_px"}


@dataclass(frozen=True)
class RawInfo:
    """What a raw file says about itself, after our corrections of LibRaw's traps.

    Attributes
    ----------
    path : str
        The file.
    make, model : str
        Camera maker and model ("" when unknown).
    kind : str
        ``"cfa"`` for a Bayer mosaic, ``"non-cfa"`` for a stack of full-resolution planes
        (film scanners, sRAW, Foveon).
    cfa_pattern : str or None
        The 2x2 Bayer pattern read row by row from the top-left visible pixel, e.g. ``"RGGB"``.
    pattern_indices : tuple of tuple of int or None
        LibRaw's colour index per quad position (0 R, 1 G, 2 B, 3 second G).
    black_levels : tuple of float
        Black level per colour index (LibRaw's ``black_level_per_channel``), raw DN.
    white_level : float
        The saturation level used for scaling, raw DN.
    white_level_source : str
        Where ``white_level`` came from (file, measured, user, or bit depth with the reason).
    camera_wb, daylight_wb : tuple of 3 float or None
        White-balance multipliers (R, G, B) normalised to G = 1.
    color_matrix : tuple of tuple of float or None
        3x3 camera RGB (white-balanced) -> linear sRGB (LibRaw's rgb_cam), ``None`` when the file
        has none.
    color_matrix_source : str
        ``"libraw color_matrix"``, ``"DNG ColorMatrixN"`` or ``"none"``.
    rgb_xyz_matrix : tuple of tuple of float or None
        LibRaw's XYZ -> camera matrix, or ``None`` when it is all zero (every DNG tested).
    size : tuple of int
        Visible image size (width, height) in pixels.
    planes : int
        Colour planes of a non-CFA file (3 for the scanner), 1 for a CFA.
    exif : Exif
        Exposure, ISO, f-number, focal length.
    dng_colour : dict or None
        A DNG's colour profile (:meth:`camoptics.radiometry.dngcolour.DngColourProfile.to_dict`):
        its colour conversions follow the DNG specification's chapter 6; ``None`` for other
        raws.
    baseline_exposure_ev : float or None
        A DNG's BaselineExposure (EV), reported and not applied; ``None`` for other raws.
    """

    path: str
    make: str
    model: str
    kind: str
    cfa_pattern: str | None
    pattern_indices: tuple[tuple[int, ...], ...] | None
    black_levels: tuple[float, ...]
    white_level: float
    white_level_source: str
    camera_wb: tuple[float, float, float] | None
    daylight_wb: tuple[float, float, float] | None
    color_matrix: tuple[tuple[float, ...], ...] | None
    color_matrix_source: str
    rgb_xyz_matrix: tuple[tuple[float, ...], ...] | None
    size: tuple[int, int]
    planes: int
    exif: Exif = field(default_factory=Exif)
    dng_colour: dict[str, Any] | None = None
    baseline_exposure_ev: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-able)."""
        d = {_UNIT_KEYS.get(k, k): getattr(self, k) for k in self.__dataclass_fields__ if k != "exif"}
        d["exif"] = self.exif.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RawInfo:
        """Inverse of :meth:`to_dict`."""
        back = {v: k for k, v in _UNIT_KEYS.items()}
        kw = {back.get(k, k): v for k, v in d.items()}
        kw["exif"] = Exif.from_dict(d.get("exif", {}))

        def tup(v: Any) -> Any:
            return tuple(tup(x) for x in v) if isinstance(v, (list, tuple)) else v

        for k in (
            "pattern_indices",
            "black_levels",
            "camera_wb",
            "daylight_wb",
            "color_matrix",
            "rgb_xyz_matrix",
            "size",
        ):
            if kw.get(k) is not None:
                kw[k] = tup(kw[k])
        return cls(**kw)


@dataclass(frozen=True)
class Mosaic:
    """A scaled raw mosaic: ``(raw - black) / (white - black)``, float32, before demosaicing.

    Attributes
    ----------
    data : ndarray
        ``(H, W)`` for a CFA, ``(H, W, planes)`` for a non-CFA file; dimensionless, black 0,
        white 1 (dark-frame noise may go slightly negative; nothing is clipped).
    saturated : ndarray of bool
        Same shape: the raw value reached ``saturation`` x the white level.
    info : RawInfo
    dark_subtracted : bool
        A dark frame was subtracted instead of the constant black levels.
    """

    data: NDArray[np.float32]
    saturated: NDArray[np.bool_]
    info: RawInfo
    dark_subtracted: bool = False


@dataclass(frozen=True)
class DecodedRaw:
    """A decoded image with the mask of clipped pixels and a record of every step.

    Attributes
    ----------
    image : ndarray
        ``(H, W, 3)`` float32, linear; black 0, white 1 before white balance (white-balanced
        and colour-converted values may exceed 1; they are not clipped).
    saturated : ndarray of bool
        ``(H, W)``: some raw sample contributing to the pixel was saturated.
    info : RawInfo
    steps : dict
        Every step and its parameters (demosaic, white balance multipliers, colour matrix).
    """

    image: NDArray[np.float32]
    saturated: NDArray[np.bool_]
    info: RawInfo
    steps: dict[str, Any]


# --------------------------------------------------------------------------------------------
# metadata


def _open(path: str | os.PathLike[str]) -> Any:
    """``rawpy.imread`` with the size check; call it inside :func:`_libraw_threads`."""
    import rawpy

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"raw file not found: {p}")
    try:
        raw = rawpy.imread(str(p))
    except Exception as exc:  # rawpy raises LibRawFileUnsupportedError, LibRawIOError, ...
        raise ValueError(f"{p}: expected a raw file LibRaw can read, got {type(exc).__name__}: {exc}") from None
    try:  # the size LibRaw read from the header; the pixels are unpacked later, on first use
        check_pixels(raw.sizes.raw_width, raw.sizes.raw_height, f"{p}: raw image")
    except BaseException:
        raw.close()
        raise
    return raw


def _tiff_tags(path: Path) -> dict[str, Any]:
    """DNG/TIFF-EP tags of the first IFDs and the EXIF IFD (empty for non-TIFF raws)."""
    try:
        import tifffile

        with tifffile.TiffFile(path) as tif:
            return merged_tags(tif.pages)
    except Exception:  # not a TIFF container (CR3, RAF...): LibRaw's metadata is all we have
        return {}


def _rational(v: Any) -> float | None:
    if v is None:
        return None
    if isinstance(v, tuple) and len(v) == 2:
        num, den = v
        return float(num) / float(den) if den else None
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def _positive(v: float | None) -> float | None:
    return v if v is not None and math.isfinite(v) and v > 0 else None


def _read_exif(other: Any, tags: dict[str, Any]) -> Exif:
    """EXIF from the TIFF tags when present (an explicit 0 means unknown), else LibRaw's ``other``
    (``None``: the tags only)."""
    fields: dict[str, Any] = {}
    for key, tag, attr in (
        ("exposure_s", "ExposureTime", "shutter_speed"),
        ("f_number", "FNumber", "aperture"),
        ("focal_length_m", "FocalLength", "focal_length"),
        ("iso", "ISOSpeedRatings", "iso_speed"),
    ):
        # colorchart.dng: EXIF ExposureTime 0/1000000 but LibRaw reports 1.0 s: trust the tag.
        lib = float(getattr(other, attr)) if other is not None else None
        val = _rational(tags[tag]) if tag in tags else _positive(lib)
        if isinstance(tags.get(tag), tuple) and len(tags[tag]) not in (2,):
            val = _rational(tags[tag][0])
        val = _positive(val)
        if val is not None and key == "focal_length_m":
            val = val * 1e-3  # EXIF focal length is in millimetres
        fields[key] = val
    ts = None
    if other is not None and other.timestamp is not None and other.timestamp.year > 1970:
        ts = other.timestamp.isoformat()
    else:  # LibRaw's order: DateTimeOriginal, else the IFD's DateTime; in LibRaw's ISO format
        stamp = tags.get("DateTimeOriginal") or tags.get("DateTime")
        ts = _iso_datetime(str(stamp)) if stamp else None
    return Exif(timestamp=ts, **fields)


def _iso_datetime(stamp: str) -> str:
    """EXIF ``YYYY:MM:DD HH:MM:SS`` -> ISO 8601 ``YYYY-MM-DDTHH:MM:SS`` (anything else as is)."""
    import datetime

    try:
        return datetime.datetime.strptime(stamp.strip().rstrip("\x00"), "%Y:%m:%d %H:%M:%S").isoformat()
    except ValueError:
        return stamp


def _matrix_or_none(m: ArrayLike, rows: int = 3) -> tuple[tuple[float, ...], ...] | None:
    a = np.asarray(m, dtype=float)[:rows, :3]
    if a.size == 0 or not np.any(a):
        return None
    return tuple(tuple(float(x) for x in row) for row in a)


def _wb(v: ArrayLike, colours: str) -> tuple[float, float, float] | None:
    """LibRaw's 4-entry multipliers (indexed by colour) -> (R, G, B) normalised to G = 1."""
    a = np.asarray(v, dtype=float)
    if a.size < 3 or not np.all(np.isfinite(a[:3])) or np.any(a[:3] <= 0):
        return None
    idx = {c: colours.index(c) for c in "RGB" if c in colours}
    if len(idx) < 3:
        return None
    rgb = np.array([a[idx["R"]], a[idx["G"]], a[idx["B"]]])
    return (float(rgb[0] / rgb[1]), 1.0, float(rgb[2] / rgb[1]))


def _dng_color_matrix(tags: dict[str, Any]) -> NDArray[np.float64] | None:
    """Camera -> linear sRGB from the DNG ColorMatrix tags, as dcraw's ``cam_xyz_coeff`` [1].

    ColorMatrixN maps XYZ to camera space [3]; the one calibrated under D65 (illuminant 21) is
    preferred, else the last one present. The rows of camera-from-sRGB are normalised to sum 1
    (so that sRGB white gives unit camera values, i.e. after white balance), then inverted.
    """
    cam_rgb = camera_from_srgb(tags)
    if cam_rgb is None:
        return None
    return np.linalg.pinv(cam_rgb / cam_rgb.sum(axis=1, keepdims=True))


def _dng_daylight(tags: dict[str, Any]) -> NDArray[np.float64] | None:
    """dcraw's ``pre_mul`` for a DNG: 1 / row sums of camera-from-sRGB (sRGB white -> equal)."""
    cam_rgb = camera_from_srgb(tags)
    if cam_rgb is None:
        return None
    sums = cam_rgb.sum(axis=1)
    return 1.0 / sums if np.all(sums > 0) else None


def _resolve_white(
    file_white: float, white_level: float | str | None, data: NDArray[Any], kind: str
) -> tuple[float, str]:
    if white_level is None or white_level == "file":
        if kind == "cfa":
            return file_white, "file white_level"
        data_max = float(data.max()) if data.size else 0.0
        if data_max > file_white:
            # The scanner NEF says 255 over 16-bit data; scaling by it clips 87.5 % of the frame.
            bits = max(int(data_max).bit_length(), 1)
            white = float(2**bits - 1)
            return white, (
                f"bit depth: file white_level {file_white:g} < data maximum {data_max:g}, used 2^{bits}-1 = {white:g}"
            )
        return file_white, "file white_level"
    if white_level == "measured":
        return float(data.max()), "measured: maximum of the raw data (meaningful only with clipped highlights)"
    try:
        white = float(white_level)
    except (TypeError, ValueError):
        raise ValueError(
            f"white_level must be None, 'file', 'measured' or a number of raw DN, got {white_level!r}"
        ) from None
    return white, "user"


def _info(raw: Any, path: Path, white_level: float | str | None = None) -> RawInfo:
    import rawpy

    tags = _tiff_tags(path)
    colours = raw.color_desc.decode("ascii", "replace") if raw.color_desc else "RGBG"
    is_cfa = raw.raw_type == rawpy.RawType.Flat and raw.raw_pattern is not None
    data = raw.raw_image_visible
    if is_cfa:
        pat = np.asarray(raw.raw_pattern)
        if pat.shape != (2, 2):
            raise ValueError(
                f"{path}: expected a 2x2 Bayer pattern, got a {pat.shape} pattern "
                "(X-Trans and other CFAs are not supported)"
            )
        pattern = "".join(colours[i] for i in pat.ravel())
        indices: tuple[tuple[int, ...], ...] | None = tuple(tuple(int(x) for x in r) for r in pat)
        planes = 1
        kind = "cfa"
    else:
        pattern, indices, kind = None, None, "non-cfa"
        planes = int(min(raw.num_colors, data.shape[-1])) if data.ndim == 3 else 1
        data = data[..., :planes] if data.ndim == 3 else data
    white, white_src = _resolve_white(float(raw.white_level), white_level, data, kind)
    cm = _matrix_or_none(raw.color_matrix)
    cm_src = "libraw color_matrix" if cm is not None else "none"
    if cm is None:
        dng = _dng_color_matrix(tags)
        if dng is not None:
            cm = _matrix_or_none(dng)
            cm_src = "DNG ColorMatrixN"
    if cm is None and "kodak" in str(tags.get("Make", "")).lower():
        from camoptics.radiometry import kdc

        kodak = kdc.color_matrix(path)
        if kodak is not None:
            cm, cm_src = _matrix_or_none(kodak), kdc.MATRIX_SOURCE
    h, w = raw.raw_image_visible.shape[:2]
    make = str(tags.get("Make", "") or "").strip()
    model = str(tags.get("Model", tags.get("UniqueCameraModel", "")) or "").strip()
    profile = _dng_profile(tags) if is_cfa or planes == 3 else None
    return RawInfo(
        path=str(path),
        make=make,
        model=model,
        kind=kind,
        cfa_pattern=pattern,
        pattern_indices=indices,
        black_levels=tuple(float(b) for b in raw.black_level_per_channel),
        white_level=white,
        white_level_source=white_src,
        camera_wb=_wb(raw.camera_whitebalance, colours),
        daylight_wb=_wb(raw.daylight_whitebalance, colours),
        color_matrix=cm,
        color_matrix_source=cm_src,
        rgb_xyz_matrix=_matrix_or_none(raw.rgb_xyz_matrix),
        size=(int(w), int(h)),
        planes=planes,
        exif=_read_exif(raw.other, tags),
        dng_colour=None if profile is None else profile.to_dict(),
        baseline_exposure_ev=None if profile is None else profile.baseline_exposure_ev,
    )


def _dng_profile(tags: dict[str, Any]) -> Any:
    """The DNG colour profile of a DNG's tags, or ``None`` (not a DNG, or no ColorMatrix1)."""
    if "DNGVersion" not in tags:
        return None
    from camoptics.radiometry.dngcolour import DngColourProfile

    try:
        return DngColourProfile.from_tags(tags)
    except (ValueError, np.linalg.LinAlgError):  # singular or malformed matrices: no DNG colour
        return None


def _libraw_indices(pattern: str) -> tuple[tuple[int, ...], ...]:
    """LibRaw's colour index per quad position for ``color_desc == "RGBG"``: R 0, G 1, B 2, and 3
    for the green that shares its row with blue (``RGGB`` -> ((0, 1), (3, 2)))."""
    rows = (pattern[:2], pattern[2:])
    idx = []
    for row in rows:
        idx.append(tuple(3 if c == "G" and "B" in row else "RGB".index(c) for c in row))
    return tuple(idx)


def _cfa_info(
    path: Path,
    data: NDArray[Any],
    pattern: str,
    tags: dict[str, Any],
    *,
    white: float,
    white_level: float | str | None,
    quad_black: NDArray[Any],
    camera_wb: tuple[float, float, float] | None,
    daylight_wb: tuple[float, float, float] | None,
    matrix: NDArray[np.float64] | None,
    matrix_source: str,
    profile: Any = None,
) -> RawInfo:
    """RawInfo of a CFA mosaic read without LibRaw, in the shape the LibRaw path gives it.

    ``quad_black`` is the black level per 2x2 position; ``white`` the file's white level
    (resolved against ``white_level`` as :func:`read_mosaic` documents).
    """
    indices = _libraw_indices(pattern)
    black = [0.0] * 4
    for i in (0, 1):
        for j in (0, 1):
            black[indices[i][j]] = float(quad_black[i, j])
    white_dn, white_src = _resolve_white(white, white_level, data, "cfa")
    return RawInfo(
        path=str(path),
        make=str(tags.get("Make", "") or "").strip(),
        model=str(tags.get("Model", tags.get("UniqueCameraModel", "")) or "").strip(),
        kind="cfa",
        cfa_pattern=pattern,
        pattern_indices=indices,
        black_levels=tuple(black),
        white_level=white_dn,
        white_level_source=white_src,
        camera_wb=camera_wb,
        daylight_wb=daylight_wb,
        color_matrix=None if matrix is None else _matrix_or_none(matrix),
        color_matrix_source=matrix_source if matrix is not None else "none",
        rgb_xyz_matrix=None,  # all zero from LibRaw for every DNG (LibRaw#425, #751) and the DC50
        size=(int(data.shape[1]), int(data.shape[0])),
        planes=1,
        exif=_read_exif(None, tags),
        dng_colour=None if profile is None else profile.to_dict(),
        baseline_exposure_ev=None if profile is None else profile.baseline_exposure_ev,
    )


@dataclass(frozen=True)
class _Opcodes:
    """A DNG's opcode lists (bytes by list number) and what OpcodeList1 did while reading."""

    lists: dict[int, bytes] = field(default_factory=dict)
    records: tuple[dict[str, Any], ...] = ()
    enabled: bool = True

    def parsed(self, n: int) -> list[Any]:
        if not self.enabled or n not in self.lists:
            return []
        from camoptics.radiometry.dngopcodes import parse_opcode_list

        return parse_opcode_list(self.lists[n], list_number=n)

    def skipped(self) -> list[dict[str, Any]]:
        """Records of every opcode, not applied (``--no-opcodes``)."""
        from camoptics.radiometry.dngopcodes import parse_opcode_list

        out = []
        for n, data in sorted(self.lists.items()):
            for op in parse_opcode_list(data, list_number=n):
                out.append({"list": n, **op.summary(), "applied": False, "reason": "opcodes off (--no-opcodes)"})
        return out


def _dng_source(
    path: Path, white_level: float | str | None, *, opcodes: bool = True
) -> tuple[RawInfo, NDArray[np.uint16], str, _Opcodes] | None:
    """RawInfo, visible mosaic, decoder and opcode lists of a DNG read by :mod:`camoptics.radiometry.dng`,
    or ``None`` (use LibRaw). OpcodeList1 is applied to the stored values here when ``opcodes``."""
    from camoptics.core.batch import default_workers, in_worker

    m = read_dng_mosaic(path, threads=1 if in_worker() else default_workers(), opcodes=opcodes)
    if m is None:
        return None
    daylight = _dng_daylight(m.tags)
    info = _cfa_info(
        path,
        m.data,
        m.pattern,
        m.tags,
        white=m.white,
        white_level=white_level,
        quad_black=m.black,
        camera_wb=_wb(np.r_[1.0 / m.as_shot_neutral, 0.0], "RGBG"),
        daylight_wb=None if daylight is None else _wb(np.r_[daylight, 0.0], "RGBG"),
        matrix=_dng_color_matrix(m.tags),
        matrix_source="DNG ColorMatrixN",
        profile=_dng_profile(m.tags),
    )
    return info, m.data, m.decoder, _Opcodes(m.opcode_lists, m.opcode_records, opcodes)


def _kdc_source(
    path: Path, white_level: float | str | None, *, opcodes: bool = True
) -> tuple[RawInfo, NDArray[np.uint16], str, _Opcodes] | None:
    """RawInfo and mosaic of a Kodak DC50 KDC decoded by :mod:`camoptics.radiometry.kdc`, or ``None``.

    The RawInfo is the one LibRaw's path gives (tests/radiometry/test_kdc.py compares them):
    LibRaw's model table has unit white-balance multipliers and ISO 84 for the DC50. ``opcodes``
    is the DNG reader's argument: a KDC has no opcode lists.
    """
    from camoptics.radiometry import kdc

    m = read_kdc_mosaic(path)
    if m is None:
        return None
    info = _cfa_info(
        path,
        m.data,
        m.pattern,
        {"ISOSpeedRatings": kdc.ISO, **m.tags},
        white=m.white,
        white_level=white_level,
        quad_black=np.zeros((2, 2)),
        camera_wb=(1.0, 1.0, 1.0),
        daylight_wb=(1.0, 1.0, 1.0),
        matrix=m.color_matrix,
        matrix_source=kdc.MATRIX_SOURCE,
    )
    return info, m.data, m.decoder, _Opcodes()


@contextlib.contextmanager
def _source(
    path: str | os.PathLike[str],
    white_level: float | str | None = None,
    *,
    libraw: bool = False,
    opcodes: bool = True,
) -> Iterator[tuple[RawInfo, NDArray[Any], Any, str, _Opcodes]]:
    """``(info, visible mosaic, LibRaw handle or None, decoder, DNG opcode lists)`` of a raw file.

    DNGs that :func:`camoptics.radiometry.dng.read_dng_mosaic` handles and Kodak DC50 KDCs that
    :func:`camoptics.radiometry.kdc.read_kdc_mosaic` handles are read without LibRaw (its unpack is most
    of a decode's time); everything else, and ``libraw=True`` (LibRaw's demosaic needs its
    handle), goes through rawpy. A DNG's OpcodeList1 is applied to the stored values on either
    path when ``opcodes``; lists 2 and 3 are returned for the decode. The mosaic is only valid
    inside the ``with`` block.
    """
    p = Path(path)
    if not libraw and p.is_file():
        # formats read without LibRaw, by suffix; a reader returns None for what it cannot read
        reader = {".dng": _dng_source, ".kdc": _kdc_source}.get(p.suffix.lower())
        fast = None
        if reader is not None:
            with reading(p, "a raw file"):
                fast = reader(p, white_level) if opcodes else reader(p, white_level, opcodes=False)
        if fast is not None:
            info, vis, decoder, ops = fast
            yield info, vis, None, decoder, ops
            return
    with _libraw_threads():
        with reading(p, "a raw file"):
            raw = _open(p)
        with raw:
            yield from _libraw_source(raw, p, white_level, opcodes)


def _libraw_source(
    raw: Any, p: Path, white_level: float | str | None, opcodes: bool
) -> Iterator[tuple[RawInfo, NDArray[Any], Any, str, _Opcodes]]:
    """The LibRaw branch of :func:`_source` (inside :func:`_libraw_threads`)."""
    import rawpy

    with reading(p, "a raw file"):
        try:  # rawpy unpacks on the first metadata question: a truncated file fails here
            info = _info(raw, p, white_level)
            vis = raw.raw_image_visible
        except rawpy.LibRawError as exc:
            raise ValueError(
                f"{p}: expected raw data LibRaw can decode, got {type(exc).__name__}: {exc!s} "
                "(a truncated or corrupt file?)"
            ) from None
        ops = _Opcodes(enabled=opcodes)
        if p.suffix.lower() == ".dng":
            from camoptics.radiometry.dng import read_opcode_lists

            ops = _Opcodes(read_opcode_lists(p), (), opcodes)
            if opcodes and 1 in ops.lists:
                ops = _Opcodes(ops.lists, _list1_into_libraw(p, raw, vis, ops), opcodes)
    yield info, vis, raw, "rawpy/LibRaw unpack", ops


def _list1_into_libraw(p: Path, raw: Any, vis: NDArray[Any], ops: _Opcodes) -> tuple[dict[str, Any], ...]:
    """Apply a DNG's OpcodeList1 for LibRaw's demosaic: LibRaw linearises at unpack, so the
    stored values it started from are read again here (our reader applies the list before the
    LinearizationTable) and written into LibRaw's buffer."""
    m = read_dng_mosaic(p, opcodes=True)
    if m is not None and m.data.shape == vis.shape:
        vis[...] = m.data
        return m.opcode_records
    raise ValueError(
        f"{p}: this DNG's OpcodeList1 needs camoptics' DNG reader, which cannot read its mosaic; "
        "expected a Bayer DNG it reads, or --no-opcodes"
    )


def read_raw_info(path: str | os.PathLike[str], *, white_level: float | str | None = None) -> RawInfo:
    """Read a raw file's pattern, levels, white balance, matrices and EXIF.

    Parameters
    ----------
    path : path-like
        Any raw file LibRaw reads (DNG, NEF, CR2, KDC, ...).
    white_level : None, "file", "measured" or float
        See :func:`read_mosaic`.

    Returns
    -------
    RawInfo
    """
    with _source(path, white_level) as (info, _vis, _raw, _decoder, _ops):
        return info


def raw_image_size(path: str | os.PathLike[str]) -> tuple[int, int] | None:
    """``(width, height)`` of a raw file's mosaic from its header (nothing decoded), or ``None``.

    For planning memory (:func:`camoptics.radiometry.pipeline.correct_files`); a file that cannot
    be read gives ``None`` here and its error when it is decoded.
    """
    p = Path(path)
    try:
        if p.suffix.lower() == ".dng":
            import tifffile

            with tifffile.TiffFile(p) as tif:
                pages = cast("list[tifffile.TiffPage]", tif.pages)  # TiffPage objects unless useframes is set
                sizes = [(pg.imagewidth, pg.imagelength) for pg in pages]
                for pg in tif.pages:
                    sizes += [(sp.imagewidth, sp.imagelength) for sp in (getattr(pg, "pages", None) or [])]
            return max(sizes, key=lambda wh: wh[0] * wh[1]) if sizes else None
        import rawpy

        with _libraw_threads(), rawpy.imread(str(p)) as raw:
            return int(raw.sizes.raw_width), int(raw.sizes.raw_height)
    except Exception:  # unreadable: decoding it reports why
        return None


def read_raw_tags(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The TIFF/EXIF tags of a raw file, by tifffile's names (``FocalLength``, ``SubjectDistance``...).

    IFD 0 and the IFDs chained after it, with the EXIF IFD's tags spread in; the first IFD that
    has a tag wins (TIFF/EP raws such as the DC50's KDC keep their EXIF tags in IFD 0). Values
    are as tifffile gives them: rationals as ``(numerator, denominator)`` tuples. A raw that is
    not a TIFF container (CR3, RAF, ...) gives ``{}``: only LibRaw's values in
    ``RawInfo.exif`` are known for it.

    Raises
    ------
    FileNotFoundError
        When the file does not exist.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"raw file not found: {p}")
    return _tiff_tags(p)


# --------------------------------------------------------------------------------------------
# mosaic


def _slot_levels(info: RawInfo) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Black level and 1 / (white - black) per 2x2 CFA slot (CFA) or per plane (non-CFA)."""
    black_c = np.asarray(info.black_levels, dtype=np.float64)
    if info.kind == "cfa":
        black = black_c[np.asarray(info.pattern_indices)]
    else:
        black = black_c[: info.planes] if black_c.size >= info.planes else np.zeros(info.planes)
    span = info.white_level - black
    if np.any(span <= 0):
        raise ValueError(
            f"{info.path}: expected white level {info.white_level:g} above the black "
            f"levels {info.black_levels}, got a non-positive range"
        )
    return black.astype(np.float32), (1.0 / span).astype(np.float32)


def _slots(a: NDArray[Any]) -> list[tuple[int, int, NDArray[Any]]]:
    """The four strided CFA sub-images of a mosaic (views, no copy)."""
    return [(i, j, a[i::2, j::2]) for i in (0, 1) for j in (0, 1)]


def _scale_cfa(
    vis: NDArray[Any],
    info: RawInfo,
    dark: NDArray[np.float32] | None,
    saturation: float,
    *,
    quantise: bool = False,
) -> tuple[NDArray[Any], NDArray[np.bool_]]:
    """Scale a CFA mosaic slot by slot (no full-size black map); optionally to uint16 for OpenCV."""
    black, inv = _slot_levels(info)
    out = np.empty(vis.shape, dtype=np.uint16 if quantise else np.float32)
    sat = np.empty(vis.shape, dtype=bool)
    tmp = np.empty((vis.shape[0] // 2 + 1, vis.shape[1] // 2 + 1), dtype=np.float32)
    for i, j, v in _slots(vis):
        t = tmp[: v.shape[0], : v.shape[1]]
        np.subtract(v, black[i, j] if dark is None else dark[i::2, j::2], out=t, dtype=np.float32)
        if quantise:
            t *= inv[i, j] * np.float32(65535.0)
            t += np.float32(0.5)
            np.clip(t, 0, 65535, out=t)
            out[i::2, j::2] = t
        else:
            np.multiply(t, inv[i, j], out=out[i::2, j::2])
        # raw >= black + saturation (white - black), on the raw values (not the dark-subtracted)
        np.greater_equal(v, black[i, j] + saturation / inv[i, j], out=sat[i::2, j::2])
    return out, sat


def _scale_planes(
    vis: NDArray[Any], info: RawInfo, dark: NDArray[np.float32] | None, saturation: float
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    black, inv = _slot_levels(info)
    data = vis[..., : info.planes] if vis.ndim == 3 else vis[..., None]
    base = black if dark is None else dark.reshape(data.shape)
    out = ((data.astype(np.float32) - base) * inv).astype(np.float32)
    sat = data >= black + saturation / inv
    return out, sat


def _half_cfa(
    vis: NDArray[Any], info: RawInfo, dark: NDArray[np.float32] | None, saturation: float
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Half-size straight from the raw slots: R, mean of the two G, B per quad (vectorised).

    Each channel is built in its own contiguous plane and the three are interleaved once
    (``cv2.merge``); the saturation test compares the raw integers with the integer threshold
    ``ceil(black + saturation (white - black))`` (the same test for integer raw values). Before
    issue 21b every slot was added into the interleaved output in place and compared as floats:
    3 of the 5 ms of the 1182 x 1888 colorchart.dng went there.
    """
    import cv2

    black, inv = _slot_levels(info)
    h2, w2 = vis.shape[0] // 2, vis.shape[1] // 2
    chan = _rgb_index(info)[np.asarray(info.pattern_indices)]
    counts = np.bincount(chan.ravel(), minlength=3).astype(np.float32)
    planes: list[NDArray[np.float32] | None] = [None, None, None]
    sat = np.zeros((h2, w2), dtype=bool)
    hit = np.empty((h2, w2), dtype=bool)
    tmp = np.empty((h2, w2), dtype=np.float32)
    integer = vis.dtype.kind == "u"
    for i, j, v in _slots(vis):
        v = v[:h2, :w2]
        c = int(chan[i, j])
        np.subtract(
            v,
            black[i, j] if dark is None else dark[i : 2 * h2 : 2, j : 2 * w2 : 2],
            out=tmp,
            dtype=np.float32,
        )
        scale = inv[i, j] / counts[c]
        acc = planes[c]
        if acc is None:
            planes[c] = tmp * scale
        else:
            tmp *= scale
            acc += tmp
        thr = black[i, j] + saturation / inv[i, j]
        if integer:
            t = math.ceil(float(thr))
            if t > np.iinfo(vis.dtype).max:
                continue
            np.greater_equal(v, max(t, 0), out=hit)
        else:
            np.greater_equal(v, thr, out=hit)
        sat |= hit
    # a pattern without a colour: zeros there, as before
    full: list[NDArray[np.float32]] = [np.zeros((h2, w2), np.float32) if q is None else q for q in planes]
    return np.asarray(cv2.merge(full), dtype=np.float32).reshape(h2, w2, 3), sat


def load_dark(paths: ArrayLike | str | os.PathLike[str] | list[Any]) -> NDArray[np.float32]:
    """Average dark frames into one raw-DN array (black level included) for subtraction.

    Parameters
    ----------
    paths : path or list of paths
        Raw dark frames taken with the lens capped, at the exposure time and ISO of the images.

    Returns
    -------
    ndarray
        ``(H, W)`` (CFA) or ``(H, W, planes)`` float32 mean raw values, in raw DN.

    References
    ----------
    .. [1] dcraw man page, option ``-K`` (subtract a dark frame made with ``dcraw -D -4 -j -t 0``).
    """
    items = [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)  # type: ignore[arg-type]
    if not items:
        raise ValueError("expected at least one dark frame, got none")
    acc: NDArray[np.float64] | None = None
    for p in items:
        with _source(p) as (info, vis, _raw, _decoder, _ops):
            data = np.asarray(vis, dtype=np.float64)
            if info.kind == "non-cfa":
                data = data[..., : info.planes]
        if acc is None:
            acc = data.copy()
        elif acc.shape != data.shape:
            raise ValueError(f"dark frame {p}: expected shape {acc.shape} like the first, got {data.shape}")
        else:
            acc += data
    assert acc is not None
    return (acc / len(items)).astype(np.float32)


def _check_dark(dark: ArrayLike | None, shape: tuple[int, ...], path: Path) -> NDArray[np.float32] | None:
    if dark is None:
        return None
    d = np.asarray(dark, dtype=np.float32)
    if d.shape != shape:
        raise ValueError(f"{path}: expected a dark frame of shape {shape} (the visible raw), got {d.shape}")
    return d


def read_mosaic(
    path: str | os.PathLike[str],
    *,
    dark: ArrayLike | None = None,
    white_level: float | str | None = None,
    saturation: float = 0.98,
    opcodes: bool = True,
) -> Mosaic:
    """Read a raw file's visible mosaic scaled to black = 0, white = 1.

    ``data = (raw - black[c]) / (white - black[c])`` with ``black[c]`` the black level of the
    pixel's CFA colour, or ``(raw - dark) / (white - black[c])`` when a dark frame is given
    (the dark frame contains the black level).

    Parameters
    ----------
    path : path-like
        Raw file.
    dark : ndarray, optional
        Mean dark frame in raw DN, shape of the visible raw (see :func:`load_dark`).
    white_level : None, "file", "measured" or float
        ``None``/``"file"``: the file's white level, unless the data exceed it (then the full
        range of the data's bit depth, e.g. the scanner NEF); ``"measured"``: the maximum of the
        data (a saturation level measured on a frame with clipped highlights); a number: that
        level in raw DN.
    saturation : float
        Fraction of ``white - black`` at or above which a raw sample is flagged saturated.
    opcodes : bool
        Apply a DNG's OpcodeList1 (to the stored values) and OpcodeList2 (to this mosaic), the
        stages the DNG specification names for them (:mod:`camoptics.radiometry.dngopcodes`).

    Returns
    -------
    Mosaic
    """
    p = Path(path)
    _check_saturation(saturation)
    with _source(p, white_level, opcodes=opcodes) as (info, vis, _raw, _decoder, ops):
        # vis may be a view on LibRaw's buffer: use it before the file closes
        shape = vis.shape if info.kind == "cfa" else (*vis.shape[:2], info.planes)
        d = _check_dark(dark, shape, p)
        if info.kind == "cfa":
            data, sat = _scale_cfa(vis, info, d, saturation)
        else:
            data, sat = _scale_planes(vis, info, d, saturation)
    list2 = ops.parsed(2)
    if list2:
        from camoptics.radiometry.dngopcodes import apply_opcodes

        data, _ = apply_opcodes(data, list2, stage=2)
    return Mosaic(data=data, saturated=sat, info=info, dark_subtracted=d is not None)


def _check_saturation(saturation: float) -> None:
    if not 0 < saturation <= 1:
        raise ValueError(f"saturation must be a fraction in (0, 1], got {saturation}")


# --------------------------------------------------------------------------------------------
# demosaicing


def _rgb_index(info: RawInfo) -> NDArray[np.int64]:
    """Map LibRaw colour indices (0..3) to output channels R=0, G=1, B=2 (second G -> 1)."""
    assert info.pattern_indices is not None and info.cfa_pattern is not None
    out = np.zeros(4, dtype=np.int64)
    for idx, letter in zip(np.ravel(info.pattern_indices), info.cfa_pattern, strict=True):
        out[idx] = "RGB".index(letter)
    return out


def half_size(mosaic: Mosaic) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """One RGB pixel per 2x2 CFA quad: R and B as sampled, G the mean of the two greens.

    No interpolation, so every output value is a linear function of raw values of its own quad
    (what photometry wants); the image is half the size in each direction (odd last row/column
    dropped). A non-CFA stack (film scanner, sRAW) has no quads: its planes are returned at full
    resolution, as LibRaw's ``half_size`` does (rawpy keeps the scanner NEF at 869 x 593).

    Returns
    -------
    image : ndarray
        ``(H // 2, W // 2, 3)`` float32 (non-CFA: ``(H, W, 3)``).
    saturated : ndarray of bool
        ``(H // 2, W // 2)``: any sample of the quad saturated (non-CFA: ``(H, W)``).

    References
    ----------
    .. [1] dcraw ``-h`` (half-size), LibRaw ``half_size``: the same binning.
    """
    data, sat = mosaic.data, mosaic.saturated
    h2, w2 = data.shape[0] // 2, data.shape[1] // 2
    if mosaic.info.kind != "cfa":
        return demosaic(mosaic, "bilinear")  # planes as they are: nothing to bin
    quads = data[: 2 * h2, : 2 * w2].reshape(h2, 2, w2, 2).transpose(0, 2, 1, 3).reshape(h2, w2, 4)
    chan = _rgb_index(mosaic.info)[np.asarray(mosaic.info.pattern_indices).ravel()]  # channel per quad slot
    img = np.empty((h2, w2, 3), dtype=np.float32)
    for c in range(3):
        slots = np.flatnonzero(chan == c)
        img[..., c] = quads[..., slots].mean(axis=-1, dtype=np.float32)
    s = np.asarray(sat[: 2 * h2, : 2 * w2].reshape(h2, 2, w2, 2).any(axis=(1, 3)))
    return img, s


_CV_CODES = {"RGGB": "RGGB", "BGGR": "BGGR", "GRBG": "GRBG", "GBRG": "GBRG"}


def _bayer_code(pattern: str, method: str) -> int:
    import cv2

    pat = pattern.replace("G", "G")  # second green is a G in the pattern string already
    if pat not in _CV_CODES:
        raise ValueError(f"expected a Bayer pattern RGGB, BGGR, GRBG or GBRG, got {pattern}")
    suffix = {"bilinear": "", "ea": "_EA"}[method]
    return int(getattr(cv2, f"COLOR_Bayer{pat}2RGB{suffix}"))


def demosaic(mosaic: Mosaic, method: str = "bilinear") -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Demosaic a scaled mosaic with OpenCV (``bilinear``, ``ea``) or bin it (``half``).

    The mosaic is quantised to 16 bits over [0, 1] (1/65535 steps, below the 14-bit raw step;
    negative dark-subtracted values clip to 0, as in LibRaw) because OpenCV's demosaicing takes
    integers only. The native sample of each CFA site is kept exactly (to the 16-bit step).

    Parameters
    ----------
    mosaic : Mosaic
    method : str
        ``"half"``, ``"bilinear"`` or ``"ea"`` (OpenCV's edge-aware). LibRaw's methods need the
        file: use :func:`decode_raw`.

    Returns
    -------
    image : ndarray
        ``(H, W, 3)`` float32 (half: ``(H // 2, W // 2, 3)``).
    saturated : ndarray of bool
        Pixels whose 3x3 neighbourhood holds a saturated sample.
    """
    import cv2

    if method == "half":
        return half_size(mosaic)
    if method not in OPENCV_DEMOSAIC:
        raise ValueError(
            f"demosaic method for a mosaic must be one of half, {', '.join(OPENCV_DEMOSAIC)}, got {method!r}"
        )
    if mosaic.info.kind != "cfa":
        img = mosaic.data
        img = np.repeat(img, 3, axis=-1) if img.shape[-1] == 1 else img[..., :3]
        return img.astype(np.float32), np.asarray(mosaic.saturated.any(axis=-1))
    q = np.clip(mosaic.data * 65535.0 + 0.5, 0, 65535).astype(np.uint16)
    assert mosaic.info.cfa_pattern is not None
    q = cv2.copyMakeBorder(q, 2, 2, 2, 2, cv2.BORDER_REFLECT_101)  # see _opencv_demosaic
    rgb = cv2.demosaicing(q, _bayer_code(mosaic.info.cfa_pattern, method))[2:-2, 2:-2]
    img = rgb.astype(np.float32) * np.float32(1.0 / 65535.0)
    sat = cv2.dilate(mosaic.saturated.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    return img, sat


def _libraw_demosaic(
    raw: Any, method: str, info: RawInfo, dark: NDArray[np.float32] | None, saturation: float
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """LibRaw's demosaic with the linear recipe on an open file; output scaled back to [0, 1]."""
    import cv2
    import rawpy

    algo = getattr(rawpy.DemosaicAlgorithm, method.upper())
    vis = raw.raw_image_visible
    black, inv = _slot_levels(info)
    sat = np.empty(vis.shape, dtype=bool)
    for i, j, v in _slots(vis):
        np.greater_equal(v, black[i, j] + saturation / inv[i, j], out=sat[i::2, j::2])
    if dark is not None:
        # LibRaw subtracts its own black later: write raw - dark + black into its buffer.
        for i, j, v in _slots(vis):
            v[...] = np.clip(np.rint(v - dark[i::2, j::2] + black[i, j]), 0, 65535).astype(vis.dtype)
    out = raw.postprocess(
        demosaic_algorithm=algo,
        gamma=(1, 1),
        no_auto_bright=True,
        output_bps=16,
        adjust_maximum_thr=0.0,  # else LibRaw rescales by the frame's maximum (x1.285)
        # LibRaw subtracts the black level before applying user_sat (measured on colorchart.dng:
        # user_sat=15000 gave slope 0.8629 = 12944/15000), so pass the white above black.
        user_sat=round(info.white_level - min(info.black_levels)),
        use_camera_wb=False,
        use_auto_wb=False,
        user_wb=[1.0, 1.0, 1.0, 1.0],
        output_color=rawpy.ColorSpace.raw,
        user_flip=0,
        highlight_mode=rawpy.HighlightMode.Clip,
    )
    img = out.astype(np.float32)
    img *= np.float32(1.0 / 65535.0)
    if img.shape[:2] != sat.shape:
        raise ValueError(f"{info.path}: LibRaw returned {img.shape[:2]} for a visible raw of {sat.shape}")
    sat = cv2.dilate(sat.view(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    return img, sat


def _dilate3(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """A boolean mask grown by one pixel (3 x 3), as the demosaics flag saturated neighbours."""
    import cv2

    return cv2.dilate(mask.view(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)


def _opencv_demosaic(
    vis: NDArray[Any],
    info: RawInfo,
    method: str,
    dark: NDArray[np.float32] | None,
    saturation: float,
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """The fast path: our own scaling to 16 bits, then OpenCV's demosaic."""
    import cv2

    q, sat = _scale_cfa(vis, info, dark, saturation, quantise=True)
    assert info.cfa_pattern is not None
    # OpenCV leaves a 1-pixel border unreliable; a 2-pixel mirror pad (BORDER_REFLECT_101 keeps the
    # CFA phase for an even pad) makes the border as exact as the interior.
    q = cv2.copyMakeBorder(q, 2, 2, 2, 2, cv2.BORDER_REFLECT_101)
    rgb = cv2.demosaicing(q, _bayer_code(info.cfa_pattern, method))[2:-2, 2:-2]
    img = np.multiply(rgb, np.float32(1.0 / 65535.0), dtype=np.float32)  # one pass
    sat = cv2.dilate(sat.view(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    return img, sat


# --------------------------------------------------------------------------------------------
# white balance and colour


def white_balance_multipliers(
    spec: str | ArrayLike,
    info: RawInfo | None,
    image: NDArray[np.floating[Any]] | None = None,
    *,
    scale: float = 1.0,
) -> NDArray[np.float32]:
    """White-balance multipliers (R, G, B), normalised to G = 1.

    Parameters
    ----------
    spec : str or sequence of 3 float
        ``"camera"`` (as shot), ``"daylight"``, ``"none"``, ``"R,G,B"`` or a sequence of three
        user multipliers, or ``"grey:x,y,w,h"``: a neutral region in full-resolution pixel
        coordinates (x, y of its top-left pixel, width, height) of the camera-RGB image.
    info : RawInfo
    image : ndarray, optional
        ``(H, W, 3)`` camera RGB, needed for ``grey:``.
    scale : float
        Output pixels per full-resolution pixel (0.5 for half-size) for ``grey:`` regions.

    Returns
    -------
    ndarray
        ``(3,)`` float32.
    """
    if not isinstance(spec, str):
        m = np.asarray(spec, dtype=np.float64).ravel()
    else:
        s = spec.strip().lower()
        if s == "none":
            m = np.ones(3)
        elif s in ("camera", "daylight"):
            wb = None if info is None else (info.camera_wb if s == "camera" else info.daylight_wb)
            if wb is None:
                raise ValueError(
                    f"{getattr(info, 'path', 'image')}: expected {s} white balance in the file, got none; "
                    "use --wb none, R,G,B or grey:x,y,w,h"
                )
            m = np.asarray(wb, dtype=np.float64)
        elif s.startswith("grey:") or s.startswith("gray:"):
            if image is None:
                raise ValueError("grey-region white balance needs the image")
            try:
                x, y, w, h = (int(v) for v in s.split(":", 1)[1].split(","))
            except ValueError:
                raise ValueError(f"expected grey:x,y,w,h in pixels, got {spec!r}") from None
            x0, y0 = int(x * scale), int(y * scale)
            x1, y1 = max(x0 + 1, int((x + w) * scale)), max(y0 + 1, int((y + h) * scale))
            hh, ww = image.shape[:2]
            if w <= 0 or h <= 0 or x0 < 0 or y0 < 0 or x1 > ww or y1 > hh:
                raise ValueError(
                    f"grey region {x},{y},{w},{h} must lie inside the image "
                    f"{int(ww / scale)}x{int(hh / scale)} px, got one outside it"
                )
            mean = image[y0:y1, x0:x1, :3].reshape(-1, 3).mean(axis=0, dtype=np.float64)
            if np.any(mean <= 0):
                raise ValueError(f"grey region {x},{y},{w},{h}: expected positive means, got {mean}")
            m = mean[1] / mean
        else:
            try:
                m = np.asarray([float(v) for v in s.split(",")])
            except ValueError:
                raise ValueError(
                    f"white balance must be camera, daylight, none, R,G,B or grey:x,y,w,h, got {spec!r}"
                ) from None
    if m.shape != (3,) or not np.all(np.isfinite(m)) or np.any(m <= 0):
        raise ValueError(f"expected 3 positive white-balance multipliers, got {m.tolist()}")
    return (m / m[1]).astype(np.float32)


def apply_white_balance(image: NDArray[np.floating[Any]], multipliers: ArrayLike) -> NDArray[np.float32]:
    """Multiply each channel of ``(..., 3)`` camera RGB by its multiplier (no clipping)."""
    m = np.asarray(multipliers, dtype=np.float32)
    if image.shape[-1] != 3 or m.shape != (3,):
        raise ValueError(f"expected (..., 3) image and 3 multipliers, got {image.shape} and {m.shape}")
    return (np.asarray(image, dtype=np.float32) * m).astype(np.float32, copy=False)


def _camera_matrix(info: RawInfo, colour: str) -> NDArray[np.float64]:
    if info.color_matrix is None:
        raise ValueError(
            f"{info.path}: colour {colour!r} needs a camera matrix, got none "
            "(color_matrix and rgb_xyz_matrix are all zero and there are no DNG "
            "ColorMatrix tags); use colour 'camera'"
        )
    return np.asarray(info.color_matrix, dtype=np.float64)


def colour_matrix(
    info: RawInfo, colour: str, multipliers: ArrayLike | None = None
) -> tuple[NDArray[np.float64] | None, dict[str, Any]]:
    """The 3x3 matrix from white-balanced camera RGB to ``colour``, and how it was found.

    For a DNG with colour tags (``RawInfo.dng_colour``), the DNG specification 1.6,
    chapter 6 (:mod:`camoptics.radiometry.dngcolour`): the white balance's neutral ``1 / m``
    gives its chromaticity and temperature by the specification's iteration, the two
    calibrations (ColorMatrix, ForwardMatrix, CameraCalibration) are interpolated in mired,
    AnalogBalance applied, and ``M = to_colour CameraToXYZ_D50 diag(1 / m)`` (the multipliers
    were applied before). XYZ D65 and linear sRGB follow from XYZ D50 by the linear Bradford
    adaptation, as the DNG SDK renders sRGB.

    Otherwise LibRaw's ``color_matrix`` (rgb_cam; reproduces LibRaw's sRGB output to a median
    relative 7-9e-5 on colorchart.dng and Blackmagic.dng), or the camera's own matrix (the KDC):
    linear sRGB = rgb_cam @ camRGB, XYZ = M_sRGB->XYZ (IEC 61966-2-1) @ rgb_cam, XYZ D50 by
    Bradford from that. ``rgb_xyz_matrix`` is never used (all zero for DNGs, LibRaw#425, #751).

    Parameters
    ----------
    info : RawInfo
    colour : str
        One of ``COLOURS``.
    multipliers : array_like, optional
        The white-balance multipliers (R, G, B) the image was multiplied by (default 1, 1, 1).

    Returns
    -------
    matrix : ndarray or None
        ``None`` for ``"camera"``.
    record : dict
        ``source`` and, for a DNG, the white balance's xy, CCT and calibration weight.
    """
    if colour not in COLOURS:
        raise ValueError(f"colour must be one of {', '.join(COLOURS)}, got {colour!r}")
    if colour == "camera":
        return None, {"source": None}
    from camoptics.radiometry.dngcolour import DngColourProfile, bradford_adaptation, xyz_d50_to

    m = np.ones(3) if multipliers is None else np.asarray(multipliers, dtype=np.float64).ravel()
    if info.dng_colour is not None:
        profile = DngColourProfile.from_dict(info.dng_colour)
        wb = profile.for_multipliers(m)
        M = xyz_d50_to(colour) @ wb.camera_to_xyz_d50 @ np.diag(1.0 / m)
        n = len(profile.colour_matrices)
        record = {
            "source": f"DNG 1.6 chapter 6: {wb.method}, {n} calibration{'s' if n > 1 else ''} "
            f"({', '.join(f'{t:g} K' for t in profile.temperatures_k)})",
            "dng_white_balance": wb.to_dict(),
        }
        return M, record
    import colour as cs

    rgb_cam = _camera_matrix(info, colour)
    if colour == "srgb-linear":
        M = rgb_cam
    else:
        M = np.asarray(cs.RGB_COLOURSPACES["sRGB"].matrix_RGB_to_XYZ) @ rgb_cam
        if colour == "xyz-d50":
            d65 = cs.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
            M = bradford_adaptation(d65, (0.3457, 0.3585)) @ M
    return M, {"source": info.color_matrix_source}


def camera_to_colour(
    image: NDArray[np.floating[Any]],
    info: RawInfo,
    colour: str = "camera",
    multipliers: ArrayLike | None = None,
) -> tuple[NDArray[np.float32], NDArray[np.float64] | None]:
    """Convert white-balanced camera RGB to camera RGB, CIE XYZ (D65 or D50) or linear sRGB.

    The matrix is :func:`colour_matrix`'s (the DNG specification's for a DNG).

    Parameters
    ----------
    image : ndarray
        ``(..., 3)`` white-balanced camera RGB, linear.
    info : RawInfo
    colour : str
        ``"camera"``, ``"xyz"`` (D65), ``"xyz-d50"`` (the DNG PCS) or ``"srgb-linear"``.
    multipliers : array_like, optional
        The white-balance multipliers the image was multiplied by (a DNG's colour depends on
        the white balance; default 1, 1, 1).

    Returns
    -------
    image : ndarray
        ``(..., 3)`` float32, linear.
    matrix : ndarray or None
        The 3x3 matrix applied (``None`` for camera RGB).
    """
    M, _ = colour_matrix(info, colour, multipliers)
    if M is None:
        return np.asarray(image, dtype=np.float32), None
    out = np.einsum("ij,...j->...i", M.astype(np.float32), np.asarray(image, dtype=np.float32))
    return out.astype(np.float32, copy=False), M


# --------------------------------------------------------------------------------------------
# the whole decode


def decode_raw(
    path: str | os.PathLike[str],
    *,
    demosaic_method: str = "half",
    white_balance: str | ArrayLike = "none",
    colour: str = "camera",
    dark: ArrayLike | None = None,
    white_level: float | str | None = None,
    saturation: float = 0.98,
    opcodes: bool = True,
) -> DecodedRaw:
    """Decode a raw file to linear float32 RGB (black 0, white 1 before white balance).

    Parameters
    ----------
    path : path-like
        Raw file (CFA or non-CFA).
    demosaic_method : str
        ``"half"`` (one pixel per CFA quad), ``"bilinear"``, ``"ea"`` (OpenCV, the fast path),
        or LibRaw's ``"vng"``, ``"ppg"``, ``"ahd"``, ``"dcb"``, ``"dht"``, ``"aahd"``,
        ``"linear"``. Ignored for a non-CFA file, which keeps its full resolution (as LibRaw).
    white_balance : str or sequence
        See :func:`white_balance_multipliers`. Default ``"none"`` keeps raw ratios.
    colour : str
        ``"camera"``, ``"xyz"`` (CIE XYZ, D65), ``"xyz-d50"`` (the DNG profile connection
        space) or ``"srgb-linear"``; a DNG's per the DNG specification (:func:`colour_matrix`).
    dark : ndarray, optional
        Mean dark frame in raw DN (:func:`load_dark`).
    white_level : None, "file", "measured" or float
        See :func:`read_mosaic`.
    saturation : float
        Fraction of the white level flagged saturated.
    opcodes : bool
        Apply a DNG's opcode lists at the stages the DNG specification names
        (:mod:`camoptics.radiometry.dngopcodes`): OpcodeList1 to the stored values,
        OpcodeList2 to the mosaic in linear reference values, OpcodeList3 after the demosaic
        (at half size, pixel areas halved). ``steps["dng_opcodes"]`` lists each opcode;
        ``False`` skips them all (and lists them as skipped).

    Returns
    -------
    DecodedRaw
    """
    p = Path(path)
    if demosaic_method not in DEMOSAIC_METHODS:
        raise ValueError(f"demosaic must be one of {', '.join(DEMOSAIC_METHODS)}, got {demosaic_method!r}")
    _check_saturation(saturation)
    method = demosaic_method
    from camoptics.radiometry.dngopcodes import apply_opcodes

    op_records: list[dict[str, Any]] = []
    with _source(p, white_level, libraw=method in LIBRAW_DEMOSAIC, opcodes=opcodes) as (info, vis, raw, decoder, ops):
        # vis may be a view on LibRaw's buffer: use it before the file closes
        shape = vis.shape if info.kind == "cfa" else (*vis.shape[:2], info.planes)
        d = _check_dark(dark, shape, p)
        op_records += list(ops.records) if opcodes else ops.skipped()
        list2, list3 = ops.parsed(2), ops.parsed(3)
        if info.kind != "cfa":
            # no mosaic, nothing to halve: every method keeps the planes at full resolution, as
            # LibRaw's half_size does (the scanner NEF stays 869 x 593 in rawpy)
            mosaic = Mosaic(*_scale_planes(vis, info, d, saturation), info=info)
            if list2:
                planes, recs = apply_opcodes(mosaic.data, list2, stage=2)
                mosaic, op_records = replace(mosaic, data=planes), op_records + recs
            method = "none (non-CFA planes, full resolution)"
            img, sat = demosaic(mosaic, "bilinear")
        elif list2:
            # OpcodeList2 acts on the mosaic in linear reference values: scale it, apply, then
            # demosaic that mosaic (for LibRaw's methods: written back into its buffer)
            data, sat = _scale_cfa(vis, info, d, saturation)
            data, recs = apply_opcodes(data, list2, stage=2)
            op_records += recs
            mosaic = Mosaic(data, sat, info, dark_subtracted=d is not None)
            if method in ("half", *OPENCV_DEMOSAIC):
                img, sat = demosaic(mosaic, method)
            else:
                black, inv = _slot_levels(info)
                for i, j, v in _slots(vis):
                    v[...] = np.clip(np.rint(data[i::2, j::2] / inv[i, j] + black[i, j]), 0, 65535).astype(vis.dtype)
                img, _ = _libraw_demosaic(raw, method, info, None, saturation)
                sat = _dilate3(sat)
        elif method == "half":
            img, sat = _half_cfa(vis, info, d, saturation)
        elif method in OPENCV_DEMOSAIC:
            img, sat = _opencv_demosaic(vis, info, method, d, saturation)
        else:
            img, sat = _libraw_demosaic(raw, method, info, d, saturation)
    if list3:
        img, recs = apply_opcodes(img, list3, stage=3, scale=0.5 if method == "half" else 1.0)
        op_records += recs
    scale = 0.5 if demosaic_method == "half" and info.kind == "cfa" else 1.0
    mult = white_balance_multipliers(white_balance, info, img, scale=scale)
    if np.any(mult != 1):
        img = apply_white_balance(img, mult)
    M, colour_record = colour_matrix(info, colour, mult)
    if M is not None:
        img = np.einsum("ij,...j->...i", M.astype(np.float32), img).astype(np.float32, copy=False)
    steps = {
        "decoder": f"camoptics.radiometry.raw ({decoder})",
        "black_levels_dn": list(info.black_levels),
        "white_level_dn": info.white_level,
        "white_level_source": info.white_level_source,
        "dark_frame": d is not None,
        "scale": "(raw - black) / (white - black)",
        "demosaic": method,
        "white_balance": white_balance if isinstance(white_balance, str) else "user",
        "white_balance_multipliers_rgb": mult.tolist(),
        "colour": colour,
        "colour_matrix": None if M is None else M.tolist(),
        "colour_matrix_source": colour_record["source"],
        **{k: v for k, v in colour_record.items() if k != "source"},
        "baseline_exposure_ev": info.baseline_exposure_ev,
        "saturation_fraction": saturation,
        "saturated_pixels": int(sat.sum()),
        "dng_opcodes": op_records,
    }
    return DecodedRaw(image=np.ascontiguousarray(img, dtype=np.float32), saturated=sat, info=info, steps=steps)


def with_white_level(info: RawInfo, white: float) -> RawInfo:
    """A copy of ``info`` with another white level (source ``"user"``)."""
    return replace(info, white_level=float(white), white_level_source="user")


def linearity(path: str | os.PathLike[str], image: NDArray[np.floating[Any]], demosaic_method: str) -> dict[str, float]:
    """Slope and offset of a decoded camera-RGB image against ``(raw - black) / (white - black)``.

    The reference is computed here independently of the decode, from LibRaw's
    ``raw_colors_visible`` and ``black_level_per_channel`` (rawpy#115: indexed by CFA colour): at every CFA
    site the decoded value of the site's own colour (for ``half``: R, mean G, B of each quad) is
    regressed on the reference, over samples in (0.002, 0.95). A linear decode has slope 1 and
    offset 0.

    Returns
    -------
    dict
        ``slope``, ``offset``, ``max_abs_residual`` (dimensionless), ``samples``.
    """
    with _libraw_threads(), _open(path) as raw:
        info = _info(raw, Path(path))
        vis = np.array(raw.raw_image_visible, dtype=np.float64)
        if info.kind == "cfa":
            cols = np.array(raw.raw_colors_visible)
    if info.kind != "cfa":
        planes = vis[..., : info.planes]
        ref = (planes - np.asarray(info.black_levels[: info.planes])) / (
            info.white_level - np.asarray(info.black_levels[: info.planes])
        )
        ours = np.asarray(image, dtype=np.float64)[..., : info.planes]  # every method: full size
    else:
        black = np.asarray(info.black_levels, dtype=np.float64)[cols]
        ref_full = (vis - black) / (info.white_level - black)
        chan = _rgb_index(info)[cols]
        if demosaic_method == "half":
            h2, w2 = ref_full.shape[0] // 2, ref_full.shape[1] // 2
            ref = np.zeros((h2, w2, 3))
            cnt = np.zeros(3)
            for i, j, v in _slots(ref_full):
                c = int(chan[i, j])
                ref[..., c] += v[:h2, :w2]
                cnt[c] += 1
            ref /= cnt
            ours = np.asarray(image, dtype=np.float64)
        else:
            ref = ref_full
            ours = np.take_along_axis(np.asarray(image, dtype=np.float64), chan[..., None], axis=-1)[..., 0]
    ref, ours = ref.ravel(), ours.ravel()
    keep = (ref > 0.002) & (ref < 0.95)
    if keep.sum() < 10:
        raise ValueError(f"{path}: expected at least 10 unclipped samples for the linearity fit, got {int(keep.sum())}")
    slope, offset = np.polyfit(ref[keep], ours[keep], 1)
    resid = ours[keep] - (slope * ref[keep] + offset)
    return {
        "slope": float(slope),
        "offset": float(offset),
        "max_abs_residual": float(np.abs(resid).max()),
        "samples": int(keep.sum()),
    }
