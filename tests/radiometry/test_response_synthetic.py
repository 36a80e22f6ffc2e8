"""Response calibration against ground truth: brackets rendered through known responses.

The truth is :func:`camoptics.radiometry.synthetic.inverse_response_table` of the response used to render
(``f^{-1}(code / 255)``); the comparison removes each channel's scale (only the shape of a curve
is identifiable) and reports the RMS of the natural-log difference, so 0.01 = 1 %.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from camoptics.radiometry.response import RESPONSE_METHODS, calibrate_response
from camoptics.radiometry.synthetic import (
    RESPONSES,
    SensorNoise,
    inverse_response_table,
    render_bracket,
    synthetic_scene,
)

TIMES = [1 / 256, 1 / 64, 1 / 16, 1 / 4, 1.0, 4.0]


def rms_log_error(inv_est: np.ndarray, inv_true: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Per-channel RMS of ln(estimate) - ln(truth) over levels lo..hi after removing the offset."""
    d = np.log(inv_est[lo : hi + 1]) - np.log(inv_true[lo : hi + 1])[:, None]
    d -= d.mean(axis=0)
    return np.sqrt(np.mean(d**2, axis=0))


@pytest.fixture(scope="module")
def scene() -> np.ndarray:
    return synthetic_scene((128, 192), seed=3)


def opencv_debevec(imgs: list[np.ndarray], times: list[float]) -> np.ndarray:
    bgr = [cv2.cvtColor(i, cv2.COLOR_RGB2BGR) for i in imgs]
    crf = cv2.createCalibrateDebevec().process(bgr, np.asarray(times, np.float32))
    return np.maximum(crf[:, 0, ::-1].astype(np.float64), 1e-12)


@pytest.mark.parametrize("name", ["srgb", "log60", "filmic"])
def test_debevec_noisy_within_1_percent_and_better_than_opencv(
    scene: np.ndarray, name: str
) -> None:
    # shot + read noise (20000 e- full well, 4 e- read): over codes 10..245 our curve is within
    # 1 % of the truth (measured 0.3-0.6 %); OpenCV's CalibrateDebevec on the same images: 1.3-3.4 %
    f = RESPONSES[name]()
    imgs = render_bracket(scene, TIMES, f, bits=8, seed=1)
    truth = inverse_response_table(f, 8)
    ours = calibrate_response(imgs, TIMES, method="debevec1997").inverse_response
    err = rms_log_error(ours, truth, 10, 245)
    err_cv = rms_log_error(opencv_debevec(imgs, TIMES), truth, 10, 245)
    assert np.all(err < 0.01), err
    assert np.all(err < err_cv), (err, err_cv)


@pytest.mark.parametrize("name", sorted(RESPONSES))
def test_debevec_noise_free_within_1_percent_over_10_245(scene: np.ndarray, name: str) -> None:
    # quantisation only: every response, including the pure power law, within 1 % over 10..245
    # (measured 0.3-0.74 %; over 5..250, where the hat weight over the valid range is near 0,
    # 1.2-2.0 %)
    f = RESPONSES[name]()
    imgs = render_bracket(scene, TIMES, f, bits=8, noise=None)
    curve = calibrate_response(imgs, TIMES, method="debevec1997")
    err = rms_log_error(curve.inverse_response, inverse_response_table(f, 8), 10, 245)
    assert np.all(err < 0.01), err
    assert curve.quality.monotone


def test_debevec_16_bit_input_binned(scene: np.ndarray) -> None:
    # 16-bit codes are binned to 1024 levels; the truth is taken at the same level centres
    f = RESPONSES["srgb"]()
    imgs = render_bracket(scene, TIMES, f, bits=16, seed=2)
    curve = calibrate_response(imgs, TIMES, method="debevec1997")
    assert curve.bit_depth == 16 and curve.levels == 1024
    truth = inverse_response_table(f, 16, 1024)
    err = rms_log_error(curve.inverse_response, truth, 40, 980)
    assert np.all(err < 0.01), err
    lin = curve.linearize(imgs[2])
    assert lin.dtype == np.float32 and lin.shape == imgs[2].shape


def test_monotone_constraint_removes_decreasing_steps(scene: np.ndarray) -> None:
    # a small smoothness weight makes the unconstrained solution wiggle; the constraint fixes it
    f = RESPONSES["filmic"]()
    imgs = render_bracket(scene, TIMES[:3], f, bits=8, seed=4)
    free = calibrate_response(imgs, TIMES[:3], smoothness=0.5, monotone=False, samples=400)
    mono = calibrate_response(imgs, TIMES[:3], smoothness=0.5, monotone=True, samples=400)
    assert sum(free.quality.decreasing_steps) > 0
    assert mono.quality.decreasing_steps == (0, 0, 0)


def test_robertson_never_nan_and_interpolates_unobserved(scene: np.ndarray) -> None:
    # a scene spanning few stops leaves the top codes unobserved; OpenCV returns NaN there
    f = RESPONSES["srgb"]()
    dim = scene**0.25 * 0.2  # compress the dynamic range: only the lower codes occur
    times = [1 / 16, 1 / 4, 1.0]
    imgs = render_bracket(dim, times, f, bits=8, seed=5, exposure_scale=1.0)
    curve = calibrate_response(imgs, times, method="robertson2003")
    assert np.all(np.isfinite(curve.inverse_response))
    assert max(curve.quality.unobserved_levels) > 0
    assert any("never observed" in w for w in curve.quality.warnings)
    assert np.all(np.diff(np.log(curve.inverse_response[200:]), axis=0) >= 0)
    bgr = [cv2.cvtColor(i, cv2.COLOR_RGB2BGR) for i in imgs]
    cv = cv2.createCalibrateRobertson().process(bgr, np.asarray(times, np.float32))
    assert np.isnan(cv).any()  # the OpenCV behaviour this method avoids (opencv#18180)


def test_robertson_accuracy(scene: np.ndarray) -> None:
    # regularised Robertson on the small noisy filmic bracket: measured 1.2-1.6 % (before its
    # regularisation 3-5 %; on the larger camera-like renders 0.4-0.7 %, test_response_camera)
    f = RESPONSES["filmic"]()
    imgs = render_bracket(scene, TIMES, f, bits=8, seed=1)
    curve = calibrate_response(imgs, TIMES, method="robertson")
    err = rms_log_error(curve.inverse_response, inverse_response_table(f, 8), 10, 245)
    assert np.all(err < 0.02), err


def test_mitsunaga_refines_exposure_ratios(scene: np.ndarray) -> None:
    # nominal times off by up to 12 %: the refined ratios are closer to the true ones
    f = RESPONSES["filmic"]()
    true_t = np.array([1 / 64, 1 / 16, 1 / 4, 1.0])
    imgs = render_bracket(scene, true_t, f, bits=8, noise=None)
    nominal = true_t * np.array([1.0, 1.12, 0.92, 1.05])
    curve = calibrate_response(imgs, nominal, method="mitsunaga1999", refine_ratios=True)
    r_true = true_t[:-1] / true_t[1:]
    r_nom = nominal[:-1] / nominal[1:]
    r_fit = np.asarray(curve.parameters["exposure_ratios"])
    assert np.max(np.abs(np.log(r_fit / r_true))) < 0.5 * np.max(np.abs(np.log(r_nom / r_true)))
    err = rms_log_error(curve.inverse_response, inverse_response_table(f, 8), 10, 245)
    assert np.all(err < 0.04), err
    assert curve.quality.monotone


def test_mitsunaga_known_times_accuracy(scene: np.ndarray) -> None:
    f = RESPONSES["srgb"]()
    imgs = render_bracket(scene, TIMES, f, bits=8, noise=None)
    curve = calibrate_response(imgs, TIMES, method="mitsunaga")
    err = rms_log_error(curve.inverse_response, inverse_response_table(f, 8), 10, 245)
    assert np.all(err < 0.01), err


def test_registry_and_quality_fields(scene: np.ndarray) -> None:
    assert set(RESPONSE_METHODS) == {"debevec1997", "robertson2003", "mitsunaga1999"}
    imgs = render_bracket(scene, TIMES[:2], RESPONSES["srgb"](), bits=8, seed=1)
    curve = calibrate_response(imgs, TIMES[:2])
    q = curve.quality
    assert any("only 2 exposures" in w for w in q.warnings)
    assert len(q.reprojection_rms_codes) == 3 and min(q.smoothness_lambda) > 0
    assert min(q.n_pixels) * (2 - 1) > curve.levels  # N(P-1) > levels guaranteed


# --- bad input -----------------------------------------------------------------------------


def _imgs(n: int = 3) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.integers(0, 256, (20, 30, 3), dtype=np.uint8) for _ in range(n)]


@pytest.mark.parametrize(
    ("images", "times", "match"),
    [
        (_imgs(1), [1.0], "at least 2 images, got 1"),
        ([*_imgs(2), np.zeros((21, 30, 3), np.uint8)], [1, 2, 4], "same size"),
        (_imgs(3), None, "exposure time per image"),
        (_imgs(3), [1, 2], r"exposure time per image \(3 images\), got 2"),
        (_imgs(3), [1, 4, 2], "strictly increasing"),
        (_imgs(3), [1, 1, 2], "strictly increasing"),
        (_imgs(3), [1, -2, 4], "positive"),
        ([np.full((20, 30, 3), 255, np.uint8)] * 3, [1, 2, 4], "saturated or black"),
        ([im.astype(np.float32) for im in _imgs(3)], [1, 2, 4], "integer-coded"),
    ],
)
def test_bad_input_one_line_errors(
    images: list[np.ndarray], times: list[float] | None, match: str
) -> None:
    with pytest.raises(ValueError, match=match) as info:
        calibrate_response(images, times)
    assert "\n" not in str(info.value)


def test_unknown_method() -> None:
    with pytest.raises(ValueError, match="method is invalid"):
        calibrate_response(_imgs(3), [1, 2, 4], method="grossberg")


@pytest.mark.parametrize("method", ["robertson2003", "mitsunaga1999"])
def test_all_saturated_other_methods(method: str) -> None:
    with pytest.raises(ValueError, match="saturated or black"):
        calibrate_response([np.zeros((20, 30, 3), np.uint8)] * 3, [1, 2, 4], method=method)


def test_noise_model_shapes() -> None:
    rng = np.random.default_rng(0)
    from camoptics.radiometry.synthetic import add_sensor_noise, quantize, sensor_capture

    x = np.full((50, 50), 0.25)
    noisy = add_sensor_noise(x, SensorNoise(full_well_e=10000, read_noise_e=0), rng)
    # Poisson: std of X = sqrt(2500) / 10000 = 0.005
    assert abs(noisy.std() - 0.005) < 0.0008
    assert quantize(np.array([0.0, 0.5, 1.2]), 12).tolist() == [0, 2048, 4095]
    raw = sensor_capture(x, 2.0, None, 14, noise=None)
    assert raw.dtype == np.uint16 and int(raw[0, 0]) == round(0.5 * 16383)


def test_robertson_regularised_against_the_papers_iteration(scene: np.ndarray) -> None:
    # the paper's iteration (no smoothness term) is jagged and far from the truth; regularised
    # (Debevec's smoothness term and ratio) it is monotone, converges within its budget and is
    # within 2 % on this small (128 x 192) bracket (measured 1.2-1.7 %; unregularised 3-5 %)
    f = RESPONSES["filmic"]()
    imgs = render_bracket(scene, TIMES, f, bits=8, seed=1)
    raw = calibrate_response(imgs, TIMES, method="robertson2003", samples=3000, regularise=False)
    reg = calibrate_response(imgs, TIMES, method="robertson2003", samples=3000)
    truth = inverse_response_table(f, 8)
    assert sum(raw.quality.decreasing_steps) > 0
    assert reg.quality.decreasing_steps == (0, 0, 0)
    assert all(reg.parameters["converged"]) and max(reg.parameters["iterations"]) < 100
    assert np.all(rms_log_error(reg.inverse_response, truth, 10, 245) < 0.02)
    assert np.all(rms_log_error(raw.inverse_response, truth, 10, 245) > 0.025)


def test_lcurve_smoothness(scene: np.ndarray) -> None:
    # the L-curve corner: measured 0.4-0.5 % RMS ln error on this input (auto rule: 0.3 %)
    f = RESPONSES["filmic"]()
    imgs = render_bracket(scene, TIMES, f, bits=8, seed=1)
    auto = calibrate_response(imgs, TIMES)
    lc = calibrate_response(imgs, TIMES, smoothness="lcurve")
    assert lc.quality.smoothness_lambda != auto.quality.smoothness_lambda
    assert np.all(rms_log_error(lc.inverse_response, inverse_response_table(f, 8), 10, 245) < 0.01)
    with pytest.raises(ValueError, match="smoothness"):
        calibrate_response(imgs, TIMES, smoothness="gcv")


def test_reduced_normal_equations_equal_the_dense_schur_complement() -> None:
    # the assembly from the pairs of each pixel's observations against the dense normal
    # equations of Debevec & Malik's system with the ln E_i block eliminated by hand
    from camoptics.radiometry.response.debevec1997 import reduced_normal_equations

    rng = np.random.default_rng(0)
    n, P, L = 200, 6, 20
    z = rng.integers(0, L, (n, P))
    a = rng.random((n, P)) * (rng.random((n, P)) > 0.3)
    lt = np.log(2.0 ** np.arange(P))
    H, c, _, _ = reduced_normal_equations(z, a, lt, L)
    A = np.zeros((n * P, L + n))
    b = np.zeros(n * P)
    for i in range(n):
        for j in range(P):
            r, w = i * P + j, np.sqrt(a[i, j])
            A[r, z[i, j]] += w
            A[r, L + i] -= w
            b[r] = w * lt[j]
    N, y = A.T @ A, A.T @ b
    ok = np.diag(N)[L:] > 0
    Nge = N[:L, L:][:, ok]
    inv = np.linalg.inv(N[L:, L:][np.ix_(ok, ok)])
    np.testing.assert_allclose(H, N[:L, :L] - Nge @ inv @ Nge.T, atol=1e-10)
    np.testing.assert_allclose(c, y[:L] - Nge @ inv @ y[L:][ok], atol=1e-10)
