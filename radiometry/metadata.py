"""What a photo records about its camera, lens and exposure: EXIF of JPEG/TIFF files and of raws.

JPEG and TIFF files are read with Pillow (``Image.getexif``, the EXIF IFD and IFD 0); raw files
through the raw readers of :mod:`camoptics.radiometry.raw` (their TIFF tags with :func:`~.read_raw_tags`,
their make, model, pixel count and LibRaw's values with :func:`~.read_raw_info`). Every value is
in SI with the unit in its name, and every field says where it came from (``sources``) or, when
the file records it in a way known to be wrong, what is wrong with it (``problems``); a field
with neither is missing.

Known-bad values are reported, not used [1]_: a focal length, f-number, exposure time, ISO or
35 mm-equivalent focal length recorded as 0 (what cameras write when they do not know, e.g.
syoyo/tinydng's colorchart.dng, written by Magic Lantern), a rational with a zero denominator,
and a SubjectDistance of 0 ("unknown") or with the numerator 0xFFFFFFFF ("infinity", which
cameras also write when the focus distance is not known).

Maker notes are not read. The one maintained Python EXIF reader that parses them (exifread
3.5) gives Canon's ShotInfo ``SubjectDistance`` as a bare integer whose unit varies by model,
and Nikon's ``ManualFocusDistance`` only for manually focused shots; none of the public test
photos read here carries either (the frobisher JPEGs of colour-hdri-tests-datasets have no maker
note), so neither could be checked.

References
----------
.. [1] CIPA DC-008-2019 / JEITA CP-3451E, *Exchangeable image file format for digital still
   cameras: Exif Version 2.32*, section 4.6.5 (SubjectDistance: numerator 0xFFFFFFFF is
   infinity, 0 is unknown; FocalLengthIn35mmFilm: 0 is unknown; SubjectDistanceRange codes).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from camoptics.core.io import RAW_SUFFIXES as _RAW_SUFFIXES

__all__ = ["RAW_SUFFIXES", "PhotoMetadata", "read_photo_metadata"]

#: File suffixes read as raw files (through camoptics.radiometry.raw), not with Pillow: several of them
#: (NEF, KDC, DNG, ...) are TIFF containers whose first image is only a thumbnail.
RAW_SUFFIXES = _RAW_SUFFIXES  # one list: camoptics.core.io's (read_image refuses these)

# field -> (EXIF tag code, tifffile's name, kind); kind: "text", "rational" or "short".
_TAGS: dict[str, tuple[int, str, str]] = {
    "make": (0x010F, "Make", "text"),
    "model": (0x0110, "Model", "text"),
    "lens_make": (0xA433, "LensMake", "text"),
    "lens_model": (0xA434, "LensModel", "text"),
    "focal_length_m": (0x920A, "FocalLength", "rational"),
    "focal_length_35mm_m": (0xA405, "FocalLengthIn35mmFilm", "short"),
    "f_number": (0x829D, "FNumber", "rational"),
    "exposure_s": (0x829A, "ExposureTime", "rational"),
    "iso": (0x8827, "ISOSpeedRatings", "short"),
    "subject_distance_m": (0x9206, "SubjectDistance", "rational"),
    "subject_distance_range": (0xA40C, "SubjectDistanceRange", "short"),
    "timestamp": (0x9003, "DateTimeOriginal", "text"),
}
_EXIF_IFD = 0x8769
_DATETIME = (0x0132, "DateTime")
_UNIQUE_CAMERA_MODEL = (0xC614, "UniqueCameraModel")
#: EXIF focal lengths are in millimetres.
_MM = {"focal_length_m", "focal_length_35mm_m"}
#: EXIF 2.32 SubjectDistanceRange codes.
_RANGES = {1: "macro", 2: "close view", 3: "distant view"}
#: EXIF's 0xFFFFFFFF numerator: "infinity" for SubjectDistance.
_INFINITY = 0xFFFFFFFF


@dataclass(frozen=True)
class PhotoMetadata:
    """What one photo records (SI units; ``None`` where the file does not say, or says wrongly).

    Attributes
    ----------
    path : str
        The file.
    kind : {"image", "raw"}
        ``raw``: read through :mod:`camoptics.radiometry.raw`, and ``image_size_px`` is the sensor's
        pixel count; ``image``: a JPEG/TIFF read with Pillow, which may be a resized copy.
    make, model : str or None
        Camera maker and model as recorded (a DNG without Make gives its UniqueCameraModel).
    lens_make, lens_model : str or None
        EXIF LensMake / LensModel.
    focal_length_m, focal_length_35mm_m : float or None
        Focal length and the 35 mm-equivalent focal length (EXIF FocalLengthIn35mmFilm), metres.
    f_number : float or None
        Aperture f-number.
    exposure_s : float or None
        Exposure time, seconds.
    iso : float or None
        ISO speed.
    subject_distance_m : float or None
        EXIF SubjectDistance, metres (finite; "infinity" is a problem, not a value).
    subject_distance_range : str or None
        EXIF SubjectDistanceRange: "macro", "close view" or "distant view".
    timestamp : str or None
        DateTimeOriginal (else DateTime), ISO 8601 where it parses.
    image_size_px : (int, int) or None
        Width and height in pixels: the file's pixels (``image``) or the raw mosaic's visible
        area (``raw``).
    sources : dict
        Field name -> where the value came from ("EXIF FocalLength", "LibRaw", ...).
    problems : dict
        Field name -> one line saying what the file records and why it is not used.
    """

    path: str
    kind: str
    make: str | None = None
    model: str | None = None
    lens_make: str | None = None
    lens_model: str | None = None
    focal_length_m: float | None = None
    focal_length_35mm_m: float | None = None
    f_number: float | None = None
    exposure_s: float | None = None
    iso: float | None = None
    subject_distance_m: float | None = None
    subject_distance_range: str | None = None
    timestamp: str | None = None
    image_size_px: tuple[int, int] | None = None
    sources: dict[str, str] = field(default_factory=dict)
    problems: dict[str, str] = field(default_factory=dict)

    @property
    def camera(self) -> str | None:
        """Maker and model as one name (the model alone when it already starts with the maker)."""
        if not self.model:
            return self.make or None
        words = [w.lower() for w in (self.make or "").replace(",", " ").split() if len(w) > 2]
        if words and not any(self.model.lower().startswith(w) for w in words):
            return f"{self.make} {self.model}"
        return self.model

    def missing(self, *names: str) -> list[str]:
        """Which of the named fields the file does not record at all (no value, no problem)."""
        return [n for n in names if getattr(self, n) is None and n not in self.problems]

    def to_dict(self) -> dict[str, Any]:
        """Plain dict, SI with the unit in the key; ``sources`` and ``problems`` as given."""
        out: dict[str, Any] = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["image_size_px"] = list(self.image_size_px) if self.image_size_px else None
        return out


def _text(v: Any) -> str | None:
    if v is None:
        return None
    if isinstance(v, bytes):
        v = v.decode("latin-1", "replace")
    s = str(v).replace("\x00", " ").strip()
    return s or None


def _pair(v: Any) -> tuple[float, float] | float | None:
    """A RATIONAL as ``(numerator, denominator)`` (Pillow's IFDRational or tifffile's tuple),
    or a plain float when the reader already divided."""
    if v is None:
        return None
    if hasattr(v, "numerator") and hasattr(v, "denominator") and not isinstance(v, int):
        return float(v.numerator), float(v.denominator)
    if isinstance(v, tuple):
        if len(v) >= 2 and all(isinstance(x, (int, float)) for x in v[:2]):
            return float(v[0]), float(v[1])
        return _pair(v[0]) if v else None
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def _short(v: Any) -> float | None:
    if isinstance(v, tuple):
        v = v[0] if v else None
    try:
        return None if v is None else float(v)
    except (TypeError, ValueError):
        return None


def _parse(name: str, tag: str, kind: str, raw: Any) -> tuple[Any, str | None]:
    """``(value in SI, problem)`` of one recorded tag; at most one of them is not ``None``."""
    if kind == "text":
        return _text(raw), None
    if name == "subject_distance_range":
        code = _short(raw)
        if code is None or int(code) not in _RANGES:
            return None, f"EXIF {tag} is {raw!r}: 0 or an unknown code, the camera did not say"
        return _RANGES[int(code)], None
    if kind == "short":
        value = _short(raw)
        if value is None:
            return None, f"EXIF {tag} is {raw!r}, not a number"
    else:
        pair = _pair(raw)
        if pair is None:
            return None, f"EXIF {tag} is {raw!r}, not a number"
        if isinstance(pair, tuple):
            num, den = pair
            if name == "subject_distance_m" and num == _INFINITY:
                return None, (
                    f"EXIF {tag} is 'infinity' (numerator 0xFFFFFFFF), which cameras also write when they do not "
                    "know the focus distance"
                )
            if den == 0:
                return None, f"EXIF {tag} is {num:g}/0: no value"
            value = num / den
        else:
            value = pair
    if not math.isfinite(value) or value <= 0:
        what = "'unknown' in EXIF 2.32" if name == "subject_distance_m" else "the camera did not know it"
        return None, f"EXIF {tag} is {value:g}: {what}"
    if name in _MM:
        value *= 1e-3
    if name == "iso" and value == 65535:
        return None, f"EXIF {tag} is 65535: EXIF's 'at least 65535', the real value is in another tag"
    return value, None


def _iso_stamp(stamp: str) -> str:
    import datetime

    try:
        return datetime.datetime.strptime(stamp.strip(), "%Y:%m:%d %H:%M:%S").isoformat()
    except ValueError:
        return stamp


def _collect(get: Any, origin: str) -> tuple[dict[str, Any], dict[str, str], dict[str, str]]:
    """Fields, sources and problems from ``get(code, name) -> raw value or None``."""
    values: dict[str, Any] = {}
    sources: dict[str, str] = {}
    problems: dict[str, str] = {}
    for name, (code, tag, kind) in _TAGS.items():
        raw = get(code, tag)
        if raw is None and name == "timestamp":
            raw, tag = get(*_DATETIME), _DATETIME[1]
        if raw is None or (kind == "text" and _text(raw) is None):
            continue
        value, problem = _parse(name, tag, kind, raw)
        if problem is not None:
            problems[name] = problem
        elif value is not None:
            values[name] = _iso_stamp(value) if name == "timestamp" else value
            sources[name] = f"{origin} {tag}"
    return values, sources, problems


def _no_exif(path: Path) -> ValueError:
    names = ", ".join(_TAGS[k][1] for k in ("make", "model", "focal_length_m", "f_number", "exposure_s", "iso"))
    return ValueError(f"{path}: no EXIF metadata: expected the tags {names}; found none")


def _read_image(path: Path) -> PhotoMetadata:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            size = (int(im.size[0]), int(im.size[1]))
            exif = im.getexif()
            sub = exif.get_ifd(_EXIF_IFD)
    except UnidentifiedImageError:
        raise ValueError(
            f"{path}: expected a JPEG, TIFF or raw photo (raw suffixes: .dng, .nef, .cr2, ...), "
            "got a file Pillow cannot identify"
        ) from None

    def get(code: int, _name: str) -> Any:
        return sub.get(code, exif.get(code))

    values, sources, problems = _collect(get, "EXIF")
    if not values and not problems:
        raise _no_exif(path)
    sources["image_size_px"] = "the file's pixels"
    return PhotoMetadata(path=str(path), kind="image", image_size_px=size, sources=sources, problems=problems,
                         **values)


def _read_raw(path: Path) -> PhotoMetadata:
    from camoptics.radiometry.raw import read_raw_info, read_raw_tags

    tags = read_raw_tags(path)
    info = read_raw_info(path)
    values, sources, problems = _collect(lambda _code, name: tags.get(name), "EXIF")
    if "model" not in values and _text(tags.get(_UNIQUE_CAMERA_MODEL[1])):
        values["model"] = _text(tags[_UNIQUE_CAMERA_MODEL[1]])
        sources["model"] = "DNG UniqueCameraModel"
    # LibRaw's values where the file has no tag at all (CR3, RAF...: no TIFF tags; the DC50: ISO
    # from LibRaw's camera table). A tag recorded wrongly stays a problem: LibRaw only echoes it.
    libraw = {"focal_length_m": info.exif.focal_length_m, "f_number": info.exif.f_number,
              "exposure_s": info.exif.exposure_s, "iso": info.exif.iso}
    for name, value in libraw.items():
        if value is not None and name not in values and name not in problems:
            values[name] = value
            sources[name] = "LibRaw: no tag in the file, LibRaw's own value (its camera table)"
    for name, text in (("make", info.make), ("model", info.model)):
        if name not in values and _text(text):
            values[name] = _text(text)
            sources[name] = "LibRaw"
    if not values and not problems:
        raise _no_exif(path)
    sources["image_size_px"] = "the raw mosaic's visible area: the sensor's pixels"
    return PhotoMetadata(path=str(path), kind="raw", image_size_px=(int(info.size[0]), int(info.size[1])),
                         sources=sources, problems=problems, **values)


def read_photo_metadata(path: str | os.PathLike[str]) -> PhotoMetadata:
    """Read the camera, lens and exposure fields of a photo or raw file.

    Parameters
    ----------
    path : path-like
        A JPEG or TIFF with EXIF, or a raw file (suffixes in :data:`RAW_SUFFIXES`).

    Returns
    -------
    PhotoMetadata

    Raises
    ------
    FileNotFoundError
        When the file does not exist.
    ValueError
        When the file is not an image these readers know, or records none of the EXIF fields
        (one line naming the tags expected).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"photo not found: {p}")
    if p.suffix.lower() in RAW_SUFFIXES:
        return _read_raw(p)
    return _read_image(p)
