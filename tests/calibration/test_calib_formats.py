"""Camera files: native camera.yaml, ROS, Kalibr, COLMAP, mrcal, JSON; round trips, real files."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from camoptics.calibration.formats import (
    FORMATS,
    detect_format,
    export_camera,
    import_camera,
    load_camera,
    read_camera_file,
    save_camera,
)
from camoptics.calibration.formats._common import load_yaml_text
from camoptics.calibration.formats.colmap import read_colmap_cameras
from camoptics.calibration.formats.kalibr import read_kalibr_camchain, write_kalibr
from camoptics.calibration.models import CameraModel
from tests.conftest import shared_path

K = np.array([[536.07, 0, 342.37], [0, 536.02, 235.54], [0, 0, 1]])
D14 = np.array(
    [-0.2651, -0.0467, 0.0018, -0.0003, 0.2523, 0.01, -0.02, 0.03,
     0.001, -0.002, 0.0015, 0.0005, 0.02, -0.01]
)  # fmt: skip
FE = CameraModel(
    (1280, 1024),
    [[349.48, 0, 604.19], [0, 347.69, 530.96], [0, 0, 1]],
    [-0.0358, 0.0064, -0.0045, 0.00035],
    "fisheye",
)
MODELS = {n: CameraModel((640, 480), K, D14[:n]) for n in (4, 5, 8, 12, 14)} | {"fisheye": FE}
# Which models each format can hold exactly (others are refused, tested below).
REPRESENTABLE = {
    "opencv": [4, 5, 8, 12, 14, "fisheye"],
    "json": [4, 5, 8, 12, 14, "fisheye"],
    "ros": [4, 5, 8, 12, 14, "fisheye"],
    "colmap": [4, 5, 8, "fisheye"],
    "mrcal": [4, 5, 8, 12],
    "kalibr": [4, "fisheye"],
}
SUFFIX = {"opencv": ".yaml", "json": ".json", "ros": ".yaml", "colmap": ".txt",
          "mrcal": ".cameramodel", "kalibr": ".yaml"}  # fmt: skip


def _same_projection(a: CameraModel, b: CameraModel) -> None:
    assert a.image_size == b.image_size
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-0.5, 0.5, (200, 2)), rng.uniform(1, 3, 200)])
    # repr() of float64 is exact, so the files round-trip to the last bit: 1e-9 px
    np.testing.assert_allclose(a.project(pts), b.project(pts), atol=1e-9)


@pytest.mark.parametrize(
    ("fmt", "key"), [(f, k) for f, keys in REPRESENTABLE.items() for k in keys]
)
def test_round_trip_every_format(tmp_path: Path, fmt: str, key: int | str) -> None:
    cam = MODELS[key]
    path = tmp_path / f"cam{SUFFIX[fmt]}"
    export_camera(path, cam, fmt)
    assert detect_format(path) == fmt
    back = load_camera(path)
    _same_projection(cam, back)
    if fmt in ("opencv", "json", "mrcal"):
        assert back == cam  # these keep the lens model exactly


@pytest.mark.parametrize(
    ("fmt", "key", "match"),
    [
        ("kalibr", 5, "radtan has only k1, k2, p1, p2 and k3 are non-zero"),
        ("kalibr", 8, "k3, k4, k5, k6 are non-zero"),
        ("mrcal", "fisheye", "no Kannala-Brandt"),
        ("mrcal", 14, "no sensor tilt"),
        ("colmap", 12, "no thin-prism"),
    ],
)
def test_unrepresentable_models_are_refused(tmp_path: Path, fmt: str, key, match: str) -> None:
    path = tmp_path / f"out{SUFFIX[fmt]}"
    with pytest.raises(ValueError, match=match):
        export_camera(path, MODELS[key], fmt)
    assert not path.exists() and not list(tmp_path.iterdir())  # nothing half-written


def test_skew_is_refused_where_formats_have_none(tmp_path: Path) -> None:
    Ks = FE.K.copy()
    Ks[0, 1] = 0.5  # the fisheye's alpha = 0.5 / fx
    cam = CameraModel(FE.image_size, Ks, FE.dist, "fisheye")
    for fmt in ("kalibr", "colmap"):
        with pytest.raises(ValueError, match="skew"):
            export_camera(tmp_path / f"x{SUFFIX[fmt]}", cam, fmt)
    for fmt in ("opencv", "ros", "json"):  # a full 3x3 K keeps it
        export_camera(tmp_path / f"ok{SUFFIX[fmt]}", cam, fmt)
        assert load_camera(tmp_path / f"ok{SUFFIX[fmt]}") == cam
    with pytest.raises(ValueError, match="pinhole lens models take no skew"):
        CameraModel((640, 480), Ks, D14[:4])


def test_zero_tilt_opencv14_exports_to_mrcal_as_opencv12(tmp_path: Path) -> None:
    cam = CameraModel((640, 480), K, np.concatenate([D14[:12], [0.0, 0.0]]))
    export_camera(tmp_path / "m.cameramodel", cam, "mrcal")
    back = load_camera(tmp_path / "m.cameramodel")
    assert back.lens_model == "opencv12"
    _same_projection(cam, back)


# ---------------- native camera.yaml


def test_native_file_is_readable_by_cv2_filestorage(tmp_path: Path) -> None:
    cam = MODELS[8]
    path = save_camera(
        tmp_path / "camera.yaml",
        cam,
        avg_reprojection_error=0.25,
        per_view_reprojection_errors=[0.2, 0.3, 0.25],
        covariance=np.diag(np.arange(1.0, 13.0)),
        board={"spec": "chessboard:9x6:25mm", "square_size_m": 0.025},
        tool="camoptics 0.1.0",
        outliers_rejected=True,
    )
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert fs.getNode("image_width").real() == 640 and fs.getNode("image_height").real() == 480
    np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), K)
    np.testing.assert_array_equal(fs.getNode("distortion_coefficients").mat().ravel(), D14[:8])
    assert fs.getNode("lens_model").string() == "opencv8"
    assert fs.getNode("avg_reprojection_error").real() == 0.25
    fs.release()
    cf = read_camera_file(path)
    assert cf.model == cam
    np.testing.assert_array_equal(cf.extras["covariance"], np.diag(np.arange(1.0, 13.0)))
    np.testing.assert_array_equal(cf.extras["per_view_reprojection_errors"], [0.2, 0.3, 0.25])
    assert cf.extras["board"] == {"spec": "chessboard:9x6:25mm", "square_size_m": 0.025}
    assert cf.extras["tool"] == "camoptics 0.1.0" and cf.extras["outliers_rejected"] == 1
    assert not [p for p in tmp_path.iterdir() if p.name != "camera.yaml"]  # no temp file left


def test_minimal_opencv_sample_files(tmp_path: Path) -> None:
    # What OpenCV 4.x's persistence writes: the %YAML:1.0 header, only the core keys.
    (tmp_path / "min.yml").write_text(
        "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n"
        "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
        "   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]\n"
        "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n"
        "   data: [ -0.1, 0.01, 0., 0., 0. ]\n"
    )
    cam = load_camera(tmp_path / "min.yml")
    assert cam.lens_model == "opencv5" and cam.fx == 500.0 and cam.image_size == (640, 480)
    # The tutorial's fisheye flag, cameraMatrix spelling and image_size list.
    fs = cv2.FileStorage(str(tmp_path / "fe.xml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_size", np.array([[1280], [1024]], dtype=np.float64))
    fs.write("cameraMatrix", FE.K)
    fs.write("distCoeffs", FE.dist.reshape(1, 4))
    fs.write("fisheye_model", 1)
    fs.release()
    assert load_camera(tmp_path / "fe.xml") == FE


def test_pyyaml_helper_reads_opencv_headers_and_matrices() -> None:
    data = load_yaml_text(
        "%YAML:1.0\n---\nm: !!opencv-matrix\n   rows: 2\n   cols: 2\n   dt: d\n"
        "   data: [1, 2, 3, 4]\n"
    )
    np.testing.assert_array_equal(data["m"], [[1, 2], [3, 4]])


def test_bad_files_give_one_line_errors(tmp_path: Path) -> None:
    (tmp_path / "junk.yaml").write_text("hello: [1, 2\n")
    with pytest.raises(ValueError, match=r"junk\.yaml"):
        load_camera(tmp_path / "junk.yaml")
    (tmp_path / "nok.yaml").write_text("%YAML:1.0\n---\nfoo: 1\n")
    with pytest.raises(ValueError, match="expected a camera file with camera_matrix"):
        load_camera(tmp_path / "nok.yaml")
    with pytest.raises(FileNotFoundError):
        load_camera(tmp_path / "missing.yaml")
    with pytest.raises(ValueError, match='camera format "bogus" is invalid'):
        export_camera(tmp_path / "x", MODELS[5], "bogus")
    assert sorted(FORMATS) == ["colmap", "json", "kalibr", "mrcal", "opencv", "ros"]


@pytest.mark.shared_data
def test_real_opencv_sample_files() -> None:
    folder = shared_path("calib", "opencv_samples_left_right")
    # left_intrinsics.yml: samples/cpp/calibration.cpp's reference result (folder README).
    cf = read_camera_file(folder / "left_intrinsics.yml")
    assert cf.format == "opencv" and cf.model.lens_model == "opencv5"
    np.testing.assert_allclose(cf.model.fx, 535.91573396163199, rtol=1e-15)
    np.testing.assert_allclose(cf.model.cy, 235.57082909788173, rtol=1e-15)
    np.testing.assert_allclose(cf.model.dist[4], 0.23839153080878486, rtol=1e-15)
    assert cf.extras["board_width"] == 9 and cf.extras["flags"] == 2
    assert cf.extras["per_view_reprojection_errors"].shape == (13,)
    np.testing.assert_allclose(cf.extras["avg_reprojection_error"], 0.39259098975581364)
    assert cf.extras["extrinsic_parameters"].shape == (13, 6)
    # intrinsics.yml: stereo_calib.cpp's M1/D1 without an image size
    with pytest.raises(ValueError, match="image_width and image_height"):
        load_camera(folder / "intrinsics.yml")
    cam = load_camera(folder / "intrinsics.yml", image_size=(640, 480))
    np.testing.assert_allclose(cam.fx, 534.80326845051309, rtol=1e-15)


# ---------------- ROS


ROS_EXAMPLE = """image_width: 640
image_height: 480
camera_name: 08144361026320a0
camera_matrix:
  rows: 3
  cols: 3
  data: [1168.68, 0, 295.015, 0, 1169.01, 252.247, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-1.04482, 1.59252, -0.0196308, 0.0287906, 0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [1168.68, 0, 295.015, 0, 0, 1169.01, 252.247, 0, 0, 0, 1, 0]
"""  # verbatim: ros-perception/image_common camera_info_manager/tests/test_calibration.yaml


def test_ros_verbatim_example(tmp_path: Path) -> None:
    path = tmp_path / "ost.yaml"
    path.write_text(ROS_EXAMPLE)
    assert detect_format(path) == "ros"
    cf = read_camera_file(path)
    assert cf.model.lens_model == "opencv5" and cf.model.fx == 1168.68 and cf.model.cx == 295.015
    assert cf.extras["camera_name"] == "08144361026320a0"
    assert cf.extras["projection_matrix"].shape == (3, 4)
    # import to camera.yaml keeps the name
    imported = import_camera(path, tmp_path / "camera.yaml")
    again = read_camera_file(tmp_path / "camera.yaml")
    assert again.model == imported.model and again.extras["camera_name"] == "08144361026320a0"
    assert again.extras["imported_format"] == "ros"


def test_ros_writes_plumb_bob_equidistant_and_rational(tmp_path: Path) -> None:
    for key, name, n in [(4, "plumb_bob", 5), (8, "rational_polynomial", 8),
                         ("fisheye", "equidistant", 4)]:  # fmt: skip
        export_camera(tmp_path / "r.yaml", MODELS[key], "ros")
        text = (tmp_path / "r.yaml").read_text()
        assert f"distortion_model: {name}\n" in text
        assert f"distortion_coefficients:\n  rows: 1\n  cols: {n}\n" in text


def test_ros_projection_is_the_alpha0_camera(tmp_path: Path) -> None:
    from camoptics.calibration.undistort import new_camera_matrix

    export_camera(tmp_path / "r.yaml", MODELS[5], "ros")
    P = read_camera_file(tmp_path / "r.yaml").extras["projection_matrix"]
    np.testing.assert_allclose(
        P[:, :3], new_camera_matrix(MODELS[5], 0.0, keep_aspect=False).K, rtol=1e-15
    )
    np.testing.assert_array_equal(P[:, 3], 0.0)


# ---------------- Kalibr


KALIBR_EXAMPLE = """cam0:
  camera_model: pinhole
  intrinsics: [461.629, 460.152, 362.680, 246.049]
  distortion_model: radtan
  distortion_coeffs: [-0.27695497, 0.06712482, 0.00087538, 0.00011556]
  T_cam_imu:
  - [0.01779318, 0.99967549,-0.01822936, 0.07008565]
  - [-0.9998017, 0.01795239, 0.00860714,-0.01771023]
  - [0.00893160, 0.01807260, 0.99979678, 0.00399246]
  - [0.0, 0.0, 0.0, 1.0]
  timeshift_cam_imu: -8.121e-05
  rostopic: /cam0/image_raw
  resolution: [752, 480]
"""  # verbatim: the mrcal-from-kalibr SYNOPSIS (dkogan/mrcal)


def test_kalibr_verbatim_example(tmp_path: Path) -> None:
    path = tmp_path / "camchain.yaml"
    path.write_text(KALIBR_EXAMPLE)
    assert detect_format(path) == "kalibr"
    cf = read_camera_file(path)
    assert cf.model.lens_model == "opencv4" and cf.model.image_size == (752, 480)
    np.testing.assert_array_equal(cf.model.dist, [-0.27695497, 0.06712482, 0.00087538, 0.00011556])
    assert cf.extras["T_cam_imu"].shape == (4, 4) and cf.extras["rostopic"] == "/cam0/image_raw"


def test_kalibr_two_camera_chain(tmp_path: Path) -> None:
    T = np.eye(4)
    T[0, 3] = -0.0836  # the OpenCV stereo pair's baseline (research note 4a), metres
    write_kalibr(tmp_path / "chain.yaml", [MODELS[4], MODELS[4].scaled(1.0)], T_cn_cnm1=[T])
    cams = read_kalibr_camchain(tmp_path / "chain.yaml")
    assert len(cams) == 2 and cams[1].extras["cam_overlaps"] == [0]
    np.testing.assert_array_equal(cams[1].extras["T_cn_cnm1"], T)
    assert load_camera(tmp_path / "chain.yaml", camera=1) == MODELS[4]


# ---------------- COLMAP


COLMAP_EXAMPLE = """# Camera list with one line of data per camera:
#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]
# Number of cameras: 3
1 SIMPLE_PINHOLE 3072 2304 2559.81 1536 1152
2 PINHOLE 3072 2304 2560.56 2560.56 1536 1152
3 SIMPLE_RADIAL 3072 2304 2559.69 1536 1152 -0.0218531
"""  # verbatim: colmap doc/format.rst


def test_colmap_verbatim_example_and_half_pixel(tmp_path: Path) -> None:
    path = tmp_path / "cameras.txt"
    path.write_text(COLMAP_EXAMPLE)
    assert detect_format(path) == "colmap"
    cams = read_colmap_cameras(path)
    assert [c.extras["colmap_model"] for c in cams] == [
        "SIMPLE_PINHOLE",
        "PINHOLE",
        "SIMPLE_RADIAL",
    ]
    # COLMAP's (0.5, 0.5) top-left pixel centre: cx 1536 there is 1535.5 here
    assert cams[0].model.cx == 1535.5 and cams[0].model.cy == 1151.5
    np.testing.assert_array_equal(cams[2].model.dist, [-0.0218531, 0, 0, 0])
    assert load_camera(path, camera_id=2).fx == 2560.56


def test_colmap_writes_shifted_principal_point(tmp_path: Path) -> None:
    export_camera(tmp_path / "cameras.txt", MODELS[4], "colmap")
    line = (tmp_path / "cameras.txt").read_text().splitlines()[-1].split()
    assert line[:4] == ["1", "OPENCV", "640", "480"]
    assert float(line[6]) == 342.37 + 0.5 and float(line[7]) == 235.54 + 0.5
    export_camera(tmp_path / "fe.txt", FE, "colmap")
    assert " OPENCV_FISHEYE 1280 1024 " in (tmp_path / "fe.txt").read_text()


# ---------------- mrcal


MRCAL_EXAMPLE = """{
    'lensmodel':  'LENSMODEL_OPENCV8',

    # intrinsics are fx,fy,cx,cy,distortion0,distortion1,....
    'intrinsics': [ 1761.181055, 1761.250444, 1965.706996, 1087.518797, -0.01266096516, 0.03590794372, -0.0002547045941, 0.0005275929652, 0.01968883397, 0.01482863541, -0.0562239888, 0.0500223357,],

    # extrinsics are rt_fromref
    'extrinsics': [ 2e-2, -3e-1, -1e-2,  1., 2, -3., ],

    'imagersize': [ 4000, 2200 ]
}
"""  # noqa: E501  verbatim: dkogan/mrcal test/data/cam0.opencv8.cameramodel


def test_mrcal_verbatim_example(tmp_path: Path) -> None:
    path = tmp_path / "cam0.opencv8.cameramodel"
    path.write_text(MRCAL_EXAMPLE)
    cf = read_camera_file(path)
    assert cf.model.lens_model == "opencv8" and cf.model.image_size == (4000, 2200)
    assert cf.model.fx == 1761.181055 and cf.model.dist[7] == 0.0500223357
    np.testing.assert_array_equal(cf.extras["rt_cam_ref"], [2e-2, -3e-1, -1e-2, 1.0, 2.0, -3.0])
    # and a file that is not a mrcal model
    (tmp_path / "bad.cameramodel").write_text("{'lensmodel': 'LENSMODEL_CAHVOR', "
                                             "'intrinsics': [1,2,3,4,5,6,7,8,9], "
                                             "'imagersize': [10, 10]}")  # fmt: skip
    with pytest.raises(ValueError, match="LENSMODEL_CAHVOR has no OpenCV equivalent"):
        load_camera(tmp_path / "bad.cameramodel")


def test_json_keeps_extras(tmp_path: Path) -> None:
    save_camera(tmp_path / "c.json", MODELS[5], rms_px=0.25, stddev={"fx": 0.6})
    cf = read_camera_file(tmp_path / "c.json")
    assert cf.model == MODELS[5]
    assert cf.extras["rms_px"] == 0.25 and cf.extras["stddev"] == {"fx": 0.6}
    assert "camoptics_version" in cf.extras
