"""``camoptics photometric stereo | integrate`` and the demo step, on the bundled sample."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from camoptics.cli import _register, cli
from tests.conftest import ROOT, shared_path

SAMPLE = ROOT / "data" / "photometric_sample"


@pytest.fixture(scope="module")
def run():
    _register()
    runner = CliRunner()

    def invoke(*args: str):
        return runner.invoke(cli, [str(a) for a in args], catch_exceptions=False)

    return invoke


def test_stereo_on_the_sample_writes_outputs_and_json(run, tmp_path):
    res = run("photometric", "stereo", SAMPLE, "--method", "robust", "--depth",
              "--out", tmp_path, "--json")
    assert res.exit_code == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["pixels_solved"] == 6288 and summary["n_images"] == 12
    # The robust method on the sample measures 0.20 deg (least squares 10.05 deg; the old
    # rank-trimmed "robust" 1.68).
    assert summary["mean_angular_error_deg"] < 0.3
    n = np.load(tmp_path / "normals.npy")
    assert n.dtype == np.float32 and n.shape == (128, 128, 3)
    for name in ("normals.png", "albedo.tiff", "flags.png", "depth.npy", "photometric_stereo.json"):
        assert (tmp_path / name).is_file()
    depth = np.load(tmp_path / "depth.npy")
    truth = np.load(SAMPLE / "height_gt.npy")
    mask = np.isfinite(depth)
    e = (depth - truth)[mask]
    assert np.sqrt(np.mean((e - e.mean()) ** 2)) < 0.6  # pixels; measured 0.389


def test_stereo_from_image_files_with_a_light_file(run, tmp_path):
    files = sorted(SAMPLE.glob("0*.png"))
    res = run("photometric", "stereo", *files, "--lights", SAMPLE / "light_directions.txt",
              "--intensities", SAMPLE / "light_intensities.txt", "--mask", SAMPLE / "mask.png",
              "--truth", SAMPLE / "normal_gt.npy", "--method", "ls", "--out", tmp_path, "--json")
    assert res.exit_code == 0, res.stderr
    assert json.loads(res.stdout)["mean_angular_error_deg"] == pytest.approx(10.05, abs=0.05)


def test_integrate_command(run, tmp_path):
    out = tmp_path / "depth.npy"
    res = run("photometric", "integrate", SAMPLE / "normal_gt.npy", "--mask", SAMPLE / "mask.png",
              "--truth", SAMPLE / "height_gt.npy", "--out", out, "--json")
    assert res.exit_code == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["rmse_px"] < 0.45 and out.is_file()  # measured 0.384 px (steep rim)
    res = run("photometric", "integrate", SAMPLE / "normal_gt.npy", "--method", "fft",
              "--spacing", "0.1mm", "--out", out, "--json")
    assert res.exit_code == 0 and "height_range_m" in json.loads(res.stdout)


@pytest.mark.parametrize(
    ("lights", "n_images", "message"),
    [
        ("0 0 1\n0.6 0 0.8\n", 2, "at least 3 lights, got 2"),
        ("0 0 1\n0.6 0 0.8\n-0.6 0 0.8\n", 3, "coplanar: S^T S is singular (condition number"),
    ],
)
def test_bad_lights_are_one_line_errors(run, tmp_path, lights, n_images, message):
    (tmp_path / "l.txt").write_text(lights)
    files = sorted(SAMPLE.glob("0*.png"))[:n_images]
    res = run("photometric", "stereo", *files, "--lights", tmp_path / "l.txt", "--out", tmp_path / "out")
    assert res.exit_code == 2
    assert message in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_images_of_different_sizes(run, tmp_path):
    from camoptics.core.io import write_image

    write_image(tmp_path / "odd.png", np.zeros((10, 12, 3), np.uint16))
    files = [*sorted(SAMPLE.glob("0*.png"))[:3], tmp_path / "odd.png"]
    (tmp_path / "l.txt").write_text("0 0 1\n0.6 0 0.8\n0 0.6 0.8\n0.5 0.5 0.7\n")
    res = run("photometric", "stereo", *files, "--lights", tmp_path / "l.txt", "--out", tmp_path / "out")
    assert res.exit_code == 2 and "different sizes" in res.stderr


def test_demo_step(tmp_path):
    from camoptics.photometric import DEMO_STEPS

    lines: list[str] = []
    step = DEMO_STEPS[0]
    assert step.order == 60
    out = step.run(tmp_path, lines.append)
    assert out["robust_mean_angular_error_deg"] < 2.5 < out["ls_mean_angular_error_deg"]
    assert out["height_rmse_px"] < 0.6
    json.dumps(out)
    assert any("angular error" in line for line in lines)


@pytest.mark.shared_data
def test_chrome_sphere_option_on_uw_images(run, tmp_path):
    root = shared_path("photometric", "uw_psmimages")
    res = run("photometric", "stereo", root / "gray", "--chrome-sphere", root / "chrome",
              "--mask", root / "gray" / "gray.mask.png", "--out", tmp_path, "--json")
    assert res.exit_code == 0, res.stderr
    assert json.loads(res.stdout)["pixels_solved"] > 1000
    lights = np.loadtxt(tmp_path / "light_directions.txt")
    from camoptics.radiometry.photometric.lights import read_lights

    ref = read_lights(root / "lights.txt")
    assert np.degrees(np.arccos(np.clip(np.sum(lights * ref, axis=1), -1, 1))).mean() < 3.5


def test_lookup_with_a_rendered_calibration_sphere(run, tmp_path):
    # A sphere of the sample's material under the sample's lights (camoptics.radiometry.photometric.render),
    # written as a DiLiGenT folder: Woodham's table then inverts the vase by lookup.
    from camoptics.radiometry.photometric.io import read_diligent
    from camoptics.radiometry.photometric.render import render, sphere_scene, write_diligent
    from camoptics.radiometry.photometric.sample import SAMPLE as PARAMS

    ds = read_diligent(SAMPLE)
    ren = render(sphere_scene(160), ds.lights, None, PARAMS["reflectance"],
                 rho_s=PARAMS["rho_s"], sigma=PARAMS["sigma"])
    write_diligent(tmp_path / "sphere", ren, peak=float(ren.images.max()))
    res = run("photometric", "stereo", SAMPLE, "--method", "lookup", "--calibration-sphere",
              tmp_path / "sphere", "--out", tmp_path / "out", "--json")
    assert res.exit_code == 0, res.stderr
    # Measured 0.50 deg (table spacing of a 160 px sphere; noise); least squares 9.96.
    assert json.loads(res.stdout)["mean_angular_error_deg"] < 1.0
    res = run("photometric", "stereo", SAMPLE, "--method", "lookup", "--out", tmp_path / "o2")
    assert res.exit_code == 2 and "--calibration-sphere" in res.stderr


@pytest.mark.shared_data
def test_uw_folder_is_read_as_published(run, tmp_path):
    # Issue 18: the UW buddha folder failed ("expected 13 light directions"): buddha.albedo.png
    # (an earlier solution's output) was read as a 13th image. lights.txt is in the parent.
    root = shared_path("photometric", "uw_psmimages")
    res = run("photometric", "stereo", root / "buddha", "--out", tmp_path, "--json")
    assert res.exit_code == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["n_images"] == 12 and "uw layout" in summary["input"]
    assert summary["pixels_solved"] > 30000


def test_plain_folder_with_normals_gt_and_estimated_intensities(run, tmp_path):
    # A rendered folder as plain files (no filenames.txt), truth named normals_gt.npy, lamps
    # differing 2x and not given: a warning without --estimate-intensities, the estimate with it.
    from camoptics.radiometry.photometric.render import render, vase_scene
    from camoptics.radiometry.photometric.sample import sample_lights

    lights = sample_lights(12)
    e = np.linspace(1.0, 2.0, 12)
    ren = render(vase_scene(64), lights, e, "lambertian", albedo=0.4)
    folder = tmp_path / "obj"
    folder.mkdir()
    from camoptics.core.io import write_image

    for j, img in enumerate(ren.images):
        write_image(folder / f"img_{j:02d}.png", np.round(img / ren.images.max() * 65535)
                    .astype(np.uint16))
    write_image(folder / "mask.png", np.where(ren.mask, 255, 0).astype(np.uint8))
    np.save(folder / "normals_gt.npy", ren.normals)
    np.savetxt(folder / "light_directions.txt", lights)
    res = run("photometric", "stereo", folder, "--out", tmp_path / "a", "--json")
    assert res.exit_code == 0, res.stderr
    plain = json.loads(res.stdout)
    assert "unequal lamps" in res.stderr and plain["warnings"]
    assert plain["mean_angular_error_deg"] > 5  # the truth was found; equal lamps assumed
    res = run("photometric", "stereo", folder, "--estimate-intensities", "--depth",
              "--integrate-method", "bini", "--out", tmp_path / "b", "--json")
    assert res.exit_code == 0, res.stderr
    est = json.loads(res.stdout)
    assert est["mean_angular_error_deg"] < 0.5 and "warnings" not in est
    strengths = np.loadtxt(tmp_path / "b" / "light_intensities.txt")
    np.testing.assert_allclose(strengths / strengths[0], e / e[0], rtol=0.01)
    assert np.isfinite(np.load(tmp_path / "b" / "depth.npy")[ren.mask]).all()
