"""``camoptics rig`` and ``camoptics rectify``: calibrate a camera rig, rectify stereo pairs.

``camoptics rig --camera 'left*.jpg' --camera 'right*.jpg' --board chessboard:9x6:25mm
--out rig.yaml`` detects the board in every camera's images, pairs the frames by the number in
the file names, calibrates every camera and the rig jointly (:func:`camoptics.calibration.rig.calibrate_rig`)
and writes ``rig.yaml`` (plus a Kalibr camchain, a ROS stereo pair or COLMAP rigs on request).
``--json`` prints ``cameras`` (in the order given: name, K, dist, rms_px, T_cam_ref and its
stddev) and ``baselines_m`` (``"cam0-cam1": 0.0836``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from camoptics.cli import COUNT, JSON_OPTION, UNIT_INTERVAL, DemoStep, emit, guard_outputs, print_table

_json = JSON_OPTION


def _summary(rig: Any, compare: dict[str, Any] | None = None) -> dict[str, Any]:
    import numpy as np

    cams = []
    for c in rig.cameras:
        cams.append({
            "name": c.name,
            "lens_model": c.model.lens_model,
            "image_size": list(c.model.image_size),
            "K": c.model.K.tolist(),
            "dist": c.model.dist.tolist(),
            "rms_px": c.rms_px,
            "T_cam_ref": np.asarray(c.T_cam_ref).tolist(),
            "stddev": {
                "rotation_deg": np.asarray(c.rotation_std_deg).tolist(),
                "translation_m": np.asarray(c.translation_std_m).tolist(),
                "intrinsics": dict(zip(c.model.param_names,
                                       np.asarray(c.intrinsics_std).tolist(), strict=True)),
            },
            "n_views": c.n_views,
            "n_points": c.n_points,
            "n_outliers": c.n_outliers,
            "outliers": [{"frame": k, "point_id": i, "residual_px": r} for k, i, r in c.outliers],
            "per_view_rms_px": dict(c.per_view_rms_px),
        })  # fmt: skip
    out: dict[str, Any] = {
        "cameras": cams,
        "reference": rig.cameras[rig.reference].name,
        "baselines_m": rig.baselines_m(),
        "baseline_std_m": dict(rig.baseline_std_m),
        "baseline_std_iid_m": dict(rig.baseline_std_iid_m),
        "uncertainty_method": rig.uncertainty_method,
        "pair_rms_px": dict(rig.pair_rms_px),
        "rms_px": rig.rms_px,
        "rms_convention": "RMS per point (2-D norm)",
        "board": rig.board,
        "board_warp_mm": _warp_mm(rig),
    }
    if compare is not None:
        out["opencv_calibrate_multiview"] = {
            k: v for k, v in compare.items() if k not in ("opencv_T_cam_ref", "opencv_K")
        }
    return out


def _warp_mm(rig: Any) -> dict[str, float | None] | None:
    """The board warp in mm (as mrcal prints it), or None when not estimated."""
    w, sd = rig.board_warp_m, rig.board_warp_std_m
    if w is None:
        return None
    return {"x": 1e3 * w[0], "y": 1e3 * w[1],
            "x_std": None if sd is None else 1e3 * sd[0], "y_std": None if sd is None else 1e3 * sd[1]}  # fmt: skip


def _warp_row(rig: Any) -> tuple[str, str] | None:
    bw = _warp_mm(rig)
    if bw is None:
        return None
    return ("board warp (centre)", f"x {bw['x']:.3f} +/- {bw['x_std'] or 0:.3f} mm, "
                                   f"y {bw['y']:.3f} +/- {bw['y_std'] or 0:.3f} mm")


def _human(rig: Any, compare: dict[str, Any] | None, files: dict[str, dict[str, str]] | None = None) -> None:
    rows = []
    for c in rig.cameras:
        t = c.T_cam_ref[:3, 3] * 1e3
        sd = c.translation_std_m * 1e3
        rows.append((
            f"{c.name} ({c.model.lens_model})",
            f"fx {c.model.fx:.2f} px, RMS {c.rms_px:.3f} px, {c.n_views} views, "
            f"{c.n_outliers} outliers; t_cam_ref ({t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f}) mm "
            f"+/- ({sd[0]:.3f}, {sd[1]:.3f}, {sd[2]:.3f}) mm, rotation +/- "
            f"({', '.join(f'{v:.4f}' for v in c.rotation_std_deg)}) deg",
        ))  # fmt: skip
        if c.per_view_rms_px:
            worst = max(c.per_view_rms_px, key=c.per_view_rms_px.get)
            where = Path((files or {}).get(c.name, {}).get(worst, "")).name
            rows.append((f"  worst view of {c.name}",
                         f"frame {worst} {where}: {c.per_view_rms_px[worst]:.3f} px"))  # fmt: skip
    for k, v in rig.baselines_m().items():
        rows.append((f"baseline {k}", f"{v * 1e3:.3f} +/- {rig.baseline_std_m.get(k, 0) * 1e3:.3f} mm, "
                     f"pair RMS {rig.pair_rms_px.get(k, float('nan')):.3f} px"))  # fmt: skip
    rows.append(("RMS", f"{rig.rms_px:.3f} px per point"))
    if _warp_row(rig):
        rows.append(_warp_row(rig))  # type: ignore[arg-type]
    if rig.uncertainty_method:
        iid = ", ".join(f"{k} {v * 1e3:.3f} mm" for k, v in rig.baseline_std_iid_m.items())
        rows.append(("1-sigma", rig.uncertainty_method + (f" (baselines i.i.d.: {iid})" if iid else "")))
    if compare is not None:
        if "error" in compare:
            rows.append(("cv2.calibrateMultiview", f"failed: {compare['error']}"))
        else:
            rows.append(("cv2.calibrateMultiview", f"RMS {compare['opencv_rms_px']:.3f} px; " + ", ".join(
                f"{k} {v * 1e3:.3f} mm" for k, v in compare["opencv_baselines_m"].items())))  # fmt: skip
    print_table(rows, title="rig calibration")


def _write_report(path: Path, rig: Any, summary: dict[str, Any]) -> None:
    """The HTML report (camoptics.calibration.report's shared page): header table, rig top view, per-view
    RMS of every camera."""
    import numpy as np

    from camoptics.calibration.report import html_page, new_figure, png_base64
    from camoptics.core.io import atomic_write

    rows = [("board", rig.board), ("reference camera", summary["reference"]),
            ("RMS (per point, 2-D norm)", f"{rig.rms_px:.3f} px")]  # fmt: skip
    for c in rig.cameras:
        t, sd = 1e3 * c.T_cam_ref[:3, 3], 1e3 * c.translation_std_m
        rows.append((f"{c.name} ({c.model.lens_model})",
                     f"RMS {c.rms_px:.3f} px, {c.n_views} views, {c.n_outliers} outliers; t_cam_ref "
                     f"({t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f}) +/- ({sd[0]:.3f}, {sd[1]:.3f}, {sd[2]:.3f}) mm; "
                     f"rotation 1-sigma ({', '.join(f'{v:.4f}' for v in c.rotation_std_deg)}) deg"))  # fmt: skip
    for k, v in summary["baselines_m"].items():
        rows.append((f"baseline {k}", f"{1e3 * v:.3f} +/- {1e3 * summary['baseline_std_m'].get(k, 0):.3f} mm, "
                     f"pair RMS {summary['pair_rms_px'].get(k, float('nan')):.3f} px"))  # fmt: skip
    if _warp_row(rig):
        rows.append(_warp_row(rig))  # type: ignore[arg-type]
    if rig.uncertainty_method:
        rows.append(("1-sigma", rig.uncertainty_method))
    figs = []
    fig, ax = new_figure(6.4, 4.8)
    for c in rig.cameras:  # top view (x right, z forward) in the reference frame
        C = c.centre_ref
        z = c.T_cam_ref[2, :3] * 0.05  # the optical axis, 5 cm, in the reference frame
        (line,) = ax.plot([C[0], C[0] + z[0]], [C[2], C[2] + z[2]], "-", lw=2)
        ax.plot(C[0], C[2], "o", color=line.get_color(), label=c.name)
    boards = np.array([T[:3, 3] for T in rig.T_ref_board.values()]) if rig.T_ref_board else np.zeros((0, 3))
    if boards.size:
        ax.plot(boards[:, 0], boards[:, 2], "k.", ms=4, label="board origins")
    ax.set_xlabel("x (m, reference frame)")
    ax.set_ylabel("z (m, forward)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)
    figs.append((png_base64(fig), "Rig seen from above: camera centres, optical axes, board poses"))
    fig, ax = new_figure(6.4, 3.6)
    for c in rig.cameras:
        keys = list(c.per_view_rms_px)
        ax.plot(range(len(keys)), [c.per_view_rms_px[k] for k in keys], "o-", ms=3, label=c.name)
    ax.set_xlabel("view")
    ax.set_ylabel("RMS per point (px)")
    ax.legend(fontsize=8)
    figs.append((png_base64(fig), "Per-view reprojection RMS of each camera"))
    atomic_write(path, html_page("camoptics rig calibration", rows, figs))


def _camera_files(cameras: tuple[str, ...]) -> list[list[str]]:
    """Each camera's files, copies within a camera dropped (a warning names them); the same
    content under two cameras refused: one camera given twice has a 0 mm baseline."""
    from camoptics.calibration.rig import expand_camera_inputs
    from camoptics.core.inputs import content_hash, drop_duplicates

    files = []
    for i, pattern in enumerate(cameras):
        kept, dups = drop_duplicates(expand_camera_inputs(pattern))
        if dups:
            click.echo(f"camoptics: warning: --camera {i + 1}: {len(dups)} duplicate image(s) dropped: "
                       + ", ".join(str(d) for d in dups[:4]), err=True)
        files.append(kept)
    hashes = [[content_hash(f) for f in fs] for fs in files]
    owner: dict[str, tuple[int, str]] = {}
    for i, (fs, hs) in enumerate(zip(files, hashes, strict=True)):
        for f, h in zip(fs, hs, strict=True):
            if h in owner and owner[h][0] != i:
                j, other = owner[h]
                if set(hs) <= set(hashes[j]):
                    raise ValueError(
                        f"--camera {i + 1} ({cameras[i]}) holds the same images as --camera {j + 1} "
                        f"({cameras[j]}); expected the images of another camera (one camera twice has no baseline)"
                    )
                raise ValueError(
                    f"{f} (--camera {i + 1}) has the same content as {other} (--camera {j + 1}); "
                    "expected each image to belong to one camera"
                )
            owner.setdefault(h, (i, f))
    return files


@click.command("rig")
@click.option("--camera", "cameras", multiple=True, required=True,
              help="Images of one camera: a glob ('left*.jpg'), a folder or a file. Repeat per camera, in order.")
@click.option("--board", required=True, help="Board spec, e.g. chessboard:9x6:25mm (inner corners).")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="The rig file to write (rig.yaml).")
@click.option("--name", "names", multiple=True, help="Camera names, one per --camera (default cam0, cam1, ...).")
@click.option("--model", "models", multiple=True,
              help="Lens model, once for all cameras or once per camera: opencv4|5|8|12|14|fisheye (default opencv5).")
@click.option("--reference", default=None, help="Reference camera (name or index); default the first.")
@click.option("--match", type=click.Choice(["name", "index"]), default="name", show_default=True,
              help="Pair frames by the number in the file names, or by position.")
@click.option("--no-outliers", is_flag=True, help="Keep every point (no outlier rejection).")
@click.option("--compare-opencv", is_flag=True, help="Also run cv2.calibrateMultiview and report the difference.")
@click.option("--uncertainty", type=click.Choice(["cluster", "jackknife", "iid"]), default="cluster",
              show_default=True,
              help="1-sigma allowing for corner errors correlated within a frame: the larger of the i.i.d. "
                   "figure and a cluster-robust sandwich over frames (cluster) or a leave-one-frame-out "
                   "jackknife (one re-solve per frame); iid assumes independent corners.")
@click.option("--board-warp", is_flag=True,
              help="Also estimate the board's flex (mrcal's two-parameter warp, reported in mm), jointly.")
@click.option("--kalibr", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write a Kalibr camchain.yaml (T_cn_cnm1).")
@click.option("--ros", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Also write a ROS stereo camera_info pair of the first two cameras into this folder.")
@click.option("--colmap", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Also write COLMAP cameras.txt and rigs.txt into this folder.")
@click.option("--report", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write an HTML report.")
@click.option("--workers", type=COUNT, default=None, help="Detection processes (default: all cores).")
@click.option("--no-cache", is_flag=True, help="Do not read or write the corner cache beside the images.")
@_json
@guard_outputs({"out": "--out", "kalibr": "--kalibr", "ros": "--ros", "colmap": "--colmap", "report": "--report"},
               ["cameras"])
def rig_cmd(cameras: tuple[str, ...], board: str, out: Path, names: tuple[str, ...],
            models: tuple[str, ...], reference: str | None, match: str, no_outliers: bool,
            compare_opencv: bool, uncertainty: str, board_warp: bool, kalibr: Path | None, ros: Path | None,
            colmap: Path | None, report: Path | None, workers: int | None, no_cache: bool,
            as_json: bool) -> None:  # fmt: skip
    """Calibrate a rig of cameras (stereo or N cameras, pinhole and fisheye mixed)."""
    from camoptics.calibration.formats.rig import save_rig, write_colmap_rig, write_kalibr_rig, write_ros_stereo
    from camoptics.calibration.rig import calibrate_rig, compare_calibrate_multiview, observations_from_images

    if len(cameras) < 2:
        raise ValueError(f"expected --camera at least twice (one per camera), got {len(cameras)}")
    if names and len(names) != len(cameras):
        raise ValueError(f"expected one --name per --camera ({len(cameras)}), got {len(names)}")
    if models and len(models) not in (1, len(cameras)):
        raise ValueError(f"expected --model once or once per camera ({len(cameras)}), got {len(models)}")
    lm: Any = models[0] if len(models) == 1 else (list(models) or "opencv5")
    files = _camera_files(cameras)
    obs, b = observations_from_images(files, board, names=list(names) or None,
                                      lens_models=lm, match=match, progress=not as_json,
                                      workers=workers, cache=not no_cache)  # fmt: skip
    ref: Any = 0 if reference is None else (int(reference) if reference.isdigit() else reference)
    rig = calibrate_rig(obs, b.object_points(), reference=ref, board=b.spec,
                        outlier_rejection=not no_outliers, uncertainty=uncertainty,
                        board_warp=board_warp)  # fmt: skip
    cmp = compare_calibrate_multiview(obs, b.object_points(), rig) if compare_opencv else None
    save_rig(out, rig)
    summary = _summary(rig, cmp)
    summary["out"] = str(out)
    if kalibr is not None:
        summary["kalibr"] = str(write_kalibr_rig(kalibr, rig))
    if ros is not None:
        summary["ros"] = [str(p) for p in write_ros_stereo(ros, rig, 0, 1)]
    if colmap is not None:
        summary["colmap"] = [str(p) for p in write_colmap_rig(colmap, rig)]
    if report is not None:
        _write_report(report, rig, summary)
        summary["report"] = str(report)
    file_map = {o.name: dict(o.files) for o in obs}
    emit(summary, as_json=as_json, human=lambda: _human(rig, cmp, file_map))


@click.command("rectify")
@click.option("--rig", "rig_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), required=True,
              help="Rig file (rig.yaml or a Kalibr camchain).")
@click.option("--pair", default=None, help="The two cameras, 'left,right' (names or indices); default the first two.")
@click.option("--alpha", type=UNIT_INTERVAL, default=0.0, show_default=True,
              help="0 keeps only valid pixels, 1 keeps every source pixel.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Output folder: OUT/<camera name>/<stem>.png per image.")
@click.argument("images", nargs=-1, required=True)
@_json
@guard_outputs({"out": "--out"}, ["rig_path", "images"])
def rectify_cmd(rig_path: Path, pair: str | None, alpha: float, out: Path, images: tuple[str, ...],
                as_json: bool) -> None:  # fmt: skip
    """Rectify stereo pairs: IMAGES are the left images then the right images (globs allowed),
    paired by the number in their names. Each camera's images go to a folder named after it, so
    left and right files that share a name (KITTI, EuRoC) do not collide."""
    import glob

    import numpy as np

    from camoptics.calibration.formats.rig import load_rig
    from camoptics.calibration.rig import match_frames
    from camoptics.calibration.stereo import StereoRectifier
    from camoptics.core.io import read_image, write_image
    from camoptics.core.outputs import check_inside, check_outputs, safe_name

    rig = load_rig(rig_path)
    parts = ["0", "1"] if pair is None else [p.strip() for p in pair.split(",")]
    if len(parts) != 2 or not all(parts):
        raise ValueError(f"expected --pair as 'left,right' (two camera names), got {pair!r}")
    a, b = parts
    ia, ib = rig.index(int(a) if a.isdigit() else a), rig.index(int(b) if b.isdigit() else b)
    files: list[str] = []
    for pat in images:
        hits = sorted(glob.glob(pat))
        files += hits if hits else [pat]
    missing = [f for f in files if not Path(f).is_file()]
    if missing:
        raise ValueError(f"expected image files, got {len(missing)} missing: {', '.join(missing[:3])}")
    if len(files) % 2:
        raise ValueError(f"expected as many left as right images (an even count), got {len(files)}")
    half = len(files) // 2
    left_k, right_k = match_frames([files[:half], files[half:]], "name")
    shared = [k for k in left_k if k in right_k]
    if not shared:
        raise ValueError("expected left and right images with matching numbers in their names, got no pair")
    names = [safe_name(rig.cameras[i].name, "a camera name in the rig file") for i in (ia, ib)]
    if names[0] == names[1]:
        raise ValueError(f"expected two different cameras in --pair, got {names[0]} twice")
    targets = {k: (out / names[0] / (Path(left_k[k]).stem + ".png"), out / names[1] / (Path(right_k[k]).stem + ".png"))
               for k in shared}  # fmt: skip
    planned = [p for pair in targets.values() for p in pair]
    check_outputs([out, *planned], [*files, rig_path])
    check_inside(planned, out)
    st = StereoRectifier.from_rig(rig, ia, ib, alpha=alpha)
    written = []
    for k in shared:
        L, R = read_image(left_k[k]), read_image(right_k[k])
        rl, rr = st.rectify(L, R)
        for p, img in zip(targets[k], (rl, rr), strict=True):
            write_image(p, np.ascontiguousarray(img))
            written.append(str(p))
    summary = {"pairs": len(shared), "written": written, "rectification": st.to_dict(),
               "baseline_m": st.baseline, "cameras": [rig.cameras[ia].name, rig.cameras[ib].name]}  # fmt: skip
    emit(summary, as_json=as_json, human=lambda: print_table(
        [("pairs", str(len(shared))), ("method", st.method), ("baseline", f"{st.baseline * 1e3:.3f} mm"),
         ("out", str(out))], title="rectify"))  # fmt: skip


COMMANDS = [rig_cmd, rectify_cmd]


def _demo(workdir: Path, echo: Any) -> dict[str, Any]:
    import json

    import numpy as np
    from scipy.spatial.transform import Rotation

    from camoptics import data as camoptics_data
    from camoptics.calibration.formats.rig import save_rig
    from camoptics.calibration.rig import calibrate_rig, observations_from_images

    root = Path(camoptics_data.path("rig_sample"))
    truth = json.loads((root / "truth.json").read_text())
    names = [c["name"] for c in truth["cameras"]]
    lm = [c["model"]["lens_model"] for c in truth["cameras"]]
    from camoptics.calibration.detect import DetectionSettings

    # in-process, no forked time-bound child: earlier demo steps may have started OpenCV's
    # thread pool, and a fork after that can deadlock
    obs, b = observations_from_images([str(root / n) for n in names], truth["board"], names=names,
                                      lens_models=lm, workers=1, cache=False,  # bundled data stays clean
                                      settings=DetectionSettings(timeout_s=None))  # fmt: skip
    rig = calibrate_rig(obs, b.object_points(), board=b.spec)
    save_rig(workdir / "rig.yaml", rig)
    rows = {}
    for c, t in zip(rig.cameras, truth["cameras"], strict=True):
        Tt = np.asarray(t["T_cam_ref"])
        rot_err = float(np.degrees(np.linalg.norm(
            Rotation.from_matrix(c.T_cam_ref[:3, :3] @ Tt[:3, :3].T).as_rotvec())))  # fmt: skip
        t_err = float(np.linalg.norm(c.T_cam_ref[:3, 3] - Tt[:3, 3]))
        echo(f"  {c.name} ({c.model.lens_model}): t_cam_ref recovered "
             f"{np.round(1e3 * c.T_cam_ref[:3, 3], 2).tolist()} mm, true "
             f"{np.round(1e3 * Tt[:3, 3], 2).tolist()} mm; rotation error {rot_err:.4f} deg, "
             f"translation error {1e3 * t_err:.3f} mm, RMS {c.rms_px:.3f} px")  # fmt: skip
        rows[c.name] = {"rotation_error_deg": rot_err, "translation_error_m": t_err, "rms_px": c.rms_px}
    echo(f"  baselines: {', '.join(f'{k} {1e3 * v:.2f} mm' for k, v in rig.baselines_m().items())}")
    return {"cameras": rows, "baselines_m": rig.baselines_m(), "rms_px": rig.rms_px,
            "rig_file": str(workdir / "rig.yaml")}  # fmt: skip


DEMO_STEPS = [DemoStep(30, "rig", "Calibrate the sample rig (two pinhole cameras and a fisheye)", _demo)]
