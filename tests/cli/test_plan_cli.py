"""``camoptics plan``: the JSON, the previews, --simulate, --from, the depth of field, the video
guide (on a video the test renders and on the caliscope ChArUco videos) and bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from camoptics.calibration import plan as planning
from camoptics.calibration.coverage import ZONES
from camoptics.calibration.models import CameraModel
from camoptics.calibration.targets import parse_board

BOARD = "chessboard:9x6:25mm"
NOMINAL = ("--fx", "536", "--image-size", "640x480")
ACCENT_BGR = np.array([91, 73, 209])  # the report's #d1495b


def _has_colour(img: np.ndarray, bgr: np.ndarray, tol: int = 40) -> bool:
    return bool(np.any(np.all(np.abs(img[..., :3].astype(int) - bgr) < tol, axis=-1)))


def test_plan_json_and_previews(run_cli, tmp_path):
    prev = tmp_path / "prev"
    code, out, err = run_cli("plan", "--board", BOARD, *NOMINAL, "--views", "4", "--json", "--preview", prev)
    assert code == 0, err
    s = json.loads(out)
    assert s["mode"] == "plan" and s["views_captured"] == 0 and len(s["poses"]) == 4
    board = parse_board(BOARD)
    zones = {z for row in ZONES for z in row}
    for p in s["poses"]:
        T = np.array(p["T_cam_board"])
        assert T.shape == (4, 4) and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
        centre = T[:3, :3] @ np.array([0.1, 0.0625, 0.0]) + T[:3, 3]  # the pattern's centre, metres
        assert p["distance_m"] == pytest.approx(np.linalg.norm(centre))
        assert 0 <= p["tilt_deg"] <= 45 + 1e-6 and p["image_region"]["zone"] in zones
        assert s["reach"]["distance_m"][0] - 1e-9 <= p["distance_m"] <= s["reach"]["distance_m"][1] + 1e-9
        q = planning.outline_px(CameraModel.pinhole((640, 480), 536.0), board, T)
        assert np.all(q > 0) and np.all(q[:, 0] < 639) and np.all(q[:, 1] < 479)
    u = s["projection_uncertainty_px"]
    assert len(u["grid"]) == 16 * 12 and u["center"] < u["top_left"]
    assert s["projection_uncertainty_px_now"] is None and s["worst_corner_px"] == pytest.approx(
        max(u[k] for k in ("top_left", "top_right", "bottom_left", "bottom_right")))
    names = sorted(p.name for p in prev.iterdir())
    assert names == ["coverage_after.png", "coverage_before.png", *(f"pose_{i:02d}.png" for i in range(1, 5))]
    pose = cv2.imread(str(prev / "pose_01.png"))
    after = cv2.imread(str(prev / "coverage_after.png"))
    assert pose.shape[1] >= 600 and after.shape[1] > after.shape[0]
    # report style: the board outline in the report's accent colour
    assert _has_colour(pose, ACCENT_BGR) and _has_colour(after, ACCENT_BGR)
    assert s["previews"] == [str(prev / n) for n in
                             [*(f"pose_{i:02d}.png" for i in range(1, 5)), "coverage_before.png", "coverage_after.png"]]


def test_simulate_a_plans_poses_and_a_recipe(run_cli, tmp_path):
    code, out, err = run_cli("plan", "--board", BOARD, *NOMINAL, "--views", "5", "--json", "--noise", "0.2")
    assert code == 0, err
    plan = json.loads(out)
    f = tmp_path / "plan.json"
    f.write_text(out)
    code, out, err = run_cli("plan", "--board", BOARD, *NOMINAL, "--simulate", "--poses", f, "--json", "--noise", "0.2")
    assert code == 0, err
    sim = json.loads(out)
    assert sim["mode"] == "simulate" and len(sim["poses"]) == 5
    for k in ("center", "top_left", "bottom_right"):
        assert sim["projection_uncertainty_px"][k] == pytest.approx(plan["projection_uncertainty_px"][k], rel=1e-9)
    code, out, err = run_cli("plan", "--board", BOARD, *NOMINAL, "--simulate", "--recipe", "4@0.45m:30deg,1@0.6m",
                             "--json")
    assert code == 0, err
    rec = json.loads(out)
    assert [round(p["distance_m"], 6) for p in rec["poses"]] == [0.45] * 4 + [0.6]
    assert rec["noise_px"] == planning.DEFAULT_NOISE_PX and "assumed" in rec["noise_source"]
    assert rec["worst_corner_px"] > plan["worst_corner_px"] * 0.2  # a sane, finite figure
    # human output names every pose and the prediction
    code, out, _ = run_cli("plan", "--board", BOARD, *NOMINAL, "--simulate", "--recipe", "3@0.5m:20deg")
    assert code == 0 and "pose 3" in out and "predicted after" in out  # the result table: stdout


def test_plan_from_captured_images_measures_the_noise(run_cli, tmp_path):
    from camoptics.calibration.synthetic import render_view
    from tests.calibration.plan_synth import centre_poses, lenses

    cam = lenses()["mild5"]
    board = parse_board(BOARD)
    folder = tmp_path / "shots"
    folder.mkdir()
    for i, T in enumerate(centre_poses(cam, board, 5, seed=4)):
        v = render_view(cam, board, T, supersample=2, blur_sigma_px=0.7, noise_sigma=1.0)
        cv2.imwrite(str(folder / f"v{i}.png"), v.image)
    code, out, err = run_cli("plan", "--board", BOARD, "--from", folder, "--views", "3", "--json")
    assert code == 0, err
    s = json.loads(out)
    assert s["views_captured"] == 5 and "measured on 5" in s["noise_source"] and 0.005 < s["noise_px"] < 0.1
    assert s["camera"]["image_size"] == [480, 360] and "calibrated from 5" in s["camera_source"]
    now, after = s["worst_corner_px_now"], s["worst_corner_px"]
    assert after < (now if now is not None else math.inf) and len(s["poses"]) == 3
    # the same views from the corner cache the detection wrote beside the images
    caches = sorted((folder / ".camoptics-corners").glob("*.json"))
    assert len(caches) == 5
    args = [a for c in caches for a in ("--corners", c)]
    code, out, err = run_cli("plan", "--board", BOARD, *args, "--views", "3", "--json")
    assert code == 0, err
    c = json.loads(out)
    assert c["views_captured"] == 5 and c["noise_px"] == pytest.approx(s["noise_px"], rel=1e-9)
    assert c["projection_uncertainty_px"]["top_left"] == pytest.approx(s["projection_uncertainty_px"]["top_left"])
    # with a camera file the views are placed through it (solvePnP) and the noise measured so
    from camoptics.calibration.formats import save_camera

    cam_file = save_camera(tmp_path / "camera.yaml", cam)
    code, out, err = run_cli("plan", "--board", BOARD, "--camera", cam_file, "--from", folder, "--views", "2", "--json")
    assert code == 0, err
    k = json.loads(out)
    assert k["views_captured"] == 5 and "through the given camera" in k["noise_source"]
    assert k["camera_source"].startswith("calibrated (camera.yaml)") and 0.005 < k["noise_px"] < 0.1
    # outputs never inside an input folder
    code, _, err = run_cli("plan", "--board", BOARD, "--from", folder, "--preview", folder / "prev")
    assert code == 2 and "inside the input folder" in err


def test_depth_of_field_limits_the_distances(run_cli):
    from camoptics.optics.sensors import sensor_format

    args = ("plan", "--board", BOARD, "--sensor", "6.4x4.8mm", "--focal", "5.4mm", "--image-size", "640x480",
            "--f-number", "2.8", "--focus", "0.45m", "--views", "3", "--json")
    code, out, err = run_cli(*args)
    assert code == 0, err
    s = json.loads(out)
    near, far = planning.focus_limits(5.4e-3, 2.8, 0.45, sensor_format("6.4x4.8mm").coc)
    lo, hi = s["reach"]["distance_m"]
    assert lo >= near - 1e-9 and hi <= far + 1e-9 and any("in focus from" in n for n in s["notes"])
    board = parse_board(BOARD)
    for p in s["poses"]:
        T = np.array(p["T_cam_board"])
        z = (board.object_points() @ T[:3, :3].T + T[:3, 3])[:, 2]
        assert z.min() >= near - 1e-9 and z.max() <= far + 1e-9


@pytest.mark.parametrize(("args", "message"), [
    ((), "expected a camera"),
    (("--image-size", "640x480", "--fx", "500", "--out", "x.mp4"), "--out is the annotated video"),
    (("--image-size", "640x480", "--fx", "500", "--simulate"), "expected one of --poses FILE or --recipe"),
    (("--image-size", "640-480", "--fx", "500"), "expected WIDTHxHEIGHT"),
    (("--image-size", "640x480", "--fx", "500", "--f-number", "4"), "--f-number and --focus together"),
    (("--image-size", "640x480", "--fx", "500", "--f-number", "4", "--focus", "1m"), "focal length in metres"),
    (("--image-size", "640x480", "--fx", "500", "--simulate", "--recipe", "4x1m"), "expected a recipe"),
    (("--sensor", "1in", "--focal", "8mm"), "--image-size"),
    (("--image-size", "640x480", "--fx", "500", "--max-distance", "0.01m"), "no distance range left"),
    (("--video", "README.md", "--out", "g.mp4", "--simulate"), "--simulate go with planning"),
])
def test_bad_input_is_one_line_and_exit_2(run_cli, args, message):
    code, out, err = run_cli("plan", "--board", BOARD, *args)
    assert code == 2 and out == "" and message in err and err.count("\n") == 1, err


def _render_video(path: Path, n: int = 30) -> None:
    """A board swept across a 320x240 view, tilting as it goes, at 10 fps."""
    from camoptics.calibration.synthetic import _RayField, render_view

    cam = CameraModel((320, 240), [[270.0, 0, 161.0], [0, 270.0, 118.0], [0, 0, 1]], [-0.1, 0.02, 0, 0, 0])
    board = parse_board(BOARD)
    field = _RayField(cam, 8.0)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (320, 240))
    for i in range(n):
        a = i / (n - 1)
        px = np.array([70 + 180 * a, 80 + 80 * math.sin(3 * a)])
        ray = cam.unproject(px)
        T = planning.poses_on_rays(board, ray, 0.5, math.radians(30), 2 * math.pi * a, 0.0)[0]
        img = render_view(cam, board, T, supersample=1, blur_sigma_px=0.6, noise_sigma=1.0, _field=field).image
        writer.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    writer.release()


def test_video_guide_on_a_rendered_video(run_cli, tmp_path):
    video = tmp_path / "capture.mp4"
    _render_video(video)
    out = tmp_path / "guide.mp4"
    code, stdout, err = run_cli("plan", "--video", video, "--out", out, "--board", BOARD, "--json")
    assert code == 0, err
    s = json.loads(stdout)
    assert s["frames"] == 30 and s["views"] >= 10 and s["calibrated"] and s["next_target"] is not None
    assert s["timeline"][-1]["worst_corner_px"] is not None
    cap = cv2.VideoCapture(str(out))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    assert len(frames) == 30 and frames[0].shape == (240, 320, 3)
    # every frame carries the report-style header (white panel) and, once planned, the red target
    assert all(float(f[2:8, 150:300].mean()) > 200 for f in frames)
    assert _has_colour(frames[-1], ACCENT_BGR, 60)
    # the output is never the input
    code, _, err = run_cli("plan", "--video", video, "--out", video, "--board", BOARD)
    assert code == 2 and "is the input" in err


@pytest.mark.slow
@pytest.mark.parametrize("cam", ["cam_0", "cam_1"])  # cam_1 is a mirrored recording
def test_video_guide_on_the_caliscope_charuco_videos(run_cli, tmp_path, shared_data, cam):
    video = shared_data("calib", "caliscope_charuco_intrinsic", f"{cam}.mp4")
    out = tmp_path / "guide.mp4"
    code, stdout, err = run_cli("plan", "--video", video, "--out", out, "--board",
                                "charuco:4x5:54mm:40.5mm:DICT_4X4_1000", "--json")
    assert code == 0, err
    s = json.loads(stdout)
    # research notes 4d: 46 (cam_0) and 45 (cam_1, mirrored) of the 48 frames hold the board
    assert s["frames"] == 48 and s["views"] >= 10 and s["calibrated"]
    assert s["next_target"] is not None and cv2.VideoCapture(str(out)).get(cv2.CAP_PROP_FRAME_COUNT) == 48


def test_demo_step(run_cli, tmp_path):
    code, out, err = run_cli("demo", "--only", "plan", "--workdir", str(tmp_path), "--json")
    assert code == 0, err
    assert "worst_corner_px" in out
