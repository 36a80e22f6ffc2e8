"""Resource limits: a pixel-count cap checked from headers before decoding, and memory-aware workers.

A corrupt or hostile header can claim any size: a DNG whose ImageWidth was changed from 4128 to
593653 asks for a 1.3-gigapixel mosaic (5 GB, 23 s) before anything looks at the pixels, and a
blank 30000 x 30000 PNG is 26 kB on disk but 2.7 GB decoded. Every reader therefore asks
:func:`check_pixels` with the size its header states *before* it decodes, and refuses images
larger than :func:`max_pixels` with one line that says how to raise the limit.

The default is Pillow's ``Image.MAX_IMAGE_PIXELS`` (89,478,485 px: a 1 GiB buffer of 24-bit
pixels), the limit a user of the Python imaging stack already meets; OpenCV's own is 2^30 px.
``camoptics --max-pixels N`` (or ``--max-pixels`` after any command) raises it for one run,
:func:`pixel_limit` for a block of Python, and :func:`camoptics.core.batch.run_batch` hands the
limit in force to its workers (processes and Dask tasks alike).

:func:`image_size` reads the size of an image file from its header alone (Pillow for PNG,
JPEG, BMP, WebP, PPM and friends; tifffile for TIFF; the text headers of Radiance HDR and PFM by
hand). :func:`available_memory` and :func:`workers_for_memory` choose how many processes a batch
of large images can run side by side.

References
----------
.. [1] Pillow, "Image.open: decompression bomb protection" (``MAX_IMAGE_PIXELS``),
   https://pillow.readthedocs.io/en/stable/reference/Image.html
.. [2] OpenCV, ``OPENCV_IO_MAX_IMAGE_PIXELS`` (imgcodecs, ``validateInputImageSize``).
.. [3] Linux ``proc(5)``: ``/proc/meminfo`` ``MemAvailable``; cgroup v2 ``memory.max``.
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
from collections.abc import Iterator
from pathlib import Path

__all__ = [
    "DEFAULT_MAX_PIXELS",
    "PixelLimitError",
    "available_memory",
    "check_pixels",
    "image_size",
    "max_pixels",
    "parse_pixel_count",
    "pixel_limit",
    "set_max_pixels",
    "workers_for_memory",
]

#: Pillow's ``Image.MAX_IMAGE_PIXELS``: ``1024 * 1024 * 1024 // 4 // 3`` pixels.
DEFAULT_MAX_PIXELS = 1024 * 1024 * 1024 // 4 // 3

_max_pixels = DEFAULT_MAX_PIXELS


class PixelLimitError(ValueError):
    """An image (or a size a file states) is larger than the pixel-count limit."""


def max_pixels() -> int:
    """The pixel-count limit in force (pixels per image: width x height x frames)."""
    return _max_pixels


def _checked_limit(n: int | float) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, float)) or not math.isfinite(n) or n < 1:
        raise ValueError(f"expected a pixel limit that is a positive whole number, got {n!r}")
    return int(n)


def set_max_pixels(n: int | float) -> int:
    """Set the limit for this process; returns the previous one."""
    global _max_pixels
    before = _max_pixels
    _max_pixels = _checked_limit(n)
    return before


@contextlib.contextmanager
def pixel_limit(n: int | float | None) -> Iterator[None]:
    """Run a block with another pixel limit (``None``: leave it as it is)."""
    if n is None:
        yield
        return
    before = set_max_pixels(n)
    try:
        yield
    finally:
        set_max_pixels(before)


_SUFFIX = {"k": 1e3, "m": 1e6, "mp": 1e6, "mpx": 1e6, "g": 1e9, "gp": 1e9, "gpx": 1e9}


def parse_pixel_count(text: str) -> int:
    """``"200M"``, ``"200Mpx"``, ``"2e8"``, ``"150000000"`` -> pixels (a positive whole number)."""
    s = str(text).strip().lower().replace("_", "")
    for suffix in sorted(_SUFFIX, key=len, reverse=True):
        if s.endswith(suffix):
            head, scale = s[: -len(suffix)], _SUFFIX[suffix]
            break
    else:
        head, scale = s, 1.0
    try:
        v = float(head) * scale
    except ValueError:
        v = float("nan")
    if not math.isfinite(v) or v < 1:
        raise ValueError(f"--max-pixels: expected a positive pixel count (150000000, 150M, 1.5e8), got {text!r}")
    return int(v)


_HINT = "a corrupt header? if the image is really this large, raise the limit with --max-pixels"


def check_pixels(
    width: int | float, height: int | float, what: str, *, frames: int | float = 1, hint: str = _HINT
) -> None:
    """Refuse an image whose header states a size that is not positive or exceeds the limit.

    Parameters
    ----------
    width, height : int
        The size the header states, pixels.
    what : str
        What is being read, for the message (``"photo.png"``, ``"camera.yaml: image size"``).
    frames : int
        Pages, planes or frames decoded together (their pixels add up).
    hint : str
        What to do about it, for the message (a size asked for rather than read: "lower --dpi").

    Raises
    ------
    ValueError
        The size is not a positive whole number of pixels.
    PixelLimitError
        ``width * height * frames`` exceeds :func:`max_pixels`.
    """
    vals = []
    for name, v in (("width", width), ("height", height), ("frame count", frames)):
        try:
            f = float(v)
        except (TypeError, ValueError):
            f = float("nan")
        if not math.isfinite(f) or f < 1 or f != int(f):
            raise ValueError(f"{what}: expected a positive whole {name} in pixels, got {v!r}")
        vals.append(int(f))
    w, h, n = vals
    total = w * h * n
    limit = _max_pixels
    if total > limit:
        frames_txt = f" x {n} frames" if n > 1 else ""
        raise PixelLimitError(
            f"{what}: {w} x {h} px{frames_txt} = {_count(total)} exceeds the limit of {_count(limit)} ({hint})"
        )


def _count(n: int) -> str:
    return f"{n / 1e6:.1f} Mpx" if n >= 1e6 else f"{n:,} px"


# ------------------------------------------------------------------------------------------------
# image sizes from headers


def _radiance_size(head: bytes) -> tuple[int, int] | None:
    """Width, height of a Radiance RGBE file from its text header (``-Y H +X W``)."""
    if not head.startswith((b"#?RADIANCE", b"#?RGBE")):
        return None
    for line in head.split(b"\n")[1:64]:
        parts = line.split()
        if len(parts) == 4 and parts[0][1:] in (b"Y", b"X") and parts[2][1:] in (b"Y", b"X"):
            try:
                a, b = int(parts[1]), int(parts[3])
            except ValueError:
                return None
            return (b, a) if parts[0][1:] == b"Y" else (a, b)
    return None


def _pfm_size(head: bytes) -> tuple[int, int] | None:
    """Width, height of a portable float map (``PF``/``Pf``, then ``W H``)."""
    if not head.startswith((b"PF", b"Pf")):
        return None
    parts = head[2:64].split()
    try:
        return int(parts[0]), int(parts[1])
    except (IndexError, ValueError):
        return None


def _tiff_size(path: Path) -> tuple[int, int, int] | None:
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            series = tif.series[0]
            shape, axes = tuple(series.shape), str(series.axes)
    except Exception:  # not a TIFF tifffile can parse: the reader reports it
        return None
    dims = dict(zip(axes, shape, strict=False))
    w, h = dims.get("X"), dims.get("Y")
    if w is None or h is None:
        return None
    frames = 1
    for ax, n in dims.items():
        if ax not in "XYSC":  # pages, planes, depth, time: decoded together
            frames *= int(n)
    return int(w), int(h), frames


_PILLOW_LOCK = threading.Lock()


def image_size(path: str | os.PathLike[str]) -> tuple[int, int, int] | None:
    """``(width, height, frames)`` of an image file read from its header, or ``None`` if unknown.

    Nothing is decoded: Pillow parses the header of PNG, JPEG, BMP, GIF, WebP, PPM/PGM, JPEG
    2000 and others lazily, tifffile the first IFDs of a TIFF, and the text headers of Radiance
    ``.hdr`` and ``.pfm`` files are read here. ``frames`` counts the pages or planes a reader
    decodes together (a multi-page TIFF series).
    """
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            head = fh.read(4096)
    except OSError:
        return None
    if head[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
        return _tiff_size(p)
    for parse in (_radiance_size, _pfm_size):
        got = parse(head)
        if got is not None:
            return got[0], got[1], 1
    import warnings

    from PIL import Image

    # Pillow's own bomb check warns or raises without the size: it is off while the header is read
    with _PILLOW_LOCK, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        saved = Image.MAX_IMAGE_PIXELS
        Image.MAX_IMAGE_PIXELS = None
        try:
            with Image.open(p) as im:
                w, h = im.size
                frames = int(getattr(im, "n_frames", 1) or 1) if im.format in ("TIFF", "MPO") else 1
        except Exception:  # not a format Pillow knows, or a header it cannot parse
            return None
        finally:
            Image.MAX_IMAGE_PIXELS = saved
    return int(w), int(h), frames


# ------------------------------------------------------------------------------------------------
# memory


def _meminfo_available() -> int | None:
    try:
        text = Path("/proc/meminfo").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("MemAvailable:"):
            return int(line.split()[1]) * 1024
    return None


def _cgroup_available() -> int | None:
    """What the cgroup (v2) of this process may still allocate, or ``None`` without a limit."""
    try:
        rel = Path("/proc/self/cgroup").read_text().strip().split("\n")[0].split("::", 1)[1]
        base = Path("/sys/fs/cgroup") / rel.lstrip("/")
        limit = (base / "memory.max").read_text().strip()
        if limit == "max":
            return None
        return max(0, int(limit) - int((base / "memory.current").read_text().strip()))
    except (OSError, IndexError, ValueError):
        return None


def available_memory() -> int | None:
    """Bytes this process can allocate without swapping: ``MemAvailable``, within a cgroup limit.

    ``None`` when the platform says nothing (then only CPUs decide the number of workers).
    """
    got = [v for v in (_meminfo_available(), _cgroup_available()) if v is not None]
    if not got:
        try:
            import psutil  # an optional dependency (dask's), for platforms without /proc
        except ImportError:
            return None
        return int(psutil.virtual_memory().available)
    return min(got)


#: Share of the free memory a batch plans to use (the rest: the parent, the page cache, others).
MEMORY_SHARE = 0.75


def workers_for_memory(cpus: int, bytes_per_item: float | None, *, available: int | None = None) -> int:
    """How many items of ``bytes_per_item`` can run side by side: at most ``cpus``, at least 1.

    Parameters
    ----------
    cpus : int
        The CPU bound (the default number of processes).
    bytes_per_item : float or None
        Peak memory of one item, bytes (``None``: CPUs alone decide).
    available : int, optional
        Free memory, bytes (default :func:`available_memory`).
    """
    if not bytes_per_item or bytes_per_item <= 0:
        return max(1, cpus)
    free = available_memory() if available is None else available
    if free is None:
        return max(1, cpus)
    return max(1, min(cpus, int(MEMORY_SHARE * free // bytes_per_item)))
