"""HDR merging and HDR files, against synthetic ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from camoptics.radiometry.hdr import align_mtb, merge_hdr, read_hdr, write_hdr
from camoptics.radiometry.response import ResponseCurve
from camoptics.radiometry.synthetic import RESPONSES, inverse_response_table, render_bracket, synthetic_scene

TIMES = [1 / 64, 1 / 16, 1 / 4, 1.0]


def _true_curve(name: str = "srgb") -> ResponseCurve:
    inv = np.maximum(inverse_response_table(RESPONSES[name](), 8), 1e-7)
    return ResponseCurve(bit_depth=8, method="truth", inverse_response=np.stack([inv] * 3, axis=1))


def _stops_error(E: np.ndarray, truth: np.ndarray, sel: np.ndarray) -> float:
    d = np.log2(E[sel]) - np.log2(truth[sel])
    d -= np.median(d)
    return float(np.median(np.abs(d)))


@pytest.fixture(scope="module")
def scene() -> np.ndarray:
    return synthetic_scene((96, 144), dynamic_range_stops=10.0, seed=2)


@pytest.mark.parametrize("weighting", ["robertson", "debevec"])
def test_merge_recovers_radiance_with_true_response(scene: np.ndarray, weighting: str) -> None:
    imgs = render_bracket(scene, TIMES, RESPONSES["srgb"](), bits=8, seed=1)
    res = merge_hdr(imgs, TIMES, _true_curve(), weighting=weighting)
    assert res.radiance.dtype == np.float32 and np.isfinite(res.radiance).all()
    sel = res.weight_sum > 0
    # noise + 8-bit quantisation: median error well under 0.05 stops
    assert _stops_error(res.radiance, scene, sel) < 0.05
    assert res.info["response"] == "truth"


def test_linear_merge_without_response(scene: np.ndarray) -> None:
    # raw-like 14-bit linear captures: no response, the info says so
    imgs = render_bracket(scene, TIMES, None, bits=14, seed=3)
    res = merge_hdr(imgs, TIMES, None, white_level=2**14 - 1)
    assert res.info["response"].startswith("none (linear input")
    # shot and read noise: median 0.014 stops measured; noise-free (below) it is exact to rounding
    assert _stops_error(res.radiance, scene, res.weight_sum > 0) < 0.03
    clean = render_bracket(scene, TIMES, None, bits=14, noise=None)
    res_c = merge_hdr(clean, TIMES, None, white_level=2**14 - 1)
    assert _stops_error(res_c.radiance, scene, res_c.weight_sum > 0) < 0.002
    flt = [im.astype(np.float32) / (2**14 - 1) for im in imgs]
    res_f = merge_hdr(flt, TIMES)
    np.testing.assert_allclose(res_f.radiance, res.radiance, rtol=1e-5)


def test_clipped_everywhere_stays_finite() -> None:
    imgs = [np.full((4, 4, 3), 255, np.uint8), np.full((4, 4, 3), 255, np.uint8)]
    imgs[0][0, 0] = 0
    imgs[1][0, 0] = 0
    res = merge_hdr(imgs, [0.5, 1.0], _true_curve())
    assert np.isfinite(res.radiance).all()
    assert res.info["clipped_bright_samples"] == 45 and res.info["clipped_dark_samples"] == 3
    assert res.radiance[1, 1, 0] == pytest.approx(1.0 / 0.5)  # top code / shortest time


def test_alignment_recovers_known_shift(scene: np.ndarray) -> None:
    big = synthetic_scene((160, 200), dynamic_range_stops=8.0, seed=5)
    imgs = render_bracket(big, TIMES, RESPONSES["srgb"](), bits=8, seed=1)
    shifted = [imgs[0], np.roll(imgs[1], (3, -2), axis=(0, 1)), imgs[2], imgs[3]]
    _, shifts = align_mtb(shifted, reference=2)
    assert shifts[1] == (2, -3)  # (dx, dy) that undoes the roll of (+3 rows, -2 columns)
    assert shifts[0] == (0, 0) and shifts[3] == (0, 0)
    res = merge_hdr(shifted, TIMES, _true_curve(), align=True)
    assert res.info["alignment_shifts_px"][1] == [2, -3]


def test_ghost_mask_flags_moving_content(scene: np.ndarray) -> None:
    imgs = render_bracket(scene, TIMES, RESPONSES["srgb"](), bits=8, noise=None)
    moved = [im.copy() for im in imgs]
    moved[3][20:40, 20:40] = 30  # something dark walked in during the longest exposure
    curve = _true_curve()
    res = merge_hdr(moved, TIMES, curve, ghost_threshold_stops=1.0)
    assert res.ghost_mask is not None
    # where the intruder differs from the true content by > 2 stops it must be flagged
    change = np.abs(np.log2(curve.linearize(moved[3])) - np.log2(curve.linearize(imgs[3])))
    expected = change.max(axis=2) > 2.0
    assert expected.sum() > 100
    assert res.ghost_mask[expected].mean() > 0.9
    outside = np.ones_like(expected)
    outside[18:42, 18:42] = False
    assert res.ghost_mask[outside].mean() < 0.01
    clean = merge_hdr(imgs, TIMES, curve, ghost_threshold_stops=1.0)
    assert clean.ghost_mask.mean() < 0.01


@pytest.mark.parametrize("suffix", [".hdr", ".tif"])
def test_hdr_file_round_trip(tmp_path, suffix: str) -> None:
    rng = np.random.default_rng(0)
    img = np.exp(rng.normal(0, 3, (12, 17, 3))).astype(np.float32)
    path = write_hdr(tmp_path / f"scene{suffix}", img)
    back = read_hdr(path)
    assert back.shape == img.shape
    if suffix == ".tif":
        np.testing.assert_allclose(back, img, rtol=1e-6)
    else:  # RGBE: 8-bit mantissas sharing the exponent of the largest channel of the pixel
        tol = img.max(axis=2, keepdims=True) / 128.0
        assert np.all(np.abs(back - img) <= tol)


def test_hdr_header_with_leading_lines(tmp_path) -> None:
    img = np.ones((4, 5, 3), np.float32)
    p = write_hdr(tmp_path / "a.hdr", img)
    raw = p.read_bytes()
    (tmp_path / "b.hdr").write_bytes(b"VIEW= -vtv\n" + raw)  # like Debevec's memorial.hdr
    np.testing.assert_allclose(read_hdr(tmp_path / "b.hdr"), img, rtol=0.01)


def test_write_errors(tmp_path) -> None:
    with pytest.raises(ValueError, match=r"\.exr, \.hdr or \.tif"):
        write_hdr(tmp_path / "x.png", np.ones((2, 2, 3)))
    with pytest.raises(ValueError, match="finite"):
        write_hdr(tmp_path / "x.hdr", np.full((2, 2, 3), np.nan))
    with pytest.raises(ValueError, match="65504"):
        write_hdr(tmp_path / "x.exr", np.full((2, 2, 3), 1e5))
    with pytest.raises(ValueError, match="exr_type"):
        write_hdr(tmp_path / "x.exr", np.ones((2, 2, 3)), exr_type="double")


def test_merge_bad_input() -> None:
    a = np.zeros((4, 4, 3), np.uint8)
    with pytest.raises(ValueError, match="same shape"):
        merge_hdr([a, np.zeros((5, 4, 3), np.uint8)], [1, 2], _true_curve())
    with pytest.raises(ValueError, match="strictly increasing"):
        merge_hdr([a, a, a], [1, 4, 2], _true_curve())
    with pytest.raises(ValueError, match="weighting is invalid"):
        merge_hdr([a, a], [1, 2], _true_curve(), weighting="mean")
    with pytest.raises(ValueError, match="integer codes"):
        merge_hdr([a.astype(np.float32)] * 2, [1, 2], _true_curve())


@pytest.mark.parametrize("exr_type", ["float", "half"])
def test_exr_round_trip_through_openexr(tmp_path, exr_type: str) -> None:
    # read back through the OpenEXR package itself: float exactly, half within its rounding
    import OpenEXR

    rng = np.random.default_rng(1)
    img = np.exp(rng.normal(0, 3, (13, 19, 3))).astype(np.float32).clip(1e-3, 6e4)
    path = write_hdr(tmp_path / "scene.exr", img, exr_type=exr_type)
    ch = OpenEXR.File(str(path)).channels()
    back = np.asarray(ch["RGB"].pixels)
    if exr_type == "float":
        assert back.dtype == np.float32
        np.testing.assert_array_equal(back, img)
    else:
        assert back.dtype == np.float16
        np.testing.assert_allclose(back.astype(np.float32), img, rtol=2.0**-11)
    np.testing.assert_array_equal(read_hdr(path), back.astype(np.float32))


def _raw_bracket(noise: bool):
    """A linear 14-bit RGB bracket (raw-like) of an 8-stop scene, and its true radiance."""
    from camoptics.radiometry.synthetic import SensorNoise

    scene = synthetic_scene((64, 96), dynamic_range_stops=8.0, seed=4)
    times = [1 / 64, 1 / 16, 1 / 4, 1.0]
    imgs = render_bracket(
        scene, times, None, bits=14, noise=SensorNoise(20000, 3.0) if noise else None, seed=2,
        exposure_scale=2.0,
    )
    return imgs, times, scene * 2.0


def test_raw_bracket_merge_within_1_percent_where_any_frame_is_unclipped() -> None:
    # noise-free 14-bit linear bracket: every pixel unclipped in some frame is within 1 % of
    # the true radiance (measured max 0.02 %); saturated samples never enter
    imgs, times, truth = _raw_bracket(noise=False)
    res = merge_hdr(imgs, times, None, white_level=2**14 - 1)
    assert res.info["weighting"] == "noise"
    seen = np.zeros(truth.shape, bool)
    for im in imgs:
        seen |= im < 0.98 * (2**14 - 1)
    rel = np.abs(res.radiance[seen] / truth[seen] - 1.0)
    assert seen.mean() > 0.99 and rel.max() < 0.01, rel.max()


def test_raw_bracket_merge_noise_aware_weights_unbiased() -> None:
    # shot + read noise (20000 e-, 3 e-): median relative error 1.0 % (the shot noise of a few
    # thousand electrons), no bias; the noise-optimal weights beat
    # Robertson's code-value weights on the same linear data
    imgs, times, truth = _raw_bracket(noise=True)
    res = merge_hdr(imgs, times, None, white_level=2**14 - 1)
    rob = merge_hdr(imgs, times, None, white_level=2**14 - 1, weighting="robertson")
    sel = res.weight_sum > 0
    r = res.radiance[sel] / truth[sel] - 1.0
    r_rob = rob.radiance[sel] / truth[sel] - 1.0
    assert np.median(np.abs(r)) < 0.015 and abs(np.median(r)) < 0.002
    assert np.sqrt(np.mean(r**2)) < np.sqrt(np.mean(r_rob**2))
    a, b = res.info["noise_model"]["a"], res.info["noise_model"]["b"]
    # the variance model found from the bracket: shot noise 1/full well, read noise (3/20000)^2
    assert a == pytest.approx(1 / 20000, rel=0.25) and b == pytest.approx((3 / 20000) ** 2, rel=1.0)
