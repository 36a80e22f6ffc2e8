"""``camoptics undistort``: remove lens distortion from a batch of images.

CLI only: the work is :class:`camoptics.calibration.undistort.Undistorter`.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any

import click

from camoptics.cli import (
    JSON_OPTION,
    WORKERS_OPTION,
    DemoStep,
    batch_exit,
    emit,
    guard_outputs,
    report_duplicate_inputs,
)

__all__ = ["COMMANDS", "DEMO_STEPS", "undistort"]


@functools.lru_cache(maxsize=4)
def _undistorter(model_json: str, alpha: float, interpolation: str) -> Any:
    """One Undistorter per process and camera: the remap tables are computed once."""
    from camoptics.calibration.models import CameraModel
    from camoptics.calibration.undistort import Undistorter

    return Undistorter(
        CameraModel.from_dict(json.loads(model_json)), alpha, interpolation=interpolation
    )


#: Output suffixes undistort writes (OpenCV's encoders, tifffile for TIFF).
_EXTS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp", ".pgm", ".ppm")


def _output_path(src: Path, out_dir: Path, ext: str | None) -> Path:
    return out_dir / (src.stem + (ext if ext else src.suffix))


def _settings(model_json: str, alpha: float, interpolation: str, ext: str | None) -> dict[str, Any]:
    """What decides an output image (recorded beside it, compared on a re-run)."""
    return {"camera": json.loads(model_json), "alpha": alpha, "interpolation": interpolation, "ext": ext}


def _one(
    src: str, *, model_json: str, alpha: float, interpolation: str, out_dir: str, ext: str | None
) -> str:
    """Undistort one file; returns the output path. Module level so process pools can pickle it."""
    from camoptics.core.io import read_image, write_image
    from camoptics.core.outputs import OutputRecords

    und = _undistorter(model_json, alpha, interpolation)
    dst = _output_path(Path(src), Path(out_dir), ext)
    records = OutputRecords(out_dir, _settings(model_json, alpha, interpolation, ext))
    records.begin([dst], [src])
    img = read_image(src)
    h, w = img.shape[:2]
    if (w, h) != und.model.image_size:
        cw, ch = und.model.image_size
        raise ValueError(f"image is {w}x{h} px but the camera was calibrated at {cw}x{ch} px")
    write_image(dst, und.apply(img))
    records.complete([dst], [src])
    return str(dst)


@click.command("undistort")
@click.argument("images", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option(
    "--camera",
    "camera_path",
    required=True,
    type=click.Path(path_type=Path),
    help="Camera file: camera.yaml, an OpenCV sample's YAML, ROS, Kalibr, COLMAP, mrcal or JSON.",
)
@click.option(
    "--out",
    "out_dir",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Output folder; files are named after the inputs.",
)
@click.option(
    "--alpha",
    default=0.0,
    show_default=True,
    type=click.FloatRange(0.0, 1.0),
    help="0 crops to valid pixels only, 1 keeps every source pixel (black corners).",
)
@click.option(
    "--ext",
    default=None,
    metavar="SUFFIX",
    help="Output suffix (.png, .tif, ...); default the input's.",
)
@click.option(
    "--interpolation",
    default="linear",
    show_default=True,
    type=click.Choice(["nearest", "linear", "cubic", "lanczos"]),
)
@click.option(
    "--overwrite",
    "--force",
    "overwrite",
    is_flag=True,
    help="Redo outputs that are done (default: skip those made with the same camera and settings, "
    "so an interrupted batch resumes). Files camoptics did not write are never overwritten.",
)
@WORKERS_OPTION
@click.option(
    "--dask",
    "scheduler",
    default=None,
    metavar="ADDRESS",
    help="Dask scheduler (tcp://host:8786, or 'local').",
)
@JSON_OPTION
@guard_outputs({"out_dir": "--out"}, ["images", "camera_path"])
def undistort(
    images: tuple[Path, ...],
    camera_path: Path,
    out_dir: Path,
    alpha: float,
    ext: str | None,
    interpolation: str,
    overwrite: bool,
    workers: int | None,
    scheduler: str | None,
    as_json: bool,
) -> None:
    """Undistort IMAGES with the lens model in --camera; writes them and the new camera to --out.

    The remap tables are computed once per process and reused. The camera of the undistorted
    images (distortion-free) is written to OUT/undistorted_camera.yaml. Pixels beyond a fold of
    the distortion model are black instead of a ghost copy of the image.
    """
    from camoptics.calibration.formats import load_camera, save_camera
    from camoptics.calibration.models import check_valid_region
    from camoptics.core.batch import failures_summary, run_batch
    from camoptics.core.outputs import OutputRecords, check_inside, check_outputs, remove_stale_temporaries

    duplicates = report_duplicate_inputs(images, "image")
    model = load_camera(camera_path)
    if ext is not None:
        ext = ext if ext.startswith(".") else "." + ext
        if ext.lower() not in _EXTS:
            raise ValueError(f"expected --ext one of {', '.join(_EXTS)}, got {ext!r}")
    inputs = [p.resolve() for p in images]
    targets = {p: _output_path(p, out_dir.resolve(), ext) for p in inputs}
    cam_file = out_dir / "undistorted_camera.yaml"
    check_outputs([out_dir, cam_file, *targets.values()], [*inputs, camera_path])
    check_inside(targets.values(), out_dir)
    model_json = json.dumps(model.to_dict())
    records = OutputRecords(out_dir, _settings(model_json, alpha, interpolation, ext))
    plans = {p: records.plan([t], [p], force=overwrite) for p, t in targets.items()}
    out_dir.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out_dir)
    todo = [str(p) for p in inputs if plans[p].action != "skip"]
    skipped = len(inputs) - len(todo)
    redone = [(str(p), pl.reason) for p, pl in plans.items() if pl.action == "redo"]

    und = _undistorter(model_json, alpha, interpolation)
    rep = check_valid_region(model)
    func = functools.partial(
        _one,
        model_json=model_json,
        alpha=alpha,
        interpolation=interpolation,
        out_dir=str(out_dir),
        ext=ext,
    )
    results = run_batch(
        func, todo, workers=workers, scheduler=scheduler, description="undistorting"
    )
    cam_out = save_camera(
        cam_file,
        und.new_model,
        undistorted_from=str(camera_path),
        alpha=alpha,
    )
    failed = [{"input": r.item, "error": r.error} for r in results if not r.ok]
    summary = {
        "inputs": len(inputs),
        "written": sum(r.ok for r in results),
        "skipped_existing": skipped,
        "redone": [{"input": p, "reason": why} for p, why in redone],
        "failed": failed,
        "duplicate_inputs": duplicates,
        "out_dir": str(out_dir),
        "undistorted_camera": str(cam_out),
        "alpha": alpha,
        "K_new": und.new_model.K,
        "valid_fraction": float(und.valid.mean()),
        "distortion_covers_image": rep.covers_image,
    }

    def human() -> None:  # the result on stdout; warnings and failures on stderr
        done = f" ({skipped} already done, skipped)" if skipped else ""
        n_ok = summary["written"]
        click.echo(f"undistorted {n_ok} of {len(inputs)} image(s) into {out_dir}{done}")
        if redone:
            click.echo(f"redid {len(redone)} image(s) made earlier ({redone[0][1]})")
        nm = und.new_model
        click.echo(
            f"new camera: fx {nm.fx:.2f} fy {nm.fy:.2f} px, cx {nm.cx:.2f} cy {nm.cy:.2f} px "
            f"-> {cam_out}"
        )
        click.echo(f"{100 * summary['valid_fraction']:.1f}% of output pixels have a source pixel")
        if not rep.covers_image:
            click.echo(f"camoptics: warning: {rep.message}", err=True)

    emit(summary, as_json=as_json, human=human)
    line = failures_summary(results)
    if line:
        click.echo(f"camoptics: error: {line}", err=True)
    batch_exit(len(todo), len(failed))


def _demo(workdir: Path, echo: Any) -> dict[str, Any]:
    """Undistort a synthetic grid: straight lines bent by the lens come out straight again."""
    import numpy as np

    from camoptics.calibration.models import CameraModel, check_valid_region
    from camoptics.calibration.undistort import Undistorter

    # OpenCV's calibration of its left*.jpg samples (calibrateCamera, 5 coefficients, RMS 0.409 px).
    cam = CameraModel(
        (640, 480),
        [[536.07, 0.0, 342.37], [0.0, 536.02, 235.54], [0.0, 0.0, 1.0]],
        [-0.2651, -0.0467, 0.0018, -0.0003, 0.2523],
    )
    und = Undistorter(cam, alpha=0.0)
    # A board line 0.2 m off the axis at 0.5 m depth, seen through the lens.
    line = np.column_stack([np.linspace(-0.3, 0.3, 50), np.full(50, 0.2), np.full(50, 0.5)])
    bent = cam.project(line)
    straight = und.undistort_points(bent)

    def sag(p: Any) -> float:  # largest distance from the chord, px
        d = p[-1] - p[0]
        n = np.array([-d[1], d[0]]) / np.hypot(*d)
        return float(np.max(np.abs((p - p[0]) @ n)))

    echo(
        f"a straight line imaged through the lens sags {sag(bent):.2f} px; "
        f"after undistortion {sag(straight):.2e} px"
    )
    rational = cam.with_dist([-24.20, 147.14, 0.0018, -0.0004, -9.136, -23.92, 140.52, 30.82])
    rep = check_valid_region(rational)
    echo(f"OpenCV's RATIONAL fit of the same images: {rep.message[:110]}...")
    return {
        "sag_before_px": sag(bent),
        "sag_after_px": sag(straight),
        "rational_covers_image": rep.covers_image,
        "rational_valid_radius_px": rep.valid_radius_px,
    }


COMMANDS = [undistort]
DEMO_STEPS = [
    DemoStep(25, "undistort", "Undistortion: straight lines stay straight; folds are caught", _demo)
]
