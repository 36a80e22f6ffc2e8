"""The C kernel of the pinhole inverse (camoptics.calibration._distc) against its numpy fallback.

The numpy iteration is the reference (its round trip is checked against OpenCV's forward model in
test_calib_models.py); the kernel starts from a coarse grid's guesses and runs in blocks on
threads, so its rays may differ from the fallback's by rounding only: 1e-14 on unit vectors
(measured at most 1.3e-15 on these models), and the flags (NaN pattern) must be identical.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from camoptics.calibration import distortion
from camoptics.calibration.models import CameraModel
from tests.calibration.test_calib_models import D14, K_LEFT, RATIONAL_D, RATIONAL_K

pytestmark = pytest.mark.skipif(
    not distortion.have_extension(), reason="camoptics.calibration._distc was not built (no C compiler at install)"
)

MODELS = {
    "opencv5 left": (D14[:5], "opencv5"),
    "opencv8": (D14[:8], "opencv8"),
    "opencv12 prism": (D14[:12], "opencv12"),
    "opencv14 tilt": (D14, "opencv14"),
    # folds inside the image: 15 % of the pixels are valid (test_calib_models, research note 4a)
    "rational fold": (RATIONAL_D, "opencv8"),
    "truncated fold": (D14[:4], "opencv4"),
}


def _pixels() -> np.ndarray:
    """Beyond the image on every side, plus non-finite and far-away points."""
    xs, ys = np.meshgrid(np.arange(-40, 680, 3.7), np.arange(-40, 520, 3.3))
    px = np.stack([xs, ys], -1).reshape(-1, 2)
    return np.vstack([px, [[np.nan, 1.0], [np.inf, 0.0], [1e9, 1e9]]])


def _both(monkeypatch: pytest.MonkeyPatch, fn: Callable[[], Any]) -> tuple[Any, Any]:
    """``fn()`` with the numpy fallback, then with the C kernel."""
    monkeypatch.setattr(distortion, "_USE_EXTENSION", False)
    ref = fn()
    monkeypatch.setattr(distortion, "_USE_EXTENSION", True)
    return ref, fn()


def _same(ref: np.ndarray, got: np.ndarray) -> None:
    assert np.array_equal(np.isnan(ref), np.isnan(got))
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-14)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_kernel_gives_the_fallbacks_rays(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    d, lens_model = MODELS[name]
    K = RATIONAL_K if name == "rational fold" else K_LEFT
    cam = CameraModel((640, 480), K, d, lens_model)
    px = _pixels()
    ref, got = _both(monkeypatch, lambda: cam.unproject(px))
    _same(ref, got)
    assert 0.1 < np.isfinite(ref[:, 0]).mean() < 1.0  # both valid and invalid pixels are exercised
    q = cam.pixels_to_distorted_normalised(px)
    (r_ref, ok_ref), (r_got, ok_got) = _both(monkeypatch, lambda: distortion.distorted_to_rays(q, d, lens_model))
    assert np.array_equal(ok_ref, ok_got)
    _same(r_ref, r_got)
    # in blocks on threads (each block builds its own grid)
    monkeypatch.setattr(distortion, "_THREAD_MIN", 1024)
    _same(ref, cam.unproject(px))


def test_kernel_checks_its_buffers() -> None:
    from camoptics.calibration import _distc

    q = np.zeros((4, 2))
    with pytest.raises(ValueError, match="expected n x 2 points"):
        _distc.rt_inverse(q, np.zeros(12), np.inf, np.empty((3, 3)), np.empty(4, bool))
    with pytest.raises(ValueError, match="expected n x 2 points"):
        _distc.rt_inverse(q, np.zeros(12), np.inf, np.empty((4, 3)), np.empty(4, bool), True, np.zeros(4))



@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_a_forked_child_unprojects_on_its_own_threads(monkeypatch: pytest.MonkeyPatch) -> None:
    """The parent's thread pool does not survive a fork: the child makes its own (no deadlock)."""
    monkeypatch.setattr(distortion, "_THREAD_MIN", 1024)
    cam = CameraModel((640, 480), K_LEFT, D14[:5])
    px = _pixels()
    ref = cam.unproject(px)  # the parent's pool now exists
    pid = os.fork()
    if pid == 0:  # the child exits 0 only when its rays are the parent's
        try:
            os._exit(0 if np.array_equal(cam.unproject(px), ref, equal_nan=True) else 1)
        except BaseException:
            os._exit(2)
    deadline = time.monotonic() + 60
    while not (status := os.waitpid(pid, os.WNOHANG))[0]:
        if time.monotonic() > deadline:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
            pytest.fail("the forked child hung in unproject")
        time.sleep(0.05)
    assert os.WIFEXITED(status[1]) and os.WEXITSTATUS(status[1]) == 0
