"""Exposure times of a bracket: from EXIF, from a times file, or from EV steps.

A times file has one entry per line, ``#`` starts a comment, and each line is either

* a time: ``1/250``, ``0.5s``, ``2ms``, ``0.004`` (seconds), or an EV offset ``-2EV`` / ``+1ev``
  (time = 2**EV seconds relative to EV 0: only the ratios matter for a response curve), or
* a ``name time`` pair (extra columns are ignored, so Debevec's ``image_list.txt`` style
  ``memorial0061.png 32 0.03125 8 0 0`` reads as 32 s), matched to the images by file name.

Files with pairs must name every image; files with bare times must have one line per image, in
image order.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from camoptics.optics.units import parse_time

__all__ = [
    "ev_offsets",
    "exif_exposure_time",
    "exposure_times_for",
    "parse_exposure",
    "read_times_file",
    "times_from_ev",
]

_EV = re.compile(r"^\s*(?P<ev>[-+]?(?:\d+\.?\d*|\.\d+))\s*ev\s*$", re.IGNORECASE)


def parse_exposure(text: str) -> float:
    """One exposure: a time (``1/250``, ``0.5s``, seconds) or an EV offset (``-2EV``: 0.25 s)."""
    m = _EV.match(text)
    if m:
        ev = float(m["ev"])
        if not -64 <= ev <= 64:  # 2**1100 overflows; no camera spans more than a few dozen stops
            raise ValueError(f"expected an EV offset between -64 and +64 stops, got {text!r}")
        return float(2.0**ev)
    t = parse_time(text)
    if not (math.isfinite(t) and t > 0):
        raise ValueError(f"expected a positive exposure time, got {text!r}")
    return t


def times_from_ev(ev: Sequence[float], base_time_s: float = 1.0) -> list[float]:
    """Exposure times ``base_time_s * 2**ev`` in seconds for EV offsets (e.g. ``[-2, 0, 2]``)."""
    if base_time_s <= 0:
        raise ValueError(f"expected a positive base time in seconds, got {base_time_s}")
    return [float(base_time_s * 2.0 ** float(e)) for e in ev]


def exif_exposure_time(path: str | os.PathLike[str]) -> float | None:
    """EXIF ExposureTime (tag 0x829A) of an image in seconds, or ``None`` when absent."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            exif = im.getexif()
            value = exif.get_ifd(0x8769).get(0x829A)
            if value is None:
                value = exif.get(0x829A)
    except (OSError, ValueError):
        return None
    if value is None:
        return None
    try:
        t = float(value)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return t if math.isfinite(t) and t > 0 else None


def read_times_file(
    path: str | os.PathLike[str], image_names: Sequence[str] | None = None
) -> list[float]:
    """Read exposure times in seconds from a times file (module notes for the format).

    Parameters
    ----------
    path : path-like
        The times file.
    image_names : sequence of str, optional
        File names of the images, to match ``name time`` pairs and to check the count.

    Returns
    -------
    list of float
        Seconds, one per image (in ``image_names`` order when given).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"times file not found: {p}")
    from camoptics.core.errors import reading

    with reading(p, "an exposure times file (one time per line, or 'name time' pairs)"):
        return _times(p, image_names)


def _times(p: Path, image_names: Sequence[str] | None) -> list[float]:
    bare: list[float] = []
    pairs: dict[str, float] = {}
    for n, raw in enumerate(p.read_text(encoding="utf-8").splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        try:
            if len(parts) == 1 or (len(parts) == 2 and parts[1].lower() in ("s", "ms", "us", "ev")):
                bare.append(parse_exposure("".join(parts)))
            else:
                pairs[Path(parts[0]).name] = parse_exposure(parts[1])
        except ValueError as exc:
            raise ValueError(f"{p}:{n}: {exc}") from None
    if bare and pairs:
        raise ValueError(f"{p}: expected either bare times or 'name time' pairs, got both")
    if pairs:
        if image_names is None:
            return list(pairs.values())
        names = [Path(nm).name for nm in image_names]
        missing = [nm for nm in names if nm not in pairs]
        if missing:
            raise ValueError(
                f"{p}: expected a time for every image, missing for {len(missing)}: "
                f"{', '.join(missing[:5])}"
            )
        return [pairs[nm] for nm in names]
    if image_names is not None and len(bare) != len(image_names):
        raise ValueError(
            f"{p}: expected one time per image ({len(image_names)} images), got {len(bare)}"
        )
    return bare


def exposure_times_for(
    paths: Sequence[str | os.PathLike[str]], times_file: str | os.PathLike[str] | None = None
) -> tuple[list[float], str]:
    """Exposure times of image files: from ``times_file`` if given, else from their EXIF.

    Returns
    -------
    times_s : list of float, source : str
        ``source`` is ``"times file <path>"`` or ``"EXIF ExposureTime"``.
    """
    names = [os.fspath(p) for p in paths]
    if times_file is not None:
        return read_times_file(times_file, names), f"times file {os.fspath(times_file)}"
    times = [exif_exposure_time(p) for p in names]
    missing = [Path(n).name for n, t in zip(names, times, strict=True) if t is None]
    if missing:
        raise ValueError(
            f"expected exposure times: {len(missing)} image(s) have no EXIF ExposureTime "
            f"({', '.join(missing[:3])}); pass --times FILE"
        )
    return [float(t) for t in times if t is not None], "EXIF ExposureTime"


def ev_offsets(times_s: Sequence[float]) -> list[float]:
    """EV offsets (stops, ``log2(t / t[0])``) of exposure times relative to the first."""
    t = np.asarray(times_s, dtype=np.float64)
    return [float(v) for v in np.log2(t / t[0])]
