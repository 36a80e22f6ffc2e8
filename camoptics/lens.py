"""``camoptics lens ...``: the lens calculators of :mod:`optics` on the command line.

Each subcommand takes lengths with units (``50mm``, ``3m``, ``4um``, ``550nm``) and prints a table,
or with ``--json`` one JSON object in SI units with the unit in the key (``near_m``); an infinite
distance is ``null``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

if TYPE_CHECKING:  # numpy is imported by the commands, not at start-up
    import numpy as np
    from numpy.typing import NDArray

from camoptics.cli import (
    ANGLE,
    DISTANCE,
    JSON_OPTION,
    LENGTH,
    POSITIVE_LENGTH,
    TIME,
    DemoStep,
    batch_exit,
    emit,
    print_table,
    report_duplicate_inputs,
)

GROUP_HELP = {
    "lens": "Lens calculators: depth of field, hyperfocal distance, blur, thin lens, angle of view, "
    "pinhole size, diffraction, vanishing points, exposure value, tilt (Scheimpflug); and `lens info` for the "
    "figures of real photos from their EXIF. Every calculator takes --from PHOTO for its defaults."
}

_json = JSON_OPTION
_focal = click.option("--focal", "-f", type=LENGTH, default=None, help="Focal length, e.g. 50mm.")
_fnum = click.option("--f-number", "-N", "f_number", type=float, default=None, help="f-number N, e.g. 8.")
_coc = click.option("--coc", type=LENGTH, default=None, help="Circle of confusion, e.g. 0.03mm.")
_sensor = click.option(
    "--sensor",
    default=None,
    help="Sensor format for the default circle of confusion (diagonal/1500): full-frame, aps-c-nikon, "
    "aps-c-canon, mft, 1in, ..., or a size like 36x24mm. Default: full-frame (or the --from photo's camera).",
)
_camera = click.option(
    "--camera", default=None,
    help='Camera body in Lensfun for the sensor (its crop factor), e.g. "Nikon D850"; instead of --sensor.',
)
_lens = click.option(
    "--lens", "lens_name", default=None,
    help="Lens name in Lensfun (with --camera or --from): warns when the focal length or f-number is "
    "outside the lens's range.",
)
_from = click.option(
    "--from", "photo", type=click.Path(path_type=Path), default=None,
    help="Take the defaults from a photo's EXIF (JPEG/TIFF or raw file): focal length, f-number, focus "
    "distance, exposure, ISO, camera body. Options given explicitly override it.",
)
_wavelength = click.option("--wavelength", type=POSITIVE_LENGTH, default="550nm", show_default=True,
                           help="Wavelength.")


class _Defaults:
    """What one calculator takes from ``--from PHOTO``, ``--camera`` and ``--lens``, with the sources.

    An option given explicitly wins; an input the photo lacks (or records wrongly) is a one-line
    error naming the option to give.
    """

    def __init__(self, photo: Path | None, camera: str | None = None, lens: str | None = None) -> None:
        from camoptics.radiometry.metadata import read_photo_metadata

        self.meta = read_photo_metadata(photo) if photo is not None else None
        self.name = photo.name if photo is not None else None
        self.camera = camera
        self.lens_name = lens
        self.sources: dict[str, str] = {}
        self.body: Any = None

    def take(self, key: str, given: float | None, option: str, field: str, *, required: bool = True) -> Any:
        """``given``, else the photo's ``field``; ``None`` (when not ``required``) or an error if neither."""
        if given is not None:
            return given
        meta = self.meta
        if meta is not None and getattr(meta, field) is not None:
            self.sources[key] = f"{self.name}: {meta.sources.get(field, 'EXIF')}"
            return getattr(meta, field)
        if not required:
            return None
        if meta is None:
            raise ValueError(f"Missing option '{option}' (or --from PHOTO with it in its EXIF)")
        why = meta.problems.get(field) or "not recorded in its EXIF"
        raise ValueError(f"Missing option '{option}': {self.name} gives none ({why})")

    def sensor(self, sensor: str | None) -> Any:
        """The sensor format: ``--sensor``, ``--camera``, the photo's body, or ``None`` (the caller's default)."""
        from camoptics.radiometry.lensinfo import photo_sensor

        if sensor is None and self.camera is None and self.meta is None:
            return None
        fmt, src, body, _notes = photo_sensor(self.meta, sensor=sensor, camera=self.camera)
        self.body = body
        if sensor is None:
            self.sources["sensor"] = src if self.camera is not None else f"{self.name}: {src}"
        return fmt

    def pixel_pitch(self, given: float | None) -> float | None:
        """``--pixel-pitch``, else the photo's (sensor long side / image long side), else ``None``."""
        if given is not None or self.meta is None:
            return given
        from camoptics.radiometry.lensinfo import lens_info

        got = lens_info(self.meta).inputs["pixel_pitch"]
        self.sources["pixel_pitch"] = f"{self.name}: {got.source}"
        return got.value

    def warnings(self, focal: float | None = None, f_number: float | None = None) -> list[str]:
        """Lens-limit warnings for the settings (the ``--lens`` named, else the photo's EXIF lens)."""
        from camoptics.radiometry import lensdb

        if self.lens_name is None and (self.meta is None or not self.meta.lens_model):
            return []
        body = self.body
        if body is None and self.camera is not None:
            body = lensdb.resolve_camera(self.camera)
        if body is None and self.meta is not None and lensdb.have_lensfun():
            body = lensdb.camera_from_exif(self.meta.make, self.meta.model)
        if self.lens_name is not None:
            if body is None:
                raise ValueError("--lens needs the camera body for Lensfun's lens search: give --camera or --from")
            lens = lensdb.resolve_lens(self.lens_name, body)
        else:
            hits = lensdb.lenses_for(body, self.meta.lens_model) if body is not None and self.meta else []
            if not hits:
                return []
            lens = hits[0]
        self.sources["lens"] = f"Lensfun: {lens.model}"
        return lensdb.lens_warnings(lens, focal, f_number)

    def finish(self, summary: dict[str, Any], rows: list[tuple[str, str]], warnings: list[str]) -> None:
        """Add the sources and warnings to a command's JSON summary and table; warnings also on stderr."""
        if self.sources:
            summary["sources"] = dict(self.sources)
            rows.append(("inputs from", "; ".join(f"{k}: {v}" for k, v in self.sources.items())))
        if warnings:
            summary["warnings"] = warnings
            for w in warnings:
                click.echo(f"camoptics: warning: {w}", err=True)


def _coc_from(coc: float | None, sensor: str | None, d: _Defaults | None = None) -> tuple[float, str]:
    from camoptics.optics.sensors import sensor_format

    if coc is not None and (sensor is not None or (d is not None and d.camera is not None)):
        raise ValueError("give either --coc or --sensor/--camera, not both")
    if coc is not None:
        return coc, "given"
    fmt = d.sensor(sensor) if d is not None else None
    if fmt is None:
        fmt = sensor_format(sensor or "full-frame")
    return fmt.coc, f"{fmt.name} diagonal/1500"


def _m(v: float | NDArray[np.float64]) -> str:
    """A length for people (the calculators return a float for scalar inputs)."""
    from camoptics.optics.units import format_length

    return format_length(float(v))


def _dist(v: float | NDArray[np.float64]) -> float | None:
    """A distance for JSON: infinity becomes null."""
    return None if math.isinf(float(v)) else float(v)


def _show(rows: list[tuple[str, str]], title: str) -> Callable[[], None]:
    return lambda: print_table(rows, title=title)


@click.command("dof")
@_focal
@_fnum
@click.option("--distance", "-s", type=LENGTH, default=None, help="Focus distance, e.g. 3m.")
@_coc
@_sensor
@_camera
@_lens
@click.option("--approximate", is_flag=True, help="Use the s >> f approximations (H = f^2/(N c)).")
@_from
@_json
def dof(focal: float | None, f_number: float | None, distance: float | None, coc: float | None, sensor: str | None,
        camera: str | None, lens_name: str | None, approximate: bool, photo: Path | None, as_json: bool) -> None:
    """Depth of field: near and far limits of acceptable sharpness (exact thin lens)."""
    from camoptics.optics.focus import depth_of_field

    d0 = _Defaults(photo, camera, lens_name)
    focal = d0.take("focal_m", focal, "--focal", "focal_length_m")
    f_number = d0.take("f_number", f_number, "--f-number", "f_number")
    distance = d0.take("distance_m", distance, "--distance", "subject_distance_m")
    c, c_src = _coc_from(coc, sensor, d0)
    warnings = d0.warnings(focal, f_number)
    d = depth_of_field(focal, f_number, distance, c, approximate=approximate)
    summary = {
        "focal_m": focal, "f_number": f_number, "distance_m": distance, "coc_m": c,
        "approximate": approximate, "hyperfocal_m": d.hyperfocal,
        "near_m": d.near, "far_m": _dist(d.far), "dof_m": _dist(d.total),
    }
    rows = [
        ("circle of confusion", f"{_m(c)} ({c_src})"),
        ("hyperfocal distance", _m(d.hyperfocal)),
        ("near limit", _m(d.near)),
        ("far limit", _m(d.far)),
        ("depth of field", _m(d.total)),
        ("formulas", "s >> f approximation" if approximate else "exact thin lens"),
    ]
    d0.finish(summary, rows, warnings)
    emit(summary, as_json=as_json, human=_show(rows, f"{focal * 1e3:g} mm f/{f_number:g} focused at {_m(distance)}"))


@click.command("hyperfocal")
@_focal
@_fnum
@_coc
@_sensor
@_camera
@_lens
@click.option("--approximate", is_flag=True, help="H = f^2/(N c), without the + f term.")
@_from
@_json
def hyperfocal(focal: float | None, f_number: float | None, coc: float | None, sensor: str | None,
               camera: str | None, lens_name: str | None, approximate: bool, photo: Path | None,
               as_json: bool) -> None:
    """Hyperfocal distance, and the near limit when focused there."""
    from camoptics.optics.focus import depth_of_field, hyperfocal_distance

    d0 = _Defaults(photo, camera, lens_name)
    focal = d0.take("focal_m", focal, "--focal", "focal_length_m")
    f_number = d0.take("f_number", f_number, "--f-number", "f_number")
    c, c_src = _coc_from(coc, sensor, d0)
    warnings = d0.warnings(focal, f_number)
    H = hyperfocal_distance(focal, f_number, c, approximate=approximate)
    near = depth_of_field(focal, f_number, H, c, approximate=approximate).near
    summary = {"focal_m": focal, "f_number": f_number, "coc_m": c, "hyperfocal_m": H, "near_m": near}
    rows = [("circle of confusion", f"{_m(c)} ({c_src})"), ("hyperfocal distance", _m(H)),
            ("sharp from (focused at H)", f"{_m(near)} to ∞")]
    d0.finish(summary, rows, warnings)
    emit(summary, as_json=as_json, human=_show(rows, f"{focal * 1e3:g} mm f/{f_number:g}"))


@click.command("blur")
@_focal
@_fnum
@click.option("--focus", type=DISTANCE, default=None, help="Focus distance, e.g. 3m (or 'inf').")
@click.option("--object", "object_", type=LENGTH, required=True, help="Object distance, e.g. 2m.")
@click.option("--pixel-pitch", type=LENGTH, default=None, help="Pixel pitch, e.g. 4um, for the blur in pixels.")
@_from
@_json
def blur(focal: float | None, f_number: float | None, focus: float | None, object_: float,
         pixel_pitch: float | None, photo: Path | None, as_json: bool) -> None:
    """Blur-circle diameter of an object when the lens is focused elsewhere.

    Positive for objects nearer than the focus, negative beyond it.
    """
    from camoptics.optics.focus import blur_circle, blur_px

    d0 = _Defaults(photo)
    focal = d0.take("focal_m", focal, "--focal", "focal_length_m")
    f_number = d0.take("f_number", f_number, "--f-number", "f_number")
    focus = d0.take("focus_m", focus, "--focus", "subject_distance_m")
    pixel_pitch = d0.pixel_pitch(pixel_pitch)
    warnings = d0.warnings(focal, f_number)
    b = blur_circle(focal, f_number, focus, object_)
    summary: dict[str, Any] = {"focal_m": focal, "f_number": f_number, "focus_m": focus, "object_m": object_,
                               "blur_diameter_m": b}
    rows = [("blur diameter", f"{_m(b)} ({'nearer than focus' if b > 0 else 'beyond focus' if b < 0 else 'in focus'})")]
    if pixel_pitch is not None:
        summary["pixel_pitch_m"] = pixel_pitch
        summary["blur_px"] = blur_px(b, pixel_pitch)
        rows.append(("blur", f"{summary['blur_px']:.3g} px"))
    d0.finish(summary, rows, warnings)
    emit(summary, as_json=as_json, human=_show(rows, f"{focal * 1e3:g} mm f/{f_number:g}"))


@click.command("thin")
@_focal
@click.option("--object", "object_", type=LENGTH, default=None, help="Object distance (give this or --image).")
@click.option("--image", "image_", type=LENGTH, default=None, help="Image distance (to find the object distance).")
@_from
@_json
def thin(focal: float | None, object_: float | None, image_: float | None, photo: Path | None, as_json: bool) -> None:
    """Gaussian lens law 1/i + 1/o = 1/f: image distance and magnification."""
    from camoptics.optics.thinlens import image_distance, magnification, object_distance

    d0 = _Defaults(photo)
    focal = d0.take("focal_m", focal, "--focal", "focal_length_m")
    if object_ is None and image_ is None:
        object_ = d0.take("object_distance_m", None, "--object", "subject_distance_m", required=False)
    o: float | NDArray[np.float64]
    i: float | NDArray[np.float64]
    if object_ is not None and image_ is None:
        o, i = object_, image_distance(focal, object_)
    elif image_ is not None and object_ is None:
        o, i = object_distance(focal, image_), image_
    else:
        raise ValueError("give exactly one of --object and --image")
    m = magnification(focal, o)
    summary = {"focal_m": focal, "object_distance_m": _dist(o), "image_distance_m": _dist(i), "magnification": m}
    rows = [("object distance", _m(o)), ("image distance", _m(i)),
            ("magnification", f"{m:.6g}" + (f" (1:{1 / m:.4g})" if m > 0 else ""))]
    d0.finish(summary, rows, d0.warnings(focal))
    emit(summary, as_json=as_json, human=_show(rows, f"thin lens f = {focal * 1e3:g} mm"))


@click.command("two-lens")
@click.option("--f1", type=LENGTH, required=True, help="Focal length of lens 1 (negative for diverging: -50mm).")
@click.option("--f2", type=LENGTH, required=True, help="Focal length of lens 2.")
@click.option("--separation", "-d", type=LENGTH, required=True, help="Distance between the lenses.")
@click.option("--object", "object_", type=LENGTH, default=None,
              help="Object distance in front of lens 1 (default: the --from photo's focus distance).")
@_from
@_json
def two_lens(f1: float, f2: float, separation: float, object_: float | None, photo: Path | None,
             as_json: bool) -> None:
    """Two thin lenses d apart: final image position and total magnification (zoom)."""
    from camoptics.optics.thinlens import two_lens_system

    d0 = _Defaults(photo)
    object_ = d0.take("object_m", object_, "--object", "subject_distance_m")
    s = two_lens_system(f1, f2, separation, object_)
    summary = {"image_distance_1_m": s.image_distance_1, "object_distance_2_m": s.object_distance_2,
               "image_distance_m": s.image_distance_2, "magnification": s.magnification,
               "object_to_image_m": s.object_to_image_m}
    rows = [("first image (behind lens 1)", _m(s.image_distance_1)),
            ("final image (behind lens 2)", _m(s.image_distance_2)),
            ("total magnification", f"{s.magnification:.6g}"),
            ("object to final image", _m(s.object_to_image_m))]
    d0.finish(summary, rows, [])
    emit(summary, as_json=as_json, human=_show(rows, "two-lens system"))


@click.command("fov")
@_focal
@click.option("--sensor", default=None,
              help="Sensor format name or size, e.g. full-frame or 36x24mm (or --camera, or the --from photo's).")
@_camera
@_lens
@click.option("--focus", type=LENGTH, default=None, help="Focus distance for the close-focus correction (default ∞).")
@_from
@_json
def fov(focal: float | None, sensor: str | None, camera: str | None, lens_name: str | None, focus: float | None,
        photo: Path | None, as_json: bool) -> None:
    """Angle of view (horizontal, vertical, diagonal), crop factor and equivalent focal length."""
    import numpy as np

    from camoptics.optics.thinlens import angle_of_view

    d0 = _Defaults(photo, camera, lens_name)
    focal = d0.take("focal_m", focal, "--focal", "focal_length_m")
    focus = d0.take("focus_m", focus, "--focus", "subject_distance_m", required=False)
    fmt = d0.sensor(sensor)
    if fmt is None:
        raise ValueError("Missing option '--sensor' (or --camera, or --from PHOTO)")
    warnings = d0.warnings(focal)
    a = angle_of_view(focal, fmt.width, fmt.height, math.inf if focus is None else focus)
    summary = {"focal_m": focal, "sensor": fmt.name, "sensor_width_m": fmt.width, "sensor_height_m": fmt.height,
               "horizontal_deg": float(np.degrees(a.horizontal)), "vertical_deg": float(np.degrees(a.vertical)),
               "diagonal_deg": float(np.degrees(a.diagonal)), "crop_factor": a.crop_factor,
               "equivalent_focal_m": focal * a.crop_factor}
    rows = [("horizontal", f"{summary['horizontal_deg']:.2f}°"), ("vertical", f"{summary['vertical_deg']:.2f}°"),
            ("diagonal", f"{summary['diagonal_deg']:.2f}°"), ("crop factor", f"{a.crop_factor:.3f}"),
            ("35 mm equivalent", _m(summary["equivalent_focal_m"]))]
    d0.finish(summary, rows, warnings)
    emit(summary, as_json=as_json, human=_show(rows, f"{focal * 1e3:g} mm on {fmt.name}"))


@click.command("pinhole")
@_focal
@_wavelength
@click.option("--rule", type=click.Choice(["course", "rayleigh", "airy"]), default="course", show_default=True,
              help="course: 2 sqrt(f λ); rayleigh: 1.9 sqrt(f λ); airy: sqrt(2.44 f λ).")
@_from
@_json
def pinhole(focal: float | None, wavelength: float, rule: str, photo: Path | None, as_json: bool) -> None:
    """Ideal pinhole diameter for a pinhole-to-film distance and wavelength."""
    from camoptics.optics.pinhole import pinhole_diameter

    d0 = _Defaults(photo)
    focal = d0.take("focal_m", focal, "--focal", "focal_length_m")
    d = pinhole_diameter(focal, wavelength, rule=rule)  # type: ignore[arg-type]
    summary = {"focal_m": focal, "wavelength_m": wavelength, "rule": rule, "diameter_m": d, "f_number": focal / d}
    rows = [("pinhole diameter", _m(d)), ("f-number", f"f/{focal / d:.0f}"), ("rule", rule)]
    d0.finish(summary, rows, [])
    emit(summary, as_json=as_json, human=_show(rows, f"pinhole at {_m(focal)}, λ = {wavelength * 1e9:g} nm"))


@click.command("airy")
@_fnum
@_wavelength
@click.option("--pixel-pitch", type=LENGTH, default=None,
              help="Pixel pitch: also give the diffraction-limited f-number.")
@_from
@_json
def airy(f_number: float | None, wavelength: float, pixel_pitch: float | None, photo: Path | None,
         as_json: bool) -> None:
    """Airy disk diameter 2.44 λ N (and where diffraction reaches one pixel)."""
    from camoptics.optics.diffraction import airy_disk_diameter, diffraction_limited_f_number

    d0 = _Defaults(photo)
    f_number = d0.take("f_number", f_number, "--f-number", "f_number")
    pixel_pitch = d0.pixel_pitch(pixel_pitch)
    warnings = d0.warnings(None, f_number)
    d = airy_disk_diameter(f_number, wavelength)
    summary: dict[str, Any] = {"f_number": f_number, "wavelength_m": wavelength, "airy_diameter_m": d}
    rows = [("Airy disk diameter", _m(d))]
    if pixel_pitch is not None:
        limit = diffraction_limited_f_number(pixel_pitch, wavelength)  # checks the pitch is > 0
        summary["pixel_pitch_m"] = pixel_pitch
        summary["airy_px"] = d / pixel_pitch
        summary["diffraction_limited_f_number"] = limit
        rows += [("Airy disk", f"{d / pixel_pitch:.3g} px"),
                 ("Airy disk = 1 px at", f"f/{summary['diffraction_limited_f_number']:.3g}")]
    d0.finish(summary, rows, warnings)
    emit(summary, as_json=as_json, human=_show(rows, f"f/{f_number:g}, λ = {wavelength * 1e9:g} nm"))


@click.command("sharpest")
@_focal
@click.option("--near", type=LENGTH, required=True, help="Nearest distance to hold sharp.")
@click.option("--far", type=DISTANCE, required=True, help="Farthest distance to hold sharp ('inf' allowed).")
@_wavelength
@click.option("--coc", type=LENGTH, default=None, help="Also give the f-number that keeps defocus within this CoC.")
@_from
@_json
def sharpest(focal: float | None, near: float, far: float, wavelength: float, coc: float | None,
             photo: Path | None, as_json: bool) -> None:
    """Focus distance and the f-number with the least defocus + diffraction blur over a range."""
    from camoptics.optics.diffraction import sharpest_aperture
    from camoptics.optics.focus import focus_for_range

    d0 = _Defaults(photo)
    focal = d0.take("focal_m", focal, "--focal", "focal_length_m")
    s = sharpest_aperture(near, far, focal, wavelength)
    summary: dict[str, Any] = {"focal_m": focal, "near_m": near, "far_m": _dist(far), "focus_m": s.focus_distance,
                               "f_number": s.f_number, "defocus_blur_m": s.defocus_blur_m,
                               "diffraction_blur_m": s.diffraction_blur_m, "total_blur_m": s.total_blur_m}
    rows = [("focus at", _m(s.focus_distance)), ("sharpest f-number", f"f/{s.f_number:.3g}"),
            ("blur at the limits", f"{_m(s.total_blur_m)} (defocus {_m(s.defocus_blur_m)}, "
             f"diffraction {_m(s.diffraction_blur_m)}, in quadrature)")]
    if coc is not None:
        summary["coc_m"] = coc
        summary["f_number_for_coc"] = focus_for_range(near, far, focal, coc).f_number
        rows.append(("f-number for the CoC", f"f/{summary['f_number_for_coc']:.3g}"))
    # the f-number found is a suggestion: check it against the photo's lens
    d0.finish(summary, rows, d0.warnings(focal, float(s.f_number)))
    emit(summary, as_json=as_json, human=_show(rows, f"{focal * 1e3:g} mm, {_m(near)} to {_m(far)}"))


@click.command("vanishing")
@_focal
@click.option("--direction", required=True,
              help="3-D line direction lx,ly,lz in the camera frame (x right, y down, z forward).")
@_from
@_json
def vanishing(focal: float | None, direction: str, photo: Path | None, as_json: bool) -> None:
    """Vanishing point (f lx/lz, f ly/lz) of lines with a given 3-D direction."""
    from camoptics.optics.pinhole import vanishing_point
    from camoptics.optics.units import parse_vector

    d0 = _Defaults(photo)
    focal = d0.take("focal_m", focal, "--focal", "focal_length_m")
    lv = parse_vector(direction, 3)
    if not all(math.isfinite(v) for v in lv):
        raise ValueError(f"--direction: expected finite numbers lx,ly,lz, got {direction!r}")
    x, y = (float(v) for v in vanishing_point(lv, focal))
    summary = {"focal_m": focal, "direction": list(lv), "x_m": x, "y_m": y}
    rows = [("x", _m(x)), ("y", _m(y))]
    d0.finish(summary, rows, d0.warnings(focal))
    emit(summary, as_json=as_json, human=_show(rows, f"vanishing point of {lv}"))


@click.command("ev")
@_fnum
@click.option("--time", "-t", "time_", type=TIME, default=None, help="Exposure time, e.g. 1/250 or 0.5s.")
@click.option("--iso", type=float, default=None, help="ISO speed for EV100 [default: 100, or the --from photo's].")
@_from
@_json
def ev(f_number: float | None, time_: float | None, iso: float | None, photo: Path | None, as_json: bool) -> None:
    """Exposure value EV = log2(N²/t) and the ISO-normalised EV100."""
    from camoptics.optics.diffraction import exposure_value, exposure_value_100

    d0 = _Defaults(photo)
    f_number = d0.take("f_number", f_number, "--f-number", "f_number")
    time_ = d0.take("exposure_s", time_, "--time", "exposure_s")
    iso = d0.take("iso", iso, "--iso", "iso", required=False)
    iso = 100.0 if iso is None else iso
    e = exposure_value(f_number, time_)
    e100 = exposure_value_100(f_number, time_, iso)
    summary = {"f_number": f_number, "exposure_s": time_, "iso": iso, "ev": e, "ev100": e100}
    rows = [("EV", f"{e:.3f}"), ("EV100", f"{e100:.3f}")]
    d0.finish(summary, rows, d0.warnings(None, f_number))
    emit(summary, as_json=as_json, human=_show(rows, f"f/{f_number:g}, {time_:g} s, ISO {iso:g}"))


@click.command("scheimpflug")
@_focal
@click.option("--tilt", type=ANGLE, required=True, help="Lens tilt, e.g. 3deg.")
@click.option("--focus", type=LENGTH, default=None, help="Where the plane of focus crosses the line of sight.")
@_from
@_json
def scheimpflug(focal: float | None, tilt: float, focus: float | None, photo: Path | None, as_json: bool) -> None:
    """Tilted lens: hinge distance J = f/sin(tilt) and the plane of sharp focus."""
    import numpy as np

    from camoptics.optics.scheimpflug import focus_plane

    d0 = _Defaults(photo)
    focal = d0.take("focal_m", focal, "--focal", "focal_length_m")
    focus = d0.take("focus_m", focus, "--focus", "subject_distance_m")
    p = focus_plane(focal, tilt, focus)
    summary = {"focal_m": focal, "tilt_deg": float(np.degrees(tilt)), "focus_m": focus,
               "hinge_distance_m": p.hinge_distance,
               "plane_angle_to_sensor_deg": float(np.degrees(p.angle_to_sensor_plane)),
               "plane_angle_to_line_of_sight_deg": float(np.degrees(p.angle_to_line_of_sight))}
    rows = [("hinge distance", _m(p.hinge_distance)),
            ("plane of focus vs line of sight", f"{summary['plane_angle_to_line_of_sight_deg']:.3f}°"),
            ("plane of focus vs sensor plane", f"{summary['plane_angle_to_sensor_deg']:.3f}°")]
    d0.finish(summary, rows, d0.warnings(focal))
    emit(summary, as_json=as_json, human=_show(rows, f"{focal * 1e3:g} mm tilted {np.degrees(tilt):g}°"))


@click.command("sensors")
@_json
def sensors(as_json: bool) -> None:
    """List the bundled sensor formats with their crop factor and default circle of confusion."""
    from camoptics.optics.sensors import sensor_formats

    fmts = sensor_formats()
    summary = {"formats": [{"name": f.name, "aliases": list(f.aliases), "width_m": f.width, "height_m": f.height,
                            "crop_factor": f.crop_factor, "coc_m": f.coc, "description": f.description}
                           for f in fmts]}
    rows = [(f.name, f"{f.width * 1e3:g} x {f.height * 1e3:g} mm, crop {f.crop_factor:.2f}, "
             f"CoC {f.coc * 1e3:.4f} mm") for f in fmts]
    emit(summary, as_json=as_json, human=_show(rows, "sensor formats (CoC = diagonal/1500)"))


def _short(source: str) -> str:
    """The kind of a source, for a figure's line: EXIF, Lensfun, LibRaw, default, option, sensor."""
    for kind in ("EXIF", "Lensfun", "LibRaw", "DNG", "default", "option"):
        if source.startswith(kind) or source.startswith(f"{kind} "):
            return kind
    if source.startswith("sensor"):
        return "sensor"
    return source


def _seconds(t: float) -> str:
    if t < 1 and abs(1 / t - round(1 / t)) < 1e-6 * (1 / t):
        return f"1/{round(1 / t)} s"
    return f"{t:g} s" + (f" ≈ 1/{round(1 / t)}" if t < 0.5 else "")





#: Figure name -> label of its line in ``lens info``.
_LABELS = {
    "angle_of_view": "angle of view", "equivalent_focal_length": "35 mm equivalent", "hyperfocal": "hyperfocal",
    "depth_of_field": "depth of field", "circle_of_confusion": "circle of confusion",
    "background_blur": "blur of ∞ background", "airy_disk": "Airy disk", "diffraction_limit": "diffraction limit",
    "ev": "EV", "ev100": "EV100",
}


def _figure_text(name: str, v: dict[str, Any], info: Any) -> str:
    if name == "angle_of_view":
        at = (f"focused at {_m(info.inputs['focus_distance'].value)}" if info.inputs["focus_distance"].value
              else "focused at ∞: no focus distance")
        return f"{v['horizontal_deg']:.2f}° x {v['vertical_deg']:.2f}°, diagonal {v['diagonal_deg']:.2f}° ({at})"
    if name == "equivalent_focal_length":
        exif = v["exif_equivalent_focal_m"]
        mine = f"{_m(v['equivalent_focal_m'])} (focal length x crop {info.inputs['crop_factor'].value:.3f})"
        return mine + (f"; EXIF FocalLengthIn35mmFilm says {_m(exif)}" if exif else "")
    if name == "hyperfocal":
        return f"{_m(v['hyperfocal_m'])}; focused there, sharp from {_m(v['near_m'])} to ∞"
    if name == "depth_of_field":
        return f"{_m(v['near_m'])} to {_m(v['far_m'])} ({_m(v['dof_m'])} deep)"
    if name == "circle_of_confusion":
        return f"{_m(v['coc_m'])} = {v['coc_px']:.3g} px"
    if name == "background_blur":
        return f"{_m(v['blur_diameter_m'])} = {v['blur_px']:.3g} px"
    if name == "airy_disk":
        return f"{_m(v['airy_diameter_m'])} = {v['airy_px']:.3g} px at {info.inputs['wavelength'].value * 1e9:g} nm"
    if name == "diffraction_limit":
        return (f"Airy disk = 1 px at f/{v['diffraction_limited_f_number']:.3g} "
                f"({_m(info.inputs['pixel_pitch'].value)} pixels)")
    if name == "ev":
        return f"{v['ev']:.3f}"
    return f"{v['ev100']:.3f}"


def _info_rows(info: Any) -> list[tuple[str, str]]:
    """The lines of one photo: the fields it records (with their tags), then each derived figure."""
    from camoptics.radiometry.lensinfo import INPUT_LABELS

    meta = info.metadata
    rows: list[tuple[str, str]] = []
    cam = f"{meta.camera} ({meta.sources.get('model', 'EXIF')})" if meta.camera else "not recorded (no EXIF Model)"
    if info.camera is not None:
        cam += (f" → Lensfun: {info.camera.name}, mount {info.camera.mount}, crop factor "
                f"{info.camera.crop_factor:.3f}")
    rows.append(("camera", cam))
    if info.lens is not None:
        lens = info.lens
        span = (f"{lens.min_focal_m * 1e3:g}-{lens.max_focal_m * 1e3:g} mm" if lens.min_focal_m and lens.max_focal_m
                else "focal range unknown")
        rows.append(("lens", f"{meta.lens_model or lens.model} → Lensfun: {lens.model}, {span}, "
                             f"f/{lens.min_f_number or '?'}-{lens.max_f_number or '?'}"))
    else:
        rows.append(("lens", meta.lens_model + " (not in Lensfun)" if meta.lens_model
                     else "not recorded (no EXIF LensModel)"))

    def field_row(label: str, name: str, text: Any) -> None:
        value = getattr(meta, name)
        if value is not None:
            rows.append((label, f"{text(value)} ({meta.sources.get(name, 'EXIF')})"))
        elif name in meta.problems:
            rows.append((label, f"not used: {meta.problems[name]}"))
        else:
            rows.append((label, "missing: not recorded in the file"))

    field_row("focal length", "focal_length_m", _m)
    field_row("35 mm equivalent (EXIF)", "focal_length_35mm_m", _m)
    field_row("f-number", "f_number", lambda v: f"f/{v:g}")
    field_row("exposure time", "exposure_s", _seconds)
    field_row("ISO", "iso", lambda v: f"{v:g}")
    field_row("focus distance", "subject_distance_m", _m)
    if meta.subject_distance_range is not None:
        rows.append(("distance range", f"{meta.subject_distance_range} (EXIF SubjectDistanceRange)"))
    if meta.timestamp:
        rows.append(("taken", f"{meta.timestamp} ({meta.sources.get('timestamp', 'EXIF')})"))
    if meta.image_size_px:
        rows.append(("image size", f"{meta.image_size_px[0]} x {meta.image_size_px[1]} px "
                                   f"({meta.sources.get('image_size_px', 'file')})"))
    focus = info.inputs["focus_distance"]
    if focus.value is not None and focus.source.startswith("option"):
        rows.append(("focus distance used", f"{_m(focus.value)} ({focus.source})"))
    w, h = info.inputs["sensor"].value
    rows.append(("sensor", f"{w * 1e3:.2f} x {h * 1e3:.2f} mm ({info.inputs['sensor'].source})"))
    pitch = info.inputs["pixel_pitch"]
    rows.append(("pixel pitch", f"{_m(pitch.value)} ({pitch.source})" if pitch.value else f"missing: {pitch.note}"))
    for name, fig in info.figures.items():
        label = _LABELS.get(name, name)
        if fig.missing is not None:
            rows.append((label, f"not computed: {fig.missing}"))  # the reasons are on the field lines
            continue
        used = ", ".join(f"{INPUT_LABELS.get(i, i)} {_short(info.inputs[i].source)}" for i in fig.inputs)
        rows.append((label, f"{_figure_text(name, fig.values, info)}; from: {used}"))
    for w_ in info.warnings:
        rows.append(("warning", w_))
    for n in info.notes:
        rows.append(("note", n))
    return rows


def _info_row(info: Any) -> list[str]:
    """One row of the batch table."""
    meta, fig = info.metadata, info.figures

    def val(name: str, key: str, fmt: Callable[[Any], str]) -> str:
        v = fig[name].values.get(key)
        return "-" if v is None else fmt(v)

    dof = fig["depth_of_field"].values
    return [
        Path(meta.path).name,
        meta.camera or "-",
        _m(meta.focal_length_m) if meta.focal_length_m else "-",
        f"f/{meta.f_number:g}" if meta.f_number else "-",
        _seconds(meta.exposure_s).split(" ≈")[0] if meta.exposure_s else "-",
        f"{meta.iso:g}" if meta.iso else "-",
        _m(info.inputs["focus_distance"].value) if info.inputs["focus_distance"].value else "-",
        val("angle_of_view", "horizontal_deg", lambda v: f"{v:.1f}°"),
        val("hyperfocal", "hyperfocal_m", _m),
        "-" if dof["near_m"] is None else f"{_m(dof['near_m'])}-{_m(dof['far_m'])}",
        val("airy_disk", "airy_px", lambda v: f"{v:.2g}"),
        val("ev100", "ev100", lambda v: f"{v:.2f}"),
    ]


_BATCH_COLUMNS = ["photo", "camera", "focal", "N", "time", "ISO", "focus", "AOV h", "H", "DOF", "Airy px", "EV100"]


@click.command("info")
@click.argument("photos", nargs=-1, required=True, type=click.Path(path_type=Path))
@_camera
@click.option("--sensor", default=None, help="Sensor format instead of the camera's (full-frame, 23.6x15.7mm, ...).")
@_lens
@click.option("--coc", type=POSITIVE_LENGTH, default=None,
              help="Circle of confusion (default: sensor diagonal / 1500).")
@click.option("--focus", type=POSITIVE_LENGTH, default=None,
              help="Focus distance instead of EXIF SubjectDistance, e.g. 3m.")
@click.option("--pixel-pitch", type=POSITIVE_LENGTH, default=None,
              help="Pixel pitch instead of sensor width / image width, e.g. 6.4um.")
@_wavelength
@_json
def info(photos: tuple[Path, ...], camera: str | None, sensor: str | None, lens_name: str | None,
         coc: float | None, focus: float | None, pixel_pitch: float | None, wavelength: float,
         as_json: bool) -> None:
    """Lens figures of real photos from their EXIF (JPEG/TIFF and raw files).

    Prints the fields each photo records (camera, lens, focal length, 35 mm equivalent,
    f-number, exposure, ISO, focus distance, image size), then the angle of view, hyperfocal
    distance, depth of field and background blur at the recorded focus distance, the circle of
    confusion and the Airy disk in pixels (with the diffraction-limited f-number), EV and EV100;
    each line names the source of its inputs (EXIF, Lensfun, LibRaw, default, option) or what
    was missing. The sensor comes from the camera body in Lensfun before the bundled formats.
    Several photos give one row each.
    """
    from camoptics.radiometry.lensinfo import lens_info

    if camera is not None and sensor is not None:
        raise ValueError("give either --camera or --sensor, not both")
    body = None
    if camera is not None:
        from camoptics.radiometry.lensdb import resolve_camera

        body = resolve_camera(camera)  # once, and refused before any photo is read
    report_duplicate_inputs(photos, "photo")
    kw: dict[str, Any] = {"camera": body, "sensor": sensor, "lens": lens_name, "coc": coc, "focus_distance": focus,
          "pixel_pitch": pixel_pitch, "wavelength": wavelength}
    if len(photos) == 1:
        one = lens_info(photos[0], **kw)  # an error is one line, exit 2
        title = f"{photos[0].name}: {one.metadata.camera or 'camera not recorded'}"
        emit({"photos": [one.to_dict()], "failed": []}, as_json=as_json, human=_show(_info_rows(one), title))
        return
    done, failed = [], []
    for p in photos:
        try:
            done.append(lens_info(p, **kw))
        except Exception as exc:  # named below; a bug is labelled as one
            from camoptics.core.errors import describe

            failed.append({"path": str(p), "error": describe(exc)})

    def human() -> None:
        from rich.console import Console
        from rich.markup import escape
        from rich.table import Table

        table = Table(title=f"lens figures of {len(done)} photos", box=None, pad_edge=False)
        rows = [_info_row(i) for i in done]
        for k, col in enumerate(_BATCH_COLUMNS):  # nothing cut off: names whole, the rest folds
            widest = max((len(r[k]) for r in rows), default=len(col))
            if k == 1:  # the camera's full name is in the one-photo view and the JSON
                table.add_column(col, no_wrap=True, max_width=20, overflow="ellipsis")
            else:
                table.add_column(col, no_wrap=True, min_width=max(widest, len(col)))
        for i in done:
            table.add_row(*(escape(c) for c in _info_row(i)))
        # wide enough for every column: a narrow terminal wraps the lines instead of cutting cells
        need = sum(max([len(col)] + [min(len(r[k]), 20 if k == 1 else 999) for r in rows]) + 2
                   for k, col in enumerate(_BATCH_COLUMNS))
        console = Console(width=max(Console().width, need))  # the result: stdout
        console.print(table)
        notes = Console(stderr=True)
        for i in done:
            for line in (*i.metadata.problems.values(), *i.warnings):
                notes.print(escape(f"{Path(i.metadata.path).name}: {line}"), highlight=False, soft_wrap=True)

    emit({"photos": [i.to_dict() for i in done], "failed": failed}, as_json=as_json, human=human)
    if failed:
        names = "; ".join(f"{f['error']}" for f in failed)
        click.echo(f"camoptics: error: {len(failed)} of {len(photos)} photos could not be read: {names}", err=True)
    batch_exit(len(photos), len(failed))


SUBCOMMANDS = {
    "lens": [info, dof, hyperfocal, blur, thin, two_lens, fov, pinhole, airy, sharpest, vanishing, ev, scheimpflug,
             sensors]
}


def _demo(workdir: Path, echo: Callable[[str], None]) -> dict[str, Any]:
    """Worked lens examples, each beside its published value and where it is published."""
    import numpy as np

    from camoptics.core.io import write_json
    from camoptics.optics.diffraction import airy_disk_diameter, exposure_value_100
    from camoptics.optics.focus import depth_of_field, hyperfocal_distance
    from camoptics.optics.pinhole import pinhole_diameter
    from camoptics.optics.thinlens import angle_of_view

    d = depth_of_field(0.05, 8, 3.0, 0.03e-3)
    H = hyperfocal_distance(0.05, 8, 0.03e-3)
    a = angle_of_view(0.05, 0.036, 0.024)
    checks = [
        ("hyperfocal 50 mm f/8 c=0.03 mm", H, 10.467, "m", "Wikipedia 'Hyperfocal distance'"),
        ("near limit focused at 3 m", d.near, 2.3379, "m", "exact thin lens"),
        ("far limit focused at 3 m", d.far, 4.1853, "m", "exact thin lens"),
        ("horizontal AOV 50 mm full frame", float(np.degrees(a.horizontal)), 39.6, "deg", "ayton.id.au table"),
        ("pinhole f=100 mm airy rule", pinhole_diameter(0.1, 550e-9, "airy") * 1e3, 0.366, "mm", "sundial list"),
        ("Airy disk f/8 550 nm", airy_disk_diameter(8, 550e-9) * 1e6, 10.74, "um", "2.44 lambda N"),
        ("EV100 f/8 1/250 s ISO 400", exposure_value_100(8, 1 / 250, 400), 11.9658, "EV", "colour-hdri doctest"),
    ]
    out = []
    for name, ours, ref, unit, src in checks:
        echo(f"  {name:36s} {ours:10.4f} {unit:4s} (published {ref:g}, {src})")
        out.append({"name": name, "ours": ours, "published": ref, "unit": unit, "source": src})
    write_json(workdir / "lens.json", {"checks": out})
    echo(f"  wrote {workdir / 'lens.json'}")
    return {"checks": len(out)}


DEMO_STEPS = [DemoStep(10, "lens", "Lens calculators (published worked examples)", _demo)]
