"""Valid inputs of every kind a command reads, and the bad variants of each, made in the tests.

:func:`build` writes one small valid file (or folder) per kind; :func:`variants` makes the bad
versions of one of them: missing, empty, truncated, corrupted, oversized (a header that states
a size far over the pixel limit), and the kind's NaN / infinite / zero / negative contents. Every
variant is a new file beside the valid ones; nothing here reads ../shared/data.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import struct
import zlib
from pathlib import Path

import numpy as np

from camoptics import data as camoptics_data

#: Image size of the small camera every image of the corpus matches (width, height).
SIZE = (64, 48)


def _png(path: Path, w: int, h: int, *, channels: int = 3, rows: int | None = None) -> Path:
    """A PNG whose header says ``w x h`` (8-bit); only ``rows`` rows of zeros are stored (all by default)."""
    colour = {1: 0, 3: 2}[channels]
    comp = zlib.compressobj(9)
    row = b"\x00" + b"\x00" * (w * channels)
    n = h if rows is None else rows
    data = b"".join(comp.compress(row) for _ in range(n)) + comp.flush()

    def chunk(t: bytes, d: bytes) -> bytes:
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)

    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, colour, 0, 0, 0))
                     + chunk(b"IDAT", data) + chunk(b"IEND", b""))  # fmt: skip
    return path


def write_dng(path: Path, codes: np.ndarray, *, make: str = "Camoptics", model: str = "Synthetic") -> Path:
    """A minimal uncompressed DNG 1.4 (RGGB mosaic, black 256, white 4095) that LibRaw and
    :mod:`camoptics.radiometry.dng` both read."""
    import tifffile

    tags = [
        (50706, 1, 4, (1, 4, 0, 0), True),  # DNGVersion
        (50707, 1, 4, (1, 1, 0, 0), True),  # DNGBackwardVersion
        (271, 2, 0, make, True),  # Make
        (272, 2, 0, model, True),  # Model
        (50708, 2, 0, f"{make} {model}", True),  # UniqueCameraModel
        (50721, 10, 9, (6461, 10000, -1164, 10000, -857, 10000, -3825, 10000, 11597, 10000,
                        2534, 10000, -416, 10000, 1540, 10000, 6039, 10000), True),  # ColorMatrix1
        (50778, 3, 1, 21, True),  # CalibrationIlluminant1 = D65
        (50728, 5, 3, (500, 1000, 1000, 1000, 700, 1000), True),  # AsShotNeutral
        (33421, 3, 2, (2, 2), True),  # CFARepeatPatternDim
        (33422, 1, 4, (0, 1, 1, 2), True),  # CFAPattern RGGB
        (50714, 4, 1, 256, True),  # BlackLevel
        (50717, 4, 1, 4095, True),  # WhiteLevel
    ]  # fmt: skip
    tifffile.imwrite(path, codes.astype(np.uint16), photometric=32803, subfiletype=0, extratags=tags)
    return path


def dng_image_width_offset(path: Path) -> int:
    """Byte offset of the 4-byte ImageWidth value of a classic little-endian TIFF's IFD 0."""
    data = path.read_bytes()
    assert data[:4] == b"II*\x00", "a little-endian classic TIFF"
    (ifd,) = struct.unpack_from("<I", data, 4)
    (n,) = struct.unpack_from("<H", data, ifd)
    for k in range(n):
        code, typ, count = struct.unpack_from("<HHI", data, ifd + 2 + 12 * k)
        if code == 256:
            assert count == 1 and typ in (3, 4)
            return ifd + 10 + 12 * k
    raise AssertionError("no ImageWidth tag")


def patch_image_width(src: Path, dst: Path, width: int, offset: int | None = None) -> Path:
    """A copy of a TIFF/DNG whose ImageWidth (IFD 0, a LONG) says ``width``: 3 changed bytes."""
    data = bytearray(src.read_bytes())
    at = dng_image_width_offset(src) if offset is None else offset
    struct.pack_into("<I", data, at, width)
    dst.write_bytes(bytes(data))
    return dst


ALIAS_BOMB = (
    'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n'
    "b: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]\nc: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]\n"
    "d: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c]\ne: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d]\n"
    "f: &f [*e,*e,*e,*e,*e,*e,*e,*e,*e]\ng: &g [*f,*f,*f,*f,*f,*f,*f,*f,*f]\n"
    "h: &h [*g,*g,*g,*g,*g,*g,*g,*g,*g]\ni: &i [*h,*h,*h,*h,*h,*h,*h,*h,*h]\n"
)


def _camera_yaml(w: int, h: int, fx: str = "60.0", dist: str = "0.0, 0.0, 0.0, 0.0, 0.0", extra: str = "") -> str:
    """An OpenCV FileStorage camera file as text (so that bad values can be written into it)."""
    return (
        "%YAML:1.0\n---\n"
        f"image_width: {w}\nimage_height: {h}\n"
        "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
        f"   data: [ {fx}, 0., 31.5, 0., 60.0, 23.5, 0., 0., 1. ]\n"
        "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n"
        f"   data: [ {dist} ]\n{extra}"
    )


def build(root: Path) -> dict[str, Path]:
    """Write the valid corpus under ``root``; returns kind -> path."""
    import cv2
    import tifffile
    from PIL import Image

    from camoptics.calibration.formats import save_camera
    from camoptics.calibration.formats.rig import save_rig
    from camoptics.calibration.models import CameraModel
    from camoptics.calibration.rig.model import RigCalibration, RigCamera

    root.mkdir(parents=True, exist_ok=True)
    w, h = SIZE
    rng = np.random.default_rng(14)
    out: dict[str, Path] = {}
    scene = cv2.GaussianBlur((rng.random((h, w, 3)) * 200 + 20).astype(np.uint8), (0, 0), 1.5)
    out["image"] = root / "img.png"
    cv2.imwrite(str(out["image"]), scene)
    out["image2"] = root / "img2.png"
    cv2.imwrite(str(out["image2"]), np.ascontiguousarray(scene[::-1]))
    pair = root / "pair"
    pair.mkdir()
    out["left"], out["right"] = pair / "l01.png", pair / "r01.png"
    cv2.imwrite(str(out["left"]), scene)
    cv2.imwrite(str(out["right"]), np.ascontiguousarray(scene[:, ::-1]))
    out["grey"] = root / "grey.png"
    cv2.imwrite(str(out["grey"]), cv2.cvtColor(scene, cv2.COLOR_BGR2GRAY))
    # ground truth for shape from shading on the grey image: a sphere's normals and heights
    yy, xx = np.mgrid[0:h, 0:w]
    r2 = ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / (0.45 * h) ** 2
    inside = r2 < 1
    nz = np.sqrt(np.clip(1 - r2, 0, 1))
    normals = np.dstack([(xx - (w - 1) / 2) / (0.45 * h), -(yy - (h - 1) / 2) / (0.45 * h), nz]).astype(np.float32)
    normals[~inside] = 0
    out["grey_normals"] = root / "grey_normals.npy"
    np.save(out["grey_normals"], normals)
    out["grey_height"] = root / "grey_height.npy"
    np.save(out["grey_height"], np.where(inside, nz * 0.45 * h, np.nan).astype(np.float32))
    out["grey_mask"] = root / "grey_mask.png"
    cv2.imwrite(str(out["grey_mask"]), (inside * 255).astype(np.uint8))
    out["tiff16"] = root / "lin.tif"
    tifffile.imwrite(out["tiff16"], (scene.astype(np.uint16) * 200), photometric="rgb")
    out["tiff16b"] = root / "lin2.tif"
    tifffile.imwrite(out["tiff16b"], (scene[::-1].astype(np.uint16) * 150), photometric="rgb")
    exif = Image.Exif()
    exif[0x010F], exif[0x0110] = "Canon", "Canon EOS 5D Mark II"
    ifd = exif.get_ifd(0x8769)
    ifd[0x920A], ifd[0x829D], ifd[0x829A], ifd[0x8827], ifd[0x9206] = 50.0, 8.0, 0.004, 400, 3.0
    out["photo"] = root / "photo.jpg"
    Image.fromarray(scene[..., ::-1]).save(out["photo"], exif=exif, quality=95)
    out["photo2"] = root / "photo2.jpg"
    Image.fromarray(scene[::-1, ::-1]).save(out["photo2"], exif=exif, quality=90)
    out["dng"] = write_dng(root / "raw.dng", rng.integers(300, 4000, (h, w)))
    # a camera, in two formats; a rig of two of them 6 cm apart
    cam = CameraModel((w, h), [[60.0, 0, 31.5], [0, 60.0, 23.5], [0, 0, 1]], [0.0] * 5)
    out["camera"] = root / "camera.yaml"
    out["camera"].write_text(_camera_yaml(w, h))
    out["camera_json"] = save_camera(root / "camera.json", cam)
    T = np.eye(4)
    T[0, 3] = -0.06
    z3 = np.zeros(3)
    cams = tuple(RigCamera(n, cam, t, z3, z3, np.zeros(9), 0.1, 5, 100, 0)
                 for n, t in (("left", np.eye(4)), ("right", T)))
    out["rig"] = save_rig(root / "rig.yaml", RigCalibration(cams, 0, 0.1, 0.1, {}, {}, board="chessboard:9x6:25mm"))
    # radiometry: a bracket, a times file, a response curve, a vignetting model, a flat
    resp = Path(camoptics_data.path("response_sample"))
    out["bracket"] = root / "bracket"
    shutil.copytree(resp, out["bracket"], ignore=shutil.ignore_patterns("true_response.json"))
    out["times"] = out["bracket"] / "times.txt"
    out["bracket0"] = out["bracket"] / "bracket_0.png"
    # board description file, a calibration sample (3 rendered views), a photometric folder
    out["board"] = root / "board.yaml"
    out["board"].write_text("type: chessboard\ncolumns: 9\nrows: 6\nsquare_m: 0.025\n")
    calib = Path(camoptics_data.path("calib_sample"))
    out["views"] = root / "views"
    out["views"].mkdir()
    for n in ("view00.png", "view01.png", "view02.png", "view03.png"):
        shutil.copy(calib / n, out["views"] / n)
    out["video"] = root / "views.mp4"  # the views as frames of a video (MPEG-4 part 2)
    vw = cv2.VideoWriter(str(out["video"]), cv2.VideoWriter_fourcc(*"mp4v"), 4, (640, 480))
    for n in sorted(out["views"].glob("*.png")):
        vw.write(cv2.imread(str(n)))
    vw.release()
    out["diligent"] = root / "diligent"
    shutil.copytree(Path(camoptics_data.path("photometric_sample")), out["diligent"])
    out["lights"] = out["diligent"] / "light_directions.txt"
    out["stereo0"] = out["diligent"] / "001.png"
    out["intensities"] = out["diligent"] / "light_intensities.txt"
    out["mask"] = out["diligent"] / "mask.png"
    out["normals"] = out["diligent"] / "normal_gt.npy"
    out["height"] = out["diligent"] / "height_gt.npy"
    out["K"] = root / "K.txt"
    out["K"].write_text("500 0 63.5\n0 500 63.5\n0 0 1\n")  # the 128 x 128 photometric sample's camera
    rig = Path(camoptics_data.path("rig_sample"))  # two cameras of rendered chessboard views
    for cam in ("cam0", "cam1"):
        out[f"rig_{cam}"] = root / "rig_sample" / cam
        shutil.copytree(rig / cam, out[f"rig_{cam}"])
    raw_sample = Path(camoptics_data.path("raw_sample"))
    out["flat"] = root / "flat_0.tif"
    shutil.copy(raw_sample / "flat_0.tif", out["flat"])
    out["flat_camera"] = root / "flat_camera.json"
    shutil.copy(raw_sample / "camera.json", out["flat_camera"])
    return out


def build_slow(root: Path, corpus: dict[str, Path]) -> dict[str, Path]:
    """The inputs that need a fit to make: a response curve and a vignetting model."""
    from camoptics.core.io import read_image
    from camoptics.radiometry.exposure import read_times_file
    from camoptics.radiometry.response import calibrate_response
    from camoptics.radiometry.vignetting import fit_vignetting

    names = sorted(p for p in corpus["bracket"].glob("bracket_*.png"))
    times = read_times_file(corpus["times"], [p.name for p in names])
    curve = calibrate_response([read_image(p) for p in names], times, method="debevec1997")
    out = {"response": root / "response.json"}
    curve.save(out["response"])
    flat = read_image(corpus["flat"]).astype(np.float32) / 65535.0
    out["vignetting"] = root / "vignetting.json"
    fit_vignetting([flat]).save(out["vignetting"])
    return out


# ------------------------------------------------------------------------------------------------
# bad variants


def _truncated(src: Path, dst: Path) -> Path:
    data = src.read_bytes()
    dst.write_bytes(data[: max(1, len(data) // 2)])
    return dst


def _corrupted(src: Path, dst: Path) -> Path:
    """Structure broken: text formats get a line of binary garbage, binary ones their header
    (the bytes after the magic number) overwritten."""
    data = bytearray(src.read_bytes())
    if src.suffix.lower() in (".yaml", ".yml", ".json", ".txt", ".toml"):
        cut = len(data) // 2
        data[cut:cut] = b"\n\x00\xff\xfe{[: &*!! \x01\n"
    else:
        start = 8 if data[:4] != b"\x93NUM" else 10
        for i in range(start, min(len(data), start + 40)):
            data[i] ^= 0xA5
    dst.write_bytes(bytes(data))
    return dst


def _oversized(kind: str, src: Path, dst: Path) -> Path | None:
    """A header stating a size far over the pixel limit (the file itself stays small)."""
    if kind in _IMAGES:
        return _png(dst.with_suffix(".png"), 100_000, 100_000, channels=1 if kind in ("grey", "mask") else 3, rows=2)
    if kind in ("tiff16", "tiff16b", "flat"):
        import tifffile

        # a real 16-bit TIFF (8 x 8) whose ImageWidth says 10^7
        tifffile.imwrite(dst, np.zeros((8, 8), np.uint16))
        return patch_image_width(dst, dst, 10_000_000)
    if kind == "dng":
        return patch_image_width(src, dst, 593_653)
    if kind in ("camera", "flat_camera", "camera_json"):
        dst = dst.with_suffix(".yaml")
        dst.write_text(_camera_yaml(1_000_000, 1_000_000))
        return dst
    if kind in ("normals", "height"):
        with open(dst, "wb") as fh:  # a .npy header claiming 10^5 x 10^5 x 3 floats, no data
            shape = (100_000, 100_000, 3) if kind == "normals" else (100_000, 100_000)
            header = {"descr": "<f4", "fortran_order": False, "shape": shape}
            np.lib.format.write_array_header_1_0(fh, header)
        return dst
    if kind in ("board", "rig"):
        dst.write_text(ALIAS_BOMB)  # the YAML readers' "oversized": a 439-byte alias bomb
        return dst
    return None


def _content(kind: str, what: str, src: Path, dst: Path) -> Path | None:
    """NaN / inf / zero / negative contents for the kinds whose content is numbers."""
    value = {"nan": ".nan", "inf": ".inf", "zero": "0", "negative": "-60"}[what]
    tvalue = {"nan": "nan", "inf": "inf", "zero": "0", "negative": "-1"}[what]
    if kind == "camera":
        if what == "zero":
            dst.write_text(_camera_yaml(0, 48))
        elif what == "negative":
            dst.write_text(_camera_yaml(-64, 48))
        else:
            dst.write_text(_camera_yaml(64, 48, fx=value))
        return dst
    if kind == "times":
        n = len([ln for ln in src.read_text().splitlines() if ln.strip() and not ln.startswith("#")])
        lines = [tvalue] + ["1/30"] * (n - 1)
        dst.write_text("\n".join(lines) + "\n")
        return dst
    if kind in ("lights", "intensities", "K"):
        a = np.loadtxt(src, ndmin=2)
        a[0, :] = float(tvalue) if what != "negative" else -a[0, :]
        np.savetxt(dst, a)
        return dst
    if kind in ("normals", "height"):
        a = np.load(src)
        a[...] = {"nan": np.nan, "inf": np.inf, "zero": 0.0, "negative": -1.0}[what]
        np.save(dst, a)
        return dst
    if kind in ("tiff16", "tiff16b", "flat"):
        import tifffile

        a = tifffile.imread(src).astype(np.float32)
        a[...] = {"nan": np.nan, "inf": np.inf, "zero": 0.0, "negative": -1.0}[what]
        dst = dst.with_suffix(".tif")
        tifffile.imwrite(dst, a, photometric="rgb" if a.ndim == 3 else "minisblack")
        return dst
    if kind in _IMAGES:
        import cv2

        if what in ("zero",):
            a = cv2.imread(str(src), cv2.IMREAD_UNCHANGED)
            cv2.imwrite(str(dst.with_suffix(".png")), np.zeros_like(a))  # a black frame
            return dst.with_suffix(".png")
        return None  # 8-bit files hold no NaN, infinity or negative values
    if kind in ("response", "vignetting", "camera_json", "flat_camera"):
        d = json.loads(src.read_text())
        bad = {"nan": float("nan"), "inf": float("inf"), "zero": 0.0, "negative": -1.0}[what]

        def poison(x: object) -> object:  # every number of the file becomes the bad value
            if isinstance(x, bool):
                return x
            if isinstance(x, (int, float)):
                return bad
            if isinstance(x, list):
                return [poison(v) for v in x]
            if isinstance(x, dict):
                return {k: (poison(v) if k not in ("schema", "version") else v) for k, v in x.items()}
            return x

        dst.write_text(json.dumps(poison(d)))
        return dst
    return None


#: The bad variants every file input gets (kinds without one skip it).
VARIANTS = ("missing", "empty", "truncated", "corrupted", "oversized", "nan", "inf", "zero", "negative")
_IMAGES = {"image", "image2", "grey", "left", "right", "mask", "bracket0", "stereo0"}
_CONTENT = {"camera", "times", "lights", "intensities", "K", "normals", "height", "tiff16", "tiff16b", "flat",
            "response", "vignetting", "camera_json", "flat_camera"}
_OVERSIZED = _IMAGES | {"tiff16", "tiff16b", "flat", "dng", "camera", "flat_camera", "camera_json", "normals",
                        "height", "board", "rig"}
#: Kind-specific bad inputs beyond VARIANTS (see _extra).
EXTRA = {
    "camera": ("null-size", "bad-dt", "alias-bomb"),
    "response": ("nested",),
    "vignetting": ("nested",),
    "times": ("ev1100", "wrong-count"),
    "lights": ("wrong-count",),
}


#: Kinds made like another kind (the same variants).
_LIKE = {"grey_normals": "normals", "grey_height": "height", "grey_mask": "mask"}


def has_variant(kind: str, what: str) -> bool:
    """Whether :func:`variant` makes ``what`` for ``kind`` (an 8-bit PNG holds no NaN, ...)."""
    kind = _LIKE.get(kind, kind)
    if what in ("missing", "empty", "truncated", "corrupted"):
        return kind not in ("views", "diligent", "bracket")
    if what == "oversized":
        return kind in _OVERSIZED
    if what in ("nan", "inf", "negative"):
        return kind in _CONTENT
    if what == "zero":
        return kind in _CONTENT or kind in _IMAGES
    return what in EXTRA.get(kind, ())


def _extra(kind: str, what: str, src: Path, dst: Path) -> Path:
    if what == "null-size":
        dst.write_text(_camera_yaml(64, 48).replace("image_width: 64", "image_width: null"))
    elif what == "bad-dt":
        dst.write_text(_camera_yaml(64, 48).replace("dt: d", "dt: zz", 1))
    elif what == "alias-bomb":
        dst.write_text("distortion_model: plumb_bob\n" + ALIAS_BOMB + "camera_matrix: {rows: 3, cols: 3, data: *i}\n")
    elif what == "nested":
        dst.write_text("[" * 100_000 + "]" * 100_000)
    elif what == "ev1100":
        n = len([ln for ln in src.read_text().splitlines() if ln.strip() and not ln.startswith("#")])
        dst.write_text("\n".join(["1100EV"] + ["0EV"] * (n - 1)) + "\n")
    elif what == "wrong-count":
        lines = [ln for ln in src.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
        dst.write_text("\n".join(lines[:-1]) + "\n")
    else:  # pragma: no cover - EXTRA and this function go together
        raise AssertionError(what)
    return dst


def variant(kind: str, what: str, src: Path, folder: Path) -> Path | None:
    """The ``what`` variant of the valid ``src`` of ``kind``, written into ``folder``; ``None`` if
    the kind has none (:func:`has_variant`)."""
    if not has_variant(kind, what):
        return None
    kind = _LIKE.get(kind, kind)
    folder.mkdir(parents=True, exist_ok=True)
    dst = folder / f"{what}_{src.name}"
    if what == "missing":
        return folder / f"missing_{src.name}"
    if what == "empty":
        dst.write_bytes(b"")
        return dst
    if what == "truncated":
        return _truncated(src, dst)
    if what == "corrupted":
        return _corrupted(src, dst)
    if what == "oversized":
        return _oversized(kind, src, dst)
    if what in EXTRA.get(kind, ()):
        return _extra(kind, what, src, dst)
    return _content(kind, what, src, dst)


def digest_tree(*roots: Path) -> dict[str, str]:
    """Content hash of every file under ``roots`` (the inputs must not change)."""
    out = {}
    for root in roots:
        for p in sorted(root.rglob("*")):
            if p.is_file() and ".camoptics-corners" not in p.parts:
                out[str(p)] = hashlib.blake2b(p.read_bytes(), digest_size=16).hexdigest()
    return out

