"""Normal integration: closed forms, rendered scenes, Quéau's vase and DiLiGenT depth (BiNI)."""

from __future__ import annotations

import numpy as np
import pytest

from camoptics.radiometry.photometric.integrate import (
    integrate_gradients,
    integrate_normals,
    log_depth_gradients,
)
from camoptics.radiometry.photometric.render import sphere_scene, vase_scene
from tests.conftest import shared_path


def _rmse_after_offset(z: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> float:
    e = (z - truth)[mask]
    e = e - e.mean()
    return float(np.sqrt(np.mean(e * e)))


@pytest.mark.parametrize("method", ["lsq", "dct"])
def test_plane_is_exact(method):
    # z = 0.3 x - 0.2 y (y up): p = 0.3, q = -0.2 -> along a row z rises 0.3 per column and
    # down a column (rows go down, y goes down) z rises 0.2 per row.
    h, w = 20, 30
    z = integrate_gradients(np.full((h, w), 0.3), np.full((h, w), -0.2), method=method)
    rows, cols = np.mgrid[0:h, 0:w]
    truth = 0.3 * cols + 0.2 * rows
    # lsq: the 1e-9 Tikhonov term that fixes the constant bends the plane by ~1e-7.
    assert _rmse_after_offset(z, truth, np.ones((h, w), bool)) < 1e-6
    zs = integrate_gradients(np.full((h, w), 0.3), np.full((h, w), -0.2), method=method,
                             spacing=0.5)
    np.testing.assert_allclose(zs, 0.5 * z, atol=1e-6)


def test_fft_is_exact_for_a_periodic_surface():
    h, w = 32, 48
    rows, cols = np.mgrid[0:h, 0:w].astype(float)
    ax, ay = 2 * np.pi / w, 2 * np.pi * 2 / h
    z = np.sin(ax * cols) + np.cos(ay * rows)
    p = ax * np.cos(ax * cols)  # dz/dx
    q = ay * np.sin(ay * rows)  # dz/dy = -dz/drow
    est = integrate_gradients(p, q, method="fft")
    assert _rmse_after_offset(est, z, np.ones((h, w), bool)) < 1e-9


@pytest.mark.parametrize(("scene_fn", "limit"), [(sphere_scene, 0.25), (vase_scene, 0.15)])
def test_rendered_scenes_masked_solver(scene_fn, limit):
    # Ground truth: the renderer's analytic heights (pixel units). The masked solver is limited by
    # the finite-difference error at the steep rim only.
    scene = scene_fn(96)
    inner = scene.mask & (scene.normals[..., 2] > 0.2)
    z = integrate_normals(scene.normals, inner, method="lsq")
    assert _rmse_after_offset(z, scene.height, inner) < limit
    assert np.isnan(z[~inner]).all()


def test_perspective_log_depth_of_a_tilted_plane_is_exact():
    # Plane n . X = c in the camera frame; its depth is d(u, v) = c / (n_c . r(u, v)).
    K = np.array([[500.0, 0, 40.0], [0, 480.0, 30.0], [0, 0, 1]])
    h, w = 60, 80
    n_viewer = np.array([0.3, -0.2, 0.93])
    n_viewer /= np.linalg.norm(n_viewer)
    normals = np.broadcast_to(n_viewer, (h, w, 3)).copy()
    v, u = np.mgrid[0:h, 0:w].astype(float)
    n_c = n_viewer * [1, -1, -1]
    dot = n_c[0] * (u - K[0, 2]) / K[0, 0] + n_c[1] * (v - K[1, 2]) / K[1, 1] + n_c[2]
    depth = -2.0 / dot  # c = -2 (plane in front of the camera)
    gu, gv = log_depth_gradients(normals, K)
    assert np.isfinite(gu).all() and np.isfinite(gv).all()
    est = integrate_normals(normals, np.ones((h, w), bool), K=K, depth_scale=1.0)
    ratio = est / depth
    assert ratio.std() / ratio.mean() < 1e-4


def test_errors():
    with pytest.raises(ValueError, match="method is invalid"):
        integrate_gradients(np.zeros((4, 4)), np.zeros((4, 4)), method="magic")
    with pytest.raises(ValueError, match="mask"):
        integrate_gradients(np.zeros((4, 4)), np.zeros((4, 4)), np.ones((3, 4), bool))
    with pytest.raises(ValueError, match="normal map"):
        integrate_normals(np.zeros((4, 4)))


# ------------------------------------------------------------------------------------ real data


@pytest.fixture(scope="module")
def vase():
    import scipy.io

    d = scipy.io.loadmat(shared_path("photometric", "queau_vase", "vase.mat"))
    # Quéau's p = du/d(row), q = du/d(col) (README); ours: p = dz/dx = q_Q, q = dz/dy = -p_Q.
    return d["q"], -d["p"], d["u"], d["mask"] > 0


@pytest.mark.shared_data
def test_queau_vase_crop_fft_dct_lsq(vase):
    p, q, u, mask = vase
    # demo_1_survey.m crop rows 83:310, cols 90:180 (1-based). research/photometric.md measured
    # FFT 13.417, DCT 1.274, masked quadratic 0.072 without noise.
    sl = (slice(82, 310), slice(89, 180))
    pc, qc, uc, mc = p[sl], q[sl], u[sl], mask[sl]
    full = np.ones_like(mc)
    fft = _rmse_after_offset(integrate_gradients(pc, qc, full, method="fft"), uc, mc)
    dct = _rmse_after_offset(integrate_gradients(pc, qc, full, method="dct"), uc, mc)
    lsq = _rmse_after_offset(integrate_gradients(pc, qc, mc, method="lsq"), uc, mc)
    assert fft == pytest.approx(13.4, abs=0.1)  # measured 13.392
    assert dct == pytest.approx(1.27, abs=0.05)  # measured 1.274
    assert lsq <= 0.08  # measured 0.072


@pytest.mark.shared_data
def test_queau_vase_full_mask_with_noise(vase):
    p, q, u, mask = vase
    # Acceptance: masked solver RMSE <= 0.15 with the vase's mask (noise 0.5 % of max |grad|
    # as in demo_1_survey.m; research/photometric.md: 0.134).
    rng = np.random.default_rng(1)
    gmax = max(np.abs(p).max(), np.abs(q).max())
    pn = p + 0.005 * gmax * rng.standard_normal(p.shape) * mask
    qn = q + 0.005 * gmax * rng.standard_normal(q.shape) * mask
    rmse = _rmse_after_offset(integrate_gradients(pn, qn, mask, method="lsq"), u, mask)
    assert rmse <= 0.15  # measured 0.106 (0.108 without noise)


@pytest.mark.shared_data
def test_bini_cat_perspective_depth():
    from camoptics.radiometry.photometric.io import read_mask, read_normal_map

    root = shared_path("photometric", "bini_normals", "Fig7_diligent", "cat")
    n = read_normal_map(root / "normal_map.png")
    mask = read_mask(root / "mask.png")
    K = np.loadtxt(root / "K.txt")
    gt = np.load(root / "depth_gt.npz")["depth_gt"]
    d = integrate_normals(n, mask, K=K)
    ok = mask & np.isfinite(gt)
    scale = np.median(gt[ok] / d[ok])  # BiNI evaluation: median scale, then mean |error|
    made = np.mean(np.abs(scale * d[ok] - gt[ok]))
    # BiNI (k=2, discontinuity-aware) 0.074 mm; BiNI k=0 (quadratic) 1.607 mm per
    # research/photometric.md; our trapezoid-pair quadratic measures 0.398 mm.
    assert made < 0.45


# --------------------------------------------------------------------- bilateral integration


def _sphere_before_a_plane(size=96, r=26.0):
    """Orthographic height (px): a hemisphere standing 12 px in front of a tilted plane, so its
    rim is a depth discontinuity of 12-20 px (the normals there are tangent to the view)."""
    y, x = np.mgrid[0:size, 0:size].astype(float)
    X, Y = x - size / 2, size / 2 - y
    plane = 0.15 * X + 0.05 * Y
    inside = X * X + Y * Y < r * r
    sph = 12.0 + np.sqrt(np.clip(r * r - X * X - Y * Y, 0, None))
    z = np.where(inside, sph, plane)
    nz = np.where(inside, np.sqrt(np.clip(r * r - X * X - Y * Y, 0, None)) / r, 1.0)
    n = np.where(inside[..., None], np.stack([X / r, Y / r, nz], -1),
                 np.broadcast_to(np.array([-0.15, -0.05, 1.0]) / np.linalg.norm([-0.15, -0.05, 1]),
                                 (size, size, 3)))
    return z, n, inside


def test_bini_keeps_a_depth_discontinuity_that_lsq_blurs():
    # Ground truth: the analytic heights. The smooth solvers must connect the rim of the sphere
    # to the plane behind it; bilateral integration cuts that connection (Cao et al. 2022).
    z, n, inside = _sphere_before_a_plane()
    mask = np.ones(z.shape, bool)
    plane = ~inside
    e_lsq = _rmse_after_offset(integrate_normals(n, mask, method="lsq"), z, plane)
    e_bini = _rmse_after_offset(integrate_normals(n, mask, method="bini"), z, plane)
    assert e_bini < 0.25 * e_lsq  # measured 0.214 px against 1.541 px
    assert e_bini < 0.5  # px, on the plane behind the sphere


@pytest.fixture(scope="module")
def diligent_depth():
    from camoptics.radiometry.photometric.io import read_mask, read_normal_map

    def load(obj):
        root = shared_path("photometric", "bini_normals", "Fig7_diligent", obj)
        n = read_normal_map(root / "normal_map.png")
        return n, read_mask(root / "mask.png"), np.loadtxt(root / "K.txt"), np.load(
            root / "depth_gt.npz")["depth_gt"]

    return load


def _made(d, gt, mask):
    ok = mask & np.isfinite(gt) & np.isfinite(d)
    scale = np.median(gt[ok] / d[ok])  # BiNI evaluation: median scale, then mean |error|
    return float(np.mean(np.abs(scale * d[ok] - gt[ok])))


@pytest.mark.slow
@pytest.mark.shared_data
@pytest.mark.parametrize(("obj", "bini_mm", "lsq_mm"), [
    ("cat", 0.104, 0.398), ("cow", 0.072, 0.167), ("reading", 0.324, 0.846),
])
def test_bini_beats_smooth_integration_on_diligent(diligent_depth, obj, bini_mm, lsq_mm):
    # Acceptance (issue 18): on the nine DiLiGenT maps bini beats masked least squares on 7 of 9
    # and its mean is at most BiNI's published 1.5036 mm (Cao et al., repository results.tsv).
    # Measured on all nine (benchmarks/bench_photometric.py): bear 0.495 / 0.521, buddha
    # 0.668 / 0.982, cat 0.104 / 0.398, cow 0.072 / 0.167, goblet 8.510 / 4.133, harvest 1.924 /
    # 1.992, pot1 0.627 / 1.071, pot2 0.212 / 0.157, reading 0.324 / 0.846 mm (bini / lsq):
    # 7 of 9, mean 1.437 mm. Three of the smaller objects are re-measured here.
    n, mask, K, gt = diligent_depth(obj)
    d = integrate_normals(n, mask, K=K, method="bini")
    assert _made(d, gt, mask) == pytest.approx(bini_mm, rel=0.05)
    assert _made(integrate_normals(n, mask, K=K), gt, mask) == pytest.approx(lsq_mm, rel=0.05)


def test_lsq_on_the_full_rectangle_and_by_amg_equal_the_factorisation():
    from camoptics.radiometry.photometric.integrate import _lsq

    rng = np.random.default_rng(5)
    h, w = 60, 70
    y, x = np.mgrid[0:h, 0:w]
    z = np.sin(x / 9.0) * np.cos(y / 13.0) * 5
    gu = np.gradient(z, axis=1) + 0.01 * rng.normal(size=(h, w))
    gv = np.gradient(z, axis=0) + 0.01 * rng.normal(size=(h, w))
    for mask in (np.ones((h, w), bool), (x - 35) ** 2 + (y - 30) ** 2 < 28**2):
        direct = _lsq(gu, gv, mask, "direct")
        for solver in ("auto", "amg"):
            other = _lsq(gu, gv, mask, solver)
            d = (other - direct)[mask]
            assert np.abs(d - d.mean()).max() < 1e-6 * np.ptp(direct[mask])
