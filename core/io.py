"""File I/O at the edge: atomic writes, JSON, and images in RGB order with their bit depth.

Every package writes files through :func:`atomic_write` so that an interrupted run never leaves a
half-written output, and reads images through :func:`read_image` so that OpenCV's BGR order and
8-bit truncation never leak into the science (see ``docs/conventions.md``).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "RAW_SUFFIXES",
    "atomic_path",
    "atomic_write",
    "check_image_file",
    "load_yaml",
    "read_image",
    "read_json",
    "read_npy",
    "read_table",
    "to_jsonable",
    "write_image",
    "write_json",
    "write_npy",
]


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], *, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` when the block succeeds.

    Use it for writers that want a file name (``cv2.imwrite``, ``tifffile.imwrite``,
    ``cv2.FileStorage``). The temporary file keeps the target's suffix so that writers choosing a
    format from the extension still work. On error the temporary file is removed and ``path`` is
    untouched; a killed process's temporary is removed by the next batch writing to that folder
    (:func:`camoptics.core.outputs.remove_stale_temporaries`).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    suffix = target.suffix if suffix is None else suffix
    # the host and process id in the name let remove_stale_temporaries() clean up after a killed run
    from camoptics.core.outputs import host_tag

    prefix = f".{target.stem}.{host_tag()}-{os.getpid()}-"
    fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=f".tmp{suffix}", dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp makes the file owner-only (0600); give the output the mode a plain open() would
        os.chmod(tmp_path, 0o666 & ~_umask())
        os.replace(tmp_path, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(
    path: str | os.PathLike[str],
    data: bytes | str | Callable[[IO[bytes]], Any],
) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder, then rename).

    Parameters
    ----------
    path : path-like
        Destination. Its folder is created when missing.
    data : bytes, str or callable
        The content, or a function that writes to the open binary file it is given.

    Returns
    -------
    pathlib.Path
        The destination path.
    """
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            if callable(data):
                data(fh)
            elif isinstance(data, str):
                fh.write(data.encode("utf-8"))
            else:
                fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    return Path(path)


def to_jsonable(obj: Any) -> Any:
    """Convert numpy arrays and scalars, paths and infinities into plain JSON values.

    ``inf`` and ``nan`` become ``None`` (JSON has neither; ``docs/conventions.md``).
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, float):
        return None if (math.isinf(obj) or math.isnan(obj)) else obj
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if hasattr(obj, "to_dict"):
        return to_jsonable(obj.to_dict())
    return obj


def write_json(path: str | os.PathLike[str], obj: Any, *, indent: int = 2) -> Path:
    """Write ``obj`` as JSON, atomically, after :func:`to_jsonable`."""
    text = json.dumps(to_jsonable(obj), indent=indent, allow_nan=False) + "\n"
    return atomic_write(path, text)


def write_npy(path: str | os.PathLike[str], array: NDArray[Any]) -> Path:
    """Write one array as ``.npy`` atomically (no pickles: plain dtypes only)."""
    arr = np.asarray(array)
    return atomic_write(path, lambda fh: np.save(fh, arr, allow_pickle=False))


def _no_constant(name: str) -> Any:
    raise ValueError(f"expected finite JSON numbers, got {name}")


def read_json(path: str | os.PathLike[str]) -> Any:
    """Read a JSON file; a parse error names the file and the position."""
    from camoptics.core.errors import reading

    p = Path(path)
    with reading(p, "a JSON file"):  # a file nested too deeply for the parser, bytes not UTF-8
        try:
            # NaN and Infinity are not JSON (RFC 8259, section 6); Python's parser takes them
            return json.loads(p.read_text(encoding="utf-8"), parse_constant=_no_constant)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{p}: expected JSON, got a parse error at line {exc.lineno}: {exc.msg}") from None


#: Nodes that YAML aliases may add to a document beyond the nodes written in it (see load_yaml).
YAML_ALIAS_BUDGET = 10_000


def _yaml_expansion(root: Any) -> tuple[int, int, bool]:
    """(distinct nodes, nodes after alias expansion, cyclic) of a composed YAML node graph.

    Post-order over the graph with the expanded size of every node memoised, so the count of a
    billion-laughs document is found in time linear in the nodes written.
    """
    import yaml

    size: dict[int, int] = {}
    on_path: set[int] = set()
    stack: list[tuple[Any, bool]] = [(root, False)]
    cyclic = False
    while stack:
        node, done = stack.pop()
        key = id(node)
        if done:
            on_path.discard(key)
            kids = _yaml_children(node, yaml)
            size[key] = 1 + sum(size.get(id(k), 0) for k in kids)
            continue
        if key in size:
            continue
        if key in on_path:
            cyclic = True
            break
        on_path.add(key)
        stack.append((node, True))
        stack.extend((k, False) for k in _yaml_children(node, yaml) if id(k) not in size)
    return len(size), size.get(id(root), 0), cyclic


def _yaml_children(node: Any, yaml: Any) -> list[Any]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def load_yaml(text: str, *, source: str = "YAML", loader: Any = None) -> Any:
    """Parse YAML with PyYAML's safe loader, refusing documents whose aliases expand too far.

    PyYAML shares an aliased node instead of copying it, so a 439-byte "billion laughs" document
    parses quickly, but anything that walks the result (``np.asarray``, ``json.dumps``, a
    comparison) walks 10^9 elements: 47 s and 3 GB before this check. Here the composed node
    graph is measured first: aliases may add at most :data:`YAML_ALIAS_BUDGET` nodes to the
    ones written, and a document that refers to itself (a cycle) is refused.

    Parameters
    ----------
    text : str
        The document.
    source : str
        What it is, for messages (the file name).
    loader : yaml.SafeLoader subclass, optional
        A loader with extra constructors (OpenCV's ``!!opencv-matrix``); default ``SafeLoader``.

    Raises
    ------
    ValueError
        A parse error, or an alias expansion over the budget, naming ``source``.
    """
    import yaml

    ld = (loader or yaml.SafeLoader)(text)
    try:
        try:
            node = ld.get_single_node()
        except yaml.YAMLError as exc:
            first = str(exc).strip().splitlines()[0]
            raise ValueError(f"{source}: expected YAML, got a parse error: {first}") from None
        if node is None:
            return None
        distinct, expanded, cyclic = _yaml_expansion(node)
        if cyclic:
            raise ValueError(f"{source}: expected YAML without self-referring aliases, got a cycle")
        if expanded - distinct > YAML_ALIAS_BUDGET:
            raise ValueError(
                f"{source}: expected YAML whose aliases add at most {YAML_ALIAS_BUDGET:,} nodes, got "
                f"{distinct:,} nodes that expand to {expanded:,} (an alias bomb?)"
            )
        try:
            return ld.construct_document(node)
        except yaml.YAMLError as exc:
            first = str(exc).strip().splitlines()[0]
            raise ValueError(f"{source}: expected YAML, got {first}") from None
    finally:
        ld.dispose()


def read_npy(path: str | os.PathLike[str], *, what: str = "a NumPy array (.npy)") -> Any:
    """Read a ``.npy`` array (or a ``.npz`` archive, as a dict of arrays) without pickles.

    The shape in the header is checked before the data is read: an empty array is refused, and an
    array of more than :func:`camoptics.core.limits.max_pixels` pixels (its first two axes)
    too. Whatever a malformed file raises is one error naming it.
    """
    from camoptics.core.errors import reading
    from camoptics.core.limits import check_pixels

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"file not found: {p}")
    with reading(p, what):
        if p.suffix.lower() == ".npz":
            with np.load(p, allow_pickle=False) as z:
                out = {k: np.asarray(z[k]) for k in z.files}
            if not out:
                raise ValueError(f"{p}: expected {what}, got an archive with no arrays")
            return out
        with open(p, "rb") as fh:  # the header alone: shape and dtype, before any data is read
            version = np.lib.format.read_magic(fh)
            header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, _fortran, dtype = header(fh)
        if dtype.hasobject:
            raise ValueError(f"{p}: expected {what} of numbers, got an array of Python objects")
        if not shape or 0 in shape:
            raise ValueError(f"{p}: expected {what}, got an array of shape {shape}")
        rest = int(np.prod(shape[2:], dtype=np.int64)) if len(shape) > 2 else 1
        # (H, W) maps and (H, W, 3) normals count H x W pixels; more trailing values count as frames
        check_pixels(shape[1] if len(shape) > 1 else 1, shape[0], str(p), frames=rest if rest > 4 else 1)
        return np.load(p, allow_pickle=False)


def read_table(path: str | os.PathLike[str], *, what: str = "a table of numbers", columns: int | None = None) -> Any:
    """Read a whitespace-separated text table of finite numbers (``np.loadtxt``), at least 2-D.

    Raises
    ------
    ValueError
        Text that is not numbers, NaN or infinite values, no rows, or not ``columns`` columns;
        the message names the file.
    """
    from camoptics.core.errors import reading

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"file not found: {p}")
    with reading(p, what):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpy warns on an empty file; refused below
            a = np.loadtxt(p, ndmin=2)
        if a.size == 0:
            raise ValueError(f"{p}: expected {what}, got no numbers")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{p}: expected {what} of finite numbers, got NaN or infinite values")
        if columns is not None and a.shape[1] != columns:
            raise ValueError(f"{p}: expected {what} with {columns} columns, got {a.shape[1]}")
    return a


_TIFF = {".tif", ".tiff"}
_TIFF_MAGIC = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")

#: File suffixes of camera raw formats. :func:`read_image` refuses them: read as an image, a raw
#: file gives its embedded preview (the KDC a 96 x 64 thumbnail, the NEF 320 x 218), not its data.
RAW_SUFFIXES = frozenset(
    ".3fr .arw .cr2 .cr3 .crw .dcr .dng .erf .fff .iiq .kdc .mef .mos .mrw .nef .nrw .orf .pef .raf .raw "
    ".rw2 .rwl .sr2 .srf .srw .x3f".split()
)
# TIFF/EP and DNG values that only raw files carry: PhotometricInterpretation CFA and LinearRaw,
# and the compressions of Kodak's RADC and DCR and Nikon's NEF
_RAW_PHOTOMETRIC = {32803, 34892}
_RAW_COMPRESSION = {32867, 34713, 65000}


def _raw_message(p: Path, kind: str) -> str:
    return (
        f"{p}: expected an image file (PNG, JPEG, TIFF), got a raw file ({kind}): read as an image it would "
        "give its embedded preview, not its data; decode it first (camoptics correct FILE --out DIR writes "
        "a linear TIFF)"
    )


def _tiff_raw_kind(tif: Any) -> str | None:
    """What makes a TIFF container a raw file (``"DNG"``, ``"CFA data"``, ...), or ``None``."""
    first = tif.pages[0]
    if "DNGVersion" in first.tags:
        return "DNG"
    if "TIFFEPStandardID" in first.tags:
        return "TIFF/EP"
    nst = first.tags.get("NewSubfileType")
    if nst is not None and int(nst.value) & 1 and getattr(first, "pages", None):
        return "a reduced-resolution preview in its first image"
    pages = [first, *list(getattr(first, "pages", None) or [])]
    for page in pages:
        tags = page.tags
        photometric = tags.get("PhotometricInterpretation")
        compression = tags.get("Compression")
        if photometric is not None and int(photometric.value) in _RAW_PHOTOMETRIC:
            return "CFA data"
        if compression is not None and int(compression.value) in _RAW_COMPRESSION:
            return f"raw compression {int(compression.value)}"
    return None


def check_image_file(path: str | os.PathLike[str]) -> tuple[int, int, int] | None:
    """Refuse what :func:`read_image` must not decode; returns the header's ``(w, h, frames)``.

    Checked from the file's first bytes and header, before anything is decoded: a missing
    file, a camera raw file (by suffix, or a TIFF holding raw data: DNG, CFA), and a size over
    the pixel limit (:func:`camoptics.core.limits.check_pixels`).

    Raises
    ------
    FileNotFoundError
        When the file does not exist.
    ValueError
        A raw file, or a size that is not positive or exceeds the limit.
    """
    from camoptics.core.limits import check_pixels, image_size

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"image file not found: {p}")
    if p.suffix.lower() in RAW_SUFFIXES:
        raise ValueError(_raw_message(p, p.suffix.lstrip(".").upper()))
    with open(p, "rb") as fh:
        head = fh.read(16)
    if head[:4] in _TIFF_MAGIC:
        if head[8:10] == b"CR":
            raise ValueError(_raw_message(p, "Canon CR2"))
        import tifffile

        try:
            with tifffile.TiffFile(p) as tif:
                kind = _tiff_raw_kind(tif)
        except Exception:  # a TIFF tifffile cannot parse: the decoder names the problem
            kind = None
        if kind is not None:
            raise ValueError(_raw_message(p, kind))
    size = image_size(p)
    if size is not None:
        check_pixels(size[0], size[1], str(p), frames=size[2])
    return size


def read_image(path: str | os.PathLike[str], *, grey: bool = False) -> NDArray[Any]:
    """Read an image as ``(H, W)`` or ``(H, W, 3|4)`` in RGB(A) order, keeping its bit depth.

    Before decoding, the header's size is checked against the pixel limit and camera raw files
    are refused (:func:`check_image_file`).

    Parameters
    ----------
    path : path-like
        JPEG, PNG, TIFF (8/16-bit or float), or anything OpenCV reads.
    grey : bool
        Convert colour to one channel (ITU-R BT.601 weights, as ``cv2.cvtColor``).

    Raises
    ------
    FileNotFoundError
        When the file does not exist.
    ValueError
        When it exists but cannot be decoded as an image, is a raw file, or is larger than
        :func:`camoptics.core.limits.max_pixels`.
    """
    from camoptics.core.errors import reading

    p = Path(path)
    with reading(p, "an image file (PNG, JPEG, TIFF)"):
        check_image_file(p)
        img = _decode(p)
        if grey and img.ndim == 3:
            import cv2

            img = cv2.cvtColor(np.ascontiguousarray(img[..., :3]), cv2.COLOR_RGB2GRAY)
    return img


def _decode(p: Path) -> NDArray[Any]:
    import cv2

    img: NDArray[Any] | None
    with open(p, "rb") as fh:
        magic = fh.read(4)
    if p.suffix.lower() in _TIFF or magic in _TIFF_MAGIC:
        import tifffile

        try:
            img = np.asarray(tifffile.imread(p))
        except Exception as exc:  # tifffile raises many types for corrupt files
            raise ValueError(f"{p}: expected a readable TIFF image, got {type(exc).__name__}: {exc}") from None
        if img.ndim == 3 and img.shape[0] in (3, 4) and img.shape[-1] not in (3, 4):
            img = np.moveaxis(img, 0, -1)  # planar TIFF
        if img.ndim not in (2, 3) or img.size == 0:
            raise ValueError(f"{p}: expected a single (H, W) or (H, W, C) image, got an array of shape {img.shape}")
        return img
    buf = np.fromfile(p, dtype=np.uint8)
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
    if img is None:
        raise ValueError(f"{p}: expected an image file, got {buf.size} bytes OpenCV cannot decode")
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2RGBA if img.shape[2] == 4 else cv2.COLOR_BGR2RGB
        img = cv2.cvtColor(img, code)
    return img


def write_image(path: str | os.PathLike[str], image: NDArray[Any], **tiff_kwargs: Any) -> Path:
    """Write an RGB(A) or grey image atomically, choosing the format from the suffix.

    TIFF keeps ``uint16`` and ``float32`` data exactly (via tifffile); other formats go through
    OpenCV (BGR conversion happens here).
    """
    import cv2

    img = np.asarray(image)
    p = Path(path)
    with atomic_path(p) as tmp:
        if p.suffix.lower() in _TIFF:
            import tifffile

            photometric = "rgb" if img.ndim == 3 and img.shape[2] in (3, 4) else "minisblack"
            tifffile.imwrite(tmp, img, photometric=photometric, **tiff_kwargs)
        else:
            out = img
            if img.ndim == 3:
                code = cv2.COLOR_RGBA2BGRA if img.shape[2] == 4 else cv2.COLOR_RGB2BGR
                out = cv2.cvtColor(np.ascontiguousarray(img), code)
            ok, enc = cv2.imencode(p.suffix or ".png", out)
            if not ok:
                raise ValueError(f"{p}: OpenCV cannot encode an image of shape {img.shape} and dtype {img.dtype}")
            tmp.write_bytes(enc.tobytes())
    return p
