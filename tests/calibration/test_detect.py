"""Detection: corners against exact renders and OpenCV, ChArUco mirroring/inversion, videos,
the corner cache, the time bound and the no-board diagnosis."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from camoptics.calibration.detect import (
    DetectionSettings,
    _call_with_time_limit,
    _DetectTimeoutError,
    detect,
    detect_sources,
    diagnose_no_board,
)
from camoptics.calibration.models import CameraModel
from camoptics.calibration.synthetic import match_to_truth, random_poses, render_view
from camoptics.calibration.targets import parse_board
from tests.conftest import shared_path

CAM = CameraModel(
    (480, 360),
    [[420.0, 0, 241.0], [0, 419.0, 178.5], [0, 0, 1]],
    [-0.2, 0.05, 0.0, 0.0, 0.0],
    "opencv5",
)


@pytest.fixture(scope="module")
def chess_view():
    b = parse_board("chessboard:9x6:20mm")
    T = random_poses(CAM, b, 1, rng=np.random.default_rng(3))[0]
    return b, render_view(CAM, b, T, supersample=3, noise_sigma=0.5)


def test_chessboard_corners_match_render_truth(chess_view):
    b, v = chess_view
    for det in ("sb", "classic"):
        d = detect(v.image, b, DetectionSettings(detector=det))
        assert d is not None and d.detector.startswith(det)
        err = match_to_truth(d.image_points, v.corners_px)
        # exact ground truth of the renderer; 0.15 px bounds noise + 8-bit quantisation
        assert err.max() < 0.15, (det, err.max())


def test_reduced_copy_then_full_resolution_refinement():
    b = parse_board("chessboard:9x6:20mm")
    tex = b.texture(120)  # 1440 x 1080 px drawing: searched at 600 px, refined at full size
    img = cv2.GaussianBlur(tex.image, (0, 0), 1.0)
    d = detect(img, b, DetectionSettings(max_side_px=600))
    # found on the coarse pass: a whole factor of 3 (1440 / 3 = 480 <= 600 px)
    assert d is not None and d.scale == pytest.approx(1 / 3)
    want = tex.board_to_texture(b.object_points()[:, :2])
    assert match_to_truth(d.image_points, want).max() < 0.05


def test_coarse_pass_falls_back_to_the_max_side_copy():
    b = parse_board("chessboard:9x6:20mm")
    tex = b.texture(120)
    img = cv2.GaussianBlur(tex.image, (0, 0), 1.0)
    # a 60 px coarse copy has 5 px squares: nothing there, so the 600 px copy is searched
    d = detect(img, b, DetectionSettings(max_side_px=600, coarse_side_px=60))
    assert d is not None and d.scale == pytest.approx(600 / 1440, abs=1e-3)
    want = tex.board_to_texture(b.object_points()[:, :2])
    assert match_to_truth(d.image_points, want).max() < 0.05
    off = detect(img, b, DetectionSettings(max_side_px=600, coarse_side_px=0))
    assert off is not None and off.scale == pytest.approx(600 / 1440, abs=1e-3)


def test_charuco_mirrored_and_inverted_are_found_and_mapped_back():
    b = parse_board("charuco:5x7:30mm:22mm:DICT_5X5_100")
    T = random_poses(CAM, b, 1, rng=np.random.default_rng(5), max_tilt_deg=30)[0]
    v = render_view(CAM, b, T, supersample=3)
    d = detect(v.image, b)
    assert d is not None and not d.mirrored and not d.inverted
    assert match_to_truth(d.image_points, v.corners_px, d.ids).max() < 0.3
    flipped = np.ascontiguousarray(255 - v.image[:, ::-1])
    dm = detect(flipped, b)
    assert dm is not None and dm.mirrored and dm.inverted
    want = v.corners_px[dm.ids].copy()
    want[:, 0] = (CAM.width - 1) - want[:, 0]
    assert np.abs(dm.image_points - want).max() < 0.3
    # mirrored object points describe a real view of the stored frame: a homography fits
    H, _ = cv2.findHomography(dm.object_points[:, :2], dm.image_points, 0)
    p = cv2.perspectiveTransform(dm.object_points[:, None, :2], H)[:, 0]
    assert np.abs(p - dm.image_points).max() < 2.0


def test_time_bound_kills_a_slow_search():
    t0 = time.perf_counter()
    with pytest.raises(_DetectTimeoutError):
        _call_with_time_limit(lambda: time.sleep(10), 0.3)
    assert time.perf_counter() - t0 < 5
    assert _call_with_time_limit(lambda: 42, 5.0) == 42


def test_time_bound_reraises_the_error_of_the_bounded_call():
    def bad() -> None:
        raise ValueError("x.png: expected an image file")

    with pytest.raises(ValueError, match="expected an image file"):
        _call_with_time_limit(bad, 5.0)


def test_cache_beside_images_is_reused(tmp_path, chess_view):
    b, v = chess_view
    p = tmp_path / "view.png"
    cv2.imwrite(str(p), v.image)
    r1 = detect_sources([p], b, workers=1, progress=False)
    assert len(r1.detections) == 1 and not r1.sources[0].cached
    assert list((tmp_path / ".camoptics-corners").glob("*.json"))
    r2 = detect_sources([p], b, workers=1, progress=False)
    assert r2.sources[0].cached
    np.testing.assert_allclose(r2.detections[0].image_points, r1.detections[0].image_points)
    # another board spec is another cache entry
    r3 = detect_sources([p], parse_board("chessboard:9x6:25mm"), workers=1, progress=False)
    assert not r3.sources[0].cached


def test_unreadable_inputs_are_named_not_raised(tmp_path):
    bad = tmp_path / "broken.jpg"
    bad.write_bytes(b"not an image")
    r = detect_sources(
        [bad, tmp_path / "missing.png"], "chessboard:9x6:20mm", workers=1, progress=False
    )
    assert not r.sources and len(r.failed) == 2
    assert "broken.jpg" in r.failed[0][0] and "decode" in r.failed[0][1]


def test_no_board_diagnosis_names_the_size_that_works(tmp_path, chess_view):
    _, v = chess_view
    p = tmp_path / "view.png"
    cv2.imwrite(str(p), v.image)
    msg = diagnose_no_board([p], parse_board("chessboard:10x7:20mm"))
    assert "chessboard:9x6:20mm" in msg and "squares counted" in msg


def test_opencv_left_samples_all_found_and_fixed_window_blunder_avoided():
    folder = shared_path("calib", "opencv_samples_left_right")
    g = cv2.imread(str(folder / "left02.jpg"), cv2.IMREAD_GRAYSCALE)
    b = parse_board("chessboard:9x6:25mm")
    ours = detect(g, b)
    ok, sb = cv2.findChessboardCornersSB(
        g, (9, 6), flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
    )
    ok2, c = cv2.findChessboardCorners(
        g, (9, 6), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    )
    tut = cv2.cornerSubPix(g, c, (11, 11), (-1, -1), (3, 30, 1e-3)).reshape(-1, 2)
    assert ours is not None and ok and ok2
    sb = sb.reshape(-1, 2)
    e_ours = match_to_truth(ours.image_points, sb)
    e_tut = match_to_truth(tut, sb)
    # research note 0.3: the tutorial's fixed 11x11 window is off by up to 7.7 px on left02
    assert e_tut.max() > 3.0
    # ours agrees with the sector-based detector (which has its own ~1 px misses at the
    # steepest corners; the per-view RMS check is in test_intrinsics)
    assert np.median(e_ours) < 0.15 and e_ours.max() < 2.0


@pytest.mark.slow
def test_all_four_charuco_videos_detect_without_flags():
    folder = shared_path("calib", "caliscope_charuco_intrinsic")
    b = parse_board(folder / "charuco.toml")
    st = DetectionSettings(video_max_frames=8)
    r = detect_sources(
        sorted(folder.glob("cam_*.mp4")), b, st, workers=2, progress=False, cache=False
    )
    assert len(r.sources) == 4
    for s in r.sources:
        assert len(s.detections) >= 3, s.source
        assert all(d.inverted for d in s.detections)
    # cam_1 is mirrored (README of the data set); the others are not
    assert [s.source.endswith("cam_1.mp4") for s in r.sources] == [
        any(d.mirrored for d in s.detections) for s in r.sources
    ]


@pytest.mark.parametrize("spec", ["circles:4x5:20mm", "acircles:4x11:20mm"])
def test_circle_grids_detected_through_detect(spec):
    b = parse_board(spec)
    tex = b.texture(24)
    d = detect(cv2.GaussianBlur(tex.image, (0, 0), 1.0), b)
    assert d is not None and d.detector == "circles"
    want = tex.board_to_texture(b.object_points()[:, :2])
    assert match_to_truth(d.image_points, want).max() < 0.1


def test_charuco_legacy_pattern_needs_the_legacy_flag():
    # even row count: OpenCV 4.6 changed the layout; old prints need :legacy (opencv#23152)
    legacy = parse_board("charuco:5x6:30mm:22mm:DICT_4X4_50:legacy")
    new = parse_board("charuco:5x6:30mm:22mm:DICT_4X4_50")
    img = cv2.GaussianBlur(legacy.texture(40).image, (0, 0), 0.8)
    d = detect(img, legacy)
    assert d is not None and len(d.ids) == legacy.n_corners
    dn = detect(img, new)
    assert dn is None or len(dn.ids) < legacy.n_corners


def test_a_late_image_is_counted_with_its_size(tmp_path, monkeypatch):
    import camoptics.core.bounded as bounded

    monkeypatch.setattr(bounded, "fork_is_safe", lambda: True)  # the patched cv2 reaches forked children only
    p = tmp_path / "blank.png"
    cv2.imwrite(str(p), np.full((360, 480), 128, np.uint8))  # SB finds nothing, classic is next
    monkeypatch.setattr(cv2, "findChessboardCorners", lambda *a, **k: time.sleep(10))  # in the child
    st = DetectionSettings(timeout_s=0.5)
    r = detect_sources([p], "chessboard:9x6:20mm", st, workers=1, progress=False, cache=False)
    (src,) = r.sources
    assert src.timeouts == 1 and not src.detections and src.image_size == (480, 360)


def test_the_sb_search_runs_in_process_without_a_fork(tmp_path, chess_view, monkeypatch):
    import camoptics.calibration.detect as detect_module

    b, v = chess_view
    p = tmp_path / "view.png"
    cv2.imwrite(str(p), v.image)

    def no_fork(*a, **k):
        raise AssertionError("forked although SB found the board")

    monkeypatch.setattr(detect_module, "_call_with_time_limit", no_fork)
    r = detect_sources([p], b, workers=1, progress=False, cache=False)
    assert len(r.detections) == 1 and r.detections[0].detector.startswith("sb")


def test_an_image_that_does_not_even_decode_in_time_is_named(tmp_path, monkeypatch):
    import camoptics.calibration.detect as detect_module

    p = tmp_path / "view.png"
    cv2.imwrite(str(p), np.full((360, 480), 128, np.uint8))
    monkeypatch.setattr(detect_module, "read_grey", lambda path: time.sleep(10))
    import camoptics.core.bounded as bounded

    monkeypatch.setattr(bounded, "fork_is_safe", lambda: True)  # the patch reaches forked children only
    st = DetectionSettings(timeout_s=0.5)
    # ChArUco images are read inside the bounded child (chessboards in-process, see above)
    r = detect_sources([p], "charuco:5x7:30mm:22mm:DICT_5X5_100", st, workers=1, progress=False, cache=False)
    assert not r.sources and "decodes within 0.5 s" in r.failed[0][1]


def test_read_grey_decodes_jpeg_straight_to_grey(tmp_path):
    from camoptics.calibration.detect import read_grey

    rng = np.random.default_rng(1)
    bgr = cv2.GaussianBlur(rng.integers(0, 256, (60, 80, 3)).astype(np.uint8), (0, 0), 2)
    ref = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(int)
    cv2.imwrite(str(tmp_path / "c.png"), bgr)
    np.testing.assert_array_equal(read_grey(tmp_path / "c.png"), ref)
    cv2.imwrite(str(tmp_path / "c.jpg"), bgr, [cv2.IMWRITE_JPEG_QUALITY, 100])
    # libjpeg's own luma plane: BT.601 like cvtColor, within JPEG's rounding
    assert np.abs(read_grey(tmp_path / "c.jpg").astype(int) - ref).max() <= 4
    # 16-bit files keep the percentile scaling (not IMREAD_GRAYSCALE's top byte)
    deep = (np.linspace(0, 4000, 60 * 80).reshape(60, 80)).astype(np.uint16)
    cv2.imwrite(str(tmp_path / "d.png"), deep)
    g = read_grey(tmp_path / "d.png")
    assert g.max() == 255 and g.dtype == np.uint8


def test_read_grey_jpeg_equals_opencv_grey_decode(tmp_path):
    from camoptics.calibration.detect import read_grey

    rng = np.random.default_rng(2)
    bgr = cv2.GaussianBlur(rng.integers(0, 256, (120, 160, 3)).astype(np.uint8), (0, 0), 1.5)
    for sub in (cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444):
        cv2.imwrite(str(tmp_path / "c.jpg"), bgr, [cv2.IMWRITE_JPEG_QUALITY, 90, cv2.IMWRITE_JPEG_SAMPLING_FACTOR, sub])
        np.testing.assert_array_equal(read_grey(tmp_path / "c.jpg"), cv2.imread(str(tmp_path / "c.jpg"), 0))
    (tmp_path / "bad.jpg").write_bytes(b"\xff\xd8 not a jpeg")
    with pytest.raises(ValueError, match="cannot decode"):
        read_grey(tmp_path / "bad.jpg")
