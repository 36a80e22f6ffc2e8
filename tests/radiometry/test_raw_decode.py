"""Raw decoding against independent references: the manual (raw - black) / (white - black)
normalisation, rawpy/LibRaw with the linear recipe (adjust_maximum_thr=0), and the files' own tags.

Reference numbers: ../shared/research/radiometry.md section 4.1 (measured with rawpy 0.28 /
LibRaw 0.22.2) and the DNG/TIFF tags read with tifffile.
"""

from __future__ import annotations

import numpy as np
import pytest

from camoptics.radiometry import raw as R  # noqa: N812
from tests.conftest import shared_path

pytestmark = pytest.mark.shared_data


def _file(folder: str, name: str) -> str:
    return str(shared_path("raw", folder, name))


def colorchart() -> str:
    return _file("tinydng_colorchart_dng", "colorchart.dng")


def blackmagic() -> str:
    return _file("blackmagic_pocket4k_dng", "Blackmagic.dng")


def kdc() -> str:
    return _file("kodak_dc50_kdc", "RAW_KODAK_DC50.KDC")


def scanner() -> str:
    return _file("nikon_uncompressed_nef", "Nikon_uncompressed.nef")


def _rawpy_linear(path: str, **kw: object) -> np.ndarray:
    import rawpy

    params = dict(gamma=(1, 1), no_auto_bright=True, output_bps=16, user_wb=[1, 1, 1, 1],
                  output_color=rawpy.ColorSpace.raw, user_flip=0)
    params.update(kw)
    with rawpy.imread(path) as raw:
        return raw.postprocess(**params).astype(np.float64) / 65535.0


@pytest.mark.parametrize("method", ["half", "bilinear", "ea", "ahd"])
def test_colorchart_linear_against_manual_normalisation(method: str) -> None:
    # Done-when line: slope within 1e-4 of (raw - black) / (white - black); black 2056, white 15000
    d = R.decode_raw(colorchart(), demosaic_method=method)
    lin = R.linearity(colorchart(), d.image, method)
    assert abs(lin["slope"] - 1) < 1e-4
    assert abs(lin["offset"]) < 1e-4
    assert d.info.black_levels == (2056.0,) * 4 and d.info.white_level == 15000.0


@pytest.mark.slow
@pytest.mark.parametrize("method", ["half", "bilinear"])
def test_blackmagic_linear_against_manual_normalisation(method: str) -> None:
    # 12-bit lossy JPEG tiles (SOF1) + linearisation table; black 512, white 65535
    d = R.decode_raw(blackmagic(), demosaic_method=method)
    lin = R.linearity(blackmagic(), d.image, method)
    assert abs(lin["slope"] - 1) < 1e-4
    assert d.info.cfa_pattern == "RGGB"


@pytest.mark.parametrize("path_fn", [colorchart, kdc])
def test_half_size_equals_rawpy_linear_recipe(path_fn) -> None:
    # Oracle: LibRaw half_size with adjust_maximum_thr=0 (research notes 4.1: slope 0.999997)
    path = path_fn()
    ours = R.decode_raw(path, demosaic_method="half").image.astype(np.float64)
    ref = _rawpy_linear(path, half_size=True, adjust_maximum_thr=0.0)
    assert ours.shape == ref.shape
    m = (ref > 0.002) & (ref < 0.95)
    slope = np.polyfit(ref[m], ours[m], 1)[0]
    assert abs(slope - 1) < 1e-4
    assert np.median(np.abs(ours[m] - ref[m])) < 2e-5  # LibRaw rounds to 16 bits: 0.75 DN16


def test_rawpy_default_maximum_rescales_colorchart() -> None:
    # The trap we avoid: LibRaw's default adjust_maximum_thr=0.75 scales colorchart.dng by 1.285
    ours = R.decode_raw(colorchart(), demosaic_method="half").image.astype(np.float64)
    ref = _rawpy_linear(colorchart(), half_size=True)
    m = (ours > 0.002) & (ref < 0.95)
    slope = np.polyfit(ours[m], ref[m], 1)[0]
    assert slope == pytest.approx(1.285, abs=2e-3)


def test_scanner_nef_decodes_without_clipping() -> None:
    # Stated white 255 over 16-bit data (max 54998): the default decode clips 87.5 %
    d = R.decode_raw(scanner(), demosaic_method="bilinear")
    assert d.info.kind == "non-cfa" and d.info.planes == 3
    assert d.info.white_level == 65535.0 and "bit depth" in d.info.white_level_source
    assert d.image.shape == (593, 869, 3)
    assert float((d.image >= 0.999).mean()) == 0.0
    assert float(d.image.max()) == pytest.approx(54998 / 65535, abs=1e-6)
    assert not d.saturated.any()
    lin = R.linearity(scanner(), d.image, "bilinear")
    assert abs(lin["slope"] - 1) < 1e-6


def test_scanner_nef_keeps_its_resolution_under_half_as_rawpy() -> None:
    # Oracle: rawpy half_size=True keeps a non-CFA file at 869 x 593 (nothing to bin); with
    # user_sat=65535 its linear output is the raw planes (measured: max |diff| 0 DN16)
    d = R.decode_raw(scanner(), demosaic_method="half")
    assert d.image.shape == (593, 869, 3) and d.saturated.shape == (593, 869)
    ref = _rawpy_linear(scanner(), half_size=True, user_sat=65535)
    assert ref.shape == d.image.shape
    assert float(np.abs(d.image - ref).max()) < 1e-6
    assert d.steps["demosaic"].startswith("none (non-CFA")
    np.testing.assert_array_equal(R.half_size(R.read_mosaic(scanner()))[0], d.image)
    assert abs(R.linearity(scanner(), d.image, "half")["slope"] - 1) < 1e-6


def test_kdc_decodes_with_exif() -> None:
    d = R.decode_raw(kdc(), demosaic_method="half")
    assert d.image.shape == (256, 384, 3) and d.image.dtype == np.float32
    assert d.info.cfa_pattern == "GRBG"
    ex = d.info.exif
    # EXIF of the file (tifffile): ExposureTime 435/100000, FNumber 62/10, FocalLength 37 mm
    assert ex.exposure_s == pytest.approx(0.00435)
    assert ex.f_number == pytest.approx(6.2)
    assert ex.focal_length_m == pytest.approx(0.037)
    assert ex.iso == pytest.approx(84.0)
    # saturated quads: any sample at >= 0.98 white (16383); LibRaw says 16383 is the data maximum
    assert d.saturated.sum() > 0


def test_dng_matrices_and_white_balance() -> None:
    from pathlib import Path

    info = R.read_raw_info(colorchart())  # read from the DNG tags (camoptics.radiometry.dng), no LibRaw
    assert info.rgb_xyz_matrix is None  # LibRaw leaves it all zero for DNG (LibRaw#425, #751)
    assert info.color_matrix_source == "DNG ColorMatrixN"
    # AsShotNeutral (1000/1000, 2477/1000, 1462/1000) -> multipliers 1/neutral, G = 1
    assert info.camera_wb == pytest.approx((2.477, 1.0, 2.477 / 1.462), rel=1e-4)
    # The DNG ColorMatrix1 turned into rgb_cam as dcraw does equals LibRaw's color_matrix
    with R._open(colorchart()) as raw:
        lib = R._info(raw, Path(colorchart()))
    assert lib.color_matrix_source == "libraw color_matrix"
    np.testing.assert_allclose(info.color_matrix, lib.color_matrix, atol=3e-4)


def test_srgb_linear_matches_libraw_srgb_at_daylight() -> None:
    # half-size (no demosaic differences), LibRaw output_color=sRGB with the same multipliers.
    # At the D65 white balance the DNG specification's single-ColorMatrix path (XYZ from the
    # inverse ColorMatrix, Bradford to D50 and back) and LibRaw's (dcraw's rgb_cam after
    # camera-space multipliers) are the same map: measured median 2.7e-4 (dcraw's D65 XYZ
    # and sRGB matrix vs colour-science's). At the as-shot 5301 K they differ by a median
    # 2.2 % (Bradford in XYZ against scaling in camera space): tests/radiometry/test_dng.py
    # checks that one against the specification's formula instead.
    import rawpy

    d = R.decode_raw(colorchart(), demosaic_method="half", white_balance="daylight", colour="srgb-linear")
    assert d.steps["dng_white_balance"]["cct_k"] == pytest.approx(6502, abs=5)
    m_wb = d.steps["white_balance_multipliers_rgb"]
    ref = _rawpy_linear(colorchart(), half_size=True, adjust_maximum_thr=0.0, user_wb=[m_wb[0], 1, m_wb[2], 1],
                        output_color=rawpy.ColorSpace.sRGB)
    ours = d.image.astype(np.float64)
    m = (ref > 0.01) & (ref < 0.9) & (ours < 0.9)
    assert np.median(np.abs(ours[m] / ref[m] - 1)) < 5e-4  # measured 2.7e-4
    xyz = R.decode_raw(colorchart(), demosaic_method="half", white_balance="daylight", colour="xyz").image
    import colour

    back = colour.XYZ_to_RGB(xyz, "sRGB", apply_cctf_encoding=False)
    np.testing.assert_allclose(back, d.image, rtol=2e-4, atol=1e-5)  # colour.XYZ_to_RGB vs its own matrix


def test_no_matrix_refuses_colour_conversion() -> None:
    # the scanner NEF has no matrix at all (the KDC has one: tag 37400, tests/radiometry/test_kdc.py)
    assert R.read_raw_info(scanner()).color_matrix is None
    with pytest.raises(ValueError, match="needs a camera matrix"):
        R.decode_raw(scanner(), colour="srgb-linear")


def test_grey_region_balances_the_region() -> None:
    spec = "grey:800,500,100,80"
    d = R.decode_raw(colorchart(), demosaic_method="half", white_balance=spec)
    region = d.image[250:290, 400:450].reshape(-1, 3).mean(axis=0)
    np.testing.assert_allclose(region, region[1], rtol=1e-4)


def test_dark_frame_subtraction_is_exact() -> None:
    info = R.read_raw_info(kdc())
    h = info.size[1]
    dark = np.full((h, info.size[0]), 100.0, dtype=np.float32)  # black 0 + 100 DN of dark signal
    base = R.decode_raw(kdc(), demosaic_method="half").image
    sub = R.decode_raw(kdc(), demosaic_method="half", dark=dark).image
    np.testing.assert_allclose(sub, base - 100.0 / 16383.0, atol=1e-6)
    # LibRaw's AHD gets raw - dark + black written into its buffer: the native CFA samples shift by
    # exactly the dark signal; interpolated ones move too (AHD is not linear), 1 % of them by > 1e-3
    lib = R.decode_raw(kdc(), demosaic_method="ahd", dark=dark).image
    lin = R.linearity(kdc(), lib + np.float32(100 / 16383.0), "ahd")
    assert abs(lin["slope"] - 1) < 1e-4 and abs(lin["offset"]) < 1e-5
    lib0 = R.decode_raw(kdc(), demosaic_method="ahd").image
    m = lib0 > 0.05
    assert np.median(np.abs(lib[m] - (lib0[m] - 100 / 16383.0))) < 1e-5
    with pytest.raises(ValueError, match="dark frame of shape"):
        R.decode_raw(kdc(), dark=np.zeros((3, 3)))


def test_measured_white_level_and_errors(tmp_path) -> None:
    info = R.read_raw_info(colorchart(), white_level="measured")
    assert info.white_level == 12128.0  # the frame's data maximum (research notes 4.1)
    with pytest.raises(FileNotFoundError):
        R.decode_raw(tmp_path / "missing.dng")
    bad = tmp_path / "bad.dng"
    bad.write_bytes(b"not a raw file")
    with pytest.raises(ValueError, match="expected a raw file"):
        R.decode_raw(bad)
    with pytest.raises(ValueError, match="demosaic must be one of"):
        R.decode_raw(colorchart(), demosaic_method="amaze")
    with pytest.raises(ValueError, match="white balance must be"):
        R.decode_raw(colorchart(), white_balance="tungsten")


def test_info_round_trip() -> None:
    info = R.read_raw_info(kdc())
    assert R.RawInfo.from_dict(info.to_dict()) == info


def test_mosaic_api_matches_decode_raw() -> None:
    mosaic = R.read_mosaic(kdc())
    assert mosaic.data.shape == (512, 768) and mosaic.data.dtype == np.float32
    half, sat = R.half_size(mosaic)
    np.testing.assert_allclose(half, R.decode_raw(kdc(), demosaic_method="half").image, atol=1e-7)
    bil, _ = R.demosaic(mosaic, "bilinear")
    # same method; float32 rounding may flip one 16-bit step
    np.testing.assert_allclose(bil, R.decode_raw(kdc(), demosaic_method="bilinear").image, atol=1.01 / 65535)
    assert sat.shape == half.shape[:2]


def test_load_dark_averages_raw_frames() -> None:
    dark = R.load_dark([kdc(), kdc()])
    assert dark.shape == (512, 768)
    # the file as its own dark frame leaves zero everywhere
    d = R.decode_raw(kdc(), demosaic_method="half", dark=dark)
    assert float(np.abs(d.image).max()) == 0.0
    assert d.steps["dark_frame"] is True
