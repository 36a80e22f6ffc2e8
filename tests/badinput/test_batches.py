"""Deterministic batches and what they report (issue 14): the same views and numbers locally, with
``--workers 2`` and on a Dask scheduler with threaded workers; time-outs reported; duplicates
dropped; corner caches validated.

The determinism check runs on the issue's own input, ../shared/data's caliscope videos cam_1.mp4 +
cam_2.mp4 (real H.264 webcam captures, 2 x 48 frames; the issue saw 84 and 85 views on two runs
of a threaded Dask cluster, 7 frames lost to time-outs): three runs in fresh processes (started together) with one
worker, one with ``--workers 2`` and one on a local Dask cluster whose worker runs two threads
must print the same ``--json``, every number and every view named in it. Without ../shared/data
the same check runs on ChArUco renders made here (calibration.synthetic) written as MPEG-4 files,
so detection still runs over an open ``cv2.VideoCapture``; those renders also serve the cheaper
tests below.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import SHARED_DATA, shared_path

BOARD = "charuco:5x7:30mm:22mm:DICT_5X5_100"
#: caliscope's board (charuco.toml): 4 x 5 squares of 5.4 cm, markers 0.75 of a square.
CALISCOPE_BOARD = "charuco:4x5:54mm:40.5mm:DICT_4X4_1000"


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    """Two MPEG-4 videos of a rendered ChArUco board, 8 frames each at 320 x 240."""
    import cv2

    from camoptics.calibration.synthetic import render_set, sample_camera
    from camoptics.calibration.targets import parse_board

    root = tmp_path_factory.mktemp("videos")
    cam = sample_camera().scaled(0.5)
    board = parse_board(BOARD)
    out = []
    for seed in (3, 4):
        views = render_set(cam, board, 8, seed=seed, noise_sigma=1.0, blur_sigma_px=0.5)
        path = root / f"cam_{seed}.mp4"
        vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 6, cam.image_size)
        for v in views:
            vw.write(cv2.cvtColor(v.image, cv2.COLOR_GRAY2BGR))
        vw.release()
        out.append(path)
    return out


def _calibrate_cmd(videos: list[Path], board: str, *extra: str) -> list[str]:
    return [sys.executable, "-m", "camoptics", "calibrate", *map(str, videos), "--board", board, "--no-cache", "--json",
            *extra]  # fmt: skip


def _calibrate_json(videos: list[Path], board: str, *extra: str, env: dict[str, str]) -> dict:
    """``camoptics calibrate VIDEOS --json`` in a fresh process (as a user runs it); its JSON."""
    res = subprocess.run(_calibrate_cmd(videos, board, *extra), capture_output=True, text=True, timeout=900, env=env)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def _calibrate_json_at_once(videos: list[Path], board: str, runs: int, *extra: str, env: dict[str, str]) -> list:
    """``runs`` such processes started together (they share the CPUs, as a user's runs might)."""
    procs = [subprocess.Popen(_calibrate_cmd(videos, board, *extra), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=env) for _ in range(runs)]  # fmt: skip
    out = []
    for proc in procs:
        stdout, stderr = proc.communicate(timeout=900)
        assert proc.returncode == 0, stderr
        out.append(json.loads(stdout))
    return out


def _check_deterministic(videos: list[Path], board: str, min_views: int) -> dict:
    distributed = pytest.importorskip("dask.distributed")
    # every run gets the environment of the user's shell: a LocalCluster sets OMP_NUM_THREADS=1
    # (and PYTHONHASHSEED) in its own process's environment for the workers it spawns, and a
    # CLI started from there would inherit it (a BLAS on one thread sums in another order)
    env = dict(os.environ)
    runs = _calibrate_json_at_once(videos, board, 3, "--workers", "1", env=env)
    first = runs[0]
    assert first["views_used"] >= min_views and first["timeouts"] == [], first["timeouts"]
    for other in runs[1:]:
        assert other == first, "two local runs differ"
    assert _calibrate_json(videos, board, "--workers", "2", env=env) == first, "--workers 2 differs from one worker"
    # a real scheduler whose worker runs tasks in two threads: the fork with an open
    # capture happened there; the bounded searches now run in a helper process, never a fork
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=True, dashboard_address=None) as lc:
        assert _calibrate_json(videos, board, "--dask", lc.scheduler_address, env=env) == first, "the Dask run differs"
    return first


@pytest.mark.slow
@pytest.mark.shared_data
def test_cam_1_and_cam_2_give_the_same_views_and_K_locally_with_workers_and_on_dask():
    folder = shared_path("calib", "caliscope_charuco_intrinsic")
    videos = [folder / "cam_1.mp4", folder / "cam_2.mp4"]
    first = _check_deterministic(videos, CALISCOPE_BOARD, min_views=80)
    # the README's numbers ("Nothing lost, nothing hidden"): 85 views of 96, fx 716.81 px
    assert (first["views_used"], first["views_total"]) == (85, 96)
    assert first["K"][0][0] == pytest.approx(716.81, abs=0.01)


@pytest.mark.slow
def test_renders_give_the_same_views_and_K_locally_with_workers_and_on_dask(videos):
    if (SHARED_DATA / "calib" / "caliscope_charuco_intrinsic" / "cam_2.mp4").exists():
        pytest.skip("the same check runs on the caliscope videos (test above)")
    _check_deterministic(videos, BOARD, min_views=10)


def test_a_search_bounded_from_a_thread_equals_the_forked_one(videos):
    from camoptics.calibration.detect import DetectionSettings, detect_sources
    from camoptics.core.bounded import fork_is_safe

    st = DetectionSettings(video_max_frames=4)
    here = detect_sources(videos[:1], BOARD, st, workers=1, progress=False, cache=False)
    got: dict[str, object] = {}

    def run() -> None:
        got["safe"] = fork_is_safe()  # False in a second thread: the helper process is used
        got["report"] = detect_sources(videos[:1], BOARD, st, workers=1, progress=False, cache=False)

    t = threading.Thread(target=run)
    t.start()
    t.join()
    there = got["report"]
    assert got["safe"] is False and len(here.detections) == len(there.detections) >= 3
    for a, b in zip(here.detections, there.detections, strict=True):
        assert a.frame == b.frame and np.array_equal(a.ids, b.ids) and np.array_equal(a.image_points, b.image_points)


def test_timeouts_are_reported_in_the_summary_and_json(videos, run_cli, monkeypatch):
    import camoptics.calibration.detect as detect

    real = detect._bounded_detect

    def late_on_frame_0(grey, board, st, *, source, frame=None, prefer=None):
        if frame == 0:
            raise detect._DetectTimeoutError("no result within 30 s")
        return real(grey, board, st, source=source, frame=frame, prefer=prefer)

    monkeypatch.setattr(detect, "_bounded_detect", late_on_frame_0)
    code, out, err = run_cli("calibrate", *videos, "--board", BOARD, "--no-cache", "--json", "--workers", "1")
    assert code == 0, err
    d = json.loads(out)
    assert sorted(t["frames"] for t in d["timeouts"]) == [1, 1]
    assert "ran out of time" in err and Path(videos[0]).name in err
    code, out, _ = run_cli("calibrate", *videos, "--board", BOARD, "--no-cache", "--workers", "1")
    assert "timed out" in out


def test_six_copies_of_a_view_are_one_view(tmp_path, run_cli):
    import shutil

    from camoptics import data as camoptics_data

    views = sorted(Path(camoptics_data.path("calib_sample")).glob("view0[0-4].png"))
    args = ("--board", "chessboard:9x6:25mm", "--no-cache", "--workers", "1", "--json")
    code, out, err = run_cli("calibrate", *views, *args)
    unique = json.loads(out)
    copies = []
    for i in range(5):
        copies.append(tmp_path / f"copy{i}.png")
        shutil.copy(views[0], copies[-1])
    code, out, err = run_cli("calibrate", *views, *copies, *args)
    d = json.loads(out)
    assert code == 0 and "5 duplicate input(s) dropped" in err
    # the copies change nothing: the same views, K and error bars as the five distinct images
    assert d["views_used"] == unique["views_used"] and d["K"] == unique["K"] and d["stddev"] == unique["stddev"]
    assert [x["input"] for x in d["duplicate_inputs"]] == [str(c) for c in copies]


def test_the_same_camera_twice_is_refused_by_rig(run_cli, tmp_path):
    from camoptics import data as camoptics_data

    cam0 = Path(camoptics_data.path("rig_sample")) / "cam0"
    code, _, err = run_cli("rig", "--camera", cam0, "--camera", cam0, "--board", "chessboard:9x6:25mm",
                           "--out", tmp_path / "rig.yaml")  # fmt: skip
    assert code == 2 and "holds the same images as --camera 1" in err


def test_poisoned_corner_cache_entries_are_recomputed(tmp_path):
    import shutil

    from camoptics import data as camoptics_data
    from camoptics.calibration.detect import _entry_checksum, detect_sources

    src = Path(camoptics_data.path("calib_sample")) / "view00.png"
    img = tmp_path / "view00.png"
    shutil.copy(src, img)
    first = detect_sources([img], "chessboard:9x6:25mm", workers=1, progress=False)
    (entry,) = (tmp_path / ".camoptics-corners").glob("*.json")
    good = json.loads(entry.read_text())
    truth = first.detections[0].image_points

    def nan(d):
        d["image_points"][3][0] = float("nan")

    def ten_of_54(d):
        for k in ("image_points", "object_points", "ids"):
            d[k] = d[k][:10]

    def shifted(d):
        d["image_points"] = (np.asarray(d["image_points"]) + 30).tolist()

    def outside(d):
        d["image_points"][0][0] = 5000.0

    for poison in (nan, ten_of_54, shifted, outside):
        for resign in (False, True):  # edited as is, or with its checksum recomputed
            if poison is shifted and resign:
                continue  # a consistent forgery: only re-detecting could tell (README says so)
            d = json.loads(json.dumps(good))
            poison(d["detections"][0])
            if resign:
                d["checksum"] = _entry_checksum(d)
            entry.write_text(json.dumps(d))
            again = detect_sources([img], "chessboard:9x6:25mm", workers=1, progress=False)
            assert not again.sources[0].cached, (poison.__name__, resign)
            assert np.array_equal(again.detections[0].image_points, truth)
    # an entry of another file's content is not used for this one
    other = tmp_path / "other.png"
    shutil.copy(Path(camoptics_data.path("calib_sample")) / "view01.png", other)
    d = json.loads(json.dumps(good))
    d["file_sha1"] = "0" * 40
    d["checksum"] = _entry_checksum(d)
    entry.write_text(json.dumps(d))
    assert not detect_sources([img], "chessboard:9x6:25mm", workers=1, progress=False).sources[0].cached
