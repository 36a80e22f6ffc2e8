"""``camoptics export`` / ``camoptics import``: convert camera files between tools.

CLI only: the work is :mod:`camoptics.calibration.formats`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from camoptics.cli import JSON_OPTION, Number, emit, guard_outputs, print_table

__all__ = ["COMMANDS", "export", "import_camera_cmd"]

_FORMATS = ["opencv", "ros", "kalibr", "colmap", "mrcal", "json"]


def _parse_size(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    parts = text.lower().replace(",", "x").split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise ValueError(
            f"--image-size must be WIDTHxHEIGHT in pixels (e.g. 640x480), got {text!r}"
        ) from None
    if w <= 0 or h <= 0:
        raise ValueError(f"--image-size must be positive, got {text!r}")
    from camoptics.core.limits import check_pixels

    check_pixels(w, h, "--image-size", hint="a typo? raise the limit with --max-pixels if not")
    return w, h


def _summary(model: Any, **more: Any) -> dict[str, Any]:
    return {
        "lens_model": model.lens_model,
        "image_size": list(model.image_size),
        "K": model.K,
        "dist": model.dist,
        **more,
    }


def _human(summary: dict[str, Any], title: str) -> None:
    k = summary["K"]
    print_table(
        [
            ("lens model", summary["lens_model"]),
            ("image size", f"{summary['image_size'][0]} x {summary['image_size'][1]} px"),
            ("fx, fy", f"{k[0][0]:.4f}, {k[1][1]:.4f} px"),
            ("cx, cy", f"{k[0][2]:.4f}, {k[1][2]:.4f} px"),
            ("dist", " ".join(f"{v:.6g}" for v in summary["dist"])),
            *[(key, str(v)) for key, v in summary.items() if key in ("written", "format")],
        ],
        title=title,
    )


@click.command("export")
@click.argument("camera", type=click.Path(path_type=Path))
@click.option("--to", "fmt", required=True, type=click.Choice(_FORMATS), help="Target format.")
@click.option(
    "--out",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="Output file (ROS .yaml, Kalibr .yaml, COLMAP cameras.txt, mrcal .cameramodel, .json).",
)
@click.option(
    "--alpha",
    default=0.0,
    show_default=True,
    type=click.FloatRange(0.0, 1.0),
    help="ROS only: the rectified camera of projection_matrix (0 valid pixels only, 1 keep all).",
)
@click.option("--camera-name", default="camera", show_default=True, help="ROS only: camera_name.")
@JSON_OPTION
@guard_outputs({"out": "--out"}, ["camera"])
def export(
    camera: Path, fmt: str, out: Path, alpha: float, camera_name: str, as_json: bool
) -> None:
    """Write the camera in CAMERA (camera.yaml or any readable format) for another tool.

    A model the target cannot hold exactly is refused with the reason (Kalibr's radtan has no
    k3; mrcal has no Kannala-Brandt fisheye; COLMAP has no thin-prism pinhole), never truncated.
    COLMAP's principal point is written 0.5 px larger (its top-left pixel centre is (0.5, 0.5)).
    """
    from camoptics.calibration.formats import export_camera, read_camera_file

    cf = read_camera_file(camera)
    if out.resolve() == camera.resolve():
        raise ValueError(f"--out must differ from the input {camera}")
    options: dict[str, Any] = {}
    if fmt == "ros":
        options = {"alpha": alpha, "camera_name": camera_name}
    export_camera(out, cf if fmt in ("opencv", "json") else cf.model, fmt, **options)
    summary = _summary(cf.model, written=str(out), format=fmt, read_format=cf.format)
    emit(
        summary,
        as_json=as_json,
        human=lambda: _human(summary, f"{camera.name} -> {out.name} ({fmt})"),
    )


@click.command("import")
@click.argument("source", type=click.Path(path_type=Path))
@click.option(
    "--out",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="The camoptics camera file to write (camera.yaml, or .json).",
)
@click.option(
    "--from",
    "fmt",
    default=None,
    type=click.Choice(_FORMATS),
    help="Source format (default: detected from the file).",
)
@click.option(
    "--image-size",
    default=None,
    metavar="WxH",
    help="For OpenCV files without an image size (stereo_calib's intrinsics.yml), pixels.",
)
@click.option(
    "--camera-index",
    default=None,
    type=Number(int, minimum=0),
    help="Kalibr: which camN of the camchain; COLMAP: the CAMERA_ID (default the first).",
)
@JSON_OPTION
@guard_outputs({"out": "--out"}, ["source"])
def import_camera_cmd(
    source: Path, out: Path, fmt: str | None, image_size: str | None, camera_index: int | None,
    as_json: bool,
) -> None:  # fmt: skip
    """Read a camera from SOURCE (OpenCV, ROS, Kalibr, COLMAP, mrcal, JSON) into camera.yaml."""
    from camoptics.calibration.formats import detect_format, import_camera

    if out.resolve() == source.resolve():
        raise ValueError(f"--out must differ from the input {source}")
    fmt = fmt or detect_format(source)
    options: dict[str, Any] = {}
    if image_size is not None:
        if fmt != "opencv":
            raise ValueError(f"--image-size applies to OpenCV files only, got a {fmt} file")
        options["image_size"] = _parse_size(image_size)
    if camera_index is not None:
        if fmt == "kalibr":
            options["camera"] = camera_index
        elif fmt == "colmap":
            options["camera_id"] = camera_index
        else:
            raise ValueError(f"--camera-index applies to Kalibr and COLMAP files, got a {fmt} file")
    cf = import_camera(source, out, fmt, **options)
    summary = _summary(cf.model, written=str(out), read=str(source), format=cf.format)
    emit(
        summary,
        as_json=as_json,
        human=lambda: _human(summary, f"{source.name} ({cf.format}) -> {out.name}"),
    )


COMMANDS = [export, import_camera_cmd]
