"""camoptics compare: JSON keys in SI/px, the plot, one-line errors."""

from __future__ import annotations

import json
import math

import numpy as np

from camoptics.calibration.formats import save_camera
from camoptics.calibration.models import CameraModel


def _models(tmp_path):
    a = CameraModel.pinhole((640, 480), 600.0)
    b = a.with_K(a.K + np.array([[0, 0, 2.0], [0, 0, -1.0], [0, 0, 0]]))
    return save_camera(tmp_path / "a.yaml", a), save_camera(tmp_path / "b.yaml", b)


def test_compare_json_and_plot(tmp_path, run_cli):
    pa, pb = _models(tmp_path)
    code, out, _ = run_cli("compare", pa, pb, "--json", "--plot", tmp_path / "diff.png")
    assert code == 0
    d = json.loads(out)
    pd = d["projection_diff_px"]
    assert set(pd) == {"center", "top_left", "top_right", "bottom_left", "bottom_right", "median", "max"}
    assert pd["center"] < 0.05 and pd["max"] < 1.1  # a principal-point shift is nearly a rotation
    assert d["implied_rotation_deg"] > 0.1 and d["distance_m"] is None
    assert len(d["grid"]) == 40 * 30 and d["grid"][0][:2] == [0.0, 0.0]
    assert (tmp_path / "diff.png").stat().st_size > 1000
    code, out, _ = run_cli("compare", pa, pb, "--json", "--radius", "0")
    assert math.isclose(json.loads(out)["projection_diff_px"]["center"], math.sqrt(5), rel_tol=1e-9)
    code, out, _ = run_cli("compare", pa, pb, "--json", "--distance", "2m")
    assert json.loads(out)["distance_m"] == 2.0


def test_compare_human_and_errors(tmp_path, run_cli):
    pa, pb = _models(tmp_path)
    code, out, err = run_cli("compare", pa, pb)
    assert code == 0 and err == "" and "top left" in out  # the result table is on stdout
    code, _, err = run_cli("compare", pa, tmp_path / "missing.yaml")
    assert code == 2 and err.startswith("camoptics: error:") and len(err.strip().splitlines()) == 1
    code, _, err = run_cli("compare", pa, pb, "--distance", "-3m")
    assert code == 2 and "--distance" in err
