"""``camoptics rig`` / ``camoptics rectify`` on the bundled rendered rig sample."""

from __future__ import annotations

import json

import pytest


@pytest.fixture(scope="module")
def sample():
    from camoptics import data as camoptics_data

    return camoptics_data.path("rig_sample")


@pytest.mark.slow
def test_rig_json_and_rectify(run_cli, sample, tmp_path):
    out = tmp_path / "rig.yaml"
    code, stdout, err = run_cli(
        "rig", "--camera", sample / "cam0", "--camera", sample / "cam1", "--camera", sample / "cam2",
        "--model", "opencv5", "--model", "opencv5", "--model", "fisheye",
        "--board", "chessboard:9x6:25mm", "--out", out, "--report", tmp_path / "rig.html",
        "--colmap", tmp_path / "colmap", "--workers", "1", "--json", "--board-warp",
        "--no-cache",  # the corner cache would be written beside the bundled images, into data/
    )  # fmt: skip
    assert code == 0, err
    d = json.loads(stdout)
    assert [c["name"] for c in d["cameras"]] == ["cam0", "cam1", "cam2"]
    for c in d["cameras"]:
        assert {"name", "K", "dist", "rms_px", "T_cam_ref", "stddev"} <= set(c)
        assert len(c["T_cam_ref"]) == 4 and len(c["stddev"]["rotation_deg"]) == 3
    truth = json.loads((sample / "truth.json").read_text())
    # cam1 sits 80.1 mm from cam0 in the rendered rig (truth.json)
    import numpy as np

    T1 = np.asarray(truth["cameras"][1]["T_cam_ref"])
    assert d["baselines_m"]["cam0-cam1"] == pytest.approx(np.linalg.norm(T1[:3, 3]), rel=2e-3)
    assert out.is_file() and (tmp_path / "rig.html").is_file()
    # the rendered board is flat: its warp (mm, estimated jointly) is zero within 3 sigma
    w = d["board_warp_mm"]
    assert abs(w["x"]) < 3 * w["x_std"] and abs(w["y"]) < 3 * w["y_std"], w
    assert "board warp" in (tmp_path / "rig.html").read_text()
    assert (tmp_path / "colmap" / "rigs.txt").is_file()

    left = sorted((sample / "cam0").glob("*.png"))[:2]
    right = sorted((sample / "cam1").glob("*.png"))[:2]
    code, stdout, err = run_cli("rectify", "--rig", out, "--pair", "cam0,cam1", *left, *right,
                                "--out", tmp_path / "rect", "--json")  # fmt: skip
    assert code == 0, err
    r = json.loads(stdout)
    assert r["pairs"] >= 1 and len(r["written"]) == 2 * r["pairs"]
    assert r["rectification"]["P2"][0][3] < 0  # Tx = -fx B


def test_bad_input_is_one_line(run_cli, tmp_path):
    code, _, err = run_cli("rig", "--camera", tmp_path / "nothing*.png", "--camera", tmp_path / "x*.png",
                           "--board", "chessboard:9x6:25mm", "--out", tmp_path / "r.yaml")  # fmt: skip
    assert code == 2
    assert "camoptics: error: expected image files for a camera" in err
    code, _, err = run_cli("rig", "--camera", "a", "--board", "chessboard:9x6:25mm", "--out", tmp_path / "r.yaml")
    assert code == 2 and "expected --camera at least twice" in err
    (tmp_path / "rig.yaml").write_text("%YAML:1.0\n---\nfoo: 1\n")
    code, _, err = run_cli("rectify", "--rig", tmp_path / "rig.yaml", "a.png", "b.png", "--out", tmp_path / "o")
    assert code == 2 and "expected a camoptics rig file" in err


@pytest.mark.slow
def test_camera_never_seen_with_the_others_is_named(run_cli, sample, tmp_path):
    """cam0's files renumbered so that none of its frames coincides with cam1's or cam2's."""
    import shutil

    lonely = tmp_path / "cam0"
    lonely.mkdir()
    for p in sorted((sample / "cam0").glob("*.png")):
        shutil.copy(p, lonely / f"frame{int(p.stem[5:]) + 50}.png")
    code, _, err = run_cli(
        "rig", "--camera", lonely, "--camera", sample / "cam1", "--camera", sample / "cam2",
        "--model", "opencv5", "--model", "opencv5", "--model", "fisheye",
        "--board", "chessboard:9x6:25mm", "--out", tmp_path / "rig.yaml", "--workers", "1", "--no-cache",
    )  # fmt: skip
    assert code == 2
    assert "camoptics: error: camera cam0 never sees the board in the same frame as any other" in err
    assert not (tmp_path / "rig.yaml").exists()
