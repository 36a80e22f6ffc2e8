"""Shape from shading on rendered Lambertian scenes; the numbers each method reaches are pinned.

Ground truth: the analytic normals and heights of camoptics.radiometry.photometric.render (sphere radius
28.8 px in a 64 px image; Zhang et al.'s vase in a 96 px image). Error measures as Zhang et al.
1999 (mean / std of depth error after integration, mean gradient error), see
camoptics.radiometry.photometric.shading.evaluate. The pinned values were measured on this code
(numpy 2.x, scipy 1.17); the tolerances allow for platform differences in the iteration.
"""

from __future__ import annotations

import numpy as np
import pytest

from camoptics.radiometry.photometric import render as R  # noqa: N812
from camoptics.radiometry.photometric.gradient import normals_to_stereographic
from camoptics.radiometry.photometric.shading import METHODS, evaluate_sfs, shape_from_shading
from camoptics.radiometry.photometric.shading.ikeuchi_horn1981 import occluding_boundary_fg

OBLIQUE = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
FRONT = np.array([0.0, 0.0, 1.0])


def _run(scene, light, method, **kw):
    img = R.render(scene, light).images[0]
    res = shape_from_shading(img, light, scene.mask, method=method, albedo=1.0, **kw)
    return res, evaluate_sfs(res, scene.normals, scene.height)


def test_occluding_boundary_points_along_the_silhouette_normal() -> None:
    sc = R.sphere_scene(64)
    f, g, b = occluding_boundary_fg(sc.mask)
    np.testing.assert_allclose(np.hypot(f, g)[b], 2.0, atol=1e-9)  # on f^2 + g^2 = 4
    ft, gt = normals_to_stereographic(sc.normals[b])
    # the true boundary-pixel normals point the same way (their radius is < 2: pixel centres
    # lie inside the contour)
    cosang = (f[b] * ft + g[b] * gt) / (np.hypot(f[b], g[b]) * np.hypot(ft, gt))
    err_deg = np.degrees(np.arccos(np.clip(cosang, -1, 1)))
    assert err_deg.mean() < 1.0 and err_deg.max() < 2.0  # from a pixelated silhouette
    # viewer frame: the right-hand edge of the sphere has f = -2 (normal +x, z towards the viewer)
    row = 32
    col = np.flatnonzero(b[row])[-1]
    assert f[row, col] == pytest.approx(-2.0, abs=0.05)


# (scene, light, method) -> pinned (mean depth error px, std px, mean gradient error, mean deg).
# Ikeuchi-Horn with its boundary pixels at their own slant and Gauss-Newton on the finest level;
# the 1981 iteration with the boundary on f^2 + g^2 = 4 measured (0.045, 0.070, 0.021, 0.27) and
# (1.32, 1.51, 0.213, 4.22).
PINNED = {
    ("sphere", "front", "ikeuchi-horn"): (0.038, 0.051, 0.010, 0.226),
    ("sphere", "oblique", "ikeuchi-horn"): (0.843, 0.956, 0.084, 2.69),
    ("sphere", "front", "strips"): (0.031, 0.076, 0.015, 0.126),
    ("sphere", "oblique", "strips"): (0.035, 0.076, 0.014, 0.154),
}


@pytest.mark.parametrize(("scene_name", "light_name", "method"), list(PINNED))
def test_sphere_errors_are_pinned(scene_name, light_name, method) -> None:
    light = FRONT if light_name == "front" else OBLIQUE
    res, err = _run(R.sphere_scene(64), light, method)
    depth, std, grad, ang = PINNED[(scene_name, light_name, method)]
    assert err.mean_depth_error_px == pytest.approx(depth, rel=0.15, abs=0.01)
    assert err.std_depth_error_px == pytest.approx(std, rel=0.15, abs=0.01)
    assert err.mean_gradient_error == pytest.approx(grad, rel=0.15, abs=0.005)
    assert err.mean_angular_error_deg == pytest.approx(ang, rel=0.15, abs=0.05)
    # discretisation floor: the same integration of the true normals
    assert err.depth_floor_px < 0.02
    if method == "strips":
        assert err.coverage > 0.95 and res.height is not None
    else:
        assert err.coverage == 1.0


@pytest.mark.slow
def test_vase_ikeuchi_horn_errors_are_pinned() -> None:
    # (was (0.927, 1.050, 0.088, 3.31) and (1.151, 1.514, 0.170, 4.28) with the 1981 iteration
    # and the boundary on the contour circle)
    for light, (depth, std, grad, ang) in [
        (FRONT, (0.914, 1.032, 0.080, 3.26)),
        (OBLIQUE, (0.815, 1.008, 0.093, 3.49)),
    ]:
        _, err = _run(R.vase_scene(96), light, "ikeuchi-horn")
        assert err.mean_depth_error_px == pytest.approx(depth, rel=0.15)
        assert err.std_depth_error_px == pytest.approx(std, rel=0.15)
        assert err.mean_gradient_error == pytest.approx(grad, rel=0.15)
        assert err.mean_angular_error_deg == pytest.approx(ang, rel=0.15)
        # integrating the TRUE vase normals errs by 0.017 px: the floor of the integrator
        assert err.depth_floor_px == pytest.approx(0.017, abs=0.005)


def test_explicit_update_of_the_1981_paper_also_converges() -> None:
    _, err = _run(R.sphere_scene(48), FRONT, "ikeuchi-horn", lam=1.0, update="explicit")
    assert err.mean_angular_error_deg < 2.5


def test_strips_need_a_singular_point() -> None:
    sc = R.sphere_scene(48)
    img = R.render(sc, FRONT).images[0]
    dark_centre = np.where(sc.mask, img.max() - img + 0.05, 0)  # a brightness minimum
    with pytest.raises(ValueError, match="singular point"):
        shape_from_shading(dark_centre, FRONT, sc.mask, method="strips")


def test_bad_arguments() -> None:
    sc = R.sphere_scene(32)
    img = R.render(sc, FRONT).images[0]
    assert set(METHODS) == {"ikeuchi-horn", "strips"}
    with pytest.raises(ValueError, match="method is invalid"):
        shape_from_shading(img, FRONT, sc.mask, method="pentland")
    with pytest.raises(ValueError, match="light"):
        shape_from_shading(img, [0, 0], sc.mask)
    with pytest.raises(ValueError, match="mask"):
        shape_from_shading(img, FRONT, np.ones((3, 3), bool))
    with pytest.raises(ValueError, match="lambda"):
        shape_from_shading(img, FRONT, sc.mask, lam=-1)


def test_with_noise_strips_accumulate_error_and_ikeuchi_horn_does_not() -> None:
    # Woodham section 3.1: errors accumulate along characteristic strips; the smoothness term
    # of Ikeuchi-Horn averages noise. 1 % Gaussian noise (seeded) on the oblique sphere:
    # measured IH 2.78 deg / depth std 0.92 px (noise-free 2.69 / 0.96); strips 5.22 deg / 6.3 px.
    rng = np.random.default_rng(0)
    sc = R.sphere_scene(64)
    img = R.render(sc, OBLIQUE).images[0]
    noisy = np.where(sc.mask, img + rng.normal(0, 0.01, img.shape), 0).astype(np.float32)
    errs = {}
    for method in ("ikeuchi-horn", "strips"):
        res = shape_from_shading(noisy, OBLIQUE, sc.mask, method=method, albedo=1.0)
        errs[method] = evaluate_sfs(res, sc.normals, sc.height)
    ih, st = errs["ikeuchi-horn"], errs["strips"]
    assert ih.mean_angular_error_deg == pytest.approx(2.78, rel=0.15)
    assert ih.std_depth_error_px == pytest.approx(0.92, rel=0.15)
    assert st.std_depth_error_px > 2 * ih.std_depth_error_px


def test_strips_from_several_singular_points_cover_the_vase() -> None:
    # The vase (light at the viewer) has singular points on its axis wherever f'(y) = 0;
    # strips from the convex ones: measured coverage 0.946, median 0.06 deg, mean 5.3 deg
    # (errors accumulate towards the silhouette); one seed alone covers 0.825.
    res, err = _run(R.vase_scene(96), FRONT, "strips")
    assert len(res.info["singular_points_xy"]) == 2
    assert err.coverage == pytest.approx(0.946, abs=0.03)
    assert err.median_angular_error_deg < 0.25
    assert res.height is None  # two seeds: unrelated height constants
    _, one = _run(R.vase_scene(96), FRONT, "strips", seeds=1)
    assert one.coverage < err.coverage - 0.08  # the second seed reaches the other bulge


def test_ikeuchi_horn_128_vase_at_most_the_1981_error() -> None:
    # Acceptance (issue 18): a 128 x 128 vase with the error at most today's (the 1981 iteration,
    # boundary on the contour circle: 4.15 deg, 32-55 s on a loaded 2-core machine); Gauss-
    # Newton on the finest level with the boundary slant: 3.50 deg in 2-5 s (times in
    # benchmarks/bench_shading.py, not asserted here).
    sc = R.vase_scene(128)
    res, err = _run(sc, OBLIQUE, "ikeuchi-horn")
    assert res.info["solver"] == "gauss-newton"
    assert err.mean_angular_error_deg <= 3.6 < 4.15


def test_boundary_slant_of_a_sphere() -> None:
    from camoptics.radiometry.photometric.shading.ikeuchi_horn1981 import (
        boundary_pixels,
        boundary_slant,
        silhouette_normals,
    )

    # Closed form: a boundary pixel centre 0.5 px inside the contour of a sphere of radius r has
    # sin(slant) = 1 - 0.5 / r (r = 0.45 * 128 = 57.6 px: 82.4 deg); the true normals of the
    # rendered sphere at those centres lie at 80-90 deg (their sub-pixel positions vary).
    sc = R.sphere_scene(128)
    ux, uy = silhouette_normals(sc.mask)
    b = boundary_pixels(sc.mask)
    slant = np.degrees(boundary_slant(sc.mask, ux, uy))[b]
    edge = np.degrees(np.arcsin(1 - 0.5 / 57.6))
    assert np.median(slant) == pytest.approx(edge, abs=1.0)
    true = np.degrees(np.arccos(sc.normals[b][:, 2]))
    assert abs(np.median(slant) - np.median(true)) < 2.0


def test_strips_refuse_a_highlight_but_start_beside_one() -> None:
    # A Lambertian sphere lit from the viewer plus a Torrance-Sparrow highlight at its centre:
    # the brightest point is the highlight (brighter than the albedo can make it), not a
    # singular point, and strips refuse it; with the highlight moved away from the singular
    # point (oblique light: the Lambertian peak n = s, the highlight at the half vector), strips
    # start from the true singular point.
    sc = R.sphere_scene(64)
    shiny = R.render(sc, FRONT, reflectance="lambertian+torrance-sparrow", rho_s=0.6,
                     sigma=0.1).images[0]
    with pytest.raises(ValueError, match="specular maxima"):
        shape_from_shading(shiny, FRONT, sc.mask, method="strips", albedo=1.0)
    res, err = _run(sc, OBLIQUE, "strips")
    assert res.info["specular_maxima_refused"] == 0 and err.mean_angular_error_deg < 0.3
