"""Shape from shading on ONE real image: DiLiGenT ball, image 052 (light 4 deg from the view).

The ball is not Lambertian (a specular highlight); the image is divided by its light intensity
and converted to grey with the Matlab rgb2gray weights as for photometric stereo. Measured on
this code (errors over the mask without its one-pixel rim, vs Normal_gt.mat):
Ikeuchi-Horn with the true albedo (median I / n.s over lit pixels, 0.1326): 3.20 deg mean,
2.10 median; with the default albedo (99th percentile of the image, 0.146): 6.32 deg mean.
For comparison, photometric stereo with all 96 lights: 4.10 deg (DiLiGenT baseline).
"""

from __future__ import annotations

import numpy as np
import pytest

from camoptics.core.io import read_image
from camoptics.radiometry.photometric.io import read_mask, read_normal_map
from camoptics.radiometry.photometric.shading import shape_from_shading
from camoptics.radiometry.photometric.shading.ikeuchi_horn1981 import boundary_pixels
from tests.conftest import shared_path


@pytest.mark.slow
@pytest.mark.shared_data
def test_ikeuchi_horn_on_diligent_ball_image_52() -> None:
    folder = shared_path("photometric", "diligent_ball")
    k = 51
    light = np.loadtxt(folder / "light_directions.txt")[k]
    inten = np.loadtxt(folder / "light_intensities.txt")[k]
    img = read_image(folder / f"{k + 1:03d}.png").astype(np.float64) / 65535.0 / inten
    grey = img @ np.array([0.2989, 0.5870, 0.1140])
    mask = read_mask(folder / "mask.png")
    nt = read_normal_map(folder / "Normal_gt.mat")
    ev = mask & ~boundary_pixels(mask)
    shade = nt @ light
    lit = mask & (shade > 0.3)
    albedo = float(np.median(grey[lit] / shade[lit]))
    assert albedo == pytest.approx(0.1326, abs=5e-4)
    res = shape_from_shading(grey, light, mask, albedo=albedo)
    ang = np.degrees(np.arccos(np.clip(np.sum(res.normals * nt, -1), -1, 1)))[ev]
    assert ang.mean() == pytest.approx(3.20, rel=0.15)
    assert np.median(ang) == pytest.approx(2.10, rel=0.15)


@pytest.mark.shared_data
def test_strips_refuse_the_specular_maxima_of_ball_image_52(run_cli, tmp_path) -> None:
    # Issue 18: strips used to exit 0 here, starting from the highlight (6.3x the albedo) as if it
    # were a Lambertian singular point (169 px at 75 deg). Now they say why they cannot start.
    folder = shared_path("photometric", "diligent_ball")
    code, _, err = run_cli("photometric", "sfs", folder / "052.png",
                           "--light=0.0451,-0.0618,0.9971", "--mask", folder / "mask.png",
                           "--method", "strips", "--out", tmp_path / "o")
    assert code == 2
    assert "specular maxima" in err and "6.3x the albedo" in err
    assert len(err.strip().splitlines()) == 1
