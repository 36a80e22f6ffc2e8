"""ResponseCurve: file round trips, linearisation, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from camoptics.radiometry.response import ResponseCurve, calibrate_response
from camoptics.radiometry.synthetic import RESPONSES, inverse_response_table, render_bracket, synthetic_scene


def _curve(bits: int = 8, levels: int | None = None) -> ResponseCurve:
    f = RESPONSES["srgb"]()
    inv = inverse_response_table(f, bits, levels)
    inv = np.maximum(inv, 1e-6)
    return ResponseCurve(
        bit_depth=bits, method="test", inverse_response=np.stack([inv] * 3, axis=1)
    )


def test_round_trip_dict_and_file(tmp_path) -> None:
    scene = synthetic_scene((64, 96), seed=1)
    times = [1 / 64, 1 / 16, 1 / 4, 1.0]
    curve = calibrate_response(render_bracket(scene, times, RESPONSES["srgb"](), seed=1), times)
    back = ResponseCurve.from_dict(json.loads(json.dumps(curve.to_dict())))
    np.testing.assert_array_equal(back.inverse_response, curve.inverse_response)
    assert back.quality == curve.quality and back.method == "debevec1997"
    path = curve.save(tmp_path / "response.json")
    loaded = ResponseCurve.load(path)
    np.testing.assert_array_equal(loaded.inverse_response, curve.inverse_response)
    d = json.loads(path.read_text())
    assert d["schema"] == "camoptics.response_curve" and d["schema_version"] == 2
    assert np.asarray(d["inverse_response"]).shape == (256, 3)


def test_normalisation_white_is_one() -> None:
    scene = synthetic_scene((64, 96), seed=1)
    times = [1 / 64, 1 / 16, 1 / 4, 1.0]
    curve = calibrate_response(render_bracket(scene, times, RESPONSES["filmic"](), seed=1), times)
    inv = curve.inverse_response
    assert np.isclose(inv[-1].max(), 1.0)
    np.testing.assert_allclose(inv[128], inv[128, 0])  # equal at mid-level across channels


def test_linearize_8_bit_is_the_table() -> None:
    c = _curve()
    img = np.arange(256, dtype=np.uint8).reshape(16, 16)[..., None].repeat(3, axis=2)
    lin = c.linearize(img)
    assert lin.dtype == np.float32 and lin.shape == img.shape
    np.testing.assert_allclose(lin[..., 0].ravel(), c.inverse_response[:, 0], rtol=1e-6)


def test_linearize_16_bit_interpolates_between_levels() -> None:
    c = _curve(16, 1024)
    truth_fn = RESPONSES["srgb"]()
    codes = np.array([[1000, 20000, 40000, 65000]], dtype=np.uint16)[..., None].repeat(3, axis=2)
    lin = c.linearize(codes)[0, :, 0]
    x = np.logspace(-9, 0, 400001)
    truth = np.interp(codes[0, :, 0] / 65535.0, truth_fn(x), x)
    np.testing.assert_allclose(lin, truth, rtol=2e-3)  # 1024 levels, log-linear interpolation


def test_forward_inverts_linearize() -> None:
    c = _curve()
    codes = np.array([20, 100, 200, 250])
    back = c.forward(c.inverse_response[codes, 1], channel=1)
    np.testing.assert_allclose(back, codes, atol=1e-6)


@pytest.mark.parametrize(
    ("image", "match"),
    [
        (np.zeros((4, 4, 3), np.float32), "integer codes"),
        (np.zeros((4, 4), np.uint8), r"shape \(H, W, 3\)"),
        (np.full((4, 4, 3), 300, np.uint16), r"codes in 0..255"),
    ],
)
def test_linearize_errors(image: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        _curve().linearize(image)


def test_constructor_checks() -> None:
    with pytest.raises(ValueError, match="positive"):
        ResponseCurve(bit_depth=8, method="x", inverse_response=np.zeros((256, 3)))
    with pytest.raises(ValueError, match="channels"):
        ResponseCurve(bit_depth=8, method="x", inverse_response=np.ones((256, 2)))
    with pytest.raises(ValueError, match="schema"):
        ResponseCurve.from_dict({"schema": "other"})
