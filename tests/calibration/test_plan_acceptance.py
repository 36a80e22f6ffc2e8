"""Issue 20's acceptance, on captures rendered by the tests (tests/calibration/plan_synth.py).

Each run: six board views held in the middle of the image (centre-only), rendered through the
true camera with blur, noise and vignetting, detected and calibrated by our own pipeline; the
planner proposes 5 views from that calibration; they are rendered through the true camera at
the planned poses, detected, and the 11 views calibrated again. The worst-corner figures are at
the four image corners, at infinity: the 1-sigma of ``camoptics calibrate`` and the true
projection error (true ray -> true poses -> estimated poses and intrinsics). Ten captures of 5
random reachable poses (the same reachable set, same distance range and tilt limit) are made
the same way. The ground truth is the renderer's; the measured numbers are in the README.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.calibration.plan_synth import scenario

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def pinhole_runs():
    # OpenCV's left*.jpg-like lens (k1 -0.265, k3 0.25) at 480x360, two seeds of the centre set
    return [scenario("strong5", seed, 10) for seed in (1, 2)]


def test_planned_views_bring_the_corners_under_a_pixel(pinhole_runs):
    for r in pinhole_runs:
        assert r["planned_detected"] == 5
        assert r["after_true"] <= 1.0, r["after_true"]
        # the centre-only estimate may fold before the corners (sigma infinite there)
        assert r["before_sigma"] >= 10 * r["after_sigma"], (r["before_sigma"], r["after_sigma"])


def test_random_reachable_poses_lower_it_less_than_half_as_much(pinhole_runs):
    """Read as factors, like the ">= 10x" it follows: the planned views lower the worst-corner
    sigma by F = before / after; 5 random reachable poses lower it by less than F / 2, i.e. the
    median over 10 random captures leaves more than twice the plan's sigma."""
    for r in pinhole_runs:
        rand = float(np.median(r["random_sigma"]))
        assert rand > 2.0 * r["after_sigma"], (rand, r["after_sigma"])


@pytest.mark.parametrize(("lens", "seed"), [("mild5", 1), ("fisheye", 1), ("fisheye", 2)])
def test_predicted_sigma_agrees_with_the_capture_within_1_5(lens, seed, pinhole_runs):
    runs = [scenario(lens, seed, 0)]
    if lens == "mild5":
        runs += pinhole_runs  # the strong pinhole lens too, from the runs above
    for r in runs:
        ratio = r["predicted"] / r["after_sigma"]
        assert 1 / 1.5 <= ratio <= 1.5, (lens, ratio, r["predicted"], r["after_sigma"])
        assert r["after_true"] <= 1.0
