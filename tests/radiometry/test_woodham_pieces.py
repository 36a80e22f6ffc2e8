"""Woodham's remaining pieces: curvature from displacement pairs (eqs. 8-10), two-image
photometric stereo with integrability (eqs. 23-24), colour-multiplexed one-shot stereo."""

from __future__ import annotations

import numpy as np
import pytest

from camoptics.radiometry.photometric.curvature import (
    hessian_from_displacements,
    hessian_map,
    principal_curvatures,
)
from camoptics.radiometry.photometric.render import render, sphere_scene, vase_scene
from camoptics.radiometry.photometric.stereo import angular_error_deg
from camoptics.radiometry.photometric.two_light import two_light_stereo


def test_hessian_of_a_quadric_from_any_two_displacements():
    # z = a x^2 + b x y + c y^2 has H = [[2a, b], [b, 2c]] everywhere (closed form); eq. 9 gives
    # the gradient change of any displacement and eq. 10 must invert it exactly.
    rng = np.random.default_rng(3)
    a, b, c = 0.3, -0.7, 1.1
    H = np.array([[2 * a, b], [b, 2 * c]])
    d1, d2 = rng.normal(size=(50, 2)), rng.normal(size=(50, 2))
    est = hessian_from_displacements(d1, d1 @ H.T, d2, d2 @ H.T)
    np.testing.assert_allclose(est, np.broadcast_to(H, (50, 2, 2)), atol=1e-10)
    with pytest.raises(ValueError, match="linearly independent"):
        hessian_from_displacements([1, 2], [0, 0], [2, 4], [0, 0])


def test_hessian_map_and_curvatures_of_a_sphere():
    # A sphere of radius r bulging towards the viewer: principal curvatures -1/r (closed form).
    r = 50.0
    y, x = np.mgrid[0:101, 0:101].astype(float)
    X, Y = x - 50, 50 - y
    Z = np.sqrt(np.clip(r * r - X * X - Y * Y, 1e-9, None))
    p, q = -X / Z, -Y / Z
    H = hessian_map(p, q)
    for row, col in [(50, 50), (30, 60), (70, 35)]:
        k1, k2, _ = principal_curvatures(H[row, col], p[row, col], q[row, col])
        assert k1 == pytest.approx(-1 / r, rel=2e-3) and k2 == pytest.approx(-1 / r, rel=2e-3)
    assert np.isnan(H[0, 0]).all()


@pytest.mark.parametrize("albedo", [0.7, None])
def test_two_light_stereo_on_a_sphere(albedo):
    # Noise-free Lambertian render (albedo 0.7): where both solutions face the viewer the sign
    # is chosen per region by integrability. Measured 0.36 deg mean, albedo estimated 0.7000.
    scene = sphere_scene(96)
    L = np.array([[0.4, 0.1, 0.9], [-0.3, 0.35, 0.88]])
    L = L / np.linalg.norm(L, axis=1, keepdims=True)
    ren = render(scene, L, None, "lambertian", albedo=0.7)
    lit = scene.mask & ((scene.normals @ L.T) > 0.02).all(-1)
    res = two_light_stereo(ren.images, L, lit, albedo=albedo)
    err = angular_error_deg(res.normals, scene.normals, lit)
    assert res.albedo == pytest.approx(0.7, rel=1e-3)
    assert err.mean() < 0.6 and np.median(err) < 0.01
    assert res.by_integrability[lit].mean() > 0.5  # most pixels needed the integrability test
    assert not res.ambiguous.any()
    # without the choice, the mirror solution would be 10-40 deg off on those pixels
    with pytest.raises(ValueError, match="2 images"):
        two_light_stereo(ren.images[:1], L[:1], lit)


def test_two_light_stereo_on_the_vase():
    scene = vase_scene(96)
    L = np.array([[0.4, 0.1, 0.9], [-0.3, 0.35, 0.88]])
    L = L / np.linalg.norm(L, axis=1, keepdims=True)
    ren = render(scene, L, None, "lambertian", albedo=0.7)
    lit = scene.mask & ((scene.normals @ L.T) > 0.02).all(-1)
    res = two_light_stereo(ren.images, L, lit)
    assert angular_error_deg(res.normals, scene.normals, lit).mean() < 0.6  # measured 0.44


def _one_shot(scene, lights, lamp_rgb, albedo=0.6):
    """The sum of the three lamps' RGB renders: one image, as a camera sees them switched on
    together (lamp k has the RGB spectrum lamp_rgb[k])."""
    img = np.zeros((*scene.mask.shape, 3))
    for s, e in zip(lights, lamp_rgb, strict=True):
        img += render(scene, s[None], np.asarray(e)[None], "lambertian", albedo=albedo).images[0]
    return img


LAMPS = np.array([[0.45, 0.0, 0.89], [-0.25, 0.4, 0.88], [-0.25, -0.4, 0.88]])
# crosstalk: each lamp leaks into the other channels (a real LED and Bayer filter do)
LAMP_RGB = np.array([[1.0, 0.12, 0.03], [0.08, 0.9, 0.15], [0.02, 0.1, 0.8]])


def test_colour_multiplexed_stereo_with_known_lamps():
    from camoptics.radiometry.photometric.colour_multiplexed import colour_photometric_stereo

    S = LAMPS / np.linalg.norm(LAMPS, axis=1, keepdims=True)
    scene = vase_scene(96)
    img = _one_shot(scene, S, LAMP_RGB)
    lit = scene.mask & ((scene.normals @ S.T) > 0.02).all(-1)
    res = colour_photometric_stereo(img, lit, lights=S, mixing=LAMP_RGB.T)
    assert angular_error_deg(res.normals, scene.normals, lit).max() < 1e-3  # exact (linear)
    np.testing.assert_allclose(res.albedo[lit], 0.6, atol=1e-5)
    # ignoring the crosstalk (taking each channel as one lamp) is visibly wrong
    naive = colour_photometric_stereo(img, lit, lights=S)
    assert angular_error_deg(naive.normals, scene.normals, lit).mean() > 2.0
    assert not res.shadowed[lit].any()


def test_colour_multiplexed_stereo_calibrated_on_a_sphere():
    # Woodham's calibration step in one shot: the 3 x 3 mixing from a sphere of the same
    # material under the same lamps; the lamps' spectra (crosstalk) are not needed, their
    # directions only pick the sphere's pixels lit by all three.
    from camoptics.radiometry.photometric.colour_multiplexed import (
        calibrate_colour_mixing,
        colour_photometric_stereo,
    )

    S = LAMPS / np.linalg.norm(LAMPS, axis=1, keepdims=True)
    sphere = sphere_scene(128)
    A = calibrate_colour_mixing(_one_shot(sphere, S, LAMP_RGB, albedo=1.0), sphere.normals,
                                sphere.mask, lights=S)
    np.testing.assert_allclose(A, LAMP_RGB.T @ S, atol=1e-6)
    vase = vase_scene(96)
    lit = vase.mask & ((vase.normals @ S.T) > 0.02).all(-1)
    res = colour_photometric_stereo(_one_shot(vase, S, LAMP_RGB), lit, A=A)
    assert angular_error_deg(res.normals, vase.normals, lit).max() < 1e-3
