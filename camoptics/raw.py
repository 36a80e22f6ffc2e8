"""Commands for raw files and radiometric correction: ``raw info``, ``vignetting``, ``correct``.

CLI only: every command is a call into :mod:`camoptics.radiometry.raw`, :mod:`camoptics.radiometry.vignetting` and
:mod:`camoptics.radiometry.pipeline`, imported inside the command so ``camoptics --help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from camoptics.cli import (
    DASK_OPTION,
    JSON_OPTION,
    POSITIVE,
    UNIT_INTERVAL,
    WORKERS_OPTION,
    DemoStep,
    Number,
    batch_exit,
    emit,
    guard_outputs,
    print_table,
    report_duplicate_inputs,
)

_DEMOSAIC = ["half", "bilinear", "ea", "vng", "ppg", "ahd", "dcb", "dht", "aahd", "linear"]
_COLOUR = ["camera", "xyz", "xyz-d50", "srgb-linear"]


def _fmt_m(v: Any) -> str:
    if v is None:
        return "-"
    return ", ".join(f"{x:.4g}" for x in v) if isinstance(v, (list, tuple)) else f"{v:.6g}"


@click.command("info")
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@JSON_OPTION
def info(file: Path, as_json: bool) -> None:
    """Show a raw FILE's CFA pattern, black/white levels, white balance, matrices and EXIF.

    The white level says where it came from (the scanner NEF's stated 255 over 16-bit data is
    replaced by 65535); rgb_xyz_matrix is shown as "-" when LibRaw leaves it all zero (every DNG).
    """
    from camoptics.radiometry.raw import read_raw_info

    ri = read_raw_info(file)
    d = ri.to_dict()

    def human() -> None:
        ex = ri.exif
        rows = [
            ("file", str(file)),
            ("camera", f"{ri.make} {ri.model}".strip() or "-"),
            ("kind", ri.kind + (f" ({ri.planes} planes)" if ri.kind != "cfa" else "")),
            ("CFA pattern", ri.cfa_pattern or "-"),
            ("size", f"{ri.size[0]} x {ri.size[1]} px"),
            ("black levels (DN)", _fmt_m(ri.black_levels)),
            ("white level (DN)", f"{ri.white_level:g}"),
            ("white level from", ri.white_level_source),
            ("camera WB (R,G,B)", _fmt_m(ri.camera_wb)),
            ("daylight WB (R,G,B)", _fmt_m(ri.daylight_wb)),
            (
                "camera -> sRGB",
                "-"
                if ri.color_matrix is None
                else " / ".join(_fmt_m(r) for r in ri.color_matrix) + f"  [{ri.color_matrix_source}]",
            ),
            (
                "rgb_xyz_matrix",
                "- (all zero)" if ri.rgb_xyz_matrix is None else " / ".join(_fmt_m(r) for r in ri.rgb_xyz_matrix),
            ),
            ("DNG colour", _dng_colour_row(ri.dng_colour)),
            (
                "baseline exposure",
                "-" if ri.baseline_exposure_ev is None else f"{ri.baseline_exposure_ev:+.3f} EV (not applied)",
            ),
            ("exposure", "-" if ex.exposure_s is None else f"{ex.exposure_s:.6g} s"),
            ("ISO", "-" if ex.iso is None else f"{ex.iso:g}"),
            ("f-number", "-" if ex.f_number is None else f"f/{ex.f_number:g}"),
            ("focal length", "-" if ex.focal_length_m is None else f"{ex.focal_length_m * 1e3:g} mm"),
            ("time", ex.timestamp or "-"),
        ]
        print_table(rows, title="raw file")

    emit(d, as_json=as_json, human=human)


def _positive_length(text: str, option: str) -> float:
    import math

    from camoptics.optics.units import parse_length

    v = parse_length(text)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{option}: expected a positive length, got {text!r}")
    return v


def _short_natural(model: Any) -> str:
    """The natural-falloff term in a few words (the long form is in the JSON)."""
    cam = model.entries[-1].camera
    if not model.cos4 or cam is None:
        return "none (polynomial alone)"
    text = str(model.meta.get("natural_falloff", ""))
    if "pinhole" in text:
        return f"pinhole cos^4, fitted f = {cam['K'][0][0]:.1f} px"
    return "cos^4 of the camera's rays"


def _dng_colour_row(profile: dict[str, Any] | None) -> str:
    if profile is None:
        return "-"
    temps = profile["temperatures_k"]
    n = len(profile["colour_matrices"])
    what = "ForwardMatrix" if profile.get("forward_matrices") else "ColorMatrix"
    return f"{n} calibration{'s' if n > 1 else ''} ({', '.join(f'{t:g} K' for t in temps)}), {what} (DNG 1.6 ch. 6)"


def _decode_many(paths: tuple[Path, ...], demosaic: str, dark: Any, opcodes: bool = True) -> list[Any]:
    from camoptics.radiometry.pipeline import RAW_SUFFIXES, read_linear_image
    from camoptics.radiometry.raw import decode_raw

    out = []
    for p in paths:
        if p.suffix.lower() in RAW_SUFFIXES:
            out.append(decode_raw(p, demosaic_method=demosaic, dark=dark, opcodes=opcodes).image)
        else:
            out.append(read_linear_image(p, None)[0])
    return out


@click.command("vignetting")
@click.argument("flats", nargs=-1, required=True, type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--dark",
    "darks",
    multiple=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="Dark frame(s) at the flats' exposure (repeatable).",
)
@click.option(
    "--camera",
    type=click.Path(dir_okay=False, path_type=Path),
    help="camera.yaml: principal point and the cos^4 term from its ray angles.",
)
@click.option("--no-cos4", is_flag=True, help="Fit the polynomial alone even with --camera.")
@click.option("--centre", default="principal", show_default=True, help="principal | image | fit | X,Y (pixels).")
@click.option(
    "--demosaic", type=click.Choice(_DEMOSAIC), default="half", show_default=True, help="How raw flats are decoded."
)
@click.option("--focal", help="Focal length of the flats (e.g. 24mm); default from EXIF.")
@click.option("--f-number", "f_number", type=POSITIVE, help="f-number of the flats; default from EXIF.")
@click.option("--distance", help="Focus distance (e.g. 3m); default infinity.")
@click.option(
    "--merge",
    "merge_into",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Add this fit as an entry of an existing vignetting JSON.",
)
@click.option(
    "--no-opcodes",
    is_flag=True,
    help="Do not apply DNG opcode lists (GainMap, WarpRectilinear, ...) to raw flats.",
)
@click.option(
    "--max-residual",
    type=Number(),
    default=1.0,
    show_default=True,
    help="Refuse a fit whose corrected flats stay off by more than this, percent RMS beyond noise; "
    "a negative value accepts any fit.",
)
@click.option("--out", required=True, type=click.Path(dir_okay=False, path_type=Path), help="Vignetting JSON to write.")
@click.option(
    "--plot",
    type=click.Path(dir_okay=False, path_type=Path),
    help="PNG of the falloff along the diagonal with the measured flat.",
)
@JSON_OPTION
@guard_outputs({"out": "--out", "plot": "--plot"}, ["flats", "darks", "camera", "merge_into"])
def vignetting(
    flats: tuple[Path, ...],
    darks: tuple[Path, ...],
    camera: Path | None,
    no_cos4: bool,
    centre: str,
    demosaic: str,
    focal: str | None,
    f_number: float | None,
    distance: str | None,
    merge_into: Path | None,
    no_opcodes: bool,
    max_residual: float | None,
    out: Path,
    plot: Path | None,
    as_json: bool,
) -> None:
    """Fit a vignetting model (cos^4 x Lensfun pa polynomial, per channel) to FLATS.

    Flats are raw files (decoded linearly) or 16-bit/float TIFFs of a uniform diffuse target,
    all at one lens setting; they are averaged, dark-subtracted and fitted on tile medians with
    dust left out (dust is found as small dark local dips, never as a smooth falloff). Without
    --camera the natural falloff is a fitted pinhole's cos^4 and the centre is fitted. The
    quality printed is the residual of the corrected flats over every tile, and the worst tile;
    a fit off by more than --max-residual is refused. The JSON carries the intrinsics of its
    cos^4 term.
    """
    if max_residual is not None and max_residual < 0:
        max_residual = None
    import numpy as np

    from camoptics.core.inputs import drop_duplicates
    from camoptics.optics.units import parse_vector
    from camoptics.radiometry.pipeline import RAW_SUFFIXES
    from camoptics.radiometry.raw import load_dark, read_raw_info
    from camoptics.radiometry.vignetting import VignettingModel, average_frames, fit_vignetting, plot_profile

    kept, dups = drop_duplicates(list(flats))
    if dups:  # a copy would be averaged in as a second flat and its noise counted twice
        click.echo(f"camoptics: warning: {len(dups)} duplicate flat(s) dropped: " + ", ".join(map(str, dups[:4])),
                   err=True)
        flats = tuple(Path(p) for p in kept)
    cam = None
    if camera is not None:
        from camoptics.calibration.formats import load_camera

        cam = load_camera(camera)
    is_raw = flats[0].suffix.lower() in RAW_SUFFIXES
    dark_raw = load_dark(list(darks)) if (darks and is_raw) else None
    frames = _decode_many(flats, demosaic, dark_raw, not no_opcodes)
    dark_frames = None if (not darks or is_raw) else _decode_many(darks, demosaic, None)
    for p, f in zip(flats, frames, strict=True):  # a flat is a lit, finite frame
        if not np.all(np.isfinite(f)) or not float(np.median(f)) > 0:
            raise ValueError(f"{p}: expected a flat field of finite, positive values, got "
                             + ("NaN or infinite pixels" if not np.all(np.isfinite(f)) else "a dark frame"))
    exif = read_raw_info(flats[0]).exif if is_raw else None
    focal_m = _positive_length(focal, "--focal") if focal else (exif.focal_length_m if exif else None)
    fnum = f_number if f_number is not None else (exif.f_number if exif else None)
    dist_m = _positive_length(distance, "--distance") if distance else None
    h, w = frames[0].shape[:2]
    if centre in ("principal", "image", "fit"):
        c: Any = centre
    else:
        c = parse_vector(centre, 2)
        if not (-0.5 <= c[0] <= w - 0.5 and -0.5 <= c[1] <= h - 0.5):
            raise ValueError(f"--centre: expected a point inside the {w}x{h} px flat, got {centre!r}")
    size = None
    if cam is not None and tuple(cam.image_size) != (w, h):
        size = cam.image_size  # a half-size decode of the calibrated full frame (a tuple already)
    elif is_raw and demosaic == "half":
        ri = read_raw_info(flats[0])
        size = ri.size
    model = fit_vignetting(
        frames,
        darks=dark_frames,
        camera=cam,
        cos4=False if no_cos4 else None,
        centre=c,
        focal_length_m=focal_m,
        f_number=fnum,
        distance_m=dist_m,
        image_size=size,
        max_residual=None if max_residual is None else max_residual / 100.0,
    )
    res = model.meta["residual"]
    if merge_into is not None:
        model = VignettingModel.load(merge_into).merged(model)
    bad = [e for e in model.entries if not np.all(np.isfinite(np.asarray(e.k, dtype=float)))]
    if bad:  # never write k = null
        raise ValueError(f"the vignetting fit of {flats[0]} gave non-finite coefficients; expected a smooth, lit flat")
    model.save(out)
    e = model.entries[-1]
    fall = model.falloff(focal_m, fnum, dist_m, out_size=(w, h))
    if plot is not None:
        flat = average_frames(frames, dark_frames)
        plot_profile(
            model,
            plot,
            flat=None if size is not None else flat,
            focal_length_m=focal_m,
            f_number=fnum,
            distance_m=dist_m,
        )
    summary = {
        "out": str(out),
        "flats": len(flats),
        "dark_frames": len(darks),
        "image_size_px": list(model.image_size),
        "cos4": model.cos4,
        "centre_px": list(e.centre_px),
        "k": [list(r) for r in e.k],
        "rms_relative": e.rms_relative,
        "residual": res,
        "natural_falloff": model.meta.get("natural_falloff"),
        "corner_falloff": [float(v) for v in fall[0, 0]],
        "corner_falloff_ev": [float(np.log2(v)) for v in fall[0, 0]],
        "entries": len(model.entries),
        "focal_length_m": focal_m,
        "f_number": fnum,
        "distance_m": dist_m,
        "dust_tile_fraction": model.meta.get("dust_tile_fraction"),
        "plot": None if plot is None else str(plot),
    }

    def human() -> None:
        rows = [
            ("flats / darks", f"{len(flats)} / {len(darks)}"),
            ("model", "cos^4 x pa polynomial" if model.cos4 else "pa polynomial"),
            ("natural falloff", _short_natural(model)),
            ("centre", f"({e.centre_px[0]:.2f}, {e.centre_px[1]:.2f}) px"),
        ]
        for i, r in enumerate(e.k):
            rows.append((f"k1 k2 k3 ch{i}", " ".join(f"{v:+.5f}" for v in r)))
        rows += [
            (
                "corrected flats",
                f"RMS {100 * res['rms_relative']:.3f} % over {res['cells']} tiles of {res['cell_px']} px "
                f"(noise alone {100 * res['noise_rms_relative']:.3f} %)",
            ),
            ("worst tile", f"{100 * res['max_relative']:.3f} % at r = {res['max_at_radius']:.2f}"),
            ("corner falloff", ", ".join(f"{v:.3f} ({np.log2(v):+.2f} EV)" for v in fall[0, 0])),
            ("dust", f"{100 * res['dust_tile_fraction']:.1f} % of the tiles, left out"),
            ("written", str(out) + (f", {plot}" if plot else "")),
        ]
        print_table(rows, title="vignetting fit")

    emit(summary, as_json=as_json, human=human)


@click.command("correct")
@click.argument("inputs", nargs=-1, required=True, type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--camera",
    type=click.Path(dir_okay=False, path_type=Path),
    help="camera.yaml: undistort with it (remap tables cached).",
)
@click.option(
    "--alpha",
    type=UNIT_INTERVAL,
    default=0.0,
    show_default=True,
    help="Undistortion crop: 0 valid pixels only, 1 keep every source pixel.",
)
@click.option(
    "--vignetting",
    "vignetting_file",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Vignetting JSON (from `camoptics vignetting`).",
)
@click.option(
    "--flat",
    "flats",
    multiple=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="Flat-field frame(s) for a measured flat (repeatable; exclusive with --vignetting).",
)
@click.option(
    "--dark",
    "darks",
    multiple=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="Dark frame(s) (repeatable).",
)
@click.option(
    "--response",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Response-curve JSON to linearise JPEG/8-bit inputs.",
)
@click.option(
    "--wb", default="none", show_default=True, help="camera | daylight | none | R,G,B | grey:x,y,w,h (pixels)."
)
@click.option(
    "--color",
    "--colour",
    "colour",
    type=click.Choice(_COLOUR),
    default="camera",
    show_default=True,
    help="Output colour space (linear).",
)
@click.option(
    "--demosaic",
    type=click.Choice(_DEMOSAIC),
    default="half",
    show_default=True,
    help="half = one pixel per CFA quad; bilinear/ea = OpenCV (fast); others LibRaw.",
)
@click.option(
    "--no-opcodes",
    is_flag=True,
    help="Skip DNG opcode lists (GainMap lens shading, WarpRectilinear, FixVignetteRadial, bad pixels); "
    "they are applied by default and listed in each sidecar.",
)
@click.option(
    "--lensfun-camera",
    default=None,
    help="Camera body for a Lensfun correction (e.g. 'Canon EOS 5D Mark II'); with --lensfun-lens.",
)
@click.option(
    "--lensfun-lens",
    default=None,
    help="Lens for a Lensfun correction without a calibration (e.g. 'EF 24-105mm f/4L IS USM'): "
    "its distortion, TCA and (without --vignetting/--flat) vignetting at each file's EXIF focal length.",
)
@click.option("--lensfun-focal", default=None, help="Focal length for --lensfun-lens instead of EXIF (e.g. 18mm).")
@click.option("--lensfun-f-number", type=POSITIVE, default=None, help="f-number for --lensfun-lens instead of EXIF.")
@click.option(
    "--dtype",
    "output_dtype",
    type=click.Choice(["float32", "uint16"]),
    default="float32",
    show_default=True,
    help="Output TIFF sample type.",
)
@click.option(
    "--out",
    "out_dir",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Output folder: <stem>.tif and <stem>.json per input.",
)
@WORKERS_OPTION
@DASK_OPTION
@click.option(
    "--force",
    is_flag=True,
    help="Redo inputs whose outputs are done (default: skip those made with the same settings). "
    "Files camoptics did not write are never overwritten.",
)
@JSON_OPTION
@guard_outputs({"out_dir": "--out"}, ["inputs", "camera", "vignetting_file", "flats", "darks", "response"])
def correct(
    inputs: tuple[Path, ...],
    camera: Path | None,
    alpha: float,
    vignetting_file: Path | None,
    flats: tuple[Path, ...],
    darks: tuple[Path, ...],
    response: Path | None,
    wb: str,
    colour: str,
    demosaic: str,
    no_opcodes: bool,
    lensfun_camera: str | None,
    lensfun_lens: str | None,
    lensfun_focal: str | None,
    lensfun_f_number: float | None,
    output_dtype: str,
    out_dir: Path,
    workers: int | None,
    scheduler: str | None,
    force: bool,
    as_json: bool,
) -> None:
    """Correct INPUTS (raw, or JPEG/TIFF) to linear, flat-fielded, undistorted TIFFs in --out.

    decode (with a DNG's opcodes) -> dark -> flat-field -> Lensfun distortion and TCA (with
    --lensfun-lens) -> white balance -> colour -> undistort (--camera) -> TIFF + JSON sidecar.
    A re-run skips outputs made with the same settings from the same inputs and redoes the rest;
    a bad file is named at the end while the rest finish. --out must not hold any input.
    """
    from camoptics.core.batch import failures_summary
    from camoptics.radiometry.pipeline import CorrectionSettings, correct_files

    duplicates = report_duplicate_inputs(inputs)

    settings = CorrectionSettings(
        out_dir=str(out_dir),
        demosaic=demosaic,
        white_balance=wb,
        colour=colour,
        camera=None if camera is None else str(camera),
        undistort_alpha=alpha,
        vignetting=None if vignetting_file is None else str(vignetting_file),
        flats=tuple(str(f) for f in flats),
        darks=tuple(str(d) for d in darks),
        response=None if response is None else str(response),
        output_dtype=output_dtype,
        opcodes=not no_opcodes,
        lensfun_camera=lensfun_camera,
        lensfun_lens=lensfun_lens,
        lensfun_focal_m=None if lensfun_focal is None else _positive_length(lensfun_focal, "--lensfun-focal"),
        lensfun_f_number=lensfun_f_number,
    )
    results = correct_files(
        list(inputs), settings, workers=workers, scheduler=scheduler, progress=not as_json, force=force
    )
    done = [r for r in results if r.ok]
    skipped = [r for r in done if r.value and r.value.get("skipped")]
    redone = [r for r in done if r.value and r.value.get("redone")]
    failed = failures_summary(results, label=lambda p: Path(p).name)
    summary = {
        "out_dir": str(out_dir),
        "inputs": len(results),
        "written": len(done) - len(skipped),
        "skipped_existing": len(skipped),
        "redone": [{"input": r.item, "reason": r.value["redone"]} for r in redone],
        "failed": len(results) - len(done),
        "failures": [{"input": r.item, "error": r.error} for r in results if not r.ok],
        "outputs": [r.value["output"] for r in done if r.value],
        "duplicate_inputs": duplicates,
        "settings": settings.to_dict(),
    }

    def human() -> None:
        rows = [
            ("inputs", str(len(results))),
            ("written", str(summary["written"])),
            ("skipped (already done)", str(len(skipped))),
            *([("redone", f"{len(redone)} ({redone[0].value['redone']})")] if redone else []),
            ("failed", str(summary["failed"])),
            ("output folder", str(out_dir)),
        ]
        print_table(rows, title="correct")

    emit(summary, as_json=as_json, human=human)
    if failed:
        click.echo(f"camoptics: error: {failed}", err=True)
    batch_exit(len(results), len(results) - len(done))


# ------------------------------------------------------------------------------------------------
# demo


def _demo(workdir: Path, echo: Any) -> dict[str, Any]:
    """Fit vignetting to the bundled rendered flats, then correct the bundled capture."""
    import numpy as np

    from camoptics import data as camoptics_data
    from camoptics.core.io import read_image, read_json
    from camoptics.radiometry.pipeline import CorrectionSettings, correct_files
    from camoptics.radiometry.vignetting import fit_vignetting

    root = camoptics_data.path("raw_sample")
    truth = read_json(root / "truth.json")
    from camoptics.calibration.models import CameraModel

    cam = CameraModel.from_dict(truth["camera"])
    flats = [read_image(p).astype(np.float32) / 65535.0 for p in sorted(root.glob("flat_*.tif"))]
    model = fit_vignetting(flats, camera=cam, centre="principal")
    vfile = workdir / "vignetting.json"
    model.save(vfile)
    k_fit, k_true = np.asarray(model.entries[0].k), np.asarray(truth["k"])
    echo(
        f"vignetting from {len(flats)} rendered flats ({cam.image_size[0]}x{cam.image_size[1]}, "
        f"noise and dust): cos^4 x pa, centre at the principal point"
    )
    for c, name in enumerate("RGB"):
        echo(
            f"  {name}: k fitted {np.array2string(k_fit[c], precision=4)}  true "
            f"{np.array2string(k_true[c], precision=4)}"
        )
    truth_fall = np.asarray(model.falloff())  # compare with the true model below
    from camoptics.radiometry.vignetting import render_flat_field

    true_fall = render_flat_field(cam.image_size, k_true, camera=cam, level=1.0)
    err = float(np.abs(truth_fall / true_fall - 1).max())
    echo(f"  max |fitted/true - 1| over the frame: {100 * err:.3f} %")
    out = workdir / "corrected"
    settings = CorrectionSettings(out_dir=str(out), vignetting=str(vfile), camera=str(root / "camera.json"))
    res = correct_files([root / "capture.tif"], settings, workers=1, progress=False)
    if not res[0].ok:
        raise RuntimeError(res[0].error)
    corr = read_image(res[0].value["output"])
    # the capture is a uniform grey card of radiance 0.5 seen through the lens: after the
    # flat-field and undistortion it should be 0.5 everywhere the undistorted image is valid
    valid = corr[..., 1] > 0
    dev = float(np.abs(corr[valid] / truth["card_level"] - 1).max())
    echo(
        f"corrected capture.tif -> {res[0].value['output']}: grey card within "
        f"{100 * dev:.2f} % of its true level {truth['card_level']} (was {100 * truth['capture_min_ratio']:.0f} % "
        "in the corner)"
    )
    return {
        "vignetting_max_error": err,
        "k_fitted": k_fit.tolist(),
        "k_true": k_true.tolist(),
        "corrected": res[0].value["output"],
        "card_max_deviation": dev,
    }


GROUP_HELP = {"raw": "Raw files: inspect what a raw file says about itself."}
SUBCOMMANDS = {"raw": [info]}
COMMANDS = [vignetting, correct]
DEMO_STEPS = [DemoStep(50, "correct", "correct the sample images (vignetting fit, flat-field, undistort)", _demo)]
