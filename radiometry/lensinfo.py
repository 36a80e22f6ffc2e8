"""Lens figures of a real photo: what its EXIF implies, each figure with the source of its inputs.

:func:`lens_info` reads a photo's metadata (:mod:`camoptics.radiometry.metadata`), finds its camera body
and lens in Lensfun (:mod:`camoptics.radiometry.lensdb`), and feeds the closed forms of :mod:`~camoptics.optics`:

========================  ===============================================================
figure                    inputs
========================  ===============================================================
angle of view             focal length, sensor size (and the focus distance, if recorded)
35 mm equivalent          focal length, crop factor (beside EXIF FocalLengthIn35mmFilm)
hyperfocal distance       focal length, f-number, circle of confusion
depth of field            focal length, f-number, circle of confusion, focus distance
circle of confusion       sensor diagonal / 1500, in pixels with the pixel pitch
background blur           blur circle of an object at infinity, in metres and pixels
diffraction               Airy disk 2.44 lambda N in pixels; the f-number where it is 1 px
exposure                  EV = log2(N^2 / t), EV100 with the ISO
========================  ===============================================================

Each input is an :class:`Input` saying where it came from: ``EXIF <tag>``, ``LibRaw``,
``Lensfun``, an ``option`` the caller gave, or a ``default``; a missing or known-bad input
carries the reason instead, and every figure that needs it says so rather than being computed.

The sensor comes from, in this order: the caller (``sensor``, ``camera``), the Lensfun crop
factor of the photo's body, the EXIF ratio FocalLengthIn35mmFilm / FocalLength, and last the
bundled full-frame format. A crop factor fixes the diagonal only: the sides are taken with the
image's aspect ratio (an image cropped to another aspect than the sensor's gets a sensor of that
aspect with the same diagonal). Pixel figures use the photo's own pixels: the pitch is the
sensor's long side over the image's long side. For a raw file that is the sensor's pitch; a
JPEG may be a resized copy (the frobisher JPEGs of colour-hdri-tests-datasets are 640 px wide
from a 5616 px sensor), and then the figures in pixels are that copy's.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

from camoptics.optics.sensors import SensorFormat, sensor_format
from camoptics.radiometry.lensdb import CameraBody, LensLimits
from camoptics.radiometry.metadata import PhotoMetadata

__all__ = ["INPUT_LABELS", "PLAUSIBLE_PITCH_M", "Figure", "Input", "LensInfo", "lens_info", "photo_sensor"]

#: How the inputs are named in text.
INPUT_LABELS = {
    "focal_length": "focal length", "f_number": "f-number", "exposure_time": "exposure time", "iso": "ISO",
    "focus_distance": "focus distance", "sensor": "sensor", "crop_factor": "crop factor",
    "coc": "circle of confusion", "wavelength": "wavelength", "pixel_pitch": "pixel pitch",
}

#: A pixel pitch above this cannot be a photographic sensor's: the coarsest ones are about
#: 16 um (Kodak's KAF-1300 of the 1991 DCS 100), astronomy CCDs reach 24 um. A raw file whose
#: sensor size implies more has a wrong sensor size; a JPEG that does is a resized copy.
PLAUSIBLE_PITCH_M = 25e-6
#: Relative disagreement between the Lensfun crop factor and EXIF's 35 mm-equivalent ratio that
#: is reported: EXIF FocalLengthIn35mmFilm is in whole millimetres (2.5 % at 20 mm) and Lensfun's
#: crop factors have three decimals, so 5 % is beyond rounding.
CROP_DISAGREEMENT = 0.05


@dataclass(frozen=True)
class Input:
    """One input of the figures: its value (SI) and where it came from, or why it is missing.

    Attributes
    ----------
    value : Any
        The value in SI (``None`` when missing).
    source : str
        Where it came from: "EXIF FocalLength", "Lensfun crop factor ...", "option --focus",
        "default ..."; or "missing" / "not used".
    note : str or None
        For a missing input, what the file records or lacks (one line).
    """

    value: Any
    source: str
    note: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain dict."""
        v = self.value
        if isinstance(v, tuple):
            v = list(v)
        if isinstance(v, float) and math.isinf(v):
            v = None
        return {"value": v, "source": self.source, "note": self.note}


@dataclass(frozen=True)
class Figure:
    """A derived figure: its values, the inputs it used, and what was missing (if anything).

    Attributes
    ----------
    name : str
        "angle_of_view", "hyperfocal", ...
    values : dict
        SI with the unit in the key; ``None`` for what could not be computed (and ``inf`` for
        an infinite distance, ``null`` in JSON).
    inputs : tuple of str
        The names of the :class:`Input` it needs.
    missing : str or None
        Why the values are ``None``: the inputs missing or not used ("focal length not used,
        focus distance missing"); each :class:`Input` carries the reason in its ``note``.
    """

    name: str
    values: dict[str, float | None]
    inputs: tuple[str, ...]
    missing: str | None = None

    @property
    def computed(self) -> bool:
        """True when every value was computed."""
        return self.missing is None


@dataclass(frozen=True)
class LensInfo:
    """The lens figures of one photo.

    Attributes
    ----------
    metadata : PhotoMetadata
        What the file records.
    camera : CameraBody or None
        The Lensfun body (``None`` when Lensfun does not know it, or is not installed).
    lens : LensLimits or None
        The Lensfun lens (``None`` when not recorded or not found).
    inputs : dict
        Input name -> :class:`Input`.
    figures : dict
        Figure name -> :class:`Figure`.
    warnings : tuple of str
        Settings outside the lens's limits, disagreeing sources, implausible sensor sizes.
    notes : tuple of str
        Lookups that found nothing, and what the pixel figures refer to.
    """

    metadata: PhotoMetadata
    camera: CameraBody | None
    lens: LensLimits | None
    inputs: dict[str, Input]
    figures: dict[str, Figure]
    warnings: tuple[str, ...] = ()
    notes: tuple[str, ...] = field(default_factory=tuple)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict: SI with the unit in the key; infinite distances ``None``."""

        def finite(v: Any) -> Any:
            return None if isinstance(v, float) and math.isinf(v) else v

        return {
            "path": self.metadata.path,
            "metadata": self.metadata.to_dict(),
            "camera": self.camera.to_dict() if self.camera else None,
            "lens": self.lens.to_dict() if self.lens else None,
            "inputs": {k: v.to_dict() for k, v in self.inputs.items()},
            "figures": {
                k: {**{n: finite(x) for n, x in f.values.items()},
                    "inputs": {i: self.inputs[i].source for i in f.inputs}, "missing": f.missing}
                for k, f in self.figures.items()
            },
            "warnings": list(self.warnings),
            "notes": list(self.notes),
        }


def _from_field(meta: PhotoMetadata, name: str, what: str) -> Input:
    value = getattr(meta, name)
    if value is not None:
        return Input(value, meta.sources.get(name, "EXIF"))
    if name in meta.problems:
        return Input(None, "not used", meta.problems[name])
    return Input(None, "missing", f"{what} not recorded in the file")


def photo_sensor(
    meta: PhotoMetadata | None,
    *,
    sensor: str | SensorFormat | None = None,
    camera: str | CameraBody | None = None,
) -> tuple[SensorFormat, str, CameraBody | None, list[str]]:
    """The sensor of a photo (or of a named body): ``(format, source, Lensfun body, notes)``.

    Order: ``sensor`` (a bundled format name or ``WxHmm``), ``camera`` (a body name resolved
    in Lensfun, see :func:`camoptics.radiometry.lensdb.resolve_camera`), the Lensfun body of the photo's
    Make and Model, EXIF FocalLengthIn35mmFilm / FocalLength, then the full-frame default.
    A sensor from a crop factor takes the image's aspect ratio, 3:2 without an image; it is
    oriented as the image (portrait images get a portrait sensor).

    Raises
    ------
    ValueError
        When both ``sensor`` and ``camera`` are given, or either is unknown.
    """
    from camoptics.optics.sensors import sensor_size_from_crop_factor
    from camoptics.radiometry import lensdb

    if sensor is not None and camera is not None:
        raise ValueError("give either a sensor format or a camera body, not both")
    notes: list[str] = []
    size = meta.image_size_px if meta is not None else None
    aspect = max(size) / min(size) if size and min(size) > 0 else 1.5
    aspect_src = f"the image's aspect {size[0]}:{size[1]}" if size else "aspect 3:2 assumed"
    portrait = bool(size and size[1] > size[0])

    def oriented(fmt: SensorFormat) -> SensorFormat:
        w, h = max(fmt.width, fmt.height), min(fmt.width, fmt.height)
        if portrait:
            w, h = h, w
        return SensorFormat(fmt.name, w, h, fmt.description, fmt.aliases)

    def from_crop(crop: float, name: str) -> SensorFormat:
        w, h = sensor_size_from_crop_factor(crop, aspect)
        return oriented(SensorFormat(name, float(w), float(h), f"crop {crop:.3f}"))

    if sensor is not None:
        fmt = sensor if isinstance(sensor, SensorFormat) else sensor_format(sensor)
        return oriented(fmt), f"option: sensor {fmt.name}", None, notes
    body: CameraBody | None = None
    if camera is not None:
        body = camera if isinstance(camera, CameraBody) else lensdb.resolve_camera(camera)
        return from_crop(body.crop_factor, body.name), (
            f"Lensfun crop factor {body.crop_factor:.3f} of the {body.name} (option: camera), {aspect_src}"
        ), body, notes
    if meta is not None and meta.model:
        if lensdb.have_lensfun():
            body = lensdb.camera_from_exif(meta.make, meta.model)
            if body is None:
                notes.append(f"camera {meta.camera!r} is not in Lensfun's database")
        else:
            notes.append("Lensfun (lensfunpy) is not installed: no camera lookup")
    if body is not None:
        return from_crop(body.crop_factor, body.name), (
            f"Lensfun crop factor {body.crop_factor:.3f} of the {body.name}, {aspect_src}"
        ), body, notes
    if meta is not None and meta.focal_length_35mm_m and meta.focal_length_m:
        crop = meta.focal_length_35mm_m / meta.focal_length_m
        return from_crop(crop, f"crop {crop:.3f}"), (
            f"EXIF FocalLengthIn35mmFilm / FocalLength = crop factor {crop:.3f}, {aspect_src}"
        ), None, notes
    ff = sensor_format("full-frame")
    why = "no camera body known" if meta is None or not meta.model else "camera not in Lensfun"
    return oriented(ff), f"default: full-frame 36 x 24 mm (data/sensor_formats.csv; {why})", None, notes


def _figure(name: str, inputs: dict[str, Input], needs: tuple[str, ...], compute: Any) -> Figure:
    needs = tuple(dict.fromkeys(needs))
    lacking = [n for n in needs if inputs[n].value is None]
    if lacking:
        why = ", ".join(f"{INPUT_LABELS.get(n, n)} {inputs[n].source}" for n in lacking)
        return Figure(name, {k: None for k in compute(None)}, needs, why)
    try:
        return Figure(name, compute(inputs), needs)
    except ValueError as exc:  # e.g. a focus distance inside the focal length
        return Figure(name, {k: None for k in compute(None)}, needs, str(exc))


def lens_info(
    photo: str | os.PathLike[str] | PhotoMetadata,
    *,
    camera: str | CameraBody | None = None,
    sensor: str | SensorFormat | None = None,
    lens: str | None = None,
    coc: float | None = None,
    focus_distance: float | None = None,
    pixel_pitch: float | None = None,
    wavelength: float = 550e-9,
) -> LensInfo:
    """Derive the lens figures of a photo from its EXIF, Lensfun and the closed forms of :mod:`~camoptics.optics`.

    Parameters
    ----------
    photo : path-like or PhotoMetadata
        A JPEG/TIFF with EXIF or a raw file, or its metadata already read.
    camera : str or CameraBody, optional
        A camera body instead of the photo's (a name Lensfun knows: "Nikon D850").
    sensor : str or SensorFormat, optional
        A sensor format instead of the body's (``full-frame``, ``23.6x15.7mm``, ...).
    lens : str, optional
        A lens name to look up in Lensfun instead of the photo's EXIF LensModel.
    coc : float, optional
        Circle of confusion in metres (default: the sensor diagonal / 1500).
    focus_distance : float, optional
        Focus distance in metres instead of EXIF SubjectDistance.
    pixel_pitch : float, optional
        Pixel pitch in metres instead of the sensor's long side / the image's long side.
    wavelength : float
        Wavelength of the Airy disk, metres (550 nm, green).

    Returns
    -------
    LensInfo

    Raises
    ------
    ValueError
        When the file has no EXIF, or a named camera, lens or sensor is unknown.
    """
    import numpy as np

    from camoptics.optics.diffraction import airy_disk_diameter, diffraction_limited_f_number, exposure_value
    from camoptics.optics.diffraction import exposure_value_100 as ev100
    from camoptics.optics.focus import blur_circle, blur_px, depth_of_field, hyperfocal_distance
    from camoptics.optics.thinlens import angle_of_view
    from camoptics.radiometry import lensdb
    from camoptics.radiometry.metadata import read_photo_metadata

    meta = photo if isinstance(photo, PhotoMetadata) else read_photo_metadata(photo)
    fmt, sensor_src, body, notes = photo_sensor(meta, sensor=sensor, camera=camera)
    warnings: list[str] = []

    inputs: dict[str, Input] = {
        "focal_length": _from_field(meta, "focal_length_m", "FocalLength"),
        "f_number": _from_field(meta, "f_number", "FNumber"),
        "exposure_time": _from_field(meta, "exposure_s", "ExposureTime"),
        "iso": _from_field(meta, "iso", "ISOSpeedRatings"),
        "focus_distance": _from_field(meta, "subject_distance_m", "SubjectDistance"),
    }
    if focus_distance is not None:
        inputs["focus_distance"] = Input(float(focus_distance), "option: focus distance")
    inputs["sensor"] = Input((fmt.width, fmt.height), sensor_src)
    crop = body.crop_factor if body is not None and sensor is None else float(fmt.crop_factor)
    inputs["crop_factor"] = Input(crop, sensor_src)
    inputs["coc"] = (Input(float(coc), "option: circle of confusion") if coc is not None else
                     Input(float(fmt.coc), "sensor diagonal / 1500"))
    inputs["wavelength"] = Input(float(wavelength), "default: 550 nm" if wavelength == 550e-9 else "option")
    size = meta.image_size_px
    if pixel_pitch is not None:
        inputs["pixel_pitch"] = Input(float(pixel_pitch), "option: pixel pitch")
    elif size:
        long_px = max(size)
        pitch = max(fmt.width, fmt.height) / long_px
        inputs["pixel_pitch"] = Input(pitch, f"sensor long side / {long_px} px")
        if pitch > PLAUSIBLE_PITCH_M and meta.kind == "raw":
            hint = (" Lensfun records crop factor 1 for this fixed-lens camera, which may mean its focal lengths are "
                    "35 mm-equivalent." if body is not None and body.fixed_lens and body.crop_factor == 1.0 else "")
            warnings.append(
                f"the sensor size gives {pitch * 1e6:.1f} µm pixels over the raw's {long_px} px, coarser than any "
                f"photographic sensor (at most about 16 µm): the sensor size is probably wrong, and the figures that "
                f"use it with it.{hint} Give the sensor or the camera body."
            )
        elif pitch > PLAUSIBLE_PITCH_M:
            notes.append(
                f"this file is {long_px} px across, {pitch * 1e6:.1f} µm a pixel on the sensor: a resized copy; "
                "figures in pixels are this file's pixels, not the sensor's"
            )
    else:  # pragma: no cover - both readers always give a size
        inputs["pixel_pitch"] = Input(None, "missing", "image size unknown")

    # the lens: named, else EXIF LensModel, else a fixed-lens body's own lens
    found: LensLimits | None = None
    if lens is not None:
        if body is None:
            raise ValueError("a lens lookup needs the camera body (Lensfun searches a mount's lenses): give the camera")
        found = lensdb.resolve_lens(lens, body)
    elif body is not None and meta.lens_model:
        hits = lensdb.lenses_for(body, meta.lens_model)
        found = hits[0] if hits else None
        if found is None:
            notes.append(f"lens {meta.lens_model!r} (EXIF LensModel) is not in Lensfun for the {body.name}")
    elif body is not None and body.fixed_lens:
        hits = lensdb.lenses_for(body)
        found = hits[0] if len(hits) == 1 else None
        if found is None:
            notes.append(f"Lensfun has no lens entry for the {body.name}'s fixed lens: no focal or aperture limits")
    elif body is not None:
        notes.append("lens not recorded (no EXIF LensModel): no focal or aperture limits")
    if found is not None:
        warnings.extend(lensdb.lens_warnings(found, inputs["focal_length"].value, inputs["f_number"].value))

    f35 = meta.focal_length_35mm_m
    if body is not None and f35 and meta.focal_length_m and sensor is None and camera is None:
        crop_exif = f35 / meta.focal_length_m
        if abs(crop_exif / body.crop_factor - 1) > CROP_DISAGREEMENT:
            warnings.append(
                f"EXIF FocalLengthIn35mmFilm / FocalLength gives crop factor {crop_exif:.3f}, Lensfun "
                f"{body.crop_factor:.3f} for the {body.name} (a cropped or digitally zoomed image?)"
            )

    def deg(x: Any) -> float:
        return float(np.degrees(x))

    def aov(i: dict[str, Input] | None) -> dict[str, float | None]:
        if i is None:
            return dict.fromkeys(("horizontal_deg", "vertical_deg", "diagonal_deg"))
        s = i["focus_distance"].value
        w, h = i["sensor"].value
        a = angle_of_view(i["focal_length"].value, w, h, math.inf if s is None else s)
        return {"horizontal_deg": deg(a.horizontal), "vertical_deg": deg(a.vertical), "diagonal_deg": deg(a.diagonal)}

    def equivalent(i: dict[str, Input] | None) -> dict[str, float | None]:
        if i is None:
            return {"equivalent_focal_m": None, "exif_equivalent_focal_m": f35}
        return {"equivalent_focal_m": i["focal_length"].value * i["crop_factor"].value, "exif_equivalent_focal_m": f35}

    def hyperfocal(i: dict[str, Input] | None) -> dict[str, float | None]:
        if i is None:
            return {"hyperfocal_m": None, "near_m": None}
        H = float(hyperfocal_distance(i["focal_length"].value, i["f_number"].value, i["coc"].value))
        near = depth_of_field(i["focal_length"].value, i["f_number"].value, H, i["coc"].value).near
        return {"hyperfocal_m": H, "near_m": float(near)}

    def dof(i: dict[str, Input] | None) -> dict[str, float | None]:
        if i is None:
            return {"near_m": None, "far_m": None, "dof_m": None}
        d = depth_of_field(i["focal_length"].value, i["f_number"].value, i["focus_distance"].value, i["coc"].value)
        return {"near_m": float(d.near), "far_m": float(d.far), "dof_m": float(d.total)}

    def coc_px(i: dict[str, Input] | None) -> dict[str, float | None]:
        if i is None:
            return {"coc_m": None, "coc_px": None}
        return {"coc_m": i["coc"].value, "coc_px": float(i["coc"].value / i["pixel_pitch"].value)}

    def background(i: dict[str, Input] | None) -> dict[str, float | None]:
        if i is None:
            return {"blur_diameter_m": None, "blur_px": None}
        b = float(np.abs(blur_circle(i["focal_length"].value, i["f_number"].value, i["focus_distance"].value,
                                     math.inf)))
        return {"blur_diameter_m": b, "blur_px": float(blur_px(b, i["pixel_pitch"].value))}

    def diffraction(i: dict[str, Input] | None) -> dict[str, float | None]:
        if i is None:
            return {"airy_diameter_m": None, "airy_px": None}
        d = float(airy_disk_diameter(i["f_number"].value, i["wavelength"].value))
        return {"airy_diameter_m": d, "airy_px": d / i["pixel_pitch"].value}

    def limit(i: dict[str, Input] | None) -> dict[str, float | None]:
        if i is None:
            return {"diffraction_limited_f_number": None}
        return {"diffraction_limited_f_number": float(
            diffraction_limited_f_number(i["pixel_pitch"].value, i["wavelength"].value))}

    def exposure(i: dict[str, Input] | None) -> dict[str, float | None]:
        if i is None:
            return {"ev": None}
        return {"ev": float(exposure_value(i["f_number"].value, i["exposure_time"].value))}

    def exposure100(i: dict[str, Input] | None) -> dict[str, float | None]:
        if i is None:
            return {"ev100": None}
        return {"ev100": float(ev100(i["f_number"].value, i["exposure_time"].value, i["iso"].value))}

    focus_ok = inputs["focus_distance"].value is not None
    # the circle of confusion and the pixel pitch come from the sensor unless given
    c_from = () if coc is not None else ("sensor",)
    p_from = () if pixel_pitch is not None else ("sensor",)
    figures = [
        _figure("angle_of_view", inputs, ("focal_length", "sensor") + (("focus_distance",) if focus_ok else ()), aov),
        _figure("equivalent_focal_length", inputs, ("focal_length", "crop_factor"), equivalent),
        _figure("hyperfocal", inputs, ("focal_length", "f_number", "coc", *c_from), hyperfocal),
        _figure("depth_of_field", inputs, ("focal_length", "f_number", "coc", *c_from, "focus_distance"), dof),
        _figure("circle_of_confusion", inputs, ("coc", *c_from, "pixel_pitch", *p_from), coc_px),
        _figure("background_blur", inputs, ("focal_length", "f_number", "focus_distance", "pixel_pitch", *p_from),
                background),
        _figure("airy_disk", inputs, ("f_number", "wavelength", "pixel_pitch", *p_from), diffraction),
        _figure("diffraction_limit", inputs, ("pixel_pitch", *p_from, "wavelength"), limit),
        _figure("ev", inputs, ("f_number", "exposure_time"), exposure),
        _figure("ev100", inputs, ("f_number", "exposure_time", "iso"), exposure100),
    ]
    return LensInfo(meta, body, found, inputs, {f.name: f for f in figures}, tuple(warnings), tuple(notes))
