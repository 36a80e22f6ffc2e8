"""The one-pass least-squares kernel (camoptics.radiometry.photometric._lsc) against numpy.

The numpy block path is the reference (its normals are checked against Woodham's closed form and
the renders' truth in test_stereo_photometric.py). The kernel sums the same float32 products in
another order, so normals, albedo and residuals may differ by float32 rounding only: 2e-6
(measured at most 4.2e-7 on these stacks); flags and dark pixels (a NaN reading, an all-zero
pixel) must be identical, with and without a mask.
"""

from __future__ import annotations

import numpy as np
import pytest

from camoptics.radiometry.photometric import stereo

pytestmark = pytest.mark.skipif(
    not stereo.have_extension(),
    reason="camoptics.radiometry.photometric._lsc was not built (no C compiler at install)",
)


def _stack(k: int, size: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A Lambertian sphere tiling plus noise, lights within 35 deg of the view, two dark pixels."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size] / size * 2 - 1
    n = np.stack([0.5 * xx, 0.5 * yy, np.ones_like(xx)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    az = rng.uniform(0, 2 * np.pi, k)
    el = np.radians(rng.uniform(55, 85, k))
    S = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    img = np.einsum("kc,hwc->khw", S, n) * rng.uniform(0.3, 1.0, (size, size))
    img = (img + 0.01 * rng.normal(size=img.shape)).astype(np.float32)
    img[min(3, k - 1), 5, 7] = np.nan
    img[:, 9, 9] = 0
    return img, S


@pytest.mark.parametrize("k", [3, 7, 37, 96])
@pytest.mark.parametrize("with_gains", [False, True])
@pytest.mark.parametrize("residuals", [True, False])
@pytest.mark.parametrize("masked", [False, True])
def test_kernel_equals_numpy(monkeypatch: pytest.MonkeyPatch, k: int, with_gains: bool,
                             residuals: bool, masked: bool) -> None:
    img, S = _stack(k, 150, seed=k)  # 22 500 px: tiles of 2048 and a partial one
    gains = np.linspace(0.5, 2.0, k) if with_gains else np.ones(k)
    mask = None
    if masked:  # a disc, plus the two dark pixels
        yy, xx = np.mgrid[0:150, 0:150]
        mask = (xx - 80) ** 2 + (yy - 70) ** 2 < 60**2
        mask[5, 7] = mask[9, 9] = True
    fast = stereo.photometric_stereo(img, S, mask, method="ls", intensities=gains, residuals=residuals)
    monkeypatch.setattr(stereo, "_USE_EXTENSION", False)
    ref = stereo.photometric_stereo(img, S, mask, method="ls", intensities=gains, residuals=residuals)
    np.testing.assert_allclose(fast.normals, ref.normals, atol=2e-6)
    np.testing.assert_allclose(fast.albedo, ref.albedo, rtol=2e-6, atol=2e-6)
    np.testing.assert_allclose(fast.residuals, ref.residuals, rtol=2e-6, atol=2e-6)
    np.testing.assert_array_equal(fast.flags, ref.flags)
    np.testing.assert_array_equal(fast.n_used, ref.n_used)
    assert fast.flags[5, 7] & stereo.FLAG_DARK and fast.flags[9, 9] & stereo.FLAG_DARK
    assert not np.any(fast.normals[5, 7])
    inside = np.ones((150, 150), bool) if mask is None else mask
    assert np.isnan(fast.residuals[inside]).all() != residuals
    assert not np.isnan(fast.residuals[~inside]).any()


def test_kernel_threads_split_the_pixels(monkeypatch: pytest.MonkeyPatch) -> None:
    """Several threads (small per-thread share forced) write disjoint ranges: same answer."""
    img, S = _stack(16, 300, seed=1)
    one = stereo.photometric_stereo(img, S, method="ls", intensities=np.ones(16))
    monkeypatch.setattr(stereo, "_KERNEL_PIXELS", 1000)
    monkeypatch.setattr(stereo, "_blas_threads", lambda: 3)
    many = stereo.photometric_stereo(img, S, method="ls", intensities=np.ones(16))
    np.testing.assert_array_equal(many.normals, one.normals)
    np.testing.assert_array_equal(many.residuals, one.residuals)


def test_kernel_rejects_wrong_sizes() -> None:
    from camoptics.radiometry.photometric import _lsc

    k, p = 4, 10
    f = np.zeros(3 * k, np.float32)
    with pytest.raises(ValueError, match="expected K >= 1 lights"):
        _lsc.ls_solve(f, f, np.zeros(k, np.float32), np.zeros((k, p), np.float32), k, 0, p,
                      np.zeros((p, 2), np.float32), np.zeros(p, np.float32))
