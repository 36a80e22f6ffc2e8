"""The direct DNG reader (camoptics.radiometry.dng) against LibRaw: on DNGs written here with every tag the
reader interprets (no shared data needed), and on the real DNGs of ../shared/data/raw."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from camoptics.radiometry import raw as R  # noqa: N812
from camoptics.radiometry.dng import read_dng_mosaic
from camoptics.radiometry.kdc import have_decoder as kdc_have_decoder
from tests.conftest import shared_path


def _ifd0_tags(model: str) -> list[tuple]:
    """The DNG version, names and colour tags (IFD 0 of a DNG)."""
    return [
        (50706, 1, 4, (1, 4, 0, 0), True),  # DNGVersion
        (50707, 1, 4, (1, 1, 0, 0), True),  # DNGBackwardVersion
        (271, 2, 0, "Camoptics", True),  # Make
        (272, 2, 0, model, True),  # Model
        (50708, 2, 0, f"Camoptics {model}", True),  # UniqueCameraModel
        # ColorMatrix1 (XYZ -> camera) of colorchart.dng, calibrated under D65
        (50721, 10, 9, (6461, 10000, -1164, 10000, -857, 10000, -3825, 10000, 11597, 10000,
                        2534, 10000, -416, 10000, 1540, 10000, 6039, 10000), True),
        (50778, 3, 1, 21, True),  # CalibrationIlluminant1 = D65
        (50728, 5, 3, (500, 1000, 1000, 1000, 700, 1000), True),  # AsShotNeutral
    ]


def _write_dng(
    path: Path,
    codes: np.ndarray,
    *,
    pattern: tuple[int, int, int, int] = (1, 0, 2, 1),  # GRBG
    black: tuple[int, ...] = (256, 260, 264, 258),
    black_dim: tuple[int, int] = (2, 2),
    white: int = 60000,
    active: tuple[int, int, int, int] | None = (2, 4, 62, 84),
    table: np.ndarray | None = None,
    extra: list[tuple] | None = None,
) -> Path:
    """A minimal DNG 1.4 with a Bayer mosaic and the tags LibRaw needs to read it."""
    import tifffile

    tags = [
        *_ifd0_tags("Synthetic DNG"),
        (33421, 3, 2, (2, 2), True),  # CFARepeatPatternDim
        (33422, 1, 4, pattern, True),  # CFAPattern
        (50713, 3, 2, black_dim, True),  # BlackLevelRepeatDim
        (50714, 4, len(black), black, True),  # BlackLevel
        (50717, 4, 1, white, True),  # WhiteLevel
    ]
    if active is not None:
        tags.append((50829, 4, 4, active, True))
    if table is not None:
        tags.append((50712, 3, len(table), tuple(int(x) for x in table), True))
    tags += extra or []
    tifffile.imwrite(path, codes.astype(np.uint16), photometric=32803, subfiletype=0, extratags=tags)
    return path


@pytest.fixture()
def codes() -> np.ndarray:
    rng = np.random.default_rng(4)
    return rng.integers(200, 4000, (64, 88)).astype(np.uint16)


def _libraw(path: Path) -> tuple[np.ndarray, R.RawInfo]:
    with R._open(path) as raw:
        return np.array(raw.raw_image_visible), R._info(raw, path)


def test_synthetic_dng_equals_libraw(tmp_path, codes):
    # a linearisation table with a kink (and shorter than the codes: the last entry repeats)
    x = np.arange(3000)
    table = np.where(x < 1000, 2 * x, 2000 + 3 * (x - 1000)).astype(np.uint16)
    p = _write_dng(tmp_path / "synth.dng", codes, table=table)
    m = read_dng_mosaic(p)
    assert m is not None and m.pattern == "GRBG"
    lib_vis, lib = _libraw(p)
    np.testing.assert_array_equal(m.data, lib_vis)  # active area and linearisation, exactly
    full = np.full(65536, table[-1], np.uint16)
    full[: table.size] = table
    np.testing.assert_array_equal(m.data, full[codes][2:62, 4:84])
    info = R.read_raw_info(p)
    assert info.cfa_pattern == lib.cfa_pattern == "GRBG"
    assert info.pattern_indices == lib.pattern_indices
    assert info.black_levels == pytest.approx(lib.black_levels)
    assert info.white_level == lib.white_level == 60000
    assert info.size == lib.size == (80, 60)
    assert info.camera_wb == pytest.approx(lib.camera_wb, rel=1e-5)
    assert info.daylight_wb == pytest.approx(lib.daylight_wb, rel=2e-4)
    np.testing.assert_allclose(info.color_matrix, lib.color_matrix, atol=3e-4)


def test_synthetic_dng_decodes_like_the_libraw_path(tmp_path, codes, monkeypatch):
    p = _write_dng(tmp_path / "synth.dng", codes)
    fast = R.decode_raw(p, demosaic_method="half")
    assert "tifffile" in fast.steps["decoder"]
    monkeypatch.setattr(R, "_dng_source", lambda path, white_level: None)
    slow = R.decode_raw(p, demosaic_method="half")
    assert "LibRaw" in slow.steps["decoder"]
    np.testing.assert_allclose(fast.image, slow.image, rtol=0, atol=1e-7)
    np.testing.assert_array_equal(fast.saturated, slow.saturated)
    # black per CFA position: the G at (0, 0) of GRBG has black 256, the R at (0, 1) 260
    m = R.read_mosaic(p)
    raw = codes[2:62, 4:84].astype(np.float64)
    assert m.data[0, 0] == pytest.approx((raw[0, 0] - 256) / (60000 - 256), rel=1e-6)
    assert m.data[0, 1] == pytest.approx((raw[0, 1] - 260) / (60000 - 260), rel=1e-6)


@pytest.mark.parametrize(
    "kw",
    [
        {"extra": [(50715, 10, 2, (1, 1, -1, 1), True)]},  # BlackLevelDeltaH not zero
        {"active": (1, 4, 61, 84)},  # odd origin: the CFA phase would change
        {"pattern": (0, 0, 1, 2)},  # not a Bayer quad
        {"black": (256, 260, 264), "black_dim": (1, 3)},  # a repeat the reader does not handle
    ],
)
def test_unusual_dngs_are_left_to_libraw(tmp_path, codes, kw):
    p = _write_dng(tmp_path / "odd.dng", codes, **kw)
    assert read_dng_mosaic(p) is None


def test_non_dng_files_are_left_to_libraw(tmp_path):
    import tifffile

    plain = tmp_path / "plain.dng"  # a TIFF without DNGVersion
    tifffile.imwrite(plain, np.zeros((8, 8), np.uint16))
    assert read_dng_mosaic(plain) is None
    renamed = _write_dng(tmp_path / "synth.dng", np.zeros((64, 88), np.uint16)).rename(tmp_path / "x.tif")
    assert read_dng_mosaic(renamed) is None  # only .dng files are parsed
    junk = tmp_path / "junk.dng"
    junk.write_bytes(b"II*\x00 not really a tiff")
    assert read_dng_mosaic(junk) is None
    with pytest.raises(ValueError, match="expected a raw file LibRaw can read"):
        R.decode_raw(junk)


@pytest.mark.shared_data
def test_colorchart_dng_bit_for_bit_with_libraw():
    p = Path(shared_path("raw", "tinydng_colorchart_dng", "colorchart.dng"))
    m = read_dng_mosaic(p)
    assert m is not None and m.decoder == "tifffile, uncompressed"
    lib_vis, lib = _libraw(p)
    np.testing.assert_array_equal(m.data, lib_vis)
    info = R.read_raw_info(p)
    for f in ("cfa_pattern", "pattern_indices", "black_levels", "white_level", "size", "exif"):
        assert getattr(info, f) == getattr(lib, f), f
    assert info.daylight_wb == pytest.approx(lib.daylight_wb, rel=1e-4)  # measured 4.6e-5


@pytest.mark.shared_data
def test_blackmagic_lossy_jpeg_tiles_agree_with_libraw_within_one_code():
    """Blackmagic.dng's tiles are 12-bit lossy DCT JPEG (SOF1): two IDCTs may round apart."""
    p = Path(shared_path("raw", "blackmagic_pocket4k_dng", "Blackmagic.dng"))
    m = read_dng_mosaic(p, threads=2)
    assert m is not None and "JPEG" in m.decoder
    lib_vis, lib = _libraw(p)
    d = m.data.astype(np.int64) - lib_vis.astype(np.int64)
    steps = np.diff(np.asarray(m.tags["LinearizationTable"], np.int64))
    assert np.abs(d).max() <= steps.max()  # one 12-bit code, i.e. one table step (<= 64 DN)
    assert (d != 0).mean() < 0.06  # measured 3.98 %
    assert abs(d.mean()) < 0.05  # DN, zero mean: measured 0.0073
    info = R.read_raw_info(p)
    for f in ("cfa_pattern", "pattern_indices", "black_levels", "white_level", "size"):
        assert getattr(info, f) == getattr(lib, f), f
    assert info.camera_wb == pytest.approx(lib.camera_wb, rel=1e-5)
    np.testing.assert_allclose(info.color_matrix, lib.color_matrix, atol=1e-4)
    # the decode stays linear against LibRaw's own mosaic (the oracle of the issue)
    d = R.decode_raw(p, demosaic_method="half")
    assert abs(R.linearity(p, d.image, "half")["slope"] - 1) < 1e-4


@pytest.mark.shared_data
@pytest.mark.parametrize(
    "folder,name,decoder",
    [
        # the DC50 has its own decoder (camoptics.radiometry.kdc, tests/radiometry/test_kdc.py) when built
        ("kodak_dc50_kdc", "RAW_KODAK_DC50.KDC", "camoptics RADC" if kdc_have_decoder() else "LibRaw"),
        ("nikon_uncompressed_nef", "Nikon_uncompressed.nef", "LibRaw"),
    ],
)
def test_other_raw_formats_are_not_read_as_dngs(folder, name, decoder):
    p = shared_path("raw", folder, name)
    assert read_dng_mosaic(p) is None
    assert decoder in R.decode_raw(p, demosaic_method="half").steps["decoder"]


def _worker_flag(_: int) -> bool:
    from camoptics.core.batch import in_worker

    return in_worker()


def test_in_worker_is_true_only_in_batch_workers():
    from camoptics.core.batch import in_worker, run_batch

    assert not in_worker()
    assert [r.value for r in run_batch(_worker_flag, [0, 1], workers=1, progress=False)] == [False, False]
    assert [r.value for r in run_batch(_worker_flag, [0, 1, 2], workers=2, progress=False)] == [True] * 3
    assert not in_worker()


def test_worker_mode_sets_and_restores_the_flag():
    from camoptics.core.batch import in_worker, worker_mode

    with worker_mode():
        assert in_worker()
        with worker_mode():
            assert in_worker()
        assert in_worker()
    assert not in_worker()
    with pytest.raises(RuntimeError), worker_mode():
        raise RuntimeError("boom")
    assert not in_worker()


def test_analog_balance_and_camera_calibration_enter_the_colour_matrix_as_in_libraw(tmp_path, codes):
    extra = [
        (50727, 5, 3, (1100, 1000, 1000, 1000, 900, 1000), True),  # AnalogBalance
        (50723, 10, 9, (1050, 1000, 0, 1, 0, 1, 0, 1, 1, 1, 0, 1, 0, 1, 0, 1, 950, 1000), True),
    ]
    p = _write_dng(tmp_path / "ab.dng", codes, extra=extra)
    plain = R.read_raw_info(_write_dng(tmp_path / "plain.dng", codes))
    info = R.read_raw_info(p)
    _, lib = _libraw(p)
    assert info.daylight_wb != pytest.approx(plain.daylight_wb, rel=1e-3)  # the tags matter
    assert info.daylight_wb == pytest.approx(lib.daylight_wb, rel=2e-4)
    np.testing.assert_allclose(info.color_matrix, lib.color_matrix, atol=3e-4)


def test_raw_in_a_subifd_behind_a_preview_as_cameras_write_it(tmp_path, codes):
    import tifffile

    ifd0 = _ifd0_tags("Sub")
    raw = [(33421, 3, 2, (2, 2), True), (33422, 1, 4, (0, 1, 1, 2), True), (50714, 4, 1, (256,), True),
           (50717, 4, 1, 16000, True)]
    p = tmp_path / "sub.dng"
    with tifffile.TiffWriter(p) as tw:  # IFD 0: an RGB preview; the mosaic in its SubIFD
        tw.write(np.zeros((16, 22, 3), np.uint8), photometric="rgb", subfiletype=1, subifds=1, extratags=ifd0)
        tw.write(codes, photometric=32803, subfiletype=0, extratags=raw)
    m = read_dng_mosaic(p)
    assert m is not None and m.pattern == "RGGB"
    lib_vis, lib = _libraw(p)
    np.testing.assert_array_equal(m.data, lib_vis)
    info = R.read_raw_info(p)
    assert info.black_levels == lib.black_levels and info.white_level == lib.white_level == 16000
    assert info.camera_wb == pytest.approx(lib.camera_wb, rel=1e-6)


# --- colour per the DNG specification 1.6, chapter 6 (issue 17) --------------------------------

# Two calibrations (Standard light A and D65) of a realistic camera (Blackmagic.dng's matrices),
# CameraCalibration and AnalogBalance that are not identity.
_CM = {1: [0.9495, -0.4550, 0.0283, -0.3570, 1.3227, 0.1950, -0.0463, 0.1549, 0.7350],
       2: [0.6880, -0.2475, -0.0487, -0.3926, 1.2011, 0.1579, -0.0892, 0.2006, 0.5815]}
_FM = {1: [0.4002, 0.4688, 0.0952, 0.0321, 0.9928, -0.0249, -0.0023, -0.4517, 1.2794],
       2: [0.6144, 0.3486, 0.0011, 0.2037, 0.9522, -0.1559, 0.0196, -0.2208, 1.0266]}
_CC = {1: [1.02, 0, 0, 0, 1, 0, 0, 0, 0.97], 2: [0.99, 0, 0, 0, 1, 0, 0, 0, 1.03]}
_AB = (1.05, 1.0, 0.95)
_PCS = np.array([0.3457 / 0.3585, 1.0, (1 - 0.3457 - 0.3585) / 0.3585])  # D50, the DNG PCS


def _srat(values, den=10000):
    out = []
    for v in values:
        out += [round(v * den), den]
    return tuple(out)


def _colour_dng(path: Path, codes: np.ndarray, neutral: np.ndarray, *, forward: bool) -> Path:
    import tifffile

    tags = [
        (50706, 1, 4, (1, 6, 0, 0), True), (50707, 1, 4, (1, 3, 0, 0), True),  # DNG 1.6, backward 1.3
        (271, 2, 0, "Camoptics", True), (272, 2, 0, "Dual", True), (50708, 2, 0, "Camoptics Dual", True),
        (50721, 10, 9, _srat(_CM[1]), True), (50722, 10, 9, _srat(_CM[2]), True),  # ColorMatrix1/2
        (50723, 10, 9, _srat(_CC[1]), True), (50724, 10, 9, _srat(_CC[2]), True),  # CameraCalibration1/2
        (50727, 5, 3, _srat(_AB), True),  # AnalogBalance
        (50728, 5, 3, _srat(neutral, 1000000), True),  # AsShotNeutral
        (50730, 10, 1, (-5, 10), True),  # BaselineExposure -0.5 EV
        (50778, 3, 1, 17, True), (50779, 3, 1, 21, True),  # CalibrationIlluminant1/2: A, D65
        (33421, 3, 2, (2, 2), True), (33422, 1, 4, (0, 1, 1, 2), True),  # RGGB
        (50714, 4, 1, (256,), True), (50717, 4, 1, 16000, True),
    ]
    if forward:
        tags += [(50964, 10, 9, _srat(_FM[1]), True), (50965, 10, 9, _srat(_FM[2]), True)]  # ForwardMatrix1/2
    tifffile.imwrite(path, codes, photometric=32803, subfiletype=0, extratags=tags)
    return path


def _spec_camera_to_xyz_d50(neutral, cm, fm, cc, ab, temps):
    """The specification's CameraToXYZ_D50, written out independently of camoptics.radiometry.dngcolour:
    the white's calibration weight g is the root of g = w(CCT(xy(g))) (brentq instead of the
    specification's xy iteration), its CCT by Robertson's method (colour-science), the Bradford
    adaptation from colour-science; CameraToXYZ_D50 = FM D inverse(AB CC) with
    D = inverse(diag(inverse(AB CC) neutral)), or CA inverse(AB CC CM) with CA white -> D50,
    scaled so that the neutral (largest channel 1) maps to the D50 white."""
    import colour
    from scipy.optimize import brentq

    n = np.asarray(neutral, float) / max(neutral)
    AB = np.diag(ab)

    def mix(mats, g):
        return g * np.reshape(mats[0], (3, 3)) + (1 - g) * np.reshape(mats[1], (3, 3))

    def xyz_to_camera(g):
        return AB @ mix(cc, g) @ mix(cm, g)

    def white_xy(g):
        return colour.XYZ_to_xy(np.linalg.solve(xyz_to_camera(g), n))

    def w(g):
        t = colour.temperature.uv_to_CCT_Robertson1968(colour.xy_to_UCS_uv(white_xy(g)))[0]
        return float(np.clip((1 / t - 1 / temps[1]) / (1 / temps[0] - 1 / temps[1]), 0.0, 1.0))

    g = brentq(lambda g: w(g) - g, 0.0, 1.0, xtol=1e-12)
    xy = white_xy(g)
    n = xyz_to_camera(g) @ colour.xy_to_XYZ(xy)  # the neutral as the matrices give it (= the tag's)
    n = n / n.max()
    if fm is not None:
        f = mix(fm, g)
        f = np.diag(_PCS / f.sum(axis=1)) @ f  # FM (1, 1, 1) is the D50 white
        to_ref = np.linalg.inv(AB @ mix(cc, g))
        return f @ np.linalg.inv(np.diag(to_ref @ n)) @ to_ref, g
    ca = colour.adaptation.matrix_chromatic_adaptation_VonKries(colour.xy_to_XYZ(xy), _PCS, transform="Bradford")
    m = ca @ np.linalg.inv(xyz_to_camera(g))
    return m / (m @ n)[1], g


def _planckian_xy(t):
    import colour

    if t >= 4000:
        return colour.temperature.CCT_to_xy_CIE_D(t)
    return colour.temperature.CCT_to_xy_Kang2002(t)


@pytest.mark.parametrize("forward", [True, False], ids=["ForwardMatrix", "ColorMatrix"])
@pytest.mark.parametrize("light,kelvin", [("tungsten", 3000.0), ("daylight", 5500.0), ("shade", 7500.0)])
def test_dual_illuminant_dng_develops_to_the_colour_of_the_specification(tmp_path, codes, light, kelvin, forward):
    # Done-when line of issue 17: a DNG with two illuminants (A 2850 K, D65 6500 K as the DNG SDK
    # names them) and ForwardMatrices develops, under a tungsten, a daylight and a shade white
    # balance, to the XYZ D50 of the specification's formula, to 1e-4 (shade is beyond D65: the
    # D65 calibration alone).
    import colour

    xy = _planckian_xy(kelvin)
    # the camera neutral of that light (the forward direction of the specification)
    g0 = 0.5
    for _ in range(50):
        t = colour.temperature.uv_to_CCT_Robertson1968(colour.xy_to_UCS_uv(xy))[0]
        g0 = float(np.clip((1 / t - 1 / 6500) / (1 / 2850 - 1 / 6500), 0, 1))
    cam = np.diag(_AB) @ (g0 * np.reshape(_CC[1], (3, 3)) + (1 - g0) * np.reshape(_CC[2], (3, 3))) @ (
        g0 * np.reshape(_CM[1], (3, 3)) + (1 - g0) * np.reshape(_CM[2], (3, 3)))
    neutral = cam @ colour.xy_to_XYZ(xy)
    neutral = np.round(neutral / neutral.max(), 6)
    p = _colour_dng(tmp_path / f"{light}.dng", codes, neutral, forward=forward)
    raw = R.decode_raw(p, demosaic_method="half", white_balance="none", colour="camera").image.astype(np.float64)
    dev = R.decode_raw(p, demosaic_method="half", white_balance="camera", colour="xyz-d50")
    ref_m, g = _spec_camera_to_xyz_d50(neutral, [_CM[1], _CM[2]], [_FM[1], _FM[2]] if forward else None,
                                       [_CC[1], _CC[2]], _AB, (2850.0, 6500.0))
    ref = raw @ ref_m.T
    assert float(np.abs(dev.image - ref).max()) < 1e-4
    rec = dev.steps["dng_white_balance"]
    assert rec["calibration1_weight"] == pytest.approx(g, abs=1e-6)
    assert rec["method"] == ("ForwardMatrix" if forward else "ColorMatrix + Bradford")
    assert rec["cct_k"] == pytest.approx(kelvin, rel=0.01)  # Robertson's CCT of the light's xy
    assert g == 0.0 if light == "shade" else 0 < g < 1  # beyond D65: the D65 calibration alone
    assert dev.steps["baseline_exposure_ev"] == pytest.approx(-0.5)
    # the neutral itself (largest raw channel 1, white-balanced) develops to the D50 white
    balanced = neutral / neutral.max() * np.asarray(dev.steps["white_balance_multipliers_rgb"])
    np.testing.assert_allclose(np.asarray(dev.steps["colour_matrix"]) @ balanced, _PCS, atol=1e-6)
    # D65 XYZ and linear sRGB: the D50 result through colour-science's Bradford and sRGB matrix
    d65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    ca = colour.adaptation.matrix_chromatic_adaptation_VonKries(_PCS, colour.xy_to_XYZ(d65), transform="Bradford")
    srgb = R.decode_raw(p, demosaic_method="half", white_balance="camera", colour="srgb-linear").image
    want = ref @ (np.asarray(colour.RGB_COLOURSPACES["sRGB"].matrix_XYZ_to_RGB) @ ca).T
    assert float(np.abs(srgb - want).max()) < 1e-4


@pytest.mark.shared_data
@pytest.mark.parametrize("folder,name", [("blackmagic_pocket4k_dng", "Blackmagic.dng"),
                                         ("tinydng_colorchart_dng", "colorchart.dng")])
def test_real_dngs_develop_to_the_colour_of_the_specification(folder, name):
    # Blackmagic.dng: two calibrations (A, D65) and ForwardMatrices, as shot 4109 K (weight 0.454
    # of A), BaselineExposure +2.654 EV. colorchart.dng: one ColorMatrix, no illuminant (used
    # alone), as shot 5301 K.
    import tifffile

    p = shared_path("raw", folder, name)
    with tifffile.TiffFile(p) as tif:
        from camoptics.radiometry.dng import _raw_page, merged_tags, tag_rationals

        tags = merged_tags((_raw_page(tif), tif.pages[0]))
    neutral = tag_rationals(tags["AsShotNeutral"], 3)
    raw = R.decode_raw(p, demosaic_method="half", colour="camera").image.astype(np.float64)
    dev = R.decode_raw(p, demosaic_method="half", white_balance="camera", colour="xyz-d50")
    cm = [tag_rationals(tags[f"ColorMatrix{n}"], 9) for n in (1, 2) if f"ColorMatrix{n}" in tags]
    fm = [tag_rationals(tags[f"ForwardMatrix{n}"], 9) for n in (1, 2) if f"ForwardMatrix{n}" in tags] or None
    cc = [tag_rationals(tags[f"CameraCalibration{n}"], 9) for n in (1, 2) if f"CameraCalibration{n}" in tags]
    ab = tag_rationals(tags["AnalogBalance"], 3)
    if len(cm) == 1:  # one calibration: the same matrices on both sides of the interpolation
        cm, cc = cm * 2, (cc or [np.eye(3).ravel()]) * 2
        fm = None if fm is None else fm * 2
    ref_m, g = _spec_camera_to_xyz_d50(neutral, cm, fm, cc, ab, (2850.0, 6500.0))
    ref = raw @ ref_m.T
    assert float(np.abs(dev.image - ref).max()) < 1e-4 * max(1.0, float(np.abs(ref).max()))
    if name == "Blackmagic.dng":
        assert dev.steps["dng_white_balance"]["calibration1_weight"] == pytest.approx(g, abs=1e-6)
        assert g == pytest.approx(0.4543, abs=1e-3)
        assert dev.steps["baseline_exposure_ev"] == pytest.approx(2.65412)
        assert R.read_raw_info(p).baseline_exposure_ev == pytest.approx(2.65412)


# --- DNG opcodes (specification 1.6, chapter 7), payloads built here from the byte layout -------

def _opcode(op_id: int, params: bytes, flags: int = 0) -> bytes:
    """One opcode: ID, DNG version 1.3.0.0, flags, byte count, parameters (all big-endian)."""
    import struct

    return struct.pack(">4I", op_id, 0x01030000, flags, len(params)) + params


def _oplist(*ops: bytes) -> bytes:
    import struct

    return struct.pack(">I", len(ops)) + b"".join(ops)


def _area(t=0, left=0, b=0, r=0, plane=0, planes=1, row_pitch=1, col_pitch=1) -> bytes:
    import struct

    return struct.pack(">4i4I", t, left, b, r, plane, planes, row_pitch, col_pitch)


def _gain_map(area: bytes, gains: np.ndarray) -> bytes:
    """GainMap (ID 9): the map covers the image from 0 to 1 in both directions."""
    import struct

    nv, nh = gains.shape[:2]
    mp = 1 if gains.ndim == 2 else gains.shape[2]
    head = struct.pack(">2I4dI", nv, nh, 1.0 / (nv - 1), 1.0 / (nh - 1), 0.0, 0.0, mp)
    return _opcode(9, area + head + struct.pack(f">{gains.size}f", *np.asarray(gains, np.float32).ravel()))


def _opcode_dng(path: Path, codes: np.ndarray, lists: dict[int, bytes], **kw) -> Path:
    tags = [(t, 7, len(b), b, True) for n, b in lists.items() for t in ({1: 51008, 2: 51009, 3: 51022}[n],)]
    return _write_dng(path, codes, extra=tags, **kw)


def _direct_gain(rows, cols, h, w, gains):
    """The GainMap formula written out: the map point at relative ((row + 0.5) / h, (col + 0.5) / w)
    bilinearly interpolated (map spacing 1 / (n - 1), origin 0)."""
    nv, nh = gains.shape
    out = np.empty((rows.size, cols.size))
    for a, row in enumerate(rows):
        fv = np.clip((row + 0.5) / h * (nv - 1), 0, nv - 1)
        i = min(int(fv), nv - 2)
        for b, col in enumerate(cols):
            fh = np.clip((col + 0.5) / w * (nh - 1), 0, nh - 1)
            j = min(int(fh), nh - 2)
            tv, th = fv - i, fh - j
            out[a, b] = ((1 - tv) * ((1 - th) * gains[i, j] + th * gains[i, j + 1])
                         + tv * ((1 - th) * gains[i + 1, j] + th * gains[i + 1, j + 1]))
    return out


def test_gain_map_in_list2_matches_the_formula_per_bayer_position(tmp_path, codes):
    # four maps, one per CFA position (Top/Left 0/1, pitch 2), as phones write them
    rng = np.random.default_rng(7)
    maps = [rng.uniform(0.8, 1.6, (5, 7)) for _ in range(4)]
    ops = [_gain_map(_area(i, j, 60, 80, row_pitch=2, col_pitch=2), maps[2 * i + j]) for i in (0, 1) for j in (0, 1)]
    p = _opcode_dng(tmp_path / "gain.dng", codes, {2: _oplist(*ops)})
    plain = R.read_mosaic(p, opcodes=False).data.astype(np.float64)
    got = R.read_mosaic(p).data.astype(np.float64)
    want = plain.copy()
    for i in (0, 1):
        for j in (0, 1):
            rows, cols = np.arange(i, 60, 2), np.arange(j, 80, 2)
            want[np.ix_(rows, cols)] *= _direct_gain(rows, cols, 60, 80, maps[2 * i + j])
    np.testing.assert_allclose(got, want, rtol=2e-6, atol=1e-7)
    dec = R.decode_raw(p, demosaic_method="half")
    assert [o["opcode"] for o in dec.steps["dng_opcodes"]] == ["GainMap"] * 4
    assert all(o["applied"] and o["list"] == 2 for o in dec.steps["dng_opcodes"])
    off = R.decode_raw(p, demosaic_method="half", opcodes=False)
    assert not any(o["applied"] for o in off.steps["dng_opcodes"]) and len(off.steps["dng_opcodes"]) == 4


@pytest.mark.parametrize("method", ["half", "bilinear", "ahd"])
def test_gain_map_dng_of_a_flat_comes_out_flat(tmp_path, method):
    # Done-when line of issue 17: a flat shaded by a lens (corner at 0.45 of the centre, off
    # centre, different per colour) and, per CFA position, a GainMap of the inverse shading on
    # a 31 x 41 grid: flat to 0.5 % after the decode (what is left is the map's own bilinear
    # interpolation: measured 0.28-0.29 % with 31 x 41 points, 1.7 % with 13 x 17), 60 % off before.
    import struct

    h, w = 120, 160
    tint = np.array([[1.0, 0.97], [0.97, 1.04]])

    def shade(row, col, i, j):
        return 1 - 0.55 * tint[i, j] * ((col - 83.0) ** 2 + (row - 58.0) ** 2) / (80.0**2 + 60.0**2)

    yy, xx = np.mgrid[0:h, 0:w]
    codes = np.rint(256 + 0.6 * (60000 - 256) * shade(yy, xx, yy % 2, xx % 2)).astype(np.uint16)
    nv, nh = 31, 41
    rows_k, cols_k = np.linspace(0, h - 1, nv), np.linspace(0, w - 1, nh)  # map points, in pixels
    ops = []
    for i in (0, 1):
        for j in (0, 1):
            gains = 1 / shade(rows_k[:, None], cols_k[None, :], i, j)
            # spacing and origin in the map's relative coordinates, (pixel + 0.5) / size
            head = struct.pack(">2I4dI", nv, nh, (rows_k[1] - rows_k[0]) / h, (cols_k[1] - cols_k[0]) / w,
                               0.5 / h, 0.5 / w, 1)
            params = _area(i, j, h, w, row_pitch=2, col_pitch=2) + head
            ops.append(_opcode(9, params + struct.pack(f">{gains.size}f", *gains.astype(np.float32).ravel())))
    p = _opcode_dng(tmp_path / "flat.dng", codes, {2: _oplist(*ops)}, active=None, black=(256,), black_dim=(1, 1),
                    pattern=(0, 1, 1, 2))
    img = R.decode_raw(p, demosaic_method=method).image.astype(np.float64)
    flat = img / np.median(img.reshape(-1, 3), axis=0)
    edge = 2 if method != "half" else 0  # the full-size demosaics' own 2-pixel border
    core = flat[edge : flat.shape[0] - edge, edge : flat.shape[1] - edge]
    assert float(np.abs(core - 1).max()) < 0.005
    raw = R.decode_raw(p, demosaic_method=method, opcodes=False).image.astype(np.float64)
    assert float(raw.min() / raw.max()) < 0.5  # the shading the GainMap removes


def _smooth_codes(h=64, w=88):
    """A smooth grey scene (low-frequency) under a coloured light on an RGGB mosaic, 16-bit codes."""
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    f = 0.45 + 0.2 * np.sin(xx / 13.0) * np.cos(yy / 11.0)
    colour = np.array([[1.1, 1.0], [1.0, 0.8]])[yy.astype(int) % 2, xx.astype(int) % 2]
    return np.rint(256 + colour * f * (60000 - 256)).astype(np.uint16)


def test_fix_vignette_radial_in_list3_matches_the_formula(tmp_path):
    import struct

    k, centre = (0.3, -0.1, 0.05, 0.02, -0.01), (0.55, 0.45)
    op = _opcode(3, struct.pack(">7d", *k, *centre))
    p = _opcode_dng(tmp_path / "vig.dng", _smooth_codes(), {3: _oplist(op)}, active=None, black=(256,),
                    black_dim=(1, 1), pattern=(0, 1, 1, 2))
    for method, (h, w) in (("bilinear", (64, 88)), ("half", (32, 44))):
        plain = R.decode_raw(p, demosaic_method=method, opcodes=False).image.astype(np.float64)
        got = R.decode_raw(p, demosaic_method=method).image.astype(np.float64)
        # the formula: gain 1 + k0 r^2 + ... + k4 r^10 at pixel centres, r over the largest distance
        # from (cx W, cy H) to a corner (relative coordinates: the same at half size)
        cx, cy = centre[0] * w, centre[1] * h
        rmax = np.hypot(max(cy, h - cy), max(cx, w - cx))
        yy, xx = np.mgrid[0:h, 0:w]
        r2 = ((xx + 0.5 - cx) ** 2 + (yy + 0.5 - cy) ** 2) / rmax**2
        gain = 1 + sum(kk * r2 ** (i + 1) for i, kk in enumerate(k))
        np.testing.assert_allclose(got, plain * gain[..., None], rtol=2e-6)


@pytest.mark.parametrize("planes", [1, 3])
def test_warp_rectilinear_in_list3_matches_the_formula(tmp_path, planes):
    import struct

    from scipy.ndimage import map_coordinates

    coefs = [(1.0, -0.08, 0.02, 0.0, 0.002, -0.001), (0.995, -0.075, 0.02, 0.0, 0.0, 0.0),
             (1.004, -0.085, 0.025, 0.0, 0.001, 0.0)][:planes]
    centre = (0.52, 0.47)
    params = struct.pack(">I", planes) + b"".join(struct.pack(">6d", *c) for c in coefs) + struct.pack(">2d", *centre)
    p = _opcode_dng(tmp_path / "warp.dng", _smooth_codes(), {3: _oplist(_opcode(1, params))}, active=None,
                    black=(256,), black_dim=(1, 1), pattern=(0, 1, 1, 2))
    plain = R.decode_raw(p, demosaic_method="bilinear", opcodes=False).image.astype(np.float64)
    got = R.decode_raw(p, demosaic_method="bilinear").image.astype(np.float64)
    h, w = plain.shape[:2]
    cx, cy = centre[0] * w, centre[1] * h
    rn = max(np.hypot(x - cx, y - cy) for x in (0, w) for y in (0, h))
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    dx, dy = (xx - cx) / rn, (yy - cy) / rn
    r2 = np.minimum(dx**2 + dy**2, 1.0)
    for c in range(3):
        kr0, kr1, kr2, kr3, kt0, kt1 = coefs[min(c, planes - 1)]
        ratio = kr0 + kr1 * r2 + kr2 * r2**2 + kr3 * r2**3
        sx = cx + rn * (dx * ratio + kt1 * (r2 + 2 * dx**2) + 2 * kt0 * dx * dy)
        sy = cy + rn * (dy * ratio + kt0 * (r2 + 2 * dy**2) + 2 * kt1 * dx * dy)
        # the undistorted image at the source positions, by scipy's cubic spline (not OpenCV's
        # cubic convolution): they differ by < 1e-3 on this smooth scene
        want = map_coordinates(plain[..., c], [np.clip(sy, 0, h - 1), np.clip(sx, 0, w - 1)], order=3, mode="nearest")
        inner = (slice(3, -3), slice(3, -3))
        assert float(np.abs(got[..., c][inner] - want[inner]).max()) < 1e-3
        assert float(np.abs(got[..., c] - plain[..., c]).max()) > 0.01  # the warp moved the scene


def test_fix_bad_pixels_constant_and_list_in_list1(tmp_path):
    import struct

    codes = _smooth_codes()
    bad_points = [(10, 10), (10, 11), (31, 40), (50, 77)]
    for r, c in bad_points[:2]:
        codes[r, c] = 0  # FixBadPixelsConstant: stored value 0 marks a dead pixel
    constant = _opcode(4, struct.pack(">2I", 0, 0))  # constant 0, BayerPhase 0 (R at the top-left)
    points = struct.pack(">4I", 31, 40, 50, 77)  # (row, col) pairs
    rect = struct.pack(">4I", 20, 60, 23, 63)  # top, left, bottom, right
    lst = _opcode(5, struct.pack(">3I", 0, 2, 1) + points + rect)  # BayerPhase, 2 points, 1 rectangle
    p = _opcode_dng(tmp_path / "bad.dng", codes, {1: _oplist(constant, lst)}, active=None, black=(256,),
                    black_dim=(1, 1), pattern=(0, 1, 1, 2))
    m = read_dng_mosaic(p)
    assert [r["pixels_fixed"] for r in m.opcode_records] == [2, 11]
    fixed = m.data.astype(np.float64)
    ref = codes.astype(np.float64)
    # the rule: the mean of the same-colour neighbours that are not bad (green: the 4 diagonal;
    # red and blue: the 8 at distance 2)
    def expected(r, c):
        green = (r + c) % 2 == 1  # RGGB
        offs = ((-1, -1), (-1, 1), (1, -1), (1, 1)) if green else (
            (-2, 0), (2, 0), (0, -2), (0, 2), (-2, -2), (-2, 2), (2, -2), (2, 2))
        return np.rint(np.mean([ref[r + a, c + b] for a, b in offs]))

    for r, c in bad_points:  # no two of them are same-colour neighbours
        assert fixed[r, c] == expected(r, c), (r, c)
    untouched = np.ones_like(fixed, dtype=bool)
    for r, c in bad_points:
        untouched[r, c] = False
    untouched[20:23, 60:63] = False
    np.testing.assert_array_equal(fixed[untouched], ref[untouched])
    assert np.all(np.abs(fixed[20:23, 60:63] / ref[20:23, 60:63] - 1) < 0.05)  # a filled rectangle, smooth scene
    off = read_dng_mosaic(p, opcodes=False)
    assert off.data[10, 10] == 0 and off.opcode_records == ()


def test_unknown_opcodes_skipped_when_optional_refused_otherwise(tmp_path, codes):
    import struct

    trim = _opcode(6, struct.pack(">4i", 0, 0, 10, 10), flags=1)  # TrimBounds, optional
    p = _opcode_dng(tmp_path / "opt.dng", codes, {3: _oplist(trim)})
    rec = R.decode_raw(p).steps["dng_opcodes"]
    assert rec[0]["opcode"] == "TrimBounds" and not rec[0]["applied"] and "optional" in rec[0]["reason"]
    p = _opcode_dng(tmp_path / "req.dng", codes, {3: _oplist(_opcode(6, struct.pack(">4i", 0, 0, 10, 10)))})
    with pytest.raises(ValueError, match=r"TrimBounds \(ID 6\) is not optional.*--no-opcodes"):
        R.decode_raw(p)
    assert R.decode_raw(p, opcodes=False).image.shape == (30, 40, 3)
    bad = _opcode_dng(tmp_path / "trunc.dng", codes, {2: _oplist(_opcode(9, b"\x00" * 20))})
    with pytest.raises(ValueError, match="OpcodeList2 #1 GainMap: expected"):
        R.decode_raw(bad)


def test_correct_lists_opcodes_in_the_sidecar_and_no_opcodes_skips_them(tmp_path, codes, run_cli):
    import json

    gains = np.full((3, 3), 2.0)
    (tmp_path / "in").mkdir()
    p = _opcode_dng(tmp_path / "in" / "g.dng", codes, {2: _oplist(_gain_map(_area(), gains))})
    code, _, err = run_cli("correct", p, "--out", tmp_path / "on", "--json")
    assert code == 0, err
    side = json.loads((tmp_path / "on" / "g.json").read_text())
    dec = side["steps"][0]
    assert dec["dng_opcodes"][0]["opcode"] == "GainMap" and dec["dng_opcodes"][0]["applied"]
    code, _, err = run_cli("correct", p, "--out", tmp_path / "off", "--no-opcodes", "--json")
    assert code == 0, err
    side_off = json.loads((tmp_path / "off" / "g.json").read_text())
    assert not side_off["steps"][0]["dng_opcodes"][0]["applied"] and side_off["settings"]["opcodes"] is False
    import tifffile

    on, off = tifffile.imread(tmp_path / "on" / "g.tif"), tifffile.imread(tmp_path / "off" / "g.tif")
    np.testing.assert_allclose(on, 2 * off, rtol=1e-5)  # a GainMap of 2 everywhere
