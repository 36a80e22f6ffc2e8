"""``camoptics plan``: where to hold the board next, and what a planned capture will give.

CLI only: the work is done by :mod:`camoptics.calibration.plan` (poses and predictions),
:mod:`camoptics.calibration.plan_pictures` (previews) and :mod:`camoptics.calibration.guide`
(the annotated video).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import click

from camoptics.cli import (
    ANGLE,
    COUNT,
    JSON_OPTION,
    POSITIVE,
    POSITIVE_LENGTH,
    DemoStep,
    Number,
    emit,
    guard_outputs,
    print_table,
)

_MODELS = ["opencv4", "opencv5", "opencv8", "opencv12", "opencv14", "fisheye"]


def _image_size(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    parts = text.lower().replace("×", "x").split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise ValueError(f"--image-size: expected WIDTHxHEIGHT in pixels such as 1920x1080, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise ValueError(f"--image-size: expected positive pixel counts, got {text!r}")
    from camoptics.core.limits import check_pixels

    check_pixels(w, h, "--image-size", hint="a typo? raise the limit with --max-pixels if not")
    return w, h


def nominal_camera(
    *,
    camera_path: Path | None = None,
    sensor: str | None = None,
    focal_m: float | None = None,
    image_size: tuple[int, int] | None = None,
    fx_px: float | None = None,
    lens_model: str | None = None,
) -> tuple[Any, str, float | None, float | None]:
    """``(CameraModel or None, how it was made, focal length m or None, pixel pitch m or None)``.

    ``--camera`` wins; then ``--sensor`` with ``--focal`` (and an image size); then an image size
    with ``--fx``. A nominal camera has its principal point at the image centre and no
    distortion, in the lens model the calibration will solve (``--model``, default opencv5).
    """
    from camoptics.calibration.models import CameraModel

    if camera_path is not None:
        from camoptics.calibration.formats import load_camera

        model = load_camera(camera_path)
        if lens_model is not None and lens_model != model.lens_model:
            raise ValueError(f"--model {lens_model} differs from the camera file's {model.lens_model} "
                             f"({os.path.basename(camera_path)}); omit --model or give a nominal camera")
        pitch = None
        if sensor is not None:
            from camoptics.optics.sensors import sensor_format

            pitch = sensor_format(sensor).width / model.width
        focal = None if pitch is None else model.fx * pitch
        return model, f"calibrated ({os.path.basename(camera_path)})", focal, pitch
    lens = lens_model or "opencv5"
    if sensor is not None or focal_m is not None:
        if sensor is None or focal_m is None:
            raise ValueError("expected --sensor and --focal together (a nominal camera), got only "
                             + ("--sensor" if sensor is not None else "--focal"))
        if image_size is None:
            raise ValueError("--sensor and --focal need the image size in pixels: give --image-size WxH "
                             "(or --from images)")
        from camoptics.optics.sensors import sensor_format

        fmt = sensor_format(sensor)
        w, h = image_size
        px, py = fmt.width / w, fmt.height / h
        return (CameraModel.pinhole((w, h), focal_m / px, focal_m / py, lens_model=lens),
                f"nominal ({fmt.name} sensor, {focal_m * 1e3:g} mm, {w}x{h} px)", focal_m, px)
    if fx_px is not None:
        if image_size is None:
            raise ValueError("--fx needs the image size: give --image-size WxH (or --from images)")
        if not fx_px > 0:
            raise ValueError(f"--fx: expected a focal length > 0 in pixels, got {fx_px}")
        return (CameraModel.pinhole(image_size, fx_px, lens_model=lens),
                f"nominal (fx {fx_px:g} px, {image_size[0]}x{image_size[1]} px)", None, None)
    return None, "", None, None


def _read_corners(paths: tuple[Path, ...]) -> list[Any]:
    """Detections from corner files: a corner cache of ``camoptics calibrate``
    (``.camoptics-corners/*.json``), a list of detections, or ``{"detections": [...]}``."""
    from camoptics.calibration.detect import Detection
    from camoptics.core.io import read_json

    out: list[Any] = []
    for p in paths:
        d = read_json(p)
        items = d.get("detections") if isinstance(d, dict) else d
        if not isinstance(items, list):
            raise ValueError(f"{p}: expected a corner cache (an object with 'detections') or a list of "
                             f"detections, got {type(d).__name__}")
        try:
            out.extend(Detection.from_dict(x) for x in items)
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{p}: expected detections with image_points, object_points and ids: {exc}") from None
    return out


def _read_poses(path: Path) -> list[Any]:
    """4x4 ``T_cam_board`` matrices from a JSON file: a list of matrices, a list of
    ``{"T_cam_board": ...}``, or the ``camoptics plan --json`` output (its ``poses``)."""
    import numpy as np

    from camoptics.core.io import read_json

    d = read_json(path)
    items = d.get("poses") if isinstance(d, dict) else d
    if not isinstance(items, list) or not items:
        raise ValueError(f"{path}: expected a list of poses (4x4 T_cam_board) or an object with 'poses'")
    out = []
    for i, it in enumerate(items):
        T = np.asarray(it.get("T_cam_board") if isinstance(it, dict) else it, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"{path}: pose {i + 1}: expected a finite 4x4 T_cam_board, got shape {T.shape}")
        out.append(T)
    return out


def _reach(model: Any, board: Any, min_d: float | None, max_d: float | None, f_number: float | None,
           focus: float | None, coc: float | None, focal_m: float | None, pitch: float | None,
           sensor: str | None, max_tilt: float, margin: float) -> tuple[Any, list[str]]:
    from camoptics.calibration.plan import Reach, default_distance_range, focus_limits

    notes = []
    near0, far0 = default_distance_range(model, board)
    near = near0 if min_d is None else min_d
    far = far0 if max_d is None else max_d
    if (f_number is None) != (focus is None):
        raise ValueError("expected --f-number and --focus together (the depth of field), got only "
                         + ("--f-number" if f_number is not None else "--focus"))
    if f_number is not None and focus is not None:  # both or neither (above)
        if focal_m is None:
            raise ValueError("the depth of field needs the focal length in metres: give --sensor with --focal "
                             "(or with --camera)")
        if coc is None:
            if sensor is None:
                raise ValueError("the depth of field needs a circle of confusion: give --coc or --sensor")
            from camoptics.optics.sensors import sensor_format

            coc = sensor_format(sensor).coc
        dn, df = focus_limits(focal_m, f_number, focus, coc)
        notes.append(f"in focus from {dn:.3g} to {'infinity' if math.isinf(df) else f'{df:.3g} m'} "
                     f"(f/{f_number:g} focused at {focus:.3g} m, circle of confusion {coc * 1e6:.3g} um)")
        near, far = max(near, dn), min(far, df)
    if not far > near:
        raise ValueError(f"no distance range left: the board must be between {near:.3g} and {far:.3g} m "
                         "(check --min-distance, --max-distance and the depth of field)")
    return Reach((near, far), math.degrees(max_tilt), margin), notes


def _human(s: dict[str, Any], title: str) -> None:
    rows = [
        ("camera", s["camera_source"]),
        ("board", s["board"]),
        ("views captured", str(s["views_captured"])),
        ("corner noise", f"{s['noise_px']:.3g} px per coordinate ({s['noise_source']})"),
        ("distance range", f"{s['reach']['distance_m'][0]:.2f} - {s['reach']['distance_m'][1]:.2f} m, "
                           f"tilt <= {s['reach']['max_tilt_deg']:g} deg"),
    ]
    for i, p in enumerate(s["poses"], start=1):
        r = p["image_region"]
        after = "" if p.get("predicted_worst_px") is None else f"; worst 1σ then {p['predicted_worst_px']:.2g} px"
        rows.append((f"pose {i}", f"{r['zone']}: centre ({r['center_px'][0]:.0f}, {r['center_px'][1]:.0f}) px, "
                                  f"{p['distance_m']:.2f} m, tilt {p['tilt_deg']:.0f} deg{after}"))

    def corners(u: dict[str, Any] | None, fmt: str) -> str:
        if u is None:
            return "not constrained"
        return ", ".join(f"{k.replace('_', '-')} {'invalid' if u[k] is None else format(u[k], fmt)}"
                         for k in ("center", "top_left", "top_right", "bottom_left", "bottom_right")) + " px"

    if s["views_captured"]:
        # today's figure as `calibrate` prints it; a prediction to two digits (it is an estimate)
        rows.append(("uncertainty now (1σ)", corners(s["projection_uncertainty_px_now"], ".3g")))
    rows.append(("predicted after (1σ)", corners(s["projection_uncertainty_px"], ".2g")))
    for n in s["notes"]:
        rows.append(("note", n))
    for p in s.get("previews", []):
        rows.append(("written", p))
    print_table(rows, title=title)


def _detections(sources: list[str], corner_files: tuple[Path, ...], board: Any, progress: bool,
                cache: bool = True) -> tuple[list[Any], list[str]]:
    """The captured views (detected in ``sources``, read from ``corner_files``) and notes."""
    dets: list[Any] = []
    notes = []
    if sources:
        from camoptics.calibration.detect import detect_sources

        rep = detect_sources(sources, board, progress=progress, cache=cache)
        dets += rep.detections
        if rep.failed:
            notes.append("unreadable: " + ", ".join(os.path.basename(s) for s, _ in rep.failed[:5]))
        if not rep.detections:
            notes.append(f"no board {board.spec} found in the {len(sources)} --from input(s)")
        if rep.duplicates:  # dropped by detect_sources: a copy is no second view
            click.echo(f"camoptics: warning: {len(rep.duplicates)} duplicate --from input(s) dropped: "
                       + ", ".join(str(d) for d in rep.duplicates[:4]), err=True)
    dets += _read_corners(corner_files)
    return dets, notes


def _captured(dets: list[Any], board: Any, camera: Any, lens_model: str | None, noise_px: float | None,
              ) -> dict[str, Any]:
    """The views already captured, the camera to plan with and the noise (measured or given)."""
    from camoptics.calibration.plan import DEFAULT_NOISE_PX, views_from_calibration, views_from_detections

    out: dict[str, Any] = {"views": [], "fixed_now": (), "notes": []}
    model = camera
    if dets and camera is None:
        from camoptics.calibration.intrinsics import calibrate
        from camoptics.calibration.uncertainty import calibration_covariance

        try:
            cal = calibrate(dets, board, model=lens_model or "opencv5")
        except ValueError as exc:
            raise ValueError(f"the {len(dets)} captured view(s) do not calibrate ({exc}); give a nominal camera "
                             "(--camera, --sensor with --focal, or --fx) to plan from them") from None
        model, out["views"], out["fixed_now"] = views_from_calibration(cal, dets)
        out["noise"] = calibration_covariance(cal, dets).sigma_px
        out["noise_source"] = f"measured on {cal.views_used} captured views (RMS per coordinate, dof-corrected)"
        out["source"] = (f"calibrated from {cal.views_used} captured views ({cal.model.lens_model}, "
                         f"RMS {cal.rms_px:.3g} px)")
        out["notes"] += list(cal.warnings)
    elif dets:
        import numpy as np

        out["views"] = views_from_detections(camera, dets)
        if len(out["views"]) < len(dets):
            out["notes"].append(f"{len(dets) - len(out['views'])} captured view(s) could not be placed "
                                "with the camera")
        res = [camera.project(v.object_points @ v.T_cam_board[:3, :3].T + v.T_cam_board[:3, 3]) - v.image_points
               for v in out["views"]]
        n = sum(len(r) for r in res)
        if n > 3 * len(res):
            out["noise"] = float(np.sqrt(sum(float(np.sum(r * r)) for r in res) / (2 * n - 6 * len(res))))
            out["noise_source"] = f"measured on {len(res)} captured views through the given camera (per coordinate)"
    if model is None:
        raise ValueError("expected a camera: --camera camera.yaml, --sensor with --focal and --image-size, "
                         "--image-size with --fx, or --from images that calibrate")
    out["model"] = model
    if noise_px is not None:
        if not noise_px > 0:
            raise ValueError(f"--noise: expected a corner noise > 0 px, got {noise_px}")
        out["noise"], out["noise_source"] = noise_px, "given"
    elif "noise" not in out:
        out["noise"], out["noise_source"] = DEFAULT_NOISE_PX, "assumed (the median of the real sets)"
    return out


@click.command("plan")
@click.option("--board", "board_spec", required=True, metavar="SPEC",
              help="The board: chessboard:9x6:25mm (inner corners), charuco:5x7:40mm:30mm:DICT_5X5_100, ... "
              "or a board file (as for calibrate).")
@click.option("--camera", "camera_path", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="A calibrated camera (camera.yaml or any format camoptics import reads).")
@click.option("--sensor", default=None,
              help="Nominal camera: sensor format (full-frame, aps-c-nikon, 1in, 6.4x4.8mm, ...).")
@click.option("--focal", type=POSITIVE_LENGTH, default=None, help="Nominal camera: focal length, e.g. 8mm.")
@click.option("--image-size", "image_size_text", default=None, metavar="WxH",
              help="Image size in pixels (default: from --from images or --video).")
@click.option("--fx", "fx_px", type=POSITIVE, default=None, help="Nominal camera: focal length in pixels (a guess).")
@click.option("--model", "lens_model", type=click.Choice(_MODELS), default=None,
              help="Lens model the calibration will solve (default: the camera file's, else opencv5).")
@click.option("--from", "from_paths", multiple=True, metavar="PATH",
              help="Views already captured: images, videos, folders or quoted globs (repeatable).")
@click.option("--corners", "corner_files", multiple=True,
              type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Views already captured, as corner files (a .camoptics-corners cache JSON; repeatable).")
@click.option("--no-cache", is_flag=True, help="Do not read or write the corner cache beside the --from images.")
@click.option("--views", "n_views", type=COUNT, default=5, show_default=True, help="Board poses to propose.")
@click.option("--min-distance", type=POSITIVE_LENGTH, default=None,
              help="Nearest board distance, e.g. 0.3m (default: where the board fills the image width).")
@click.option("--max-distance", type=POSITIVE_LENGTH, default=None,
              help="Farthest board distance (default: 3x the nearest).")
@click.option("--f-number", type=POSITIVE, default=None, help="Aperture, for the depth of field (with --focus).")
@click.option("--focus", type=POSITIVE_LENGTH, default=None,
              help="Focus distance, for the depth of field (with --f-number).")
@click.option("--coc", type=POSITIVE_LENGTH, default=None,
              help="Circle of confusion (default: the sensor's diagonal/1500).")
@click.option("--max-tilt", type=ANGLE, default="45deg", show_default=True,
              help="Largest board tilt against the line of sight.")
@click.option("--margin", "margin_px", type=Number(minimum=0), default=4.0, show_default=True,
              help="Keep the board (and half a square of white border) this many pixels inside the image.")
@click.option("--noise", "noise_px", type=POSITIVE, default=None,
              help="Corner noise, px per coordinate (default: measured on the captured views, else 0.135).")
@click.option("--simulate", is_flag=True, help="Predict a whole planned capture (--poses or --recipe) instead.")
@click.option("--poses", "poses_file", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="With --simulate: the poses, a JSON list of 4x4 T_cam_board (or a plan --json output).")
@click.option("--recipe", default=None, metavar="K@DIST[:TILT],...",
              help="With --simulate: groups of K views at a distance and tilt, e.g. 4@0.5m:30deg,1@0.8m.")
@click.option("--video", "video", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Annotate a capture video (with --out): coverage so far and the next target, frame by frame.")
@click.option("--out", "out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="With --video: the annotated video (.mp4 or .avi).")
@click.option("--preview", "preview", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Write pose_NN.png (where the board must appear) and coverage_before/after.png here.")
@JSON_OPTION
@guard_outputs({"preview": "--preview", "out": "--out"},
               ["from_paths", "corner_files", "camera_path", "poses_file", "video"])
def plan_cmd(board_spec: str, camera_path: Path | None, sensor: str | None, focal: float | None,
             image_size_text: str | None, fx_px: float | None, lens_model: str | None, from_paths: tuple[str, ...],
             corner_files: tuple[Path, ...], no_cache: bool, n_views: int, min_distance: float | None,
             max_distance: float | None, f_number: float | None, focus: float | None, coc: float | None,
             max_tilt: float, margin_px: float,
             noise_px: float | None, simulate: bool, poses_file: Path | None, recipe: str | None,
             video: Path | None, out: Path | None, preview: Path | None, as_json: bool) -> None:
    """Where to hold the board next, and what a planned capture will give.

    Proposes the next --views board poses that most reduce the worst projection uncertainty
    over the image (1-sigma at infinity, px, as `calibrate` reports it), each reachable: the board
    wholly in view, within the distance range (and the depth of field with --f-number/--focus),
    tilted at most --max-tilt. The camera is --camera, a nominal one (--sensor --focal, or
    --fx), or the calibration of the --from views. Prints each pose (image region, distance,
    tilt) and the predicted uncertainty now and after; --json gives the 4x4 T_cam_board of each
    (metres, OpenCV camera frame, the board frame of `camoptics board`).

    --simulate predicts a whole capture (--poses FILE or --recipe) from the corner noise;
    --video FILE --out FILE annotates a capture video with its coverage and the next target.
    """
    from camoptics.calibration.targets import parse_board

    board = parse_board(board_spec)
    if n_views < 0:
        raise ValueError(f"--views: expected a number of poses >= 0, got {n_views}")
    if video is not None:
        extra = [o for o, v in (("--from", from_paths), ("--corners", corner_files), ("--simulate", simulate),
                                ("--poses", poses_file), ("--recipe", recipe), ("--preview", preview)) if v]
        if extra:
            raise ValueError(f"--video annotates one capture video; {', '.join(extra)} go with planning, not with it")
        _video_mode(video, out, board, camera_path, sensor, focal, image_size_text, fx_px, lens_model, noise_px,
                    max_tilt, margin_px, min_distance, max_distance, as_json, preview)
        return
    if out is not None:
        raise ValueError("--out is the annotated video of --video; give --video too (or --preview DIR for pictures)")
    sources: list[str] = []
    if from_paths:
        from camoptics.calibrate import expand_inputs

        sources = expand_inputs(from_paths)
    dets, det_notes = _detections(sources, corner_files, board, progress=not as_json, cache=not no_cache)
    size = _image_size(image_size_text)
    if size is None and dets:
        from collections import Counter

        size = Counter(tuple(d.image_size) for d in dets).most_common(1)[0][0]
    camera, cam_source, focal_m, pitch = nominal_camera(camera_path=camera_path, sensor=sensor, focal_m=focal,
                                                        image_size=size, fx_px=fx_px, lens_model=lens_model)
    cap = _captured(dets, board, camera, lens_model, noise_px)
    cap["notes"] = det_notes + cap["notes"]
    model = cap["model"]
    if camera is None:
        cam_source = cap["source"]
        if sensor is not None:
            from camoptics.optics.sensors import sensor_format

            pitch = sensor_format(sensor).width / model.width
            focal_m = model.fx * pitch
    reach, reach_notes = _reach(model, board, min_distance, max_distance, f_number, focus, coc, focal_m, pitch,
                                sensor, max_tilt, margin_px)
    from camoptics.calibration import plan as planning

    if simulate:
        if (poses_file is None) == (recipe is None):
            raise ValueError("--simulate: expected one of --poses FILE or --recipe K@DIST[:TILT],..., got "
                             + ("both" if poses_file is not None else "neither"))
        warn: list[str]
        if poses_file is not None:
            poses, warn = _read_poses(poses_file), []
        else:
            assert recipe is not None  # one of the two (above)
            poses, warn = planning.recipe_poses(model, board, recipe, margin_px=margin_px)
        result = planning.simulate_capture(model, board, poses, noise_px=cap["noise"], noise_source=cap["noise_source"],
                                    views=cap["views"], fixed_now=cap["fixed_now"], reach=reach)
        notes = [*warn, *reach_notes]
    else:
        if poses_file is not None or recipe is not None:
            raise ValueError("--poses and --recipe go with --simulate")
        result = planning.plan_views(model, board, n_views, views=cap["views"], noise_px=cap["noise"],
                              noise_source=cap["noise_source"], reach=reach, fixed_now=cap["fixed_now"])
        notes = reach_notes
    import dataclasses

    result = dataclasses.replace(result, notes=(*cap["notes"], *notes, *result.notes))
    summary = result.to_dict()
    summary["camera_source"] = cam_source
    summary["mode"] = "simulate" if simulate else "plan"
    if preview is not None:
        from camoptics.calibration.plan_pictures import write_previews

        summary["previews"] = [str(p) for p in write_previews(preview, result)]
    emit(summary, as_json=as_json, human=lambda: _human(summary, "capture simulation" if simulate else "capture plan"))


def _video_mode(video: Path, out: Path | None, board: Any, camera_path: Path | None, sensor: str | None,
                focal: float | None, image_size_text: str | None, fx_px: float | None, lens_model: str | None,
                noise_px: float | None, max_tilt: float, margin_px: float, min_distance: float | None,
                max_distance: float | None, as_json: bool, preview: Path | None) -> None:
    from camoptics.calibration.guide import guide_video, video_size

    if out is None:
        raise ValueError("--video needs --out FILE (the annotated video, .mp4 or .avi)")
    if out.suffix.lower() not in (".mp4", ".avi", ".mov", ".mkv", ".m4v"):
        raise ValueError(f"--out: expected a video file name (.mp4 or .avi), got {out.name}")
    size = _image_size(image_size_text) or video_size(video)
    camera, cam_source, _, _ = nominal_camera(camera_path=camera_path, sensor=sensor, focal_m=focal,
                                              image_size=size, fx_px=fx_px, lens_model=lens_model)
    summary = guide_video(video, out, board, camera=camera, lens_model=lens_model or
                          (camera.lens_model if camera is not None else "opencv5"), noise_px=noise_px,
                          max_tilt_deg=math.degrees(max_tilt), margin_px=margin_px,
                          distance_m=(min_distance, max_distance), progress=not as_json)
    summary["camera_source"] = cam_source or summary.get("camera_source", "")

    def human() -> None:
        rows = [("frames", str(summary["frames"])), ("views", str(summary["views"])),
                ("worst corner now (1σ)", "n/a" if summary["worst_corner_px"] is None
                 else f"{summary['worst_corner_px']:.3g} px"), ("written", summary["out"])]
        nt = summary.get("next_target")
        if nt:
            r = nt["image_region"]
            rows.append(("next target", f"{r['zone']}, {nt['distance_m']:.2f} m, tilt {nt['tilt_deg']:.0f} deg"))
        print_table(rows, title="capture guide")

    emit(summary, as_json=as_json, human=human)


COMMANDS = [plan_cmd]


# -- demo ---------------------------------------------------------------------------------------


def _demo(workdir: Path, echo: Any) -> dict[str, Any]:
    from camoptics.calibration import plan as planning
    from camoptics.calibration.models import CameraModel
    from camoptics.calibration.targets import parse_board

    cam = CameraModel.pinhole((640, 480), 536.0)
    board = parse_board("chessboard:9x6:25mm")
    result = planning.plan_views(cam, board, 5, noise_px=planning.DEFAULT_NOISE_PX)
    echo(f"a nominal 640x480 camera (fx 536 px), {board.spec}: 5 poses")
    for i, p in enumerate(result.poses, start=1):
        echo(f"  {i}. {p.image_region['zone']}: {p.distance_m:.2f} m, tilt {p.tilt_deg:.0f} deg")
    wc = planning.worst_corner(result.after)
    echo(f"predicted worst-corner 1-sigma after them: {wc:.3g} px at {planning.DEFAULT_NOISE_PX} px corner noise")
    return {"poses": len(result.poses), "worst_corner_px": wc}


DEMO_STEPS = [DemoStep(25, "plan", "plan a capture for a nominal camera", _demo)]
