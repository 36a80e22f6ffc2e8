"""Lensfun distortion and TCA imported through lensfunpy, against lensfunpy's own Modifier.

No lens in ../shared/data is both in Lensfun and calibrated by us (the calibration sets have no
EXIF and come from unnamed webcams and a surround-view fisheye; the frobisher JPEGs name the body,
a Canon EOS 5D Mark II at 16 mm, but not the lens, and have no board), so the import is checked
against lensfunpy 1.18 (Lensfun 0.3.4): ``Modifier.apply_subpixel_geometry_distortion`` with
``scale=1`` gives, for every corrected pixel and channel, where it comes from in the original.
Lensfun evaluates its ptlens model with a precision of about 1e-4 relative (up to 0.06 px on
these sizes; its poly5 agrees with the formula to 4e-4 px), so that is the tolerance.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

lf = pytest.importorskip("lensfunpy", reason="lensfunpy not installed (optional extra 'lensfun')")

from camoptics.radiometry import lensdb  # noqa: E402

CASES = [
    # body, lens, focal mm, image size: ptlens (3:2), the same lens on an APS-C body (crop 1.613 vs
    # the calibration's 1.611), a portrait frame, a phone calibrated on 4:3 (ptlens with a strong
    # odd term), a compact's poly5
    ("Canon EOS 5D Mark II", "Canon EF 24-105mm f/4L IS USM", 24.0, (600, 400)),
    ("Canon EOS 550D", "Canon EF 24-105mm f/4L IS USM", 24.0, (600, 400)),
    ("Canon EOS 5D Mark II", "Canon EF 16-35mm f/2.8L II USM", 20.0, (300, 450)),
    ("Apple iPhone XS", "iPhone XS back camera", 4.25, (400, 300)),
    ("Canon PowerShot G12", "PowerShot G12", 6.1, (400, 300)),
]


def _modifier_map(prof: lensdb.LensProfile, focal_mm: float) -> np.ndarray:
    db = lf.Database()
    cam = db.find_cameras(prof.camera.maker, prof.camera.model)[0]
    lens = next(x for x in db.find_lenses(cam, prof.lens_maker, None) if x.model == prof.lens_model)
    mod = lf.Modifier(lens, cam.crop_factor, *prof.image_size)
    mod.initialize(focal_mm, 8.0, 1000.0, scale=1.0, flags=lf.ModifyFlags.DISTORTION | lf.ModifyFlags.TCA)
    return mod.apply_subpixel_geometry_distortion()  # (H, W, 3, 2): x, y per channel


@pytest.mark.parametrize("body,lens,focal,size", CASES)
def test_imported_distortion_and_tca_match_lensfuns_modifier(body, lens, focal, size):
    prof = lensdb.lens_profile(body, lens, focal * 1e-3, size)
    ref = _modifier_map(prof, focal)
    tol = 1e-3 if prof.distortion_model == "poly5" else 0.1  # Lensfun's ptlens arithmetic (see above)
    for c in range(3):
        sx, sy = prof.source_pixels(c)
        assert float(max(np.abs(sx - ref[..., c, 0]).max(), np.abs(sy - ref[..., c, 1]).max())) < tol
    # the CameraModel: a ray of the nominal pinhole lands where Lensfun samples the green channel,
    # within the residual the fit reports (+ Lensfun's own arithmetic)
    cam, resid = prof.camera_model()
    nominal = prof.nominal_camera()
    w, h = size
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    rays = np.stack([(xx - nominal.cx) / nominal.fx, (yy - nominal.cy) / nominal.fy, np.ones_like(xx)], -1)
    px = cam.project(rays.reshape(-1, 3)).reshape(h, w, 2)
    assert float(np.abs(px - ref[..., 1, :]).max()) < resid + tol
    if prof.distortion_model in ("poly3", "poly5"):
        assert resid < 1e-6 and cam.lens_model == "opencv5"  # exact in OpenCV's model
    else:
        assert resid < 2e-3 * w  # measured 0.0006-0.0017 px (Canon lenses), 0.14 px (iPhone, opencv8)


def test_tca_as_per_channel_scales():
    # EF 24-105 at 24 mm: poly3 TCA whose cubic term is small, so a scale per channel is close
    prof = lensdb.lens_profile("Canon EOS 5D Mark II", "Canon EF 24-105mm f/4L IS USM", 0.024, (600, 400))
    (sr, sg, sb), err = prof.tca_scales()
    assert prof.tca_model == "poly3" and sg == 1.0
    assert sr == pytest.approx(1.0011, abs=2e-4) and sb == pytest.approx(1.0000, abs=2e-4)
    assert err < 0.05  # px, the scale against the full poly3 over the frame
    corr = prof.correct_tca(np.ones((400, 600, 3), np.float32))
    np.testing.assert_allclose(corr, 1.0, atol=1e-6)  # a grey frame stays grey


def test_unknown_lens_and_bad_focal_are_one_line_errors():
    with pytest.raises(ValueError, match="not in Lensfun's database"):
        lensdb.lens_profile("Canon EOS 5D Mark II", "Nonexistent 13mm f/0.7", 0.013, (60, 40))
    with pytest.raises(ValueError, match="focal length must be positive"):
        lensdb.lens_profile("Canon EOS 5D Mark II", "EF 24-105mm f/4L IS USM", 0.0, (60, 40))


def _dng_with_exif(path: Path, codes: np.ndarray) -> Path:
    import tifffile

    tags = [
        (50706, 1, 4, (1, 4, 0, 0), True), (271, 2, 0, "Canon", True), (272, 2, 0, "Canon EOS 5D Mark II", True),
        (50721, 10, 9, (10000, 10000, 0, 1, 0, 1, 0, 1, 10000, 10000, 0, 1, 0, 1, 0, 1, 10000, 10000), True),
        (50778, 3, 1, 21, True), (50728, 5, 3, (1, 1, 1, 1, 1, 1), True),
        (33421, 3, 2, (2, 2), True), (33422, 1, 4, (0, 1, 1, 2), True),
        (50714, 4, 1, (0,), True), (50717, 4, 1, 65535, True),
        (37386, 5, 1, (24, 1), True), (33437, 5, 1, (8, 1), True),  # FocalLength 24 mm, FNumber 8
    ]
    tifffile.imwrite(path, codes, photometric=32803, subfiletype=0, extratags=tags)
    return path


def test_correct_with_lensfun_equals_lensfuns_own_correction(tmp_path, run_cli):
    # The whole path of `correct --lensfun-camera --lensfun-lens`: a smooth scene, decoded half
    # size (300 x 200), flat-fielded by Lensfun's vignetting at f/8 and resampled where Lensfun's
    # Modifier says each corrected pixel comes from (cubic, per channel).
    import cv2
    import tifffile

    h, w = 400, 600
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    scene = 0.3 + 0.15 * np.sin(xx / 37.0) * np.cos(yy / 29.0)
    codes = np.rint(scene * 60000).astype(np.uint16)
    (tmp_path / "in").mkdir()
    p = _dng_with_exif(tmp_path / "in" / "shot.dng", codes)
    body, lens = "Canon EOS 5D Mark II", "EF 24-105mm f/4L IS USM"
    code, _, err = run_cli("correct", p, "--out", tmp_path / "out", "--lensfun-camera", body,
                           "--lensfun-lens", lens, "--json")
    assert code == 0, err
    got = tifffile.imread(tmp_path / "out" / "shot.tif").astype(np.float64)
    from camoptics.radiometry.raw import decode_raw

    raw = decode_raw(p).image.astype(np.float64)  # half size, camera RGB
    db = lf.Database()
    cam = db.find_cameras("Canon", "Canon EOS 5D Mark II")[0]
    lf_lens = db.find_lenses(cam, "Canon", "Canon EF 24-105mm f/4L IS USM")[0]
    mod = lf.Modifier(lf_lens, cam.crop_factor, 300, 200)
    mod.initialize(24.0, 8.0, 1000.0, scale=1.0, pixel_format=np.float32, flags=lf.ModifyFlags.ALL)
    flat = raw.astype(np.float32).copy()
    assert mod.apply_color_modification(flat)  # Lensfun's vignetting correction
    src = mod.apply_subpixel_geometry_distortion()

    def remap(maps):
        return np.stack([cv2.remap(np.ascontiguousarray(flat[..., c]), *maps(c), cv2.INTER_CUBIC)
                         for c in range(3)], axis=-1)

    inner = (slice(4, -4), slice(4, -4))
    # with Lensfun's own positions: they differ from the formula by up to 0.06 px (its ptlens
    # arithmetic), 0.3 % of this scene's values where it is steepest
    want = remap(lambda c: (src[..., c, 0], src[..., c, 1]))
    assert float((np.abs(got[inner] - want[inner]) / want[inner]).max()) < 5e-3  # measured 2.7e-3
    # with the formula's positions (lens_profile, tested against Lensfun above): the same to float
    prof = lensdb.lens_profile(body, lens, 0.024, (300, 200))
    exact = remap(lambda c: tuple(m.astype(np.float32) for m in prof.source_pixels(c)))
    assert float((np.abs(got[inner] - exact[inner]) / exact[inner]).max()) < 1e-4
    import json

    side = json.loads((tmp_path / "out" / "shot.json").read_text())
    names = [s["step"] for s in side["steps"]]
    assert names.index("flat_field") < names.index("lensfun_geometry") < names.index("white_balance")
    geo = side["steps"][names.index("lensfun_geometry")]
    assert geo["distortion"]["model"] == "ptlens" and geo["camera_model"]["lens_model"] in ("opencv5", "opencv8")
    code, _, err = run_cli("correct", p, "--out", tmp_path / "o2", "--lensfun-lens", lens)
    assert code == 2 and "needs both the camera body and the lens" in err
    code, _, err = run_cli("correct", p, "--out", tmp_path / "o3", "--lensfun-camera", body,
                           "--lensfun-lens", "No such lens 3mm")
    assert code == 2 and "not in Lensfun's database" in err
