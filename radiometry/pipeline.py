"""The correction pipeline: raw or JPEG/TIFF in, linear flat-fielded undistorted TIFF out.

One file goes through these steps:

1. decode (raw: :func:`camoptics.radiometry.raw.decode_raw`; JPEG/TIFF: read, linearised through
   a response curve when given, a 16-bit or float TIFF without one taken as linear);
2. dark (raw: subtracted in raw DN before scaling; others: in linear units);
3. flat-field (a fitted :class:`camoptics.radiometry.vignetting.VignettingModel` at the file's
   EXIF lens setting, or a measured flat from flat frames decoded the same way);
4. white balance, then colour (camera RGB, XYZ or linear sRGB);
5. undistort (:class:`camoptics.calibration.undistort.Undistorter`, remap tables cached per
   process);
6. write a 16-bit or float32 TIFF and a JSON sidecar recording every step and parameter and the
   EXIF read.

:func:`correct_files` runs it over many files with :func:`camoptics.core.batch.run_batch` (processes
or a Dask cluster, bounded in-flight work, keeps going past a bad file). Outputs are written
atomically and the sidecar is written last, so a finished output is one whose sidecar exists:
a re-run skips those (resume).
"""

from __future__ import annotations

import functools
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from camoptics.core.io import RAW_SUFFIXES as _RAW_SUFFIXES

__all__ = [
    "BYTES_PER_PIXEL",
    "RAW_SUFFIXES",
    "CorrectionSettings",
    "correct_file",
    "correct_files",
    "memory_per_item",
    "output_paths",
]

SCHEMA = "camoptics.corrected/1"
#: File suffixes decoded as raw (anything else is read as an image).
RAW_SUFFIXES = _RAW_SUFFIXES  # one list: camoptics.core.io's (read_image refuses these)
_OUTPUT_DTYPES = ("float32", "uint16")


@dataclass(frozen=True)
class CorrectionSettings:
    """Everything that decides the output of :func:`correct_file` (recorded in each sidecar).

    Attributes
    ----------
    out_dir : str
        Folder of the outputs (one ``<stem>.tif`` and ``<stem>.json`` per input).
    demosaic : str
        ``half``, ``bilinear``, ``ea``, ``vng``, ``ppg``, ``ahd``, ``dcb``... (raw only).
    white_balance : str
        ``camera``, ``daylight``, ``none``, ``R,G,B`` or ``grey:x,y,w,h`` (full-size pixels).
    colour : str
        ``camera``, ``xyz`` or ``srgb-linear`` (raw only; images stay in their own RGB).
    camera : str or None
        Camera model file (``camera.yaml``/JSON) for undistortion; ``None`` skips it.
    undistort_alpha : float or None
        0 crops to valid pixels, 1 keeps every source pixel (OpenCV's ``alpha``); ``None`` keeps
        the calibrated camera matrix (output pixels are that pinhole camera's, distortion removed).
    vignetting : str or None
        A vignetting JSON (:class:`camoptics.radiometry.vignetting.VignettingModel`).
    flats, darks : tuple of str
        Flat-field frames (a measured flat; exclusive with ``vignetting``) and dark frames.
    response : str or None
        Response-curve JSON for JPEG/8-bit inputs (:class:`~camoptics.radiometry.response.curve.ResponseCurve`).
    output_dtype : str
        ``float32`` (values kept, may exceed 1) or ``uint16`` (0..1 -> 0..65535, clipped).
    white_level : float, str or None
        Passed to :func:`camoptics.radiometry.raw.read_mosaic`.
    opcodes : bool
        Apply a DNG's OpcodeList1/2/3 (gain maps, lens warp and vignetting, bad pixels) at the
        stages the DNG specification names; ``False`` skips them (``--no-opcodes``).
    lensfun_camera, lensfun_lens : str or None
        Correct a known lens without a calibration: Lensfun's distortion and TCA (one resampling
        per channel, in camera RGB, after the flat-field) and, without ``vignetting``/``flats``,
        its vignetting, at each file's EXIF focal length (and f-number); names as
        :func:`camoptics.radiometry.lensdb.resolve_camera` / ``resolve_lens`` take them.
        Exclusive with ``camera``.
    lensfun_focal_m, lensfun_f_number : float or None
        The lens setting for the Lensfun correction instead of each file's EXIF (metres, -).
    """

    out_dir: str
    demosaic: str = "half"
    white_balance: str = "none"
    colour: str = "camera"
    camera: str | None = None
    undistort_alpha: float | None = 0.0
    vignetting: str | None = None
    flats: tuple[str, ...] = ()
    darks: tuple[str, ...] = ()
    response: str | None = None
    output_dtype: str = "float32"
    white_level: float | str | None = None
    opcodes: bool = True
    lensfun_camera: str | None = None
    lensfun_lens: str | None = None
    lensfun_focal_m: float | None = None
    lensfun_f_number: float | None = None

    def __post_init__(self) -> None:
        from camoptics.radiometry.raw import COLOURS, DEMOSAIC_METHODS

        if self.demosaic not in DEMOSAIC_METHODS:
            raise ValueError(f"demosaic must be one of {', '.join(DEMOSAIC_METHODS)}, got {self.demosaic!r}")
        if self.colour not in COLOURS:
            raise ValueError(f"colour must be one of {', '.join(COLOURS)}, got {self.colour!r}")
        if self.output_dtype not in _OUTPUT_DTYPES:
            raise ValueError(f"output dtype must be float32 or uint16, got {self.output_dtype!r}")
        if self.vignetting and self.flats:
            raise ValueError("give either a vignetting model or flat frames, got both")
        if bool(self.lensfun_camera) != bool(self.lensfun_lens):
            raise ValueError(
                "a Lensfun correction needs both the camera body and the lens (--lensfun-camera and "
                f"--lensfun-lens), got camera={self.lensfun_camera!r}, lens={self.lensfun_lens!r}"
            )
        for name, v in (("focal length", self.lensfun_focal_m), ("f-number", self.lensfun_f_number)):
            if v is not None and not v > 0:
                raise ValueError(f"the Lensfun {name} must be positive, got {v}")
        if self.lensfun_lens and self.camera:
            raise ValueError(
                "give either a calibrated camera (--camera) or a Lensfun lens (--lensfun-lens) for the "
                "geometry, got both"
            )
        object.__setattr__(self, "flats", tuple(str(f) for f in self.flats))
        object.__setattr__(self, "darks", tuple(str(f) for f in self.darks))

    def to_dict(self) -> dict[str, Any]:
        """Plain dict."""
        return asdict(self)


def output_paths(input_path: str | os.PathLike[str], out_dir: str | os.PathLike[str]) -> tuple[Path, Path]:
    """The TIFF and JSON sidecar written for an input: ``<out_dir>/<stem>.tif`` and ``.json``."""
    stem = Path(input_path).stem
    d = Path(out_dir)
    return d / f"{stem}.tif", d / f"{stem}.json"


def _is_raw(path: Path) -> bool:
    return path.suffix.lower() in RAW_SUFFIXES


# ------------------------------------------------------------------------------------------------
# per-process caches (each worker builds its maps once; two entries each, so memory stays at a few
# images' worth: a 24 MP float32 falloff map is 288 MB)


@functools.lru_cache(maxsize=4)
def _load_camera(path: str) -> Any:
    try:
        from camoptics.calibration.formats import load_camera
    except ImportError:  # the formats module is not in this build: read our JSON form only
        from camoptics.calibration.models import CameraModel
        from camoptics.core.io import read_json

        if Path(path).suffix.lower() != ".json":
            raise ValueError(
                f"{path}: reading camera YAML needs camoptics.calibration.formats; give the camera as CameraModel JSON"
            ) from None
        d = read_json(path)
        return CameraModel.from_dict(d.get("camera", d))
    return load_camera(path)


@functools.lru_cache(maxsize=2)
def _undistorter(camera_path: str, size: tuple[int, int], alpha: float | None) -> Any:
    from camoptics.calibration.undistort import Undistorter

    cam = _load_camera(camera_path)
    if tuple(cam.image_size) != size:
        s = size[0] / cam.image_size[0]
        if abs(size[1] / cam.image_size[1] - s) > 1e-6:
            raise ValueError(
                f"camera {camera_path} is {tuple(cam.image_size)}, the image {size}: "
                "expected the same size or a uniform scale of it"
            )
        cam = cam.scaled(s)
    if alpha is None:  # keep the calibrated intrinsics: the output is that camera without distortion
        return Undistorter(cam, new_model=cam.without_distortion())
    return Undistorter(cam, alpha)


@functools.lru_cache(maxsize=2)
def _vignetting(path: str) -> Any:
    from camoptics.radiometry.vignetting import VignettingModel

    return VignettingModel.load(path)


@functools.lru_cache(maxsize=2)
def _falloff(
    path: str,
    focal: float | None,
    fnum: float | None,
    dist: float | None,
    size: tuple[int, int],
    channels: int,
) -> NDArray[np.float32]:
    return _vignetting(path).falloff(focal, fnum, dist, out_size=size, channels=channels)


@functools.lru_cache(maxsize=4)
def _lensfun_profile(camera: str, lens: str, focal: float, size: tuple[int, int]) -> Any:
    from camoptics.radiometry.lensdb import lens_profile

    return lens_profile(camera, lens, focal, size)


@functools.lru_cache(maxsize=2)
def _lensfun_maps(camera: str, lens: str, focal: float, size: tuple[int, int]) -> tuple[Any, ...]:
    """Lensfun's source position of every corrected pixel, per channel (float32 maps)."""
    prof = _lensfun_profile(camera, lens, focal, size)
    return tuple(tuple(m.astype(np.float32) for m in prof.source_pixels(c)) for c in range(3))


@functools.lru_cache(maxsize=2)
def _lensfun_vignetting(camera: str, lens: str, size: tuple[int, int]) -> Any:
    from camoptics.radiometry.lensdb import resolve_camera, resolve_lens
    from camoptics.radiometry.vignetting import from_lensfun

    body = resolve_camera(camera)
    found = resolve_lens(lens, body)
    return from_lensfun(body.maker, body.model, found.maker, found.model, size)


def _lensfun_correct(
    img: NDArray[np.float32], s: CorrectionSettings, exif: dict[str, Any], src: Path
) -> tuple[NDArray[np.float32], dict[str, Any]]:
    """Lensfun's distortion and TCA, one cubic resampling per channel (as Lensfun composes them)."""
    import cv2

    focal = s.lensfun_focal_m or exif.get("focal_length_m")
    if focal is None:
        raise ValueError(
            f"{src}: a Lensfun correction needs the focal length, got none in EXIF (give --lensfun-focal)"
        )
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"{src}: a Lensfun correction needs an RGB image, got shape {img.shape}")
    h, w = img.shape[:2]
    assert s.lensfun_camera is not None and s.lensfun_lens is not None
    prof = _lensfun_profile(s.lensfun_camera, s.lensfun_lens, float(focal), (w, h))
    maps = _lensfun_maps(s.lensfun_camera, s.lensfun_lens, float(focal), (w, h))
    out = np.empty_like(img)
    for c in range(3):
        mx, my = maps[c]
        out[..., c] = cv2.remap(np.ascontiguousarray(img[..., c]), mx, my, cv2.INTER_CUBIC,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    return out, {"step": "lensfun_geometry", **prof.to_dict(),
                 "resampling": "bicubic, one pass per channel (distortion then TCA, as Lensfun)"}


@functools.lru_cache(maxsize=2)
def _raw_dark(paths: tuple[str, ...]) -> NDArray[np.float32]:
    from camoptics.radiometry.raw import load_dark

    return load_dark(list(paths))


@functools.lru_cache(maxsize=2)
def _measured_flat(
    flats: tuple[str, ...],
    darks: tuple[str, ...],
    demosaic: str,
    response: str | None,
    white_level: Any,
    opcodes: bool = True,
) -> NDArray[np.float32]:
    from camoptics.radiometry.vignetting import measured_flat

    frames = [_decode_linear(Path(f), demosaic, darks, response, white_level, opcodes)[0] for f in flats]
    return measured_flat(frames)


@functools.lru_cache(maxsize=2)
def _response(path: str) -> Any:
    try:
        from camoptics.radiometry.response import ResponseCurve
    except ImportError:
        raise ValueError("--response needs camoptics.radiometry.response, which is not in this build") from None
    return ResponseCurve.load(path)


@functools.lru_cache(maxsize=2)
def _image_dark(paths: tuple[str, ...], response: str | None) -> NDArray[np.float32]:
    frames = [read_linear_image(Path(p), response)[0] for p in paths]
    return np.mean(frames, axis=0).astype(np.float32)


# ------------------------------------------------------------------------------------------------
# steps


def read_linear_image(
    path: str | os.PathLike[str], response: str | None = None
) -> tuple[NDArray[np.float32], dict[str, Any]]:
    """A non-raw image (TIFF, PNG, JPEG, ...) as linear float32 RGB, and the record of how.

    Linearised through the response curve file ``response`` (``response.json``) when given;
    otherwise 16-bit codes are taken as linear (``x / 65535``) and floats as they are, and an
    8-bit image is refused (its codes are not linear). An alpha channel is dropped.
    """
    from camoptics.core.io import read_image

    path = Path(path)

    img = read_image(path)
    if img.ndim not in (2, 3) or min(img.shape[:2]) < 2:
        raise ValueError(f"{path}: expected an (H, W) or (H, W, C) image, got an array of shape {img.shape}")
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    if response is not None:
        out = np.asarray(_response(response).linearize(img), dtype=np.float32)
        return out, {
            "step": "decode",
            "reader": "image",
            "dtype": str(img.dtype),
            "linearised_by": str(response),
        }
    if img.dtype == np.uint16:
        return img.astype(np.float32) / np.float32(65535.0), {
            "step": "decode",
            "reader": "image",
            "dtype": "uint16",
            "linear": "taken as linear: x / 65535",
        }
    if np.issubdtype(img.dtype, np.floating):
        if not np.all(np.isfinite(img)):  # NaN or inf would spread through every step unseen
            raise ValueError(f"{path}: expected finite linear values, got {int((~np.isfinite(img)).sum())} NaN or "
                             "infinite pixels")
        return img.astype(np.float32), {
            "step": "decode",
            "reader": "image",
            "dtype": str(img.dtype),
            "linear": "taken as linear (float)",
        }
    raise ValueError(
        f"{path}: an {img.dtype} image is not linear; expected a response curve "
        "(--response) for it, or a 16-bit/float TIFF"
    )


def _decode_linear(
    path: Path,
    demosaic: str,
    darks: tuple[str, ...],
    response: str | None,
    white_level: Any,
    opcodes: bool = True,
) -> tuple[NDArray[np.float32], dict[str, Any], Any]:
    """Decode one input to linear camera RGB (dark subtracted); return image, step record, info."""
    if _is_raw(path):
        from camoptics.radiometry.raw import decode_raw

        dark = _raw_dark(darks) if darks else None
        dec = decode_raw(
            path,
            demosaic_method=demosaic,
            white_balance="none",
            colour="camera",
            dark=dark,
            white_level=white_level,
            opcodes=opcodes,
        )
        rec = {"step": "decode", "reader": "raw", **dec.steps, "dark_frames": list(darks)}
        for k in (
            "white_balance",
            "white_balance_multipliers_rgb",
            "colour",
            "colour_matrix",
            "colour_matrix_source",
        ):
            rec.pop(k, None)  # applied later, after the flat-field, and recorded there
        return dec.image, rec, dec.info
    img, rec = read_linear_image(path, response)
    if darks:
        d = _image_dark(darks, response)
        if d.shape != img.shape:
            raise ValueError(f"{path}: dark frames are {d.shape}, the image {img.shape}")
        img = img - d
        rec["dark_frames"] = list(darks)
    return img, rec, None


def _exif_of(info: Any, path: Path) -> dict[str, Any]:
    if info is not None:
        return info.exif.to_dict()
    try:  # JPEG/TIFF EXIF through Pillow, when it is there
        from PIL import ExifTags, Image

        with Image.open(path) as im:
            ex = im.getexif().get_ifd(ExifTags.IFD.Exif)

        def num(tag: int) -> float | None:
            v = ex.get(tag)
            return float(v) if v else None

        fl = num(0x920A)
        iso = ex.get(0x8827)
        return {
            "exposure_s": num(0x829A),
            "f_number": num(0x829D),
            "focal_length_m": None if fl is None else fl * 1e-3,
            "iso": float(iso[0] if isinstance(iso, tuple) else iso) if iso else None,
            "timestamp": ex.get(0x9003),
        }
    except Exception:
        return {
            "exposure_s": None,
            "f_number": None,
            "focal_length_m": None,
            "iso": None,
            "timestamp": None,
        }


def correct_file(path: str | os.PathLike[str], settings: CorrectionSettings) -> dict[str, Any]:
    """Correct one file and write ``<out_dir>/<stem>.tif`` with its JSON sidecar.

    Parameters
    ----------
    path : path-like
        Raw file, or a JPEG/PNG/TIFF.
    settings : CorrectionSettings

    Returns
    -------
    dict
        ``input``, ``output``, ``sidecar``, ``skipped`` (False), ``shape``, ``seconds``.

    Raises
    ------
    ValueError
        When an output would be an input (:func:`camoptics.core.outputs.check_outputs`).

    Notes
    -----
    This always writes; :func:`correct_files` decides what a re-run may skip.
    """
    from camoptics.core.io import to_jsonable, write_image, write_json
    from camoptics.core.outputs import check_outputs

    t0 = time.perf_counter()
    src = Path(path)
    tif, side = output_paths(src, settings.out_dir)
    check_outputs([tif, side], [src, *_settings_files(settings)])
    if not src.is_file():
        raise FileNotFoundError(f"input not found: {src}")
    s = settings
    img, rec, info = _decode_linear(src, s.demosaic, s.darks, s.response, s.white_level, s.opcodes)
    steps: list[dict[str, Any]] = [rec]
    exif = _exif_of(info, src)
    h, w = img.shape[:2]
    ch = img.shape[2] if img.ndim == 3 else 1

    # flat-field
    if s.vignetting:
        key = (exif.get("focal_length_m"), exif.get("f_number"), None)
        fall = _falloff(s.vignetting, *key, (w, h), ch)
        if fall.shape[-1] != ch:
            raise ValueError(f"vignetting model has {fall.shape[-1]} channels, the image {ch}")
        if not float(fall.min()) > 0:
            raise ValueError(
                f"vignetting model {s.vignetting} gives a non-positive falloff ({float(fall.min()):.3g}) on this "
                "image; expected a model fitted to flat fields of this lens"
            )
        img = img / (fall if img.ndim == 3 else fall[..., 0])
        model = _vignetting(s.vignetting)
        entry = model.entry_at(*key)
        steps.append(
            {
                "step": "flat_field",
                "method": "vignetting model",
                "file": s.vignetting,
                "lens_setting": {"focal_length_m": key[0], "f_number": key[1], "distance_m": None},
                "cos4": model.cos4,
                "entry": entry.to_dict(),
                "model_size": list(model.image_size),
                "min_falloff": float(fall.min()),
            }
        )
    elif s.lensfun_lens and not s.flats:
        assert s.lensfun_camera is not None
        fnum = s.lensfun_f_number or exif.get("f_number")
        focal = s.lensfun_focal_m or exif.get("focal_length_m")
        try:
            vmodel = _lensfun_vignetting(s.lensfun_camera, s.lensfun_lens, (w, h))
        except ValueError as exc:  # the lens has no vignetting data: say so in the sidecar
            vmodel, reason = None, str(exc)
        else:
            reason = "no f-number or focal length (EXIF, --lensfun-f-number/--lensfun-focal)" if (
                fnum is None or focal is None) else ""
        if vmodel is not None and not reason:
            fall = vmodel.falloff(focal, fnum, None, out_size=(w, h), channels=ch)
            img = img / (fall if img.ndim == 3 else fall[..., 0])
            steps.append({"step": "flat_field", "method": "Lensfun vignetting (pa)", "source": vmodel.source,
                          "lens_setting": {"focal_length_m": focal, "f_number": fnum, "distance_m": None},
                          "entry": vmodel.entry_at(focal, fnum, None).to_dict(), "min_falloff": float(fall.min())})
        else:
            steps.append({"step": "flat_field", "method": "Lensfun vignetting (pa)", "applied": False,
                          "reason": reason})
    elif s.flats:
        flat = _measured_flat(s.flats, s.darks, s.demosaic, s.response, s.white_level, s.opcodes)
        if flat.shape != img.shape:
            raise ValueError(f"{src}: flat frames decode to {flat.shape}, the image to {img.shape}")
        img = img / flat
        steps.append(
            {
                "step": "flat_field",
                "method": "measured flat",
                "frames": list(s.flats),
                "normalised": "1 at the image centre",
                "min_flat": float(flat.min()),
            }
        )

    # Lensfun distortion and TCA, in camera RGB (before white balance and colour mix the channels)
    if s.lensfun_lens:
        img, rec_lf = _lensfun_correct(img, s, exif, src)
        steps.append(rec_lf)

    # white balance and colour
    if info is not None:
        from camoptics.radiometry.raw import apply_white_balance, colour_matrix, white_balance_multipliers

        mult = white_balance_multipliers(s.white_balance, info, img, scale=w / info.size[0])
        img = apply_white_balance(img, mult)
        M, colour_rec = colour_matrix(info, s.colour, mult)
        if M is not None:
            img = np.einsum("ij,...j->...i", M.astype(np.float32), img).astype(np.float32, copy=False)
        steps.append({"step": "white_balance", "spec": s.white_balance, "multipliers_rgb": mult.tolist()})
        steps.append(
            {
                "step": "colour",
                "space": s.colour,
                "matrix": None if M is None else M.tolist(),
                "matrix_source": colour_rec["source"],
                **{k: v for k, v in colour_rec.items() if k != "source"},
            }
        )
    else:
        if s.colour != "camera":
            raise ValueError(
                f"{src}: colour {s.colour!r} needs a raw file's camera matrix; "
                "an image stays in its own RGB (use colour 'camera')"
            )
        if s.white_balance not in ("none", "camera"):
            from camoptics.radiometry.raw import apply_white_balance, white_balance_multipliers

            mult = white_balance_multipliers(s.white_balance, None, img)
            img = apply_white_balance(img, mult)
            steps.append({"step": "white_balance", "spec": s.white_balance, "multipliers_rgb": mult.tolist()})

    # undistort
    if s.camera:
        alpha = None if s.undistort_alpha is None else float(s.undistort_alpha)
        und = _undistorter(str(s.camera), (w, h), alpha)
        img = und.apply(np.ascontiguousarray(img, dtype=np.float32))
        steps.append({"step": "undistort", "file": str(s.camera), **und.to_dict()})

    # write
    if s.output_dtype == "uint16":
        out = np.clip(np.rint(img * 65535.0), 0, 65535).astype(np.uint16)
        scale = "0..1 -> 0..65535, clipped"
    else:
        out = np.ascontiguousarray(img, dtype=np.float32)
        scale = "linear, black 0, white 1 (not clipped)"
    write_image(tif, out)
    steps.append({"step": "write", "dtype": s.output_dtype, "scale": scale, "shape": list(out.shape)})
    sidecar = {
        "schema": SCHEMA,
        "input": str(src),
        "output": str(tif),
        "exif": exif,
        "raw_info": None if info is None else info.to_dict(),
        "settings": s.to_dict(),
        "steps": steps,
    }
    write_json(side, to_jsonable(sidecar))  # last: its presence marks a finished output
    return {
        "input": str(src),
        "output": str(tif),
        "sidecar": str(side),
        "skipped": False,
        "shape": list(out.shape),
        "seconds": time.perf_counter() - t0,
    }


def _settings_files(settings: CorrectionSettings) -> list[str]:
    """The files the settings name (camera, vignetting, response, flats, darks): inputs too."""
    s = settings
    return [f for f in (s.camera, s.vignetting, s.response, *s.flats, *s.darks) if f]


def _record_settings(settings: CorrectionSettings) -> dict[str, Any]:
    """The settings an output is recorded with: all but the output folder, file names absolute."""
    d = settings.to_dict()
    d.pop("out_dir")
    for k in ("camera", "vignetting", "response"):
        if d[k]:
            d[k] = os.path.abspath(d[k])
    for k in ("flats", "darks"):
        d[k] = [os.path.abspath(f) for f in d[k]]
    return d


def _correct_item(path: str, settings: CorrectionSettings) -> dict[str, Any]:
    # Note: do not call cv2.setNumThreads in a forked worker: after the parent used OpenCV's pool
    # it hangs (measured with OpenCV 5.1).
    from camoptics.core.outputs import OutputRecords

    records = OutputRecords(settings.out_dir, _record_settings(settings))
    outs = output_paths(path, settings.out_dir)
    ins = [path, *_settings_files(settings)]
    records.begin(outs, ins)
    res = correct_file(path, settings)
    records.complete(outs, ins)
    return res


#: Peak memory of one corrected image, bytes per input pixel: 76 B/px measured for a 100-MP
#: image (7.6 GB, GitHub issue 14 of this project), which the default number of workers respects.
BYTES_PER_PIXEL = 80


def memory_per_item(paths: Sequence[str | os.PathLike[str]]) -> float | None:
    """Peak memory of correcting the largest of ``paths``, bytes, from their headers (or ``None``)."""
    from camoptics.core.limits import image_size
    from camoptics.radiometry.raw import raw_image_size

    largest = 0
    for p in paths:
        wh = raw_image_size(p) if _is_raw(Path(p)) else image_size(p)
        if wh:
            largest = max(largest, int(wh[0]) * int(wh[1]) * (int(wh[2]) if len(wh) > 2 else 1))
    return float(BYTES_PER_PIXEL * largest) if largest else None


def correct_files(
    inputs: Sequence[str | os.PathLike[str]],
    settings: CorrectionSettings,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    force: bool = False,
) -> list[Any]:
    """Correct many files with :func:`camoptics.core.batch.run_batch`, resuming a previous run.

    Parameters
    ----------
    inputs : sequence of path-like
        The files; two inputs may not share a stem (they would share an output).
    settings : CorrectionSettings
    workers : int, optional
        Processes (1: in this process).
    scheduler : str, optional
        Dask scheduler address (``tcp://host:8786``) or ``"local"``.
    progress : bool
        Progress bar on stderr.
    force : bool
        Redo items whose outputs are done (files this tool did not write are still refused).

    Returns
    -------
    list of camoptics.core.batch.BatchResult
        In input order; ``value`` is :func:`correct_file`'s dict (``skipped`` True for an item
        done earlier with the same settings and inputs; ``redone`` names why an existing output
        was made again), ``error`` names a failure.

    Raises
    ------
    ValueError
        Before any work, when an output would equal, contain or lie inside an input, two inputs
        share a stem, or a file this tool did not write is in an output's place
        (:mod:`camoptics.core.outputs`).
    """
    from camoptics.core.batch import BatchResult, run_batch
    from camoptics.core.outputs import OutputRecords, check_outputs, remove_stale_temporaries

    paths = [str(p) for p in inputs]
    stems: dict[str, str] = {}
    for p in paths:
        st = Path(p).stem
        if st in stems:
            raise ValueError(f"inputs {stems[st]} and {p} would both write {st}.tif; expected distinct file names")
        stems[st] = p
    out_dir = Path(settings.out_dir)
    outs = {p: output_paths(p, out_dir) for p in paths}
    check_outputs([out_dir, *(o for pair in outs.values() for o in pair)], [*paths, *_settings_files(settings)])
    records = OutputRecords(out_dir, _record_settings(settings))
    ins = _settings_files(settings)
    plans = {p: records.plan(outs[p], [p, *ins], force=force) for p in paths}
    out_dir.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out_dir)
    todo = [p for p in paths if plans[p].action != "skip"]
    func = functools.partial(_correct_item, settings=settings)
    ran = run_batch(func, todo, workers=workers, scheduler=scheduler, progress=progress, description="correcting",
                    memory_per_item=memory_per_item(todo))
    by_path = {r.item: r for r in ran}
    results: list[Any] = []
    for p in paths:
        tif, side = outs[p]
        plan = plans[p]
        if plan.action == "skip":
            value = {"input": p, "output": str(tif), "sidecar": str(side), "skipped": True}
            results.append(BatchResult(item=p, value=value))
            continue
        r = by_path[p]
        if r.ok and plan.action == "redo":
            r = BatchResult(item=p, value={**(r.value or {}), "redone": plan.reason})  # r.ok: a value
        results.append(r)
    return results


# ------------------------------------------------------------------------------------------------
# the bundled sample (data/raw_sample): rendered, so its ground truth is known exactly

SAMPLE_SIZE = (160, 120)
SAMPLE_K = ((-0.32, 0.06, -0.02), (-0.27, 0.03, -0.01), (-0.37, 0.09, -0.03))
SAMPLE_CARD_LEVEL = 0.5


def write_sample(folder: str | os.PathLike[str]) -> dict[str, Any]:
    """Write the demo sample: a camera, 3 rendered flat fields and one capture of a grey card.

    Deterministic (fixed seeds). The camera is a 160 x 120 px pinhole with barrel distortion
    (``camera.json``); the flats are ``0.7 cos^4(alpha) (1 + k1 r^2 + k2 r^4 + k3 r^6)`` per
    channel with noise (sigma 0.004) and 6 dust specks, as 16-bit TIFFs; ``capture.tif`` is a
    uniform card of level 0.5 seen through the same vignetting (no noise); ``truth.json`` holds the
    true k, camera and card level. Run ``python -m camoptics.radiometry.pipeline --write-sample data/raw_sample``.
    """
    from camoptics.calibration.models import CameraModel
    from camoptics.core.io import write_image, write_json
    from camoptics.radiometry.vignetting import render_flat_field

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    cam = CameraModel(
        SAMPLE_SIZE, [[110.0, 0.0, 81.0], [0.0, 110.0, 58.5], [0.0, 0.0, 1.0]], [-0.18, 0.04, 0.0, 0.0, 0.0], "opencv5"
    )
    for i in range(3):
        flat = render_flat_field(SAMPLE_SIZE, SAMPLE_K, camera=cam, level=0.7, noise_sigma=0.004, dust=6, seed=10 + i)
        write_image(
            out / f"flat_{i}.tif", np.clip(np.rint(flat * 65535), 0, 65535).astype(np.uint16), compression="zlib"
        )
    card = render_flat_field(SAMPLE_SIZE, SAMPLE_K, camera=cam, level=SAMPLE_CARD_LEVEL)
    write_image(out / "capture.tif", card.astype(np.float32), compression="zlib")
    write_json(out / "camera.json", cam.to_dict())
    truth = {
        "camera": cam.to_dict(),
        "k": [list(k) for k in SAMPLE_K],
        "card_level": SAMPLE_CARD_LEVEL,
        "capture_min_ratio": float(card.min() / SAMPLE_CARD_LEVEL),
        "made_by": "python -m camoptics.radiometry.pipeline --write-sample data/raw_sample",
    }
    write_json(out / "truth.json", truth)
    return truth


if __name__ == "__main__":  # pragma: no cover
    import sys

    if len(sys.argv) == 3 and sys.argv[1] == "--write-sample":
        print(write_sample(sys.argv[2]))
    else:
        print("usage: python -m camoptics.radiometry.pipeline --write-sample DIR", file=sys.stderr)
        raise SystemExit(2)
