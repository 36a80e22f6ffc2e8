"""``camoptics response`` / ``camoptics hdr`` on the bundled sample bracket."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from camoptics import data as camoptics_data
from camoptics.cli import _register, cli
from camoptics.radiometry.hdr import read_hdr


@pytest.fixture(scope="module")
def runner() -> CliRunner:
    _register()
    return CliRunner()


def sample() -> tuple[list[str], str]:
    folder = camoptics_data.path("response_sample")
    return sorted(str(p) for p in folder.glob("bracket_*.png")), str(folder / "times.txt")


def test_response_json_and_plot(runner: CliRunner, tmp_path: Path) -> None:
    imgs, times = sample()
    out, plot = tmp_path / "response.json", tmp_path / "curve.png"
    res = runner.invoke(
        cli, ["response", *imgs, "--times", times, "--out", str(out), "--plot", str(plot), "--json"]
    )
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["method"] == "debevec1997" and summary["monotone"] is True
    assert summary["exposure_times_s"] == pytest.approx([1 / 250, 1 / 60, 1 / 15, 1 / 4, 1.0])
    assert out.is_file() and plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # against the truth written with the sample: within 1 % RMS ln over codes 10..245
    truth = np.asarray(
        json.loads((Path(times).parent / "true_response.json").read_text())["inverse_response"]
    )
    inv = np.asarray(json.loads(out.read_text())["inverse_response"])
    d = np.log(inv[10:246]) - np.log(truth[10:246])[:, None]
    d -= d.mean(axis=0)
    assert np.sqrt((d**2).mean(axis=0)).max() < 0.01


@pytest.mark.parametrize("method", ["robertson", "mitsunaga", "mitsunaga --refine-times"])
def test_response_other_methods(runner: CliRunner, tmp_path: Path, method: str) -> None:
    imgs, times = sample()
    res = runner.invoke(
        cli,
        [
            "response",
            *imgs,
            "--times",
            times,
            "--method",
            *method.split(),
            "--out",
            str(tmp_path / "r.json"),
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["method"].startswith(method.split()[0])
    if "refine" in method:
        assert len(summary["refined_exposure_times_s"]) == 5


def test_hdr_command(runner: CliRunner, tmp_path: Path) -> None:
    imgs, times = sample()
    rj = tmp_path / "response.json"
    runner.invoke(cli, ["response", *imgs, "--times", times, "--out", str(rj)])
    out = tmp_path / "scene.hdr"
    res = runner.invoke(
        cli, ["hdr", *imgs, "--times", times, "--response", str(rj), "--out", str(out), "--json"]
    )
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["response"] == "debevec1997" and summary["dynamic_range_stops"] > 8
    E = read_hdr(out)
    assert E.shape == (160, 240, 3) and np.isfinite(E).all()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["response", "{img0}", "--times", "{times}", "--out", "{tmp}/r.json"],
            "at least 2 images, got 1",
        ),
        (["response", "{img0}", "{img1}", "--out", "{tmp}/r.json"], "no EXIF ExposureTime"),
        (
            ["hdr", "{img0}", "{img1}", "--times", "{times}", "--out", "{tmp}/s.hdr"],
            "expected --response",
        ),
        (
            ["hdr", "{img0}", "{img1}", "--times", "{times}", "--linear", "--out", "{tmp}/s.png"],
            r"\.exr, \.hdr or \.tif",
        ),
    ],
)
def test_bad_input_exit_2_one_line(
    runner: CliRunner, tmp_path: Path, args: list[str], message: str
) -> None:
    imgs, times = sample()
    fmt = {"img0": imgs[0], "img1": imgs[1], "times": times, "tmp": str(tmp_path)}
    res = runner.invoke(cli, [a.format(**fmt) for a in args])
    assert res.exit_code == 2
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("camoptics: error:")
    import re

    assert re.search(message, err[0]), err[0]


def test_demo_step(tmp_path: Path) -> None:
    from camoptics.response import DEMO_STEPS

    step = DEMO_STEPS[0]
    assert step.order == 40 and step.title == "fit a response curve"
    lines: list[str] = []
    out = step.run(tmp_path, lines.append)
    assert max(out["debevec1997"]["rms_ln_error"]) < 0.01
    assert (tmp_path / "scene.hdr").is_file() and any("debevec1997" in ln for ln in lines)


def test_response_16_bit_tiff_bracket(runner: CliRunner, tmp_path: Path) -> None:
    # 16-bit TIFFs keep their depth through camoptics.core.io.read_image; binned to 1024 levels
    from camoptics.core.io import write_image
    from camoptics.radiometry.synthetic import RESPONSES, render_bracket, synthetic_scene

    times = [1 / 64, 1 / 16, 1 / 4, 1.0]
    imgs = render_bracket(
        synthetic_scene((60, 90), seed=2), times, RESPONSES["srgb"](), bits=16, seed=2
    )
    paths = [str(write_image(tmp_path / f"b{k}.tif", im)) for k, im in enumerate(imgs)]
    (tmp_path / "t.txt").write_text("\n".join(["1/64", "1/16", "1/4", "1"]) + "\n")
    res = runner.invoke(
        cli,
        [
            "response",
            *paths,
            "--times",
            str(tmp_path / "t.txt"),
            "--out",
            str(tmp_path / "r.json"),
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert s["bit_depth"] == 16 and s["levels"] == 1024 and s["monotone"] is True


def test_hdr_on_raw_dngs_writes_exr(runner: CliRunner, tmp_path: Path) -> None:
    # a rendered raw bracket written as DNGs (with EXIF ExposureTime): merged from linear raw
    # values with noise-optimal weights, no response; the EXR reads back through OpenEXR
    import OpenEXR

    from camoptics.radiometry.synthetic import render_bracket, synthetic_scene
    from tests.radiometry.test_dng import _write_dng

    scene = synthetic_scene((32, 48), dynamic_range_stops=8.0, channels=1, seed=3)[..., 0]
    times = [(1, 64), (1, 16), (1, 4)]
    t = [a / b for a, b in times]
    black, white = 256, 16383
    mosaics = render_bracket(scene, t, None, bits=14, noise=None, exposure_scale=4.0)
    paths = []
    for k, (m, (num, den)) in enumerate(zip(mosaics, times, strict=True)):
        codes = black + np.rint(m.astype(np.float64) / 16383 * (white - black)).astype(np.uint16)
        paths.append(str(_write_dng(
            tmp_path / f"f{k}.dng", codes, black=(black,) * 4, white=white, active=None,
            extra=[(33434, 5, 1, (num, den), True)],
        )))
    out = tmp_path / "scene.exr"
    res = runner.invoke(cli, ["hdr", *paths, "--out", str(out), "--exr-type", "float", "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["weighting"] == "noise" and summary["raw"]["exposure_source"] == "EXIF ExposureTime"
    assert summary["raw"]["exposure_times_s"] == pytest.approx(t)
    E = np.asarray(OpenEXR.File(str(out)).channels()["RGB"].pixels)
    assert E.dtype == np.float32 and E.shape == (16, 24, 3)  # half-size: one pixel per quad
    # one flat-field scene per CFA quad: merged radiance proportional to the truth's quad mean
    truth = scene.reshape(16, 2, 24, 2).mean(axis=(1, 3))
    ratio = E[..., 1] / truth
    assert np.std(np.log(ratio)) < 0.02
