"""Targets: spec parsing round trips, object points against OpenCV's layouts, rendering."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from camoptics.calibration.targets import (
    Charuco,
    Chessboard,
    CircleGrid,
    board_from_dict,
    parse_board,
    render_board_image,
    save_board_figure,
)

SPECS = [
    "chessboard:9x6:25mm",
    "chessboard:6x7:10mm:inverted",
    "charuco:5x7:40mm:30mm:DICT_5X5_100",
    "charuco:4x5:54mm:40.5mm:DICT_4X4_1000:legacy:inverted",
    "circles:4x5:20mm:10mm",
    "acircles:4x11:20mm",
]


@pytest.mark.parametrize("spec", SPECS)
def test_spec_and_dict_round_trip(spec):
    b = parse_board(spec)
    assert parse_board(b.spec) == b
    assert board_from_dict(json.loads(json.dumps(b.to_dict()))) == b


def test_chessboard_object_points_metres_opencv_order():
    b = parse_board("chessboard:9x6:25mm")
    assert isinstance(b, Chessboard) and b.pattern_size == (9, 6)
    pts = b.object_points()
    # OpenCV's tutorial layout: objp[:, :2] = mgrid[0:9, 0:6].T.reshape(-1, 2) * square
    ref = np.zeros((54, 3))
    ref[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2) * 0.025
    np.testing.assert_allclose(pts, ref, atol=1e-15)


def test_charuco_object_points_match_opencv():
    b = parse_board("charuco:5x7:40mm:30mm:DICT_5X5_100:legacy")
    assert isinstance(b, Charuco)
    np.testing.assert_allclose(b.object_points(), b.cv_board().getChessboardCorners(), atol=1e-7)
    assert b.cv_board().getLegacyPattern()


def test_asymmetric_circles_layout_matches_opencv_sample():
    # OpenCV calibration.cpp: ASYMMETRIC_CIRCLES_GRID -> ((2 j + i % 2) s, i s, 0)
    b = parse_board("acircles:4x11:20mm")
    assert isinstance(b, CircleGrid) and b.asymmetric
    ref = [((2 * j + i % 2) * 0.02, i * 0.02, 0) for i in range(11) for j in range(4)]
    np.testing.assert_allclose(b.object_points(), ref, atol=1e-15)


@pytest.mark.parametrize("spec", ["chessboard:9x6:25mm", "circles:4x5:20mm", "acircles:4x11:20mm"])
def test_texture_points_found_where_the_texture_map_says(spec):
    b = parse_board(spec)
    tex = b.texture(24)
    want = tex.board_to_texture(b.object_points()[:, :2])
    if isinstance(b, Chessboard):
        ok, c = cv2.findChessboardCorners(tex.image, b.pattern_size)
        c = cv2.cornerSubPix(tex.image, c, (5, 5), (-1, -1), (3, 50, 1e-4))
    else:
        flags = cv2.CALIB_CB_ASYMMETRIC_GRID if b.asymmetric else cv2.CALIB_CB_SYMMETRIC_GRID
        ok, c = cv2.findCirclesGrid(tex.image, b.pattern_size, flags=flags)
    assert ok
    c = c.reshape(-1, 2)
    err = min(np.abs(c - want).max(), np.abs(c[::-1] - want).max())
    assert err < 0.05  # px: the drawing is exact; subpixel refiners agree to < 0.05 px


def test_charuco_texture_detected_with_ids():
    b = parse_board("charuco:5x7:40mm:30mm:DICT_5X5_100")
    tex = b.texture(40)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(b.cv_board()).detectBoard(tex.image)
    assert ids is not None and len(ids) == b.n_corners
    want = tex.board_to_texture(b.object_points()[ids.ravel(), :2])
    assert np.abs(corners.reshape(-1, 2) - want).max() < 0.1


@pytest.mark.parametrize(
    "bad",
    [
        "chessboard:9:25mm",
        "chessboard:9x6:25",
        "charuco:5x7:40mm:50mm:DICT_5X5_100",
        "charuco:5x7:40mm:30mm:DICT_NOPE",
        "triangle:3x3:1mm",
        "chessboard:1x6:25mm",
    ],
)
def test_bad_specs_say_what_was_expected(bad):
    with pytest.raises(ValueError, match=r"expected|unknown|at least|smaller"):
        parse_board(bad)


def test_board_file_yaml_and_caliscope_toml(tmp_path):
    p = tmp_path / "board.yaml"
    p.write_text("type: chessboard\ncolumns: 9\nrows: 6\nsquare: 25mm\n")
    assert parse_board(p) == Chessboard(9, 6, 0.025)
    t = tmp_path / "charuco.toml"
    t.write_text(
        'columns = 4\nrows = 5\ndictionary = "DICT_4X4_1000"\naruco_scale = 0.75\n'
        "square_size_override_cm = 5.4\ninverted = true\n"
    )
    b = parse_board(t)
    assert b == Charuco(4, 5, 0.054, 0.0405, "DICT_4X4_1000", inverted=True)


def test_print_scale_and_figures(tmp_path):
    b = parse_board("chessboard:9x6:25mm")
    img = render_board_image(b, dpi=254, margin_m=0)  # 10 px per mm -> 250 px per square
    assert img.shape == (7 * 250, 10 * 250)
    for suffix in ("png", "pdf"):
        out = save_board_figure(tmp_path / f"board.{suffix}", b, dpi=100)
        assert out.stat().st_size > 1000
    png = cv2.imread(str(tmp_path / "board.png"))
    # page = pattern (250 mm x 175 mm) + 2 x 15 mm margin, at 100 dpi
    assert abs(png.shape[1] - 280 / 25.4 * 100) <= 2 and abs(png.shape[0] - 205 / 25.4 * 100) <= 2
