"""Vignetting model, fit and Lensfun agreement.

References: lensfunpy 1.18 (Lensfun 0.3.4) Modifier and ``interpolate_vignetting``
(research notes 5.2: EF 24-105 @ 24 mm f/8 1000 m, corner gain 4.0000); ground-truth renders.
"""

from __future__ import annotations

import numpy as np
import pytest

from camoptics.calibration.models import CameraModel
from camoptics.radiometry import vignetting as V  # noqa: N812

K_TRUE = np.array([[-0.30, 0.05, -0.02], [-0.25, 0.02, -0.01], [-0.35, 0.08, -0.03]])


@pytest.fixture(scope="module")
def cam() -> CameraModel:
    K = [[230.0, 0, 163.0], [0, 230.0, 117.5], [0, 0, 1]]
    return CameraModel((320, 240), K, [-0.12, 0.03, 0.0005, -0.0003, 0.0], "opencv5")


@pytest.fixture(scope="module")
def truth(cam: CameraModel) -> np.ndarray:
    return V.render_flat_field(cam.image_size, K_TRUE, camera=cam, level=1.0)


@pytest.fixture(scope="module")
def flats(cam: CameraModel) -> list[np.ndarray]:
    return [V.render_flat_field(cam.image_size, K_TRUE, camera=cam, noise_sigma=0.005, dust=8, seed=s)
            for s in range(3)]


@pytest.mark.parametrize("centre", ["principal", "fit"])
def test_fit_rendered_flat_within_half_percent(cam, truth, flats, centre) -> None:
    # Done-when line: cos^4 from a known CameraModel x a known polynomial + noise + dust, fitted
    # to within 0.5 % everywhere
    model = V.fit_vignetting(flats, camera=cam, centre=centre)
    err = np.abs(model.falloff() / truth - 1)
    assert float(err.max()) < 0.005
    assert model.cos4 and model.entries[0].camera == cam.to_dict()
    np.testing.assert_allclose(model.entries[0].centre_px, (163.0, 117.5), atol=0.5)
    assert model.meta["dust_tile_fraction"] > 0  # the dust tiles were found and left out


def test_fit_finds_an_offset_centre_without_camera() -> None:
    size = (240, 180)
    k = [-0.4, 0.1, -0.02]
    centre = (130.0, 84.0)
    flats = [V.render_flat_field(size, k, centre_px=centre, noise_sigma=0.003, seed=s) for s in range(2)]
    model = V.fit_vignetting(flats, centre="fit")
    np.testing.assert_allclose(model.entries[0].centre_px, centre, atol=1.0)
    truth = V.render_flat_field(size, k, centre_px=centre, level=1.0)
    assert float(np.abs(model.falloff() / truth - 1).max()) < 0.005


def test_json_round_trip_is_self_contained(cam, flats, tmp_path) -> None:
    model = V.fit_vignetting(flats[:1], camera=cam, focal_length_m=0.024, f_number=8.0)
    path = model.save(tmp_path / "v.json")
    back = V.VignettingModel.load(path)
    assert back == model
    np.testing.assert_array_equal(back.falloff(), model.falloff())
    with pytest.raises(ValueError, match="schema"):
        V.VignettingModel.from_dict({"schema": "other"})


def test_half_size_evaluation_matches_binned_full_size(cam, flats) -> None:
    model = V.fit_vignetting(flats[:1], camera=cam)
    full = model.falloff().astype(np.float64)
    half = model.falloff(out_size=(160, 120)).astype(np.float64)
    binned = full.reshape(120, 2, 160, 2, 3).mean(axis=(1, 3))
    np.testing.assert_allclose(half, binned, atol=2e-3)  # a smooth map: centre vs box average


def test_correct_flattens_a_flat_and_measured_flat_is_one_at_centre(cam, truth, flats) -> None:
    model = V.fit_vignetting(flats, camera=cam)
    flat_out = model.correct(truth)
    np.testing.assert_allclose(flat_out, 1.0, atol=0.005)
    mf = V.measured_flat(flats)
    assert float(np.median(mf[110:130, 150:170])) == pytest.approx(1.0, abs=0.01)


def test_entry_interpolation_and_errors() -> None:
    e1 = V.VignettingEntry(k=((-0.4, 0.0, 0.0),), centre_px=(9.5, 7.0), focal_length_m=0.024, f_number=4.0)
    e2 = V.VignettingEntry(k=((-0.2, 0.0, 0.0),), centre_px=(9.5, 7.0), focal_length_m=0.024, f_number=8.0)
    m = V.VignettingModel((20, 15), (e1, e2))
    assert m.entry_at(0.024, 4.0).k == e1.k  # exact hit
    k_mid = m.entry_at(0.024, 16 / 3).k[0][0]  # 4/N midway between 1 and 0.5: equal weights
    assert k_mid == pytest.approx(-0.3)
    with pytest.raises(ValueError, match="needs the camera"):
        V.VignettingModel((20, 15), (e1,), cos4=True)
    with pytest.raises(ValueError, match="needs a camera"):
        V.fit_vignetting(np.ones((15, 20, 3)), cos4=True)


# --- Lensfun -----------------------------------------------------------------------------------

CAMERA = ("Canon", "Canon EOS 5D Mark II")
LENS = ("Canon", "Canon EF 24-105mm f/4L IS USM")


def _lensfun():
    return pytest.importorskip("lensfunpy", reason="lensfunpy not installed (optional extra 'lensfun')")


@pytest.mark.parametrize("setting", [(24.0, 8.0, 1000.0), (30.0, 8.0, 1000.0), (35.0, 6.3, 3.0)])
def test_lensfun_import_agrees_with_modifier(setting) -> None:
    lf = _lensfun()
    W, H = 1500, 1000
    model = V.from_lensfun(*CAMERA, *LENS, (W, H))
    db = lf.Database()
    cam = db.find_cameras(*CAMERA)[0]
    lens = db.find_lenses(cam, *LENS)[0]
    focal, fnum, dist = setting
    mod = lf.Modifier(lens, cam.crop_factor, W, H)
    mod.initialize(focal, fnum, dist, pixel_format=np.float32, flags=lf.ModifyFlags.VIGNETTING)
    gain_lf = np.ones((H, W, 3), np.float32)
    assert mod.apply_color_modification(gain_lf)
    gain = 1.0 / model.falloff(focal * 1e-3, fnum, dist)
    assert float(np.abs(gain[..., 0] - gain_lf[..., 0]).max()) < 1e-4
    if setting == (24.0, 8.0, 1000.0):
        assert gain[0, 0, 0] == pytest.approx(4.0000, abs=5e-5)  # research notes 5.2


def test_lensfun_interpolation_matches_lensfunpy() -> None:
    _lensfun()
    import lensfunpy

    db = lensfunpy.Database()
    cam = db.find_cameras(*CAMERA)[0]
    lens = db.find_lenses(cam, *LENS)[0]
    model = V.from_lensfun(*CAMERA, *LENS, (300, 200))
    for focal, fnum, dist in [(30, 8, 1000), (24, 5.6, 1000), (35, 6.3, 3), (50, 11, 0.5), (90, 4.5, 1.5)]:
        ref = lens.interpolate_vignetting(focal, fnum, dist).terms
        ours = model.entry_at(focal * 1e-3, fnum, dist).k[0]
        np.testing.assert_allclose(ours, ref, atol=1e-5)


def test_lensfun_missing_lens_is_one_line_error() -> None:
    _lensfun()
    with pytest.raises(ValueError, match="not in Lensfun"):
        V.from_lensfun("Nikon", "D800", "Nikon", "24-70", (100, 100))


# --- strong falloff with dust: accuracy and an honest quality figure (issue 17) ----------------

# Ground truth rendered here: cos^4 of a CameraModel's real ray angles (distortion included) x a
# pa polynomial, principal point off the image centre, corner illumination 0.10-0.19 (<= 0.3).
STRONG = {
    "barrel, per-channel k": ((320, 240), 230.0, (163.0, 117.5), [-0.12, 0.03, 0.0005, -0.0003, 0.0],
                              [[-0.30, 0.05, -0.02], [-0.25, 0.02, -0.01], [-0.35, 0.08, -0.03]]),
    "wide pinhole": ((360, 240), 180.0, (178.0, 121.0), [0.0] * 5, [[-0.5, 0.15, -0.05]]),
    "strong barrel, steep k": ((300, 200), 260.0, (152.0, 97.0), [-0.25, 0.08, 0.0, 0.0, 0.0],
                               [[-0.9, 0.5, -0.3]]),
    "rising k1": ((400, 300), 200.0, (205.0, 146.0), [-0.05, 0.0, 0.0, 0.0, 0.0], [[0.1, -0.3, 0.1]]),
}


def _strong(name: str, seed: int) -> tuple[CameraModel, np.ndarray, list[np.ndarray], np.ndarray]:
    """Camera, true falloff, 3 flats (noise sigma 0.005 at level 0.7, 8 dust specks each) and the
    true dust mask (pixels a speck darkens by more than 0.1 % in any frame)."""
    size, f, pp, dist, k = STRONG[name]
    cam = CameraModel(size, [[f, 0, pp[0]], [0, f, pp[1]], [0, 0, 1]], dist, "opencv5")
    kk = np.broadcast_to(np.atleast_2d(k), (3, 3))
    truth = V.render_flat_field(size, kk, camera=cam, level=1.0)
    seeds = [10 * seed + i for i in range(3)]
    flats = [V.render_flat_field(size, kk, camera=cam, noise_sigma=0.005, dust=8, seed=s) for s in seeds]
    dust = np.zeros(truth.shape[:2], dtype=bool)
    for s in seeds:  # the same seed draws the same specks (before the noise)
        dust |= V.render_flat_field(size, kk, camera=cam, dust=8, seed=s, level=1.0)[..., 0] / truth[..., 0] < 0.999
    return cam, truth, flats, dust


def _measured_residual(
    flats: list[np.ndarray], falloff: np.ndarray, dust: np.ndarray, cell: int
) -> tuple[float, float]:
    """The corrected flats' residual measured with the true dust mask: RMS and worst cell of
    (mean of the clean pixels of a cell / level - 1), cells at least a quarter clean."""
    q = np.mean(flats, axis=0) / falloff
    q = q / np.median(q[~dust], axis=0) - 1.0
    h, w = dust.shape
    vals = []
    for y in range(0, h - cell + 1, cell):
        for x in range(0, w - cell + 1, cell):
            ok = ~dust[y : y + cell, x : x + cell]
            if ok.mean() >= 0.25:
                vals.append(q[y : y + cell, x : x + cell][ok].mean(axis=0))
    v = np.abs(np.array(vals))
    return float(np.sqrt(np.mean(v**2))), float(v.max())


def _central(err: np.ndarray) -> np.ndarray:
    h, w = err.shape[:2]
    my, mx = int(0.05 * h), int(0.05 * w)
    return err[my : h - my, mx : w - mx]


@pytest.mark.parametrize("with_camera", [True, False], ids=["camera", "no-camera"])
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("name", list(STRONG))
def test_strong_falloff_with_dust_is_corrected_and_reported_honestly(name, seed, with_camera) -> None:
    # Done-when line of issue 17: corner illumination <= 0.3, dust, with and without --camera:
    # corrected flat within 0.5 % (camera) / 1 % (none) over the central 90 % of each side, and
    # the reported residual within a factor 1.5 of the one measured with the true dust mask.
    # Measured here (4 shapes x 3 seeds): max error 0.10 % with the camera, 0.24 % without;
    # reported / measured RMS 0.98-1.18, worst tile 0.69-1.41.
    cam, truth, flats, dust = _strong(name, seed)
    assert float(truth.min()) <= 0.3
    model = V.fit_vignetting(flats, camera=cam if with_camera else None)
    fall = model.falloff()
    err = np.abs(fall / truth - 1)
    assert float(_central(err).max()) < (0.005 if with_camera else 0.01)
    rep = model.meta["residual"]
    rms, worst = _measured_residual(flats, fall, dust, rep["cell_px"])
    assert 1 / 1.5 < rep["rms_relative"] / rms < 1.5
    assert 1 / 1.5 < rep["max_relative"] / worst < 1.5
    assert model.entries[0].rms_relative == rep["rms_relative"]
    if not with_camera:  # the fitted pinhole's cos^4 and the centre
        assert model.cos4 and "pinhole" in model.meta["natural_falloff"]
        np.testing.assert_allclose(model.entries[0].centre_px, cam.K[:2, 2], atol=1.0)


@pytest.mark.parametrize("name", ["barrel, per-channel k", "rising k1"])
def test_a_bad_model_is_reported_as_bad_and_refused(name) -> None:
    # The failure of the issue: the polynomial alone about the image centre, on a strong falloff
    # off-centre, is off by 6-17 %; the reported residual must say so (within 1.5x of the truth)
    # and the fit is refused by default, naming the remedy.
    _, truth, flats, dust = _strong(name, 0)
    bad = V.fit_vignetting(flats, cos4=False, centre="image", max_residual=None)
    fall = bad.falloff()
    assert float(_central(np.abs(fall / truth - 1)).max()) > 0.05
    rep = bad.meta["residual"]
    rms, worst = _measured_residual(flats, fall, dust, rep["cell_px"])
    assert rms > 0.02 and 1 / 1.5 < rep["rms_relative"] / rms < 1.5
    assert 1 / 1.5 < rep["max_relative"] / worst < 1.5
    with pytest.raises(ValueError, match=r"beyond noise.*expected at most 1 %"):
        V.fit_vignetting(flats, cos4=False, centre="image")
    # the same model checked on other flats of the lens gives the same verdict
    other = V.flat_field_residual(bad, _strong(name, 1)[2])
    assert other.beyond_noise_rms > 0.02


def test_dust_mask_cannot_take_a_smooth_falloff_for_dust() -> None:
    # Tile grids of a corrected flat: a radial misfit of -15 % at the corners and an off-centre
    # tilt of 4 % across the frame (smooth, global) are never dust; one speck is.
    rng = np.random.default_rng(3)
    hb, wb = 64, 85
    yy, xx = np.mgrid[0:hb, 0:wb].astype(float)
    r = np.hypot(xx - (wb - 1) / 2, yy - (hb - 1) / 2) / np.hypot((wb - 1) / 2, (hb - 1) / 2)
    noise = rng.normal(0, 0.002, (hb, wb))
    for smooth in (1 - 0.15 * r**4, 1 + 0.04 * (xx / wb - 0.5) + 0.02 * (yy / hb - 0.5)):
        assert not V.dust_mask(smooth + noise, r, 1 / 50).any()
        speck = smooth * (1 - 0.2 * np.exp(-((xx - 20) ** 2 + (yy - 40) ** 2) / (2 * 2.0**2)))
        mask = V.dust_mask(speck + noise, r, 1 / 50)
        # the speck (sigma 2 tiles, 20 % deep) shades 0.4 % (2 noise sigma) out to 5.6 tiles
        assert mask[40, 20] and np.all(np.hypot(xx[mask] - 20, yy[mask] - 40) < 8)
