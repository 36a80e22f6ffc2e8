"""``camoptics raw info``, ``camoptics vignetting`` and ``camoptics correct`` end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from camoptics import data as camoptics_data
from camoptics.core.io import read_image, read_json
from tests.conftest import shared_path


@pytest.mark.shared_data
def test_raw_info_json_keys(run_cli) -> None:
    kdc = shared_path("raw", "kodak_dc50_kdc", "RAW_KODAK_DC50.KDC")
    code, out, _ = run_cli("raw", "info", kdc, "--json")
    assert code == 0
    d = json.loads(out)
    assert d["cfa_pattern"] == "GRBG" and d["white_level_dn"] == 16383.0
    assert d["exif"]["exposure_s"] == pytest.approx(0.00435) and d["exif"]["focal_length_m"] == pytest.approx(0.037)
    nef = shared_path("raw", "nikon_uncompressed_nef", "Nikon_uncompressed.nef")
    code, out, _ = run_cli("raw", "info", nef)
    assert code == 0 and "non-cfa" in out and "bit depth" in out


def test_raw_info_bad_file_is_one_line_error(run_cli, tmp_path: Path) -> None:
    bad = tmp_path / "x.dng"
    bad.write_bytes(b"nope")
    code, out, err = run_cli("raw", "info", bad)
    assert code == 2 and out == ""
    assert err.startswith("camoptics: error:") and len(err.strip().splitlines()) == 1


def test_vignetting_then_correct_the_sample(run_cli, tmp_path: Path) -> None:
    root = camoptics_data.path("raw_sample")
    truth = read_json(root / "truth.json")
    flats = sorted(root.glob("flat_*.tif"))
    vfile, plot = tmp_path / "v.json", tmp_path / "profile.png"
    code, out, _ = run_cli("vignetting", *flats, "--camera", root / "camera.json", "--out", vfile,
                           "--plot", plot, "--focal", "4mm", "--json")
    assert code == 0, out
    d = json.loads(out)
    assert d["cos4"] is True and d["focal_length_m"] == pytest.approx(0.004)
    np.testing.assert_allclose(d["k"], truth["k"], atol=0.02)
    assert plot.stat().st_size > 1000
    code, out, _ = run_cli("correct", root / "capture.tif", "--vignetting", vfile, "--camera",
                           root / "camera.json", "--out", tmp_path / "out", "--workers", "1", "--json")
    assert code == 0, out
    d = json.loads(out)
    assert d["written"] == 1 and d["failed"] == 0
    img = read_image(d["outputs"][0])
    valid = img[..., 1] > 0
    assert float(np.abs(img[valid] / truth["card_level"] - 1).max()) < 0.005
    # a re-run with the same settings skips the finished output ...
    code, out, _ = run_cli("correct", root / "capture.tif", "--vignetting", vfile, "--camera",
                           root / "camera.json", "--out", tmp_path / "out", "--workers", "1", "--json")
    assert code == 0 and json.loads(out)["skipped_existing"] == 1
    # ... and one with other settings redoes it, saying why (it used to report the old file)
    code, out, _ = run_cli("correct", root / "capture.tif", "--out", tmp_path / "out", "--json")
    d = json.loads(out)
    assert code == 0 and d["skipped_existing"] == 0 and d["written"] == 1
    assert "settings differ" in d["redone"][0]["reason"] and "camera" in d["redone"][0]["reason"]


def test_correct_rejects_bad_options(run_cli, tmp_path: Path) -> None:
    root = camoptics_data.path("raw_sample")
    code, _, err = run_cli("correct", root / "capture.tif", "--out", tmp_path, "--vignetting", root / "truth.json",
                           "--flat", root / "flat_0.tif")
    assert code == 2 and "either a vignetting model or flat" in err
    code, _, err = run_cli("correct", root / "capture.tif", "--out", tmp_path / "o", "--wb", "grey:1,2")
    assert code == 2 and "failed" in err and "grey:x,y,w,h" in err


def test_demo_step_correct(run_cli, tmp_path: Path) -> None:
    code, out, _ = run_cli("demo", "--only", "correct", "--workdir", tmp_path, "--json")
    assert code == 0
    step = json.loads(out)["steps"]["correct"]
    assert step["vignetting_max_error"] < 0.005 and step["card_max_deviation"] < 0.005
