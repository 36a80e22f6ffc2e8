"""Photometric stereo: closed-form renders, error cases, and the real data's published numbers."""

from __future__ import annotations

import numpy as np
import pytest

from camoptics.radiometry.photometric.hayakawa1994 import align_normals
from camoptics.radiometry.photometric.lookup import calibrate_lookup_table
from camoptics.radiometry.photometric.render import render, sphere_scene, vase_scene
from camoptics.radiometry.photometric.sample import sample_lights
from camoptics.radiometry.photometric.stereo import (
    FLAG_FEW_READINGS,
    FLAG_OUTSIDE,
    PhotometricResult,
    angular_error_deg,
    photometric_stereo,
)
from tests.conftest import shared_path

LIGHTS = np.array(
    [[0.0, 0.0, 1.0], [0.5, 0.0, 0.866], [-0.5, 0.0, 0.866], [0.0, 0.5, 0.866],
     [0.0, -0.5, 0.866], [0.35, 0.35, 0.866]]
)
LIGHTS = LIGHTS / np.linalg.norm(LIGHTS, axis=1, keepdims=True)


def _errors_of_all_methods(images, lights, mask, gt, **kw) -> dict[str, float]:
    """Mean angular error (deg) of every calibrated method on one data set."""
    out = {}
    for method in ("ls", "shadow", "trimmed", "irls", "robust"):
        res = photometric_stereo(images, lights, mask, method=method, **kw)
        out[method] = float(angular_error_deg(res.normals, gt, mask).mean())
    return out


def _ring_lights(rng: np.random.Generator, k: int, elevations_deg: tuple[float, float]):
    """K lights on two rings (a common rig), rotated at random, azimuth +-6 deg, elevation
    +-5 deg jitter."""
    az = (np.linspace(0, 2 * np.pi, k, endpoint=False) + rng.uniform(0, 2 * np.pi)
          + rng.uniform(-0.1, 0.1, k))
    el = np.radians(np.asarray(elevations_deg)[np.arange(k) % 2] + rng.uniform(-5, 5, k))
    return np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def shiny_render(seed: int, k: int, *, intensities=None):
    """The tests' own renders with real-camera pathologies (independent of the data sets the
    methods were developed on): 16 lights on a vase with cast shadows (rings at 30 / 55 deg
    elevation), or 10 lights on a sphere (35 / 60 deg); Lambertian albedo 0.7 plus
    Torrance-Sparrow highlights (rho_s 0.5, sigma 0.15 rad); attached shadows; Gaussian noise
    0.5 % of full scale; 16-bit quantisation with the brightest 0.5 % of readings saturated."""
    rng = np.random.default_rng(seed)
    if k >= 16:
        lights, scene, cast = _ring_lights(rng, k, (30.0, 55.0)), vase_scene(96), True
    else:
        lights, scene, cast = _ring_lights(rng, k, (35.0, 60.0)), sphere_scene(96), False
    ren = render(scene, lights, intensities, "lambertian+torrance-sparrow", albedo=0.7,
                 rho_s=0.5, sigma=0.15, cast_shadows=cast)
    im = np.clip(ren.images + 0.005 * rng.standard_normal(ren.images.shape), 0, None)
    peak = np.percentile(im[:, scene.mask], 99.5)
    im = np.round(np.clip(im / peak, 0, 1) * 65535).astype(np.uint16)
    return scene, lights, im


@pytest.mark.parametrize(("k", "seed", "limit"), [(16, 7001, 0.6), (16, 7002, 0.6),
                                                  (10, 7003, 1.0), (10, 7004, 1.0)])
def test_default_robust_is_the_best_method_on_fresh_renders(k, seed, limit):
    # Acceptance (issue 18): <= 0.6 deg on the 16-light render, <= 1.0 on the 10-light one, and
    # within 5 % of our best method; seeds never used while developing (1-5 were; measured
    # there robust 0.36-0.45 / 0.61-0.69, irls 0.42-0.46 / 1.08-1.17, trimmed ~3, ls ~13).
    scene, lights, im = shiny_render(seed, k)
    err = _errors_of_all_methods(im, lights, scene.mask, scene.normals)
    assert err["robust"] <= limit
    assert err["robust"] <= 1.05 * min(err.values())
    assert err["ls"] > 10 * err["robust"]  # the render does defeat least squares


def test_robust_assumptions_hold_on_a_lambertian_object():
    # Without highlights or shadows stage 2 readmits every reading: the exact answer, like ls.
    scene = sphere_scene(48)
    ren = render(scene, LIGHTS, None, "lambertian", albedo=0.6)
    lit = _lit_by_all(scene.normals, scene.mask, LIGHTS)
    res = photometric_stereo(ren.images, LIGHTS, lit)
    assert res.method == "robust"
    assert angular_error_deg(res.normals, scene.normals, lit).max() < 1e-3
    assert res.n_used[lit].min() == len(LIGHTS)


@pytest.mark.parametrize(("k", "seed"), [(16, 7011), (10, 7012)])
def test_estimated_intensities_match_the_true_ones(k, seed):
    # Acceptance (issue 18): lamps differing 2x; with estimate_intensities the error is within
    # 10 % of the error with the true intensities. Measured (6 renders): 0.0-0.3 % worse,
    # strengths within 0.2 %; without intensities 10-19 deg.
    rng = np.random.default_rng(seed + 1)
    e = rng.uniform(1.0, 2.0, k)
    e[:2] = (1.0, 2.0)
    scene, lights, im = shiny_render(seed, k, intensities=e)
    true = photometric_stereo(im, lights, scene.mask, intensities=e)
    est = photometric_stereo(im, lights, scene.mask, estimate_intensities=True)
    e_true = angular_error_deg(true.normals, scene.normals, scene.mask).mean()
    e_est = angular_error_deg(est.normals, scene.normals, scene.mask).mean()
    assert e_est <= 1.10 * e_true
    ratio = est.intensities / e
    np.testing.assert_allclose(ratio / np.exp(np.log(ratio).mean()), 1.0, atol=0.01)
    assert est.summary()["estimated_intensities"][0] == pytest.approx(est.intensities[0])
    with pytest.warns(UserWarning, match="unequal lamps"):
        none = photometric_stereo(im, lights, scene.mask)
    assert angular_error_deg(none.normals, scene.normals, scene.mask).mean() > 5 * e_true
    with pytest.raises(ValueError, match="got both"):
        photometric_stereo(im, lights, scene.mask, intensities=e, estimate_intensities=True)


def test_equal_lamps_raise_no_warning():
    import warnings

    scene, lights, im = shiny_render(7021, 16)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        photometric_stereo(im, lights, scene.mask)  # spread measured 1.02-1.12 on such renders


def _lit_by_all(normals: np.ndarray, mask: np.ndarray, lights: np.ndarray, cos_min: float = 0.05):
    shade = normals.reshape(-1, 3) @ lights.T
    return mask & (shade.min(axis=1) > cos_min).reshape(mask.shape)


def test_lambertian_sphere_exact_normals_and_rgb_albedo():
    # Ground truth: the analytic sphere of the renderer; Lambertian images are exactly linear in
    # rho n where every light is above the surface, so LS must return the normals to rounding.
    scene = sphere_scene(48)
    inten = np.linspace(0.6, 1.4, 18).reshape(6, 3)
    albedo = np.array([0.9, 0.5, 0.2])
    ren = render(scene, LIGHTS, inten, "lambertian", albedo=albedo)
    lit = _lit_by_all(scene.normals, scene.mask, LIGHTS)
    res = photometric_stereo(ren.images, LIGHTS, lit, method="ls", intensities=inten)
    err = angular_error_deg(res.normals, scene.normals, lit)
    assert err.max() < 1e-3  # float32 rounding only
    np.testing.assert_allclose(res.albedo[lit], np.broadcast_to(albedo, (lit.sum(), 3)), atol=1e-5)
    assert res.residuals[lit].max() < 1e-5
    assert res.normals.dtype == np.float32 and res.normals.shape == (48, 48, 3)
    assert np.all(res.normals[~lit] == 0) and np.all(res.flags[~lit] & FLAG_OUTSIDE)


def test_forgetting_intensities_biases_and_uint16_matches_float():
    scene = sphere_scene(40)
    inten = np.array([1.0, 0.3, 1.0, 1.0, 2.0, 1.0])
    ren = render(scene, LIGHTS, inten, "lambertian", albedo=0.7)
    lit = _lit_by_all(scene.normals, scene.mask, LIGHTS)
    good = photometric_stereo(ren.images, LIGHTS, lit, method="ls", intensities=inten)
    with pytest.warns(UserWarning, match="unequal lamps"):
        bad = photometric_stereo(ren.images, LIGHTS, lit, method="ls")
    assert angular_error_deg(good.normals, scene.normals, lit).mean() < 1e-3
    assert angular_error_deg(bad.normals, scene.normals, lit).mean() > 5.0
    # 16-bit input is scaled by 1/65535 inside; the normals agree to quantisation.
    u16 = np.round(ren.images / ren.images.max() * 65535).astype(np.uint16)
    r16 = photometric_stereo(u16, LIGHTS, lit, method="ls", intensities=inten)
    assert angular_error_deg(r16.normals, good.normals, lit).max() < 0.05


def test_chunked_ls_equals_one_block_and_all_pixel_paths():
    scene = vase_scene(64)
    ren = render(scene, LIGHTS, None, "lambertian", albedo=np.array([0.8, 0.6, 0.4]))
    one = photometric_stereo(ren.images, LIGHTS, scene.mask, method="ls", chunk=10**7)
    many = photometric_stereo(ren.images, LIGHTS, scene.mask, method="ls", chunk=97)
    np.testing.assert_allclose(many.normals, one.normals, atol=1e-6)
    np.testing.assert_allclose(many.albedo, one.albedo, atol=1e-6)
    gray = ren.images.mean(axis=-1)
    full = photometric_stereo(gray, LIGHTS, None, method="ls", chunk=1000)  # the reshape path
    assert full.flags.max() <= 4 and np.isfinite(full.normals).all()
    # residuals=False: one whole-stack matmul, the same normals and albedo, residuals NaN
    fast = photometric_stereo(gray, LIGHTS, None, method="ls", residuals=False)
    np.testing.assert_allclose(fast.normals, full.normals, atol=1e-6)
    np.testing.assert_allclose(fast.albedo, full.albedo, atol=1e-6)
    np.testing.assert_array_equal(fast.flags, full.flags)
    assert np.isnan(fast.residuals).all()


def test_shadowed_pixels_are_flagged_never_nan():
    # Grazing lights leave the sphere's rim lit by fewer than 3 of them.
    lights = sample_lights(4, (10.0,))
    scene = sphere_scene(48)
    ren = render(scene, lights, None, "lambertian")
    res = photometric_stereo(ren.images, lights, scene.mask, method="shadow")
    assert np.isfinite(res.normals).all() and np.isfinite(res.albedo).all()
    few = (res.flags & FLAG_FEW_READINGS) > 0
    assert few.sum() > 10
    kept = ren.images > 0.005 * ren.images[:, scene.mask].max()  # the default threshold
    n_kept = kept.sum(axis=0)
    np.testing.assert_array_equal(few, scene.mask & (n_kept < 3))
    assert res.summary()["pixels_few_readings"] == int(few.sum())


@pytest.fixture(scope="module")
def shiny_sphere():
    # Sphere with Torrance-Sparrow highlights and attached shadows from 16 lights.
    lights = sample_lights(16, (30.0, 55.0))
    scene = sphere_scene(48)
    ren = render(scene, lights, None, "lambertian+torrance-sparrow", rho_s=0.4, sigma=0.15)
    return scene, lights, ren, photometric_stereo(ren.images, lights, scene.mask, method="ls")


@pytest.mark.parametrize("method", ["shadow", "trimmed", "robust", "irls"])
def test_robust_methods_beat_ls_on_highlights_and_shadows(method, shiny_sphere):
    scene, lights, ren, ls = shiny_sphere
    rob = photometric_stereo(ren.images, lights, scene.mask, method=method)
    e_ls = angular_error_deg(ls.normals, scene.normals, scene.mask).mean()
    e_rob = angular_error_deg(rob.normals, scene.normals, scene.mask).mean()
    assert e_rob < 0.6 * e_ls
    assert np.isfinite(rob.normals).all()


def test_lookup_table_from_a_sphere_inverts_a_vase():
    # Woodham's table: calibrated on a sphere of the same (non-Lambertian) material.
    lights = sample_lights(8, (40.0, 65.0))
    kw = dict(rho_s=0.3, sigma=0.2)
    sphere = sphere_scene(128)
    cal = render(sphere, lights, None, "lambertian+torrance-sparrow", **kw)
    table = calibrate_lookup_table(cal.images, sphere.normals, sphere.mask)
    vase = vase_scene(96)
    obj = render(vase, lights, None, "lambertian+torrance-sparrow", albedo=0.6, **kw)
    lit = _lit_by_all(vase.normals, vase.mask, lights, 0.1)
    res = photometric_stereo(obj.images, lights, lit, method="lookup", table=table)
    ls = photometric_stereo(obj.images, lights, lit, method="ls")
    e = angular_error_deg(res.normals, vase.normals, lit)
    assert np.median(e) < 1.0  # table spacing of a 128 px sphere (~0.9 deg between normals)
    assert e.mean() < angular_error_deg(ls.normals, vase.normals, lit).mean()
    with pytest.raises(ValueError, match="LookupTable"):
        photometric_stereo(obj.images, lights, lit, method="lookup")


def test_hayakawa_recovers_normals_up_to_rotation():
    scene = sphere_scene(48)
    lights = LIGHTS
    ren = render(scene, lights, None, "lambertian", albedo=0.8)
    lit = _lit_by_all(scene.normals, scene.mask, lights)
    res = photometric_stereo(ren.images, None, lit, method="hayakawa")
    assert "rotation" in res.ambiguity and "GBR" in res.ambiguity
    aligned, T = align_normals(res.normals, scene.normals, lit)
    assert angular_error_deg(aligned, scene.normals, lit).max() < 0.05
    np.testing.assert_allclose(np.abs(np.linalg.det(T)), 1.0, atol=1e-9)
    lights_aligned = res.lights @ T.T
    cos = np.sum(lights_aligned * lights, axis=1)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.05


def test_angular_error_small_angles_and_zero_vectors():
    a = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    b = np.array([[np.sin(1e-6), 0.0, np.cos(1e-6)], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(angular_error_deg(a, b), [np.degrees(1e-6), 90.0, 90.0],
                               rtol=1e-9)


def test_result_round_trips_through_dict():
    scene = sphere_scene(16)
    ren = render(scene, LIGHTS, None, "lambertian")
    res = photometric_stereo(ren.images, LIGHTS, scene.mask, method="trimmed")
    back = PhotometricResult.from_dict(res.to_dict())
    for name in ("normals", "albedo", "flags", "residuals", "n_used", "lights"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name))
    assert back.method == "trimmed"
    with pytest.raises(AttributeError):
        res.method = "ls"  # frozen


def test_errors_say_expected_and_got():
    imgs = np.ones((3, 4, 5))
    with pytest.raises(ValueError, match="at least 3 lights, got 2"):
        photometric_stereo(imgs[:2], LIGHTS[:2])
    coplanar = np.array([[1.0, 0, 0], [0, 1.0, 0], [0.6, 0.8, 0]])
    with pytest.raises(ValueError, match=r"coplanar.*condition number"):
        photometric_stereo(imgs, coplanar)
    with pytest.raises(ValueError, match="different sizes"):
        photometric_stereo([np.ones((4, 5)), np.ones((4, 5)), np.ones((5, 4))], LIGHTS[[0, 1, 3]])
    with pytest.raises(ValueError, match="expected 3 light directions"):
        photometric_stereo(imgs, LIGHTS[:4])
    with pytest.raises(ValueError, match="mask"):
        photometric_stereo(imgs, LIGHTS[[0, 1, 3]], np.ones((5, 4), bool))
    with pytest.raises(ValueError, match="method is invalid"):
        photometric_stereo(imgs, LIGHTS[[0, 1, 3]], method="magic")


# ------------------------------------------------------------------------------------ real data


@pytest.fixture(scope="module")
def ball():
    from camoptics.radiometry.photometric.io import read_diligent

    return read_diligent(shared_path("photometric", "diligent_ball"))


@pytest.mark.slow
@pytest.mark.shared_data
def test_diligent_ball_least_squares_matches_official_baseline(ball):
    import scipy.io

    # Official DiLiGenT least-squares result file vs GT = 4.10 deg (Shi et al. 2019 table; the
    # file's own value is 4.096, measured in ../shared/research/photometric.md).
    off = scipy.io.loadmat(shared_path("photometric", "diligent_ball", "ballPNG_Normal_l2.mat"))
    official = angular_error_deg(off["Normal_L2"], ball.normals_gt, ball.mask).mean()
    assert official == pytest.approx(4.10, abs=0.01)
    res = photometric_stereo(ball.images, ball.lights, ball.mask, method="ls",
                             intensities=ball.intensities)
    ours = angular_error_deg(res.normals, ball.normals_gt, ball.mask).mean()
    assert abs(ours - official) < 0.2  # measured 4.175
    assert angular_error_deg(res.normals, off["Normal_L2"], ball.mask).mean() < 0.1  # 0.079
    assert res.summary()["pixels_flagged"] == 0


@pytest.mark.slow
@pytest.mark.shared_data
def test_diligent_ball_default_robust_is_the_best_method(ball):
    # Acceptance (issue 18): the default robust method <= 1.8 deg on DiLiGenT ball (best
    # published non-learning method 1.74, Shi et al. 2014) and within 5 % of the best of our
    # methods. Measured: robust 1.575, trimmed 1.913, irls 1.957, shadow 3.190, ls 4.175.
    err = _errors_of_all_methods(ball.images, ball.lights, ball.mask, ball.normals_gt,
                                 intensities=ball.intensities)
    assert err["robust"] <= 1.8
    assert err["robust"] <= 1.05 * min(err.values())
    assert err["shadow"] <= 3.3 and err["irls"] <= 2.1  # the other methods as measured before


@pytest.mark.slow
@pytest.mark.shared_data
def test_diligent_ball_hayakawa_up_to_rotation(ball):
    # research/photometric.md: Hayakawa + oracle rotation 4.36 deg; ours measures 4.26.
    res = photometric_stereo(ball.images, None, ball.mask, method="hayakawa",
                             intensities=ball.intensities)
    aligned, _ = align_normals(res.normals, ball.normals_gt, ball.mask)
    assert angular_error_deg(aligned, ball.normals_gt, ball.mask).mean() < 4.5


@pytest.mark.shared_data
def test_rps_bunny_with_highlights():
    from camoptics.radiometry.photometric.io import read_mask

    root = shared_path("photometric", "rps_bunny_synthetic")
    images = np.load(root / "bunny_specular.npz")["images"]
    lights = np.load(root / "lights.npy")
    gt = np.load(root / "gt_normal.npy")
    mask = read_mask(root / "mask.png")
    # The RPS demo converts to grey by the RGB mean; so do we here (equal lamps).
    err = _errors_of_all_methods(images, lights, mask, gt, gray_weights=(1, 1, 1),
                                 intensities=np.ones(len(lights)))
    # research/photometric.md: L2 18.47 deg, rank-trimmed 2.83. Acceptance (issue 18): robust
    # <= 2.9 and within 5 % of our best. Measured: robust 2.52, trimmed 2.91, irls 4.13.
    assert err["ls"] == pytest.approx(18.47, abs=0.05)
    assert err["robust"] <= 2.9
    assert err["robust"] <= 1.05 * min(err.values())


@pytest.mark.slow
@pytest.mark.shared_data
def test_diligent_ball_lookup_table_on_held_out_rows(ball):
    # Woodham's table from the ball itself: even rows (GT normals) calibrate, odd rows are
    # looked up. Same material and lights, so specularities are in the table: measured 1.06 deg
    # on the held-out rows, against 4.18 for least squares.
    even = np.zeros(ball.mask.shape, bool)
    even[::2] = True
    table = calibrate_lookup_table(ball.images, ball.normals_gt, ball.mask & even,
                                   intensities=ball.intensities)
    held_out = ball.mask & ~even
    res = photometric_stereo(ball.images, ball.lights, held_out, method="lookup", table=table,
                             intensities=ball.intensities)
    assert angular_error_deg(res.normals, ball.normals_gt, held_out).mean() < 1.5


@pytest.mark.parametrize("method", ["ls", "robust", "irls"])
def test_nan_and_black_pixels_are_flagged_not_propagated(method):
    from camoptics.radiometry.photometric.stereo import FLAG_DARK

    scene = sphere_scene(24)
    ren = render(scene, LIGHTS, None, "lambertian", albedo=0.5)
    images = ren.images.copy()
    images[:, 12, 12] = np.nan  # a dead pixel
    images[:, 12, 13] = 0.0  # a black one
    res = photometric_stereo(images, LIGHTS, scene.mask, method=method)
    for name in ("normals", "albedo", "residuals"):
        assert np.isfinite(getattr(res, name)).all(), name
    assert res.flags[12, 13] & FLAG_DARK
    assert res.flags[12, 12] & FLAG_DARK


@pytest.mark.slow
@pytest.mark.shared_data
def test_diligent_ball_strengths_estimated_without_its_intensity_file(ball):
    # DiLiGenT's light_intensities.txt was measured on a near-Lambertian target (Shi et al.
    # 2019); estimated here from the ball's own images: measured 1.4 % mean, 5.5 % max apart
    # (their spread is 6.0x); normals 2.02 deg against 1.58 with the file.
    with pytest.warns(UserWarning, match="unequal lamps"):
        photometric_stereo(ball.images, ball.lights, ball.mask, method="ls")
    res = photometric_stereo(ball.images, ball.lights, ball.mask, estimate_intensities=True)
    g = ball.intensities @ np.array([0.2989, 0.5870, 0.1140])
    g = g / np.exp(np.log(g).mean())
    rel = res.intensities / g
    assert np.abs(rel - 1).mean() < 0.03 and np.abs(rel - 1).max() < 0.08
    assert angular_error_deg(res.normals, ball.normals_gt, ball.mask).mean() < 2.3


@pytest.mark.shared_data
def test_psbox_unequal_lamps_are_noticed():
    # PSBox's 12 lamps differ ~2.2x (its own light-strength estimation); no intensities ship.
    from camoptics.radiometry.photometric.io import read_photometric_folder
    from camoptics.radiometry.photometric.lights import read_lights

    root = shared_path("photometric", "psbox")
    ds = read_photometric_folder(root / "Objects")
    lights = read_lights(root / "light_directions.txt")
    sub = ds.images[:, ::4, ::4]  # the check samples pixels anyway
    with pytest.warns(UserWarning, match=r"unequal lamps: light \d+ looks 2\.\d+x"):
        photometric_stereo(sub, lights, method="ls")
