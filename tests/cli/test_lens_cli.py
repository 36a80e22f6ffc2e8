"""``camoptics lens ...``: the JSON keys later checks read, units, and one-line errors."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest


def _json(run_cli, *args):
    code, out, err = run_cli("lens", *args, "--json")
    assert code == 0, err
    return json.loads(out)


def test_dof_keys_and_values(run_cli):
    # ecosystem.md R13: 50 mm f/8 at 3 m, c = 0.03 mm: 2337.9 / 4185.3 / 1847.4 mm, H = 10466.7 mm.
    d = _json(run_cli, "dof", "--focal", "50mm", "--f-number", "8", "--distance", "3m", "--coc", "0.03mm")
    assert d["hyperfocal_m"] == pytest.approx(10.4667, abs=1e-4)
    assert (d["near_m"], d["far_m"], d["dof_m"]) == pytest.approx((2.3379, 4.1853, 1.8474), abs=1e-4)
    far = _json(run_cli, "dof", "--focal", "50mm", "--f-number", "8", "--distance", "30m", "--sensor", "full-frame")
    assert far["far_m"] is None and far["dof_m"] is None
    assert far["coc_m"] == pytest.approx(43.2666e-3 / 1500, rel=1e-4)
    approx = _json(run_cli, "dof", "-f", "50mm", "-N", "8", "-s", "3m", "--coc", "0.03mm", "--approximate")
    assert approx["near_m"] == pytest.approx(2.3292, abs=1e-4)


def test_hyperfocal_blur_thin_fov(run_cli):
    h = _json(run_cli, "hyperfocal", "--focal", "50mm", "--f-number", "8", "--coc", "0.03mm")
    assert (h["hyperfocal_m"], h["near_m"]) == pytest.approx((10.4667, 5.2333), abs=1e-4)  # R1
    b = _json(run_cli, "blur", "--focal", "50mm", "--f-number", "8", "--focus", "3m", "--object", "2m",
              "--pixel-pitch", "4um")
    assert b["blur_diameter_m"] > 0 and b["blur_px"] == pytest.approx(b["blur_diameter_m"] / 4e-6)
    beyond = _json(run_cli, "blur", "--focal", "50mm", "--f-number", "8", "--focus", "3m", "--object", "5m")
    assert beyond["blur_diameter_m"] < 0 and "blur_px" not in beyond
    t = _json(run_cli, "thin", "--focal", "50mm", "--object", "3m")
    assert (t["image_distance_m"], t["magnification"]) == pytest.approx((0.050847, 0.016949), abs=1e-6)  # R23
    f = _json(run_cli, "fov", "--focal", "50mm", "--sensor", "36x24mm")
    assert (f["horizontal_deg"], f["vertical_deg"], f["diagonal_deg"]) == pytest.approx((39.6, 27.0, 46.8), abs=0.05)
    assert f["crop_factor"] == pytest.approx(1.0)


def test_pinhole_airy_vanishing_ev(run_cli):
    p = _json(run_cli, "pinhole", "--focal", "100mm", "--wavelength", "550nm", "--rule", "airy")
    assert p["diameter_m"] == pytest.approx(0.366e-3, abs=1e-6)  # R15
    a = _json(run_cli, "airy", "--f-number", "8", "--wavelength", "550nm")
    assert a["airy_diameter_m"] == pytest.approx(2.44 * 550e-9 * 8)
    v = _json(run_cli, "vanishing", "--focal", "50mm", "--direction", "1,2,4")
    assert (v["x_m"], v["y_m"]) == pytest.approx((0.0125, 0.025))
    e = _json(run_cli, "ev", "--f-number", "8", "--time", "1/250", "--iso", "400")
    assert e["ev100"] == pytest.approx(11.9657842, abs=1e-7)  # R20, colour-hdri
    assert e["ev"] == pytest.approx(13.9657842, abs=1e-7)


def test_extra_calculators(run_cli):
    s = _json(run_cli, "sharpest", "--focal", "50mm", "--near", "2m", "--far", "5m", "--coc", "0.03mm")
    assert s["focus_m"] == pytest.approx(2 * 2 * 5 / 7) and s["f_number"] > 0 and s["f_number_for_coc"] > 0
    t = _json(run_cli, "two-lens", "--f1", "100mm", "--f2", "-50mm", "--separation", "60mm", "--object", "1000m")
    # telephoto of effective focal length F = 500 mm, back focal distance 200 mm: a 1 km object
    # focuses F^2 / o = 0.25 mm behind the back focal point (Newton's equation)
    assert t["image_distance_m"] == pytest.approx(0.2 + 0.5**2 / 1000, rel=1e-4)
    k = _json(run_cli, "scheimpflug", "--focal", "90mm", "--tilt", "3deg", "--focus", "5m")
    assert k["hinge_distance_m"] == pytest.approx(1.7197, abs=1e-4)
    sensors = _json(run_cli, "sensors")
    assert any(f["name"] == "full-frame" for f in sensors["formats"])


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["dof", "--focal", "50furlong", "--f-number", "8", "--distance", "3m"], "unknown length unit 'furlong'"),
        (["dof", "--focal", "50mm", "--f-number", "0", "--distance", "3m"], "f-number must be a positive"),
        (["dof", "--focal", "-50mm", "--f-number", "8", "--distance", "3m"], "focal length must be a positive"),
        (["thin", "--focal", "50mm", "--object", "40mm"], "must be greater than the focal length"),
        (["dof", "--f-number", "8", "--distance", "3m"], "Missing option '--focal'"),
        (["dof", "--focal", "50", "--f-number", "8", "--distance", "3m"], "bare number"),
        (["fov", "--focal", "50mm", "--sensor", "potato"], "unknown sensor format 'potato'"),
        (["dof", "--focal", "50mm", "-N", "8", "-s", "3m", "--coc", "0.03mm", "--sensor", "ff"], "not both"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(run_cli, args, message):
    code, out, err = run_cli("lens", *args)
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("camoptics: error: ") and message in lines[0], err


def test_console_entry_point_runs_as_a_module():
    # The real process boundary: `python -m camoptics` (the console script calls the same main).
    proc = subprocess.run(
        [sys.executable, "-m", "camoptics", "lens", "dof", "--focal", "50mm", "--f-number", "8", "--distance", "3m",
         "--json"], capture_output=True, text=True, check=False, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    from camoptics.optics import depth_of_field, sensor_format

    expected = depth_of_field(0.05, 8, 3.0, sensor_format("full-frame").coc).near  # default CoC: d/1500
    assert json.loads(proc.stdout)["near_m"] == pytest.approx(expected, rel=1e-12)
    bad = subprocess.run([sys.executable, "-m", "camoptics", "lens", "dof", "--focal", "x"], capture_output=True,
                         text=True, check=False, timeout=120)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


def test_demo_runs_the_lens_step(run_cli, tmp_path):
    code, out, err = run_cli("demo", "--only", "lens", "--workdir", str(tmp_path), "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["steps"]["lens"]["checks"] >= 5
    assert (tmp_path / "lens" / "lens.json").exists()
    code, _, err = run_cli("demo", "--only", "nonsense")
    assert code == 2 and "unknown demo step" in err


# ------------------------------------------------------------------------------------------
# lens info, --from, --camera, --lens (issue 22)


def _lensfun():
    return pytest.importorskip("lensfunpy", reason="lensfunpy not installed (optional extra 'lensfun')")


def test_lens_info_on_the_frobisher_jpegs_and_every_raw(run_cli, shared_data):
    _lensfun()
    photos = sorted(shared_data("hdr", "frobisher_001").glob("*.jpg"))
    raws = sorted(p for p in shared_data("raw").glob("*/*") if p.suffix.lower() in (".dng", ".kdc", ".nef"))
    code, out, err = run_cli("lens", "info", *photos, *raws, "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["failed"] == [] and len(d["photos"]) == len(photos) + len(raws) == 7
    for p in d["photos"]:
        assert set(p["figures"]) >= {"angle_of_view", "hyperfocal", "depth_of_field", "airy_disk", "ev", "ev100"}
        for fig in p["figures"].values():  # each figure names the source of every input it needs
            assert all(isinstance(src, str) and src for src in fig["inputs"].values())
    first = d["photos"][0]
    assert first["figures"]["hyperfocal"]["inputs"]["focal_length"] == "EXIF FocalLength"
    assert first["figures"]["hyperfocal"]["inputs"]["sensor"].startswith("Lensfun crop factor 1.000")
    # the human table: one row per photo, the known-bad colorchart EXIF said in one line each
    code, out, err = run_cli("lens", "info", *photos, *raws)
    assert code == 0
    for p in (*photos, *raws):
        assert p.name in out  # the table is the result: stdout
    assert "colorchart.dng: EXIF FocalLength is 0: the camera did not know it" in err  # notes: stderr


def test_lens_info_one_photo_names_its_sources(run_cli, shared_data):
    _lensfun()
    jpg = shared_data("hdr", "frobisher_001", "IMG_2600.jpg")
    code, out, err = run_cli("lens", "info", jpg)
    assert code == 0, err
    for text in ("16 mm (EXIF FocalLength)", "f/8 (EXIF FNumber)", "1/8 s (EXIF ExposureTime)",
                 "Lensfun: Canon EOS 5D Mark II", "not computed: focus distance missing", "EV100"):
        assert text in " ".join(out.split()), text
    # --focus fills the missing distance: the depth of field is computed, the source says so
    code, out, err = run_cli("lens", "info", jpg, "--focus", "2m", "--json")
    dof = json.loads(out)["photos"][0]["figures"]["depth_of_field"]
    assert dof["missing"] is None and dof["inputs"]["focus_distance"] == "option: focus distance"
    assert dof["near_m"] < 2 and dof["far_m"] is None  # 2 m is beyond H = 1.125 m


def test_lens_info_without_exif_is_one_line_exit_2(run_cli, tmp_path):
    from PIL import Image

    Image.new("RGB", (8, 8)).save(tmp_path / "plain.png")
    code, out, err = run_cli("lens", "info", tmp_path / "plain.png")
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "no EXIF metadata: expected the tags Make, Model, FocalLength" in lines[0]
    # in a batch the good photos still print; the bad one is named at the end, exit 1 (some failed)
    Image.new("RGB", (8, 8)).save(tmp_path / "ok.jpg", exif=_exif(FocalLength=50.0))
    code, out, err = run_cli("lens", "info", tmp_path / "ok.jpg", tmp_path / "plain.png", "--json")
    assert code == 1
    d = json.loads(out)
    assert len(d["photos"]) == 1 and d["failed"][0]["path"].endswith("plain.png")
    assert err.strip().splitlines()[-1].startswith("camoptics: error: 1 of 2 photos could not be read")


def _exif(**tags):
    from PIL import Image

    exif = Image.Exif()
    codes = {"FocalLength": 0x920A, "FNumber": 0x829D, "ExposureTime": 0x829A, "ISO": 0x8827,
             "SubjectDistance": 0x9206, "LensModel": 0xA434}
    exif[0x010F], exif[0x0110] = "Canon", "Canon EOS 5D Mark II"
    for k, v in tags.items():
        exif.get_ifd(0x8769)[codes[k]] = v
    return exif


def test_from_photo_gives_the_defaults_and_options_override(run_cli, tmp_path):
    _lensfun()
    from PIL import Image

    p = tmp_path / "shot.jpg"
    Image.new("RGB", (300, 200)).save(p, exif=_exif(FocalLength=50.0, FNumber=8.0, ExposureTime=0.004, ISO=400,
                                                    SubjectDistance=3.0))
    d = _json(run_cli, "dof", "--from", p)
    assert (d["focal_m"], d["f_number"], d["distance_m"]) == pytest.approx((0.05, 8.0, 3.0))
    assert d["sources"]["focal_m"] == "shot.jpg: EXIF FocalLength" and "Lensfun" in d["sources"]["sensor"]
    from camoptics.optics import depth_of_field

    w, h = 0.036, 0.024  # Lensfun's crop 1.0 for the 5D Mark II with the image's 3:2
    assert d["near_m"] == pytest.approx(depth_of_field(0.05, 8, 3.0, math.hypot(w, h) / 1500).near, rel=1e-9)
    over = _json(run_cli, "dof", "--from", p, "--f-number", "11", "--coc", "0.03mm")
    assert over["f_number"] == 11 and "f_number" not in over["sources"] and over["coc_m"] == pytest.approx(3e-5)
    e = _json(run_cli, "ev", "--from", p)
    assert e["ev100"] == pytest.approx(11.9657842, abs=1e-7)  # R20: f/8, 1/250 s, ISO 400
    assert _json(run_cli, "fov", "--from", p)["horizontal_deg"] == pytest.approx(
        math.degrees(2 * math.atan(0.036 / (2 * 0.05 * 3.0 / (3.0 - 0.05)))), rel=1e-6)
    for cmd, extra in (("hyperfocal", []), ("blur", ["--object", "2m"]), ("thin", []), ("pinhole", []),
                       ("airy", []), ("sharpest", ["--near", "2m", "--far", "5m"]),
                       ("vanishing", ["--direction", "1,0,2"]), ("scheimpflug", ["--tilt", "3deg"]),
                       ("two-lens", ["--f1", "100mm", "--f2", "-50mm", "--separation", "60mm"])):
        got = _json(run_cli, cmd, "--from", p, *extra)
        assert got["sources"], cmd
    airy_ = _json(run_cli, "airy", "--from", p)
    assert airy_["pixel_pitch_m"] == pytest.approx(0.036 / 300, rel=1e-3)  # sensor width / 300 px


def test_from_photo_missing_field_is_one_line(run_cli, tmp_path):
    from PIL import Image

    p = tmp_path / "nodist.jpg"
    Image.new("RGB", (30, 20)).save(p, exif=_exif(FocalLength=50.0, FNumber=8.0))
    code, out, err = run_cli("lens", "dof", "--from", p)
    assert code == 2 and out == ""
    assert err.strip() == ("camoptics: error: Missing option '--distance': nodist.jpg gives none "
                           "(not recorded in its EXIF)")


def test_camera_option_resolves_and_refuses(run_cli):
    _lensfun()
    d = _json(run_cli, "hyperfocal", "--focal", "50mm", "--f-number", "8", "--camera", "Nikon D850")
    assert d["coc_m"] == pytest.approx(math.hypot(36, 24) / 1500 * 1e-3, rel=1e-6)  # Lensfun crop 1.0, 3:2
    aps = _json(run_cli, "fov", "--focal", "50mm", "--camera", "Canon EOS Kiss X4")
    assert aps["crop_factor"] == pytest.approx(1.613, abs=1e-3)
    code, out, err = run_cli("lens", "dof", "--focal", "50mm", "-N", "8", "-s", "3m", "--camera", "Nikon D8500")
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "camera 'Nikon D8500' is not in Lensfun's database" in lines[0]
    assert "'Nikon D850'" in lines[0]
    code, _, err = run_cli("lens", "info", "x.jpg", "--camera", "Nikon D8500")
    assert code == 2 and "'Nikon D850'" in err  # refused before any photo is read


def test_lens_option_warns_outside_the_lens_limits(run_cli):
    _lensfun()
    code, out, err = run_cli("lens", "dof", "--focal", "18mm", "-N", "2.8", "-s", "3m", "--camera",
                             "Canon EOS 5D Mark II", "--lens", "EF 24-105mm f/4L IS USM", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert len(d["warnings"]) == 2 and "outside" in d["warnings"][0] and "wider" in d["warnings"][1]
    assert err.count("camoptics: warning:") == 2
    code, out, err = run_cli("lens", "dof", "--focal", "50mm", "-N", "8", "-s", "3m", "--lens", "EF 50mm")
    assert code == 2 and "--lens needs the camera body" in err
