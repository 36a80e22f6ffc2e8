"""``camoptics calibrate`` and ``camoptics board``: single-camera calibration and printable boards.

CLI only: the work is done by :func:`camoptics.calibration.calibrate_camera` (detection, the solve
and the trust figures), :func:`camoptics.calibration.save_calibration` and
:mod:`camoptics.calibration.targets`.
"""

from __future__ import annotations

import glob
import os
from pathlib import Path
from typing import Any

import click

from camoptics.cli import COUNT, JSON_OPTION, POSITIVE, DemoStep, batch_exit, emit, guard_outputs, print_table

_MODELS = ["opencv4", "opencv5", "opencv8", "opencv12", "opencv14", "fisheye", "splined"]
_IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".pgm", ".ppm", ".webp"}


def expand_inputs(inputs: tuple[str, ...]) -> list[str]:
    """Files from the arguments: files as given, folders expanded to their images and videos,
    glob patterns (quoted by the user) expanded (``calibrate`` and ``plan --from``)."""
    from camoptics.calibration.detect import VIDEO_SUFFIXES

    out: list[str] = []
    for a in inputs:
        p = Path(a)
        if p.is_dir():
            out.extend(
                sorted(
                    str(f)
                    for f in p.iterdir()
                    if f.suffix.lower() in _IMAGE_SUFFIXES | VIDEO_SUFFIXES
                )
            )
        elif any(c in a for c in "*?[") and not p.exists():
            out.extend(sorted(glob.glob(a)))
        else:
            out.append(a)
    if not out:
        raise ValueError(f"expected image or video files, got none from {' '.join(inputs)}")
    return out


def run_calibration(
    sources: list[str],
    board_spec: str,
    model: str = "opencv5",
    *,
    out: Path | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    outlier_rejection: bool = True,
    cache: bool = True,
    progress: bool = True,
    max_frames: int = 60,
    cross_validate: bool = False,
    report: Path | None = None,
    detector: str = "auto",
    refine: str = "adaptive",
    dof_correction: bool = True,
    solver_options: dict[str, Any] | None = None,
) -> tuple[Any, Any, dict[str, Any]]:
    """:func:`camoptics.calibration.calibrate_camera`, then the camera file when ``out`` is given;
    returns (Calibration, DetectionReport, JSON summary)."""
    from camoptics.calibration import DetectionSettings, calibrate_camera, save_calibration

    result = calibrate_camera(
        sources,
        board_spec,
        model,
        detection=DetectionSettings(video_max_frames=max_frames, detector=detector, refine=refine),
        outlier_rejection=outlier_rejection,
        cross_validate=cross_validate,
        dof_correction=dof_correction,
        report=report,
        workers=workers,
        scheduler=scheduler,
        cache=cache,
        progress=progress,
        **(solver_options or {}),  # regularization, board_warp, spline_knots
    )
    summary = result.summary
    if out is not None:
        save_calibration(out, result)
        summary["out"] = str(out)
    return result.calibration, result.detections, summary


def _human(s: dict[str, Any]) -> None:
    sd = s["stddev"]
    K = s["K"]

    def pm(name: str, v: float) -> str:
        return f"{v:.2f} ± {sd[name]:.2f}" if name in sd else f"{v:.2f} (fixed)"

    rows = [
        ("RMS per point", f"{s['rms_px']:.3f} px"),
        ("views used", f"{s['views_used']} of {s['views_total']} ({s['points_used']} points)"),
        ("outliers rejected", str(s["outliers"])),
        ("lens model", s["lens_model"]),
        ("image size", f"{s['image_size'][0]} x {s['image_size'][1]} px"),
        ("fx, fy", f"{pm('fx', K[0][0])}, {pm('fy', K[1][1])} px"),
        ("cx, cy", f"{pm('cx', K[0][2])}, {pm('cy', K[1][2])} px"),
        ("dist", " ".join(f"{d:.4g}" for d in s["dist"][:14])
                 + (f" ... ({len(s['dist'])} spline control values)" if len(s["dist"]) > 14 else "")),
        ("worst views", ", ".join(f"{w['view']} {w['rms_px']:.3f} px" for w in s["worst_views"])),
    ]
    bw = s.get("board_warp_mm")
    if bw:
        rows.append(("board warp (centre)", f"x {bw['x']:.3f} ± {bw['x_std'] or 0:.3f} mm, "
                                            f"y {bw['y']:.3f} ± {bw['y_std'] or 0:.3f} mm"))
    if s["mirrored_inputs"]:
        rows.append(("mirrored (auto)", ", ".join(s["mirrored_inputs"])))
    if s["inverted_inputs"]:
        rows.append(("inverted (auto)", ", ".join(s["inverted_inputs"])))
    if s["no_board_found"]:
        nb = s["no_board_found"]
        rows.append(
            ("no board in", ", ".join(nb[:6]) + (f" and {len(nb) - 6} more" if len(nb) > 6 else ""))
        )
    if s["skipped"]:
        sk = s["skipped"]
        rows.append(
            (
                "skipped",
                "; ".join(f"{x['view']}: {x['reason']}" for x in sk[:4])
                + (f"; and {len(sk) - 4} more" if len(sk) > 4 else ""),
            )
        )
    for u in s["unreadable"]:
        rows.append(("unreadable", f"{os.path.basename(u['input'])}: {u['error']}"))
    if s["duplicate_inputs"]:
        d = s["duplicate_inputs"]
        rows.append(("duplicates dropped", "; ".join(
            f"{os.path.basename(x['input'])} = {os.path.basename(x['same_as'])}" for x in d[:4])
            + (f"; and {len(d) - 4} more" if len(d) > 4 else "")))
    for t in s["timeouts"]:
        rows.append(("timed out", f"{os.path.basename(t['input'])}: {t['frames']} frame(s) not searched to the end"))
    unc = s.get("projection_uncertainty_px")
    status = s.get("valid_region", {}).get("status", {})

    def why(k: str) -> str:
        st = status.get(k, "")
        if st.startswith("outside"):
            return "outside the image circle"
        return "no ray" if st.startswith("no ray") else "invalid"

    if unc:
        rows.append(("uncertainty (1σ, inf)", ", ".join(
            f"{k.replace('_', '-')} {why(k) if unc[k] is None else f'{unc[k]:.3g}'}"
            for k in ("center", "top_left", "top_right", "bottom_left", "bottom_right")) + " px"))
    inc = s.get("uncertainty_includes") or {}
    if unc and inc.get("shift_px"):
        rows.append(("uncertainty includes", inc["method"]))
    if "valid_region" in s:
        from camoptics.calibration.imagecircle import describe_valid_region

        rows.append(("valid region", describe_valid_region(s["valid_region"]) + " (mrcal's valid-intrinsics region)"))
    if "image_circle" in s:
        ic = s["image_circle"]
        rows.append(("image circle", f"centre ({ic['center_px'][0]:.0f}, {ic['center_px'][1]:.0f}) px, radius "
                                     f"{ic['radius_px']:.0f} px ({100 * ic['image_fraction']:.0f}% of the image)"))
    if "cross_validation" in s:
        cvd = s["cross_validation"]["projection_diff_px"]
        rows.append(("halves differ", ", ".join(
            f"{k.replace('_', '-')} {'invalid' if cvd[k] is None else f'{cvd[k]:.3g}'}"
            for k in ("center", "top_left", "bottom_right")) + " px"))
    mc = s.get("model_check")
    if mc:
        rows.append(("lens model check", mc["verdict"] + "".join(f"; {r}" for r in mc["reasons"])))
        for r in mc["risks"]:
            rows.append(("model-error risk", r))
    for w in s["warnings"]:
        rows.append(("warning", w))
    for a in s.get("coverage", {}).get("advice", []):
        rows.append(("advice", a))
    if "report" in s:
        rows.append(("report", s["report"]))
    if "out" in s:
        rows.append(("written", s["out"]))
    print_table(rows, title="camera calibration")


@click.command("calibrate")
@click.argument("inputs", nargs=-1, required=True)
@click.option(
    "--board",
    "board_spec",
    required=True,
    metavar="SPEC",
    help="chessboard:9x6:25mm (inner corners), charuco:5x7:40mm:30mm:DICT_5X5_100"
    "[:legacy][:inverted] (squares), circles:/acircles:COLSxROWS:SPACING, or a "
    "board .yaml/.json/.toml file. Lengths take units.",
)
@click.option(
    "--model", type=click.Choice(_MODELS), default="opencv5", show_default=True, help="Lens model."
)
@click.option(
    "--spline-knots",
    default="12x9",
    show_default=True,
    metavar="NXxNY",
    help="Control points of --model splined (mrcal's splined stereographic model).",
)
@click.option(
    "--regularize/--no-regularize",
    default=True,
    show_default=True,
    help="Solve with a Gaussian prior on the distortion terms (each coefficient ~ N(0, 0.1^2); "
    "mrcal-style regularisation; pinhole models: the fisheye model is solved without it); "
    "--no-regularize: plain least squares (OpenCV's, mrcal's --skip-regularization).",
)
@click.option(
    "--board-warp", is_flag=True, help="Also estimate the board's flex (reported in mm)."
)
@click.option(
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Write the camera (camera.yaml: OpenCV FileStorage; .json: JSON).",
)
@JSON_OPTION
@click.option(
    "--workers", type=COUNT, default=None, help="Processes for detection (default: all CPUs)."
)
@click.option(
    "--dask",
    "scheduler",
    default=None,
    metavar="ADDRESS",
    help="Run detection on a Dask cluster (tcp://host:8786, or 'local').",
)
@click.option(
    "--no-outlier-rejection",
    is_flag=True,
    help="Keep every point (reproduces plain cv2.calibrateCamera).",
)
@click.option(
    "--no-cache", is_flag=True, help="Do not read or write the corner cache beside the images."
)
@click.option(
    "--max-frames",
    type=COUNT,
    default=60,
    show_default=True,
    help="Frames sampled evenly from each video.",
)
@click.option(
    "--cross-validate",
    is_flag=True,
    help="Also calibrate two halves of the views (even/odd) and report how they differ (px).",
)
@click.option(
    "--detector",
    type=click.Choice(["auto", "sb", "classic"]),
    default="auto",
    show_default=True,
    help="Chessboard detector: sb (findChessboardCornersSB), classic (findChessboardCorners) or "
    "auto (sb, then classic where it misses).",
)
@click.option(
    "--refine",
    type=click.Choice(["adaptive", "opencv"]),
    default="adaptive",
    show_default=True,
    help="Chessboard corner refinement: adaptive (cornerSubPix window sized from the square, px) "
    "or opencv (the tutorial's fixed 11x11 window, to reproduce published figures).",
)
@click.option(
    "--no-dof-correction",
    is_flag=True,
    help="Estimate the corner noise as sqrt(sum r^2 / 2n) as mrcal does, instead of the unbiased "
    "sqrt(sum r^2 / (2n - free parameters)) (~3 % smaller on 13 views).",
)
@click.option(
    "--report",
    "report_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Write a self-contained HTML report (plots, uncertainty map, advice).",
)
@guard_outputs({"out": "--out", "report_path": "--report"}, ["inputs"])
def calibrate_cmd(
    inputs: tuple[str, ...],
    board_spec: str,
    model: str,
    spline_knots: str,
    regularize: bool,
    board_warp: bool,
    out: Path | None,
    as_json: bool,
    workers: int | None,
    scheduler: str | None,
    no_outlier_rejection: bool,
    no_cache: bool,
    max_frames: int,
    cross_validate: bool,
    detector: str,
    refine: str,
    no_dof_correction: bool,
    report_path: Path | None,
) -> None:
    """Calibrate one camera from images and/or videos (MP4) of a board.

    Prints RMS per point (px), views used of total, outliers, the intrinsics with 1-sigma
    errors, the worst views, the projection uncertainty at the centre and corners (1-sigma,
    px, mrcal's method) and advice on coverage and suspect views. Views of another image
    size, views without a board and unreadable files are skipped by name; a board found nowhere
    gets a diagnosis (wrong size, squares counted instead of inner corners, inverted print).
    """
    sources = expand_inputs(inputs)
    solver = {"regularization": regularize, "board_warp": board_warp,
              "spline_knots": _knots(spline_knots)}
    _, _, summary = run_calibration(
        sources,
        board_spec,
        model,
        out=out,
        workers=workers,
        scheduler=scheduler,
        outlier_rejection=not no_outlier_rejection,
        cache=not no_cache,
        progress=not as_json,
        max_frames=max_frames,
        cross_validate=cross_validate,
        report=report_path,
        detector=detector,
        refine=refine,
        dof_correction=not no_dof_correction,
        solver_options=solver,
    )
    emit(summary, as_json=as_json, human=lambda: _human(summary))
    _warn(summary)
    batch_exit(len(sources), len(summary["unreadable"]))


def _warn(s: dict[str, Any]) -> None:
    """Duplicates, time-outs and unreadable inputs on stderr too (the table or JSON is on stdout)."""
    if s["duplicate_inputs"]:
        from camoptics.core.inputs import Duplicate

        names = ", ".join(str(Duplicate(d["input"], d["same_as"])) for d in s["duplicate_inputs"][:6])
        click.echo(f"camoptics: warning: {len(s['duplicate_inputs'])} duplicate input(s) dropped "
                   f"(same content as an earlier input): {names}", err=True)
    if s["timeouts"]:
        click.echo("camoptics: warning: the board search ran out of time in " + ", ".join(
            f"{os.path.basename(t['input'])} ({t['frames']} frame(s))" for t in s["timeouts"]), err=True)
    if s["unreadable"]:
        click.echo(f"camoptics: error: {len(s['unreadable'])} input(s) could not be read: " + "; ".join(
            f"{os.path.basename(u['input'])}: {u['error']}" for u in s["unreadable"][:6]), err=True)


#: Most knots per axis of the splined model (mrcal's splined models use tens: 30x18 and 60x35 in
#: its documentation; two knot values per knot, so 200x200 is 80,000 unknowns already).
MAX_SPLINE_KNOTS = 200


def _knots(text: str) -> tuple[int, int]:
    """``"12x9"`` -> (12, 9)."""
    parts = text.lower().split("x")
    try:
        nx, ny = (int(p) for p in parts)
    except ValueError:
        raise ValueError(f"expected --spline-knots NXxNY (e.g. 12x9), got {text!r}") from None
    if not (4 <= nx <= MAX_SPLINE_KNOTS and 4 <= ny <= MAX_SPLINE_KNOTS):
        raise ValueError(f"expected --spline-knots from 4x4 to {MAX_SPLINE_KNOTS}x{MAX_SPLINE_KNOTS}, got {nx}x{ny}")
    return nx, ny


@click.command("board")
@click.argument("spec")
@click.option(
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="Output .png or .pdf.",
)
@click.option("--dpi", type=POSITIVE, default=300.0, show_default=True, help="Pixels per inch.")
@click.option("--margin", default="15mm", show_default=True, help="White margin (a length).")
@JSON_OPTION
def board_cmd(spec: str, out: Path, dpi: float, margin: str, as_json: bool) -> None:
    """Write a printable board (PNG or PDF) with its spec in the margin.

    SPEC as for `calibrate --board`, e.g. chessboard:9x6:25mm. Print at 100 % scale and measure
    a square.
    """
    from camoptics.calibration.targets import CircleGrid, parse_board, save_board_figure
    from camoptics.optics.units import parse_length

    margin_m = parse_length(margin)
    if not 0 <= margin_m < float("inf"):
        raise ValueError(f"--margin: expected a length >= 0, got {margin!r}")
    board = parse_board(spec)
    path = save_board_figure(out, board, dpi=dpi, margin_m=margin_m)
    unit = board.spacing_m if isinstance(board, CircleGrid) else board.square_m
    w, h = board.size_m
    summary = {
        "out": str(path),
        "board": board.spec,
        "dpi": dpi,
        "square_m": unit,
        "pattern_width_m": w,
        "pattern_height_m": h,
        "points": board.n_corners,
    }
    emit(summary, as_json=as_json)


COMMANDS = [calibrate_cmd, board_cmd]


# -- demo ---------------------------------------------------------------------------------------


def _sample_folder() -> Path:
    """data/calib_sample, installed (camoptics_data) or in a source checkout."""
    try:
        from camoptics import data as camoptics_data

        return Path(camoptics_data.path("calib_sample"))
    except ImportError:  # running from a checkout without installing
        return Path(__file__).resolve().parents[1] / "data" / "calib_sample"


def _demo(workdir: Path, echo: Any) -> dict[str, Any]:
    import numpy as np

    from camoptics.calibration.models import CameraModel
    from camoptics.core.io import read_json

    folder = _sample_folder()
    truth = read_json(folder / "truth.json")
    true = CameraModel.from_dict(truth["camera"])
    images = [str(folder / n) for n in truth["images"]]
    echo(f"calibrating {len(images)} rendered views of {truth['board']} from {folder}")
    cal, _, _summary = run_calibration(
        images,
        truth["board"],
        true.lens_model,
        out=workdir / "camera.yaml",
        workers=1,
        cache=False,
        progress=False,
    )
    m = cal.model
    echo(
        f"RMS per point {cal.rms_px:.3f} px, {cal.views_used}/{len(images)} views, "
        f"{len(cal.outliers)} outliers"
    )
    echo(f"{'':6s}{'recovered':>12s}{'true':>12s}{'1-sigma':>10s}")
    for name, rec, tru in zip(m.param_names, m.params, true.params, strict=True):
        sd = cal.stddev.get(name, float("nan"))
        echo(f"{name:6s}{rec:12.4f}{tru:12.4f}{sd:10.4f}")
    rel = abs(m.fx / true.fx - 1) * 100
    pp = float(np.hypot(m.cx - true.cx, m.cy - true.cy))
    echo(
        f"focal error {rel:.3f} %, principal point error {pp:.2f} px; "
        f"wrote {workdir / 'camera.yaml'}"
    )
    return {
        "rms_px": cal.rms_px,
        "views_used": cal.views_used,
        "fx_error_percent": rel,
        "principal_point_error_px": pp,
        "camera": str(workdir / "camera.yaml"),
    }


DEMO_STEPS = [DemoStep(20, "calibrate", "calibrate the sample camera", _demo)]
