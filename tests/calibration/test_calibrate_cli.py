"""`camoptics calibrate` and `camoptics board`: JSON keys, one-line errors, named skips."""

from __future__ import annotations

import json
import shutil

import cv2
from click.testing import CliRunner

from camoptics.calibrate import _sample_folder
from camoptics.cli import _register, cli


def _run(args):
    _register()
    return CliRunner().invoke(cli, args)


def test_calibrate_json_has_the_promised_keys(tmp_path):
    folder = _sample_folder()
    out = tmp_path / "camera.yaml"
    r = _run(
        [
            "calibrate",
            str(folder),
            "--board",
            "chessboard:9x6:25mm",
            "--out",
            str(out),
            "--json",
            "--workers",
            "1",
            "--no-cache",
        ]
    )
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    for key in (
        "rms_px",
        "views_used",
        "views_total",
        "outliers",
        "lens_model",
        "image_size",
        "K",
        "dist",
        "stddev",
    ):
        assert key in s
    assert s["image_size"] == [640, 480] and s["views_used"] == s["views_total"] == 14
    assert set(s["stddev"]) >= {"fx", "fy", "cx", "cy", "k1"}
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)  # readable by OpenCV itself
    assert fs.getNode("camera_matrix").mat().shape == (3, 3)
    assert abs(fs.getNode("avg_reprojection_error").real() - s["rms_px"]) < 1e-9


def test_bad_inputs_give_one_line_errors_or_named_skips(tmp_path):
    folder = _sample_folder()
    imgs = sorted(folder.glob("view0[0-4].png"))
    for p in imgs:
        shutil.copy(p, tmp_path / p.name)
    (tmp_path / "broken.png").write_bytes(b"not a png")
    g = cv2.imread(str(imgs[0]), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(tmp_path / "other_size.png"), cv2.resize(g, (800, 600)))
    r = _run(
        [
            "calibrate",
            str(tmp_path),
            "--board",
            "chessboard:9x6:25mm",
            "--json",
            "--workers",
            "1",
            "--no-cache",
        ]
    )
    assert r.exit_code == 1, r.output  # calibrated, but one input failed: exit 1, named
    s = json.loads(r.stdout)
    assert [u["input"].rsplit("/", 1)[-1] for u in s["unreadable"]] == ["broken.png"]
    assert s["skipped"][0]["view"] == "other_size.png" and "800x600" in s["skipped"][0]["reason"]
    # wrong board size: one line naming the size that works
    r = _run(["calibrate", *map(str, imgs), "--board", "chessboard:10x7:25mm", "--no-cache"])
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert "found as chessboard:9x6:25mm" in r.output and r.output.count("\n") == 1
    r = _run(["calibrate", str(tmp_path / "broken.png"), "--board", "chessboard:9x6:25mm"])
    assert r.exit_code == 2 and r.output.startswith("camoptics: error:")
    r = _run(["calibrate", str(imgs[0]), "--board", "chessboard:9x6"])
    assert r.exit_code == 2 and "expected" in r.output


def test_board_command_writes_png_and_pdf(tmp_path):
    for suffix in ("png", "pdf"):
        out = tmp_path / f"board.{suffix}"
        r = _run(
            [
                "board",
                "charuco:5x7:40mm:30mm:DICT_5X5_100",
                "--out",
                str(out),
                "--dpi",
                "100",
                "--json",
            ]
        )
        assert r.exit_code == 0, r.output
        s = json.loads(r.stdout)
        assert s["square_m"] == 0.04 and out.stat().st_size > 1000
