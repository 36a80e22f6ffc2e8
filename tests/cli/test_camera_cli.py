"""``camoptics undistort``, ``export``, ``import``: outputs, JSON keys, resume, one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from camoptics.calibration.formats import load_camera, save_camera
from camoptics.calibration.models import CameraModel
from camoptics.core.io import read_image, write_image

CAM = CameraModel(
    (160, 120),
    [[134.0, 0, 85.6], [0, 134.0, 58.9], [0, 0, 1]],
    [-0.2651, -0.0467, 0.0018, -0.0003, 0.2523],
)


def _run(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    from camoptics.cli import main

    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in args])
    cap = capsys.readouterr()
    code = exc.value.code
    return (0 if code is None else int(code)), cap.out, cap.err


@pytest.fixture
def setup(tmp_path: Path) -> tuple[Path, list[Path]]:
    cam = save_camera(tmp_path / "camera.yaml", CAM)
    rng = np.random.default_rng(0)
    imgs = []
    for i, (dtype, ext) in enumerate(
        [(np.uint8, ".png"), (np.uint16, ".tif"), (np.float32, ".tif")]
    ):
        a = (rng.random((120, 160, 3)) * (255 if dtype == np.uint8 else 60000)).astype(dtype)
        imgs.append(write_image(tmp_path / "in" / f"img{i}{ext}", a))
    return cam, imgs


def test_undistort_batch_json_and_resume(capsys, tmp_path, setup) -> None:
    cam, imgs = setup
    out = tmp_path / "out"
    code, stdout, err = _run(
        capsys, "undistort", *imgs, "--camera", cam, "--out", out, "--workers", 1, "--json"
    )
    assert code == 0, err
    s = json.loads(stdout)
    assert s["written"] == 3 and s["inputs"] == 3 and s["failed"] == []
    for src in imgs:
        got = read_image(out / src.name)
        assert got.dtype == read_image(src).dtype and got.shape == (120, 160, 3)
    new = load_camera(out / "undistorted_camera.yaml")
    np.testing.assert_allclose(new.K, s["K_new"], rtol=0, atol=1e-12)
    assert not np.any(new.dist)
    # second run resumes: nothing to do
    code, stdout, _ = _run(capsys, "undistort", *imgs, "--camera", cam, "--out", out, "--json")
    assert code == 0 and json.loads(stdout)["skipped_existing"] == 3


def test_undistort_names_a_bad_input_and_keeps_going(capsys, tmp_path, setup) -> None:
    cam, imgs = setup
    bad = tmp_path / "in" / "broken.png"
    bad.write_bytes(b"not an image")
    small = write_image(tmp_path / "in" / "small.png", np.zeros((60, 80), np.uint8))
    code, stdout, _err = _run(
        capsys,
        "undistort",
        imgs[0],
        bad,
        small,
        "--camera",
        cam,
        "--out",
        tmp_path / "o",
        "--workers",
        1,
        "--json",
    )
    s = json.loads(stdout)
    assert code == 1 and s["written"] == 1  # some items failed: exit 1, each named
    errors = {Path(f["input"]).name: f["error"] for f in s["failed"]}
    assert "cannot decode" in errors["broken.png"]
    assert "80x60 px but the camera was calibrated at 160x120" in errors["small.png"]


def test_undistort_never_overwrites_inputs(capsys, tmp_path, setup) -> None:
    cam, imgs = setup
    code, _, err = _run(capsys, "undistort", imgs[0], "--camera", cam, "--out", imgs[0].parent)
    assert code == 2 and "contains the input" in err and "Traceback" not in err


def test_export_import_cycle(capsys, tmp_path, setup) -> None:
    cam, _ = setup
    for fmt, name in [
        ("ros", "ost.yaml"),
        ("colmap", "cameras.txt"),
        ("mrcal", "c.cameramodel"),
        ("json", "c.json"),
        ("opencv", "copy.yaml"),
    ]:
        code, stdout, err = _run(
            capsys, "export", cam, "--to", fmt, "--out", tmp_path / name, "--json"
        )
        assert code == 0, err
        s = json.loads(stdout)
        assert s["format"] == fmt and s["lens_model"] == "opencv5"
        assert s["image_size"] == [160, 120]
        code, stdout, err = _run(
            capsys, "import", tmp_path / name, "--out", tmp_path / f"{name}.yaml", "--json"
        )
        assert code == 0, err
        back = load_camera(tmp_path / f"{name}.yaml")
        pts = np.array([[0.1, -0.2, 1.0], [0.3, 0.2, 1.5]])
        np.testing.assert_allclose(back.project(pts), CAM.project(pts), atol=1e-9)


def test_export_refusal_is_one_line(capsys, tmp_path, setup) -> None:
    cam, _ = setup
    code, _, err = _run(capsys, "export", cam, "--to", "kalibr", "--out", tmp_path / "k.yaml")
    assert code == 2
    assert err.strip().splitlines() == [
        "camoptics: error: cannot export this opencv5 camera to Kalibr: Kalibr's radtan has only "
        "k1, k2, p1, p2 and k3 are non-zero (re-calibrate with --model opencv4 for Kalibr)"
    ]
    code, _, err = _run(capsys, "import", tmp_path / "missing.yaml", "--out", tmp_path / "x.yaml")
    assert code == 2 and "not found" in err


def test_demo_step(tmp_path) -> None:
    from camoptics.undistort import DEMO_STEPS

    lines: list[str] = []
    res = DEMO_STEPS[0].run(tmp_path, lines.append)
    assert res["sag_before_px"] > 5 and res["sag_after_px"] < 1e-6
    assert res["rational_covers_image"] is False
