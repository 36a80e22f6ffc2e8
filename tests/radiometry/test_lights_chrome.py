"""Chrome-sphere light calibration and light files."""

from __future__ import annotations

import numpy as np
import pytest

from camoptics.radiometry.photometric.lights import (
    chrome_sphere_lights,
    circle_from_mask,
    circle_from_psbox,
    read_lights,
    reflect_view,
    write_lights,
)
from camoptics.radiometry.photometric.lookup import sphere_normals
from camoptics.radiometry.photometric.sample import sample_lights
from tests.conftest import shared_path


def _angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=1), -1, 1)))


def test_reflect_view_is_the_mirror_law():
    # The light is the view reflected about the normal, not the normal: for n at 30 deg from
    # the view, the light is at 60 deg (angle of incidence = angle of reflection).
    n = np.array([np.sin(np.radians(30)), 0.0, np.cos(np.radians(30))])
    s = reflect_view(n)
    assert np.degrees(np.arccos(s[2])) == pytest.approx(60.0, abs=1e-9)
    assert np.linalg.norm(s) == pytest.approx(1.0)
    assert np.dot(n, s) == pytest.approx(n[2])  # same angle to n as the view has


def test_circle_from_mask_recovers_a_disc_even_when_cut_by_the_frame():
    h, w = 120, 160
    rows, cols = np.mgrid[0:h, 0:w]
    disc = (cols - 70.3) ** 2 + (rows - 58.6) ** 2 < 41.0**2
    for method in ("boundary", "moments"):
        xc, yc, r = circle_from_mask(disc, method=method)
        assert (xc, yc, r) == pytest.approx((70.3, 58.6, 41.0), abs=0.3)
    cut = (cols - 70.3) ** 2 + (rows - 20.0) ** 2 < 41.0**2  # top of the disc outside
    xc, yc, r = circle_from_mask(cut, method="boundary")
    assert (xc, yc, r) == pytest.approx((70.3, 20.0, 41.0), abs=0.4)


def test_chrome_sphere_rendered_highlights_give_the_lights():
    # A mirror sphere: a small highlight where the normal bisects view and light.
    lights = sample_lights(8, (30.0, 60.0))
    h = w = 201
    xc, yc, r = 100.0, 100.0, 90.0
    n, mask = sphere_normals((h, w), (xc, yc), r)
    images = []
    for s in lights:
        half = s + np.array([0, 0, 1.0])
        half /= np.linalg.norm(half)
        cosang = np.clip(n @ half, -1, 1)
        images.append(np.where(mask, 255 * np.exp(-((1 - cosang) / 2e-4)), 0).astype(np.float64))
    est = chrome_sphere_lights(images, (xc, yc, r), threshold=100)
    assert _angles_deg(est, lights).max() < 0.3  # median of a few dozen highlight pixels
    # Default threshold (0.98 x peak: a handful of pixels) and the circle fitted to the mask:
    # half-pixel quantisation of the median is ~0.6 deg of light direction at r = 90 px.
    est_mask = chrome_sphere_lights(images, mask=mask)
    assert _angles_deg(est_mask, lights).max() < 1.0
    # Taking the highlight's normal for the light (the NewProggie issue #4 slip) would be off by
    # half the light's angle from the view: 15-30 deg for these lights.
    bisector = est + np.array([0.0, 0.0, 1.0])
    normal_at_highlight = bisector / np.linalg.norm(bisector, axis=1)[:, None]
    assert _angles_deg(normal_at_highlight, lights).min() > 14.0


def test_errors():
    with pytest.raises(ValueError, match="circle"):
        chrome_sphere_lights([np.zeros((10, 10))])
    with pytest.raises(ValueError, match="no highlight"):
        chrome_sphere_lights([np.zeros((10, 10))], (5, 5, 4), threshold=10)


def test_light_files_round_trip_and_other_layouts(tmp_path):
    lights = sample_lights(5)
    p = write_lights(tmp_path / "light_directions.txt", lights)
    np.testing.assert_allclose(read_lights(p), lights, atol=1e-8)
    (tmp_path / "psbox.txt").write_text(
        "\n".join(" ".join(f"{v:.9f}" for v in row) for row in lights.T) + "\n"
    )
    np.testing.assert_allclose(read_lights(tmp_path / "psbox.txt"), lights, atol=1e-8)
    uw = "5\n" + "".join(f"{x} {y} {z}\n" for x, y, z in 2 * lights)
    (tmp_path / "uw.txt").write_text(uw)
    np.testing.assert_allclose(read_lights(tmp_path / "uw.txt"), lights, atol=1e-8)
    (tmp_path / "bad.txt").write_text("1 2\n3 4\n")
    with pytest.raises(ValueError, match="expected K x 3"):
        read_lights(tmp_path / "bad.txt")


@pytest.mark.shared_data
@pytest.mark.parametrize("probe", [1, 2])
def test_psbox_chrome_spheres_reproduce_the_repository_lights(probe):
    from camoptics.core.io import read_image

    # PSBox (yxiong/PSBox @4aa2ec9): threshold 250 on rgb2gray, median highlight, circle_data.txt
    # in flipped 1-based coordinates; acceptance: the repository's lights within 0.1 deg.
    root = shared_path("photometric", "psbox", f"LightProbe-{probe}")
    images = [read_image(root / f"Image_{i:02d}.JPG") for i in range(1, 13)]
    circle = circle_from_psbox(np.loadtxt(root / "circle_data.txt"), images[0].shape[0])
    est = chrome_sphere_lights(images, circle, threshold=250)
    ref = read_lights(root / "light_directions.txt")
    assert _angles_deg(est, ref).max() < 0.1  # measured 0.000 deg for both probes


@pytest.mark.shared_data
def test_uw_chrome_sphere_against_lights_txt():
    from camoptics.core.io import read_image
    from camoptics.radiometry.photometric.io import read_mask

    # lights.txt of unknown provenance: research/photometric.md measured 3.09 deg mean with a
    # highlight centroid; ours (median, circle fitted to the mask) 3.07 deg mean.
    root = shared_path("photometric", "uw_psmimages")
    images = [read_image(root / "chrome" / f"chrome.{i}.png") for i in range(12)]
    mask = read_mask(root / "chrome" / "chrome.mask.png")
    est = chrome_sphere_lights(images, mask=mask)
    err = _angles_deg(est, read_lights(root / "lights.txt"))
    assert err.mean() < 3.5 and err.max() < 9.0
