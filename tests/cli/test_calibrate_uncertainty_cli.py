"""camoptics calibrate: projection_uncertainty_px in --json, --cross-validate, --report (on the
bundled renders)."""

from __future__ import annotations

import json

import pytest

from camoptics import data as camoptics_data


@pytest.mark.slow
def test_calibrate_json_has_uncertainty_cross_validation_and_report(tmp_path, run_cli):
    images = sorted(str(p) for p in camoptics_data.path("calib_sample").glob("view*.png"))
    code, out, _ = run_cli("calibrate", *images, "--board", "chessboard:9x6:25mm", "--no-cache", "--workers", "1",
                           "--json", "--cross-validate", "--report", tmp_path / "report.html",
                           "--out", tmp_path / "camera.yaml")
    assert code == 0
    d = json.loads(out)
    unc = d["projection_uncertainty_px"]
    assert list(unc) == ["center", "top_left", "top_right", "bottom_left", "bottom_right", "grid"]
    assert len(unc["grid"]) == 192 and unc["center"] < unc["top_left"]
    assert set(d["cross_validation"]["projection_diff_px"]) >= {"center", "top_left", "bottom_right"}
    assert d["coverage"]["advice"] and d["report"] == str(tmp_path / "report.html")
    assert (tmp_path / "report.html").read_text().count("data:image/png;base64,") == 7
    # the renders' lens is opencv5 (camoptics.calibration.synthetic.sample_camera): the default model fits
    assert d["model_check"]["verdict"] == "adequate" and d["model_check"]["richer"]["model"] == "opencv8"
    assert "Model check</th><td>adequate" in (tmp_path / "report.html").read_text()
    assert "projection_uncertainty_px" in (tmp_path / "camera.yaml").read_text()


@pytest.mark.shared_data
def test_mrcal_settings_from_the_command_line(run_cli, shared_data):
    """The README's "mrcal settings" figures from the CLI: classic corners with the tutorial's
    11x11 cornerSubPix, no outlier rejection, mrcal's noise estimate. Research notes 4a/4b:
    OpenCV RMS 0.4087 px; mrcal 2.2 OPENCV5 OpenCV-like 0.285 px centre, 21.1 px top-left
    (tolerance 2 %, the rounding of the published figures plus the solver's); mrcal's
    OpenCV-like settings include --skip-regularization: --no-regularize."""
    folder = shared_data("calib", "opencv_samples_left_right")
    images = sorted(str(p) for p in folder.glob("left*.jpg"))
    code, out, _ = run_cli("calibrate", *images, "--board", "chessboard:9x6:25mm", "--no-cache", "--workers", "1",
                           "--json", "--detector", "classic", "--refine", "opencv", "--no-outlier-rejection",
                           "--no-dof-correction", "--no-regularize")
    assert code == 0
    d = json.loads(out)
    assert d["rms_px"] == pytest.approx(0.4087, abs=1e-3)
    assert d["projection_uncertainty_px"]["center"] == pytest.approx(0.285, rel=0.02)
    assert d["projection_uncertainty_px"]["top_left"] == pytest.approx(21.1, rel=0.02)


def test_detector_choice_is_checked(run_cli, tmp_path):
    code, _, err = run_cli("calibrate", tmp_path, "--board", "chessboard:9x6:25mm", "--detector", "fast")
    assert code == 2 and "fast" in err


@pytest.mark.slow
@pytest.mark.shared_data
def test_circular_fisheye_corners_are_outside_the_image_circle(run_cli, shared_data):
    """The dyfcalid ~180 deg fisheye: the corners of the 1280 x 1024 frame are black. They are
    reported as outside the image circle (not "invalid"), the advice does not ask for views
    there, the valid region (uncertainty < 1 px) is given over the image circle, and the lens
    model is adequate (measured: the halves differ 1.4x their predicted sigma)."""
    folder = shared_data("calib", "dyfcalid_fisheye_chessboard")
    images = sorted(str(p) for p in folder.glob("*.jpg"))
    code, out, _ = run_cli("calibrate", *images, "--board", "chessboard:6x7:25mm", "--model", "fisheye",
                           "--no-cache", "--workers", "1", "--json")
    assert code == 0
    d = json.loads(out)
    status = d["valid_region"]["status"]
    for k in ("top_left", "top_right", "bottom_left", "bottom_right"):
        assert status[k].startswith("outside the image circle"), status
    assert status["center"] == "valid"
    assert 470 < d["image_circle"]["radius_px"] < 520
    assert d["valid_region"]["fraction_of_image_circle"] > 0.5
    advice = " ".join(d["coverage"]["advice"])
    assert "corner" not in advice.split("outside the lens's image circle")[-1]
    assert "Add board views covering the top-left corner" not in advice
    assert d["model_check"]["verdict"] == "adequate"
