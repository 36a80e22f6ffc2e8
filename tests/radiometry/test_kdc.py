"""The Kodak DC50 decoder (camoptics.radiometry.kdc and its C extension) against LibRaw, bit for bit.

On KDC files written here (a TIFF laid out as the DC50 writes it, around streams of random
codes that follow the format's grammar: every code table, both escape tables, quantisers 1-63,
and about 1100 overflows of the 16-bit state per frame, counted once with an instrumented build;
the real file has none), so no shared data is needed, and on the real RAW_KODAK_DC50.KDC of
../shared/data/raw.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from camoptics.radiometry import kdc
from camoptics.radiometry import raw as R  # noqa: N812
from tests.conftest import shared_path

needs_extension = pytest.mark.skipif(
    not kdc.have_decoder(), reason="the camoptics.radiometry._radc extension was not built (no C compiler at install)"
)

# The DC50's own rgb_cam (tag 37400 of RAW_KODAK_DC50.KDC), as 12 signed rationals per file.
_MATRIX = ((0, 1.8125, -0.3365, -0.476), (0, -0.435, 1.852, -0.417), (0, -0.676, -1.393, 3.069))


def _random_stream(seed: int, cbpp: int = 152) -> bytes:
    """A RADC stream of random codes that a decoder consumes exactly, for the whole frame.

    It walks the format's grammar as the decoder does (band quantisers, then per plane blocks of
    a next-kind code followed by four samples, or runs of predicted blocks with steps), drawing
    each code as a decoder reading random bits would meet it: 8 random bits, of which the code
    table says how many the code uses.
    """
    rng = np.random.default_rng(seed)
    table = kdc.radc_tables(cbpp)
    lengths, values = (table >> 8).astype(np.int64), (table & 0xFF).astype(np.int64)
    pool = rng.integers(0, 256, size=1 << 20)
    codes: list[int] = []
    sizes: list[int] = []
    k = 0

    def symbol(t: int) -> int:
        nonlocal k
        v = int(pool[k])
        k += 1
        codes.append(v)  # left-aligned in 8 bits
        sizes.append(int(lengths[t, v]))
        return int(values[t, v])

    half = kdc.WIDTH // 2
    for _band in range(kdc.HEIGHT // 4):
        for _c in range(3):
            codes.append(int(rng.integers(1, 64)) << 2)  # the 6-bit quantiser, never 0
            sizes.append(6)
        for c in range(3):
            for _r in range(2 if c == 0 else 1):
                col, tree = half, 1
                while col > 0:
                    tree = symbol(tree)
                    if tree:
                        col -= 2
                        for _ in range(4):
                            symbol(18 if tree == 8 else tree + 10)
                    else:
                        while True:
                            nreps = symbol(9) + 1 if col > 2 else 1
                            rep = 0
                            while rep < 8 and rep < nreps and col > 0:
                                col -= 2
                                if rep & 1:
                                    symbol(10)
                                rep += 1
                            if nreps != 9:
                                break
    bits = np.unpackbits(np.asarray(codes, np.uint8)[:, None], axis=1)
    keep = np.arange(8)[None, :] < np.asarray(sizes)[:, None]
    return np.packbits(bits[keep]).tobytes() + bytes(16)


def _ifd(entries: list[tuple[int, int, int, bytes]], offset: int) -> tuple[bytes, bytes]:
    """A big-endian IFD at ``offset`` and its value area (values over 4 bytes follow it)."""
    head = struct.pack(">H", len(entries))
    area = b""
    area_start = offset + 2 + 12 * len(entries) + 4
    for tag, typ, count, data in sorted(entries):
        if len(data) <= 4:
            head += struct.pack(">HHI", tag, typ, count) + data.ljust(4, b"\0")
        else:
            head += struct.pack(">HHII", tag, typ, count, area_start + len(area))
            area += data + (b"\0" if len(data) % 2 else b"")
    return head + struct.pack(">I", 0), area


def _write_kdc(
    path: Path, stream: bytes, *, cbpp: int = 152, model: str = "Kodak Digital Science DC50 Zoom Camera"
) -> Path:
    """A KDC laid out as the DC50 writes one: IFD 0 (names, EXIF values, a SubIFD) and the
    SubIFD of the RADC strip at byte 19712, where LibRaw's DC50 entry looks for it."""

    def ascii_(s: str) -> bytes:
        return s.encode() + b"\0"

    def rational(*v: tuple[int, int]) -> bytes:
        return b"".join(struct.pack(">II", n, d) for n, d in v)

    ifd0_at = 8
    sub_at = 1024
    data_at = 19712
    ifd0 = [
        (254, 4, 1, struct.pack(">I", 1)),
        (271, 2, 22, ascii_("Eastman Kodak Company")),
        (272, 2, len(model) + 1, ascii_(model)),
        (306, 2, 20, ascii_("1997:04:23 08:00:47")),
        (330, 4, 1, struct.pack(">I", sub_at)),
        (33434, 5, 1, rational((435, 100000))),
        (33437, 5, 1, rational((62, 10))),
        (37386, 5, 1, rational((37, 1))),
    ]
    matrix = b"".join(struct.pack(">ii", round(v * 10000), 10000) for row in _MATRIX for v in row)
    sub = [
        (254, 4, 1, struct.pack(">I", 0)),
        (256, 3, 1, struct.pack(">H", 756)),
        (257, 3, 1, struct.pack(">H", 504)),
        (259, 3, 1, struct.pack(">H", kdc.COMPRESSION_RADC)),
        (273, 4, 1, struct.pack(">I", data_at)),
        (279, 4, 1, struct.pack(">I", len(stream))),
        (37122, 5, 1, rational((cbpp, 100))),
        (37400, 10, 12, matrix),
    ]
    head0, area0 = _ifd(ifd0, ifd0_at)
    head1, area1 = _ifd(sub, sub_at)
    out = bytearray(b"MM\0*" + struct.pack(">I", ifd0_at) + head0 + area0)
    assert len(out) <= sub_at
    out += bytes(sub_at - len(out)) + head1 + area1
    assert len(out) <= data_at
    out += bytes(data_at - len(out)) + stream
    path.write_bytes(bytes(out))
    return path


def _libraw_mosaic(path: Path) -> np.ndarray:
    import rawpy

    with rawpy.imread(str(path)) as raw:
        return np.array(raw.raw_image)


# ---------------------------------------------------------------------------------------------
# tables and arithmetic (no decoder needed)


def test_code_tables_are_complete_prefix_codes():
    """Every table's codes fill the 8-bit peek exactly (Kraft sum 1), and table 18 follows the
    CompressedBitsPerPixel rule."""
    for cbpp, s in ((152, 3), (243, 2)):
        t = kdc.radc_tables(cbpp)
        lengths = t >> 8
        assert lengths.min() >= 1 and lengths.max() <= 8
        # each 256-entry table is a code: entries with the same top bits share one code
        for row in t:
            n = row >> 8
            first = np.r_[0, np.flatnonzero(np.diff(row.astype(np.int64))) + 1]
            assert np.all(first % (256 >> n[first]) == 0)  # every code starts on its own boundary
        assert np.all(lengths[18] == 8 - s)
        c = np.arange(256)
        assert np.array_equal(t[18] & 0xFF, (c >> s << s) | (1 << (s - 1)))
    for codes in kdc._CODES:
        assert sum(2.0 ** -n for n, _ in codes) == 1.0


def test_tone_curve_knots():
    """The curve passes through dcraw's knots and is flat at 16383 above 4095."""
    curve = kdc.radc_curve()
    for x, y in kdc._CURVE_KNOTS[:-1]:
        assert curve[x] == y
    assert np.all(curve[4095:] == kdc.WHITE)
    assert np.all(np.diff(curve.astype(np.int64)) >= 0)


def test_reciprocal_division_is_exact():
    """The extension divides by the band quantiser with ceil(2^32 / m): exact for all its inputs
    (numerators state * 16 < 2^19, quantisers 1..63), checked exhaustively."""
    v = np.arange(1 << 19, dtype=np.uint64)
    for m in range(1, 64):
        inv = np.uint64(((1 << 32) + m - 1) // m)
        assert np.array_equal((v * inv) >> np.uint64(32), v // np.uint64(m)), m


# ---------------------------------------------------------------------------------------------
# the decoder against LibRaw


@needs_extension
@pytest.mark.parametrize(("seed", "cbpp"), [(1, 152), (2, 152), (3, 243)])
def test_random_streams_match_libraw_bit_for_bit(tmp_path, seed, cbpp):
    path = _write_kdc(tmp_path / f"random{seed}.kdc", _random_stream(seed, cbpp), cbpp=cbpp)
    ours = kdc.read_kdc_mosaic(path)
    assert ours is not None and ours.decoder.startswith("camoptics RADC")
    ref = _libraw_mosaic(path)
    assert ref.shape == ours.data.shape == (kdc.HEIGHT, kdc.WIDTH)
    assert np.array_equal(ours.data, ref)
    # the stream is random, so the frame covers the whole range, the clamps at 0 included
    assert ours.data.min() == 0 and ours.data.max() == kdc.WHITE


@needs_extension
def test_real_dc50_matches_libraw_bit_for_bit():
    path = shared_path("raw", "kodak_dc50_kdc", "RAW_KODAK_DC50.KDC")
    ours = kdc.read_kdc_mosaic(path)
    assert ours is not None
    assert np.array_equal(ours.data, _libraw_mosaic(path))
    import rawpy

    with rawpy.imread(str(path)) as raw:
        assert np.array_equal(kdc.radc_curve(), raw.tone_curve)  # LibRaw's curve, the same floats


@needs_extension
def test_raw_info_and_decode_equal_the_libraw_path(tmp_path, monkeypatch):
    """Same RawInfo (LibRaw's model table: ISO 84, unit multipliers; the matrix of tag 37400 on
    both paths) and the same decoded images, whichever decoder runs."""
    path = _write_kdc(tmp_path / "dc50.kdc", _random_stream(4))
    fast = R.read_raw_info(path)
    ours = {m: R.decode_raw(path, demosaic_method=m, colour="srgb-linear") for m in ("half", "bilinear")}
    assert "camoptics RADC" in ours["half"].steps["decoder"]
    monkeypatch.setattr(R, "_kdc_source", lambda *a, **k: None)
    slow = R.read_raw_info(path)
    assert fast == slow
    assert fast.cfa_pattern == "GRBG" and fast.white_level == kdc.WHITE and fast.exif.iso == kdc.ISO
    assert fast.color_matrix_source == kdc.MATRIX_SOURCE
    np.testing.assert_allclose(fast.color_matrix, np.asarray(_MATRIX)[:, 1:], atol=1e-4)
    assert fast.exif.timestamp == "1997-04-23T08:00:47"
    for m, d in ours.items():
        ref = R.decode_raw(path, demosaic_method=m, colour="srgb-linear")
        assert "LibRaw" in ref.steps["decoder"]
        assert np.array_equal(d.image, ref.image) and np.array_equal(d.saturated, ref.saturated)


@needs_extension
def test_opcodes_false_reads_a_kdc_as_before(tmp_path):
    """``opcodes=False`` (DNG opcode lists off) reached the KDC reader too, which did not take
    it (TypeError, found by mypy); a KDC has no opcode lists, so the decode is the same."""
    path = _write_kdc(tmp_path / "dc50.kdc", _random_stream(5))
    on, off = (R.decode_raw(path, demosaic_method="half", opcodes=o) for o in (True, False))
    assert "camoptics RADC" in off.steps["decoder"]
    assert np.array_equal(on.image, off.image) and np.array_equal(on.saturated, off.saturated)


def test_real_dc50_srgb_reproduces_libraws_srgb():
    """Tag 37400 is the matrix LibRaw's own sRGB output applies (rawpy hides it: its
    color_matrix is all zero for the DC50): ours against rawpy's sRGB at slope-1 settings."""
    import rawpy

    path = shared_path("raw", "kodak_dc50_kdc", "RAW_KODAK_DC50.KDC")
    ours = R.decode_raw(path, demosaic_method="half", colour="srgb-linear").image
    with rawpy.imread(str(path)) as raw:
        ref = raw.postprocess(half_size=True, gamma=(1, 1), no_auto_bright=True, output_bps=16,
                              adjust_maximum_thr=0.0, user_wb=[1, 1, 1, 1], output_color=rawpy.ColorSpace.sRGB,
                              user_flip=0).astype(np.float32) / 65535
    inside = np.all((ref > 0.01) & (ref < 0.99) & (ours > 0.01) & (ours < 0.99), axis=-1)
    assert inside.mean() > 0.8
    rel = np.abs(ours[inside] - ref[inside]) / ref[inside]
    assert np.median(rel) < 3e-4 and np.percentile(rel, 99) < 3e-3  # measured 9e-5 and 7e-4


# ---------------------------------------------------------------------------------------------
# what is not ours to decode


@needs_extension
def test_truncated_and_corrupt_streams_are_refused(tmp_path):
    stream = _random_stream(5)
    with pytest.raises(ValueError, match="ends before the frame"):
        kdc.decode_radc(stream[: len(stream) // 3], 152)
    with pytest.raises(ValueError, match="quantiser is 0"):
        kdc.decode_radc(bytes(4096), 152)
    # a truncated file is left to LibRaw (which reports what it finds), not decoded half-way
    path = _write_kdc(tmp_path / "short.kdc", stream[: len(stream) // 3])
    assert kdc.read_kdc_mosaic(path) is None
    with pytest.raises(ValueError, match=r"short\.kdc: expected raw data LibRaw can decode.*truncated or corrupt"):
        R.read_raw_info(path)  # ... which finds the end of the file: one line naming it


def test_other_files_and_a_missing_extension_fall_back_to_libraw(tmp_path, monkeypatch):
    stream = _random_stream(6)
    other = _write_kdc(tmp_path / "dc120.kdc", stream, model="Kodak Digital Science DC120 Zoom Camera")
    assert kdc.read_kdc_mosaic(other) is None
    (tmp_path / "junk.kdc").write_bytes(b"not a tiff at all")
    assert kdc.read_kdc_mosaic(tmp_path / "junk.kdc") is None
    good = _write_kdc(tmp_path / "good.kdc", stream).read_bytes()
    (tmp_path / "cut.kdc").write_bytes(good[:1000])  # the SubIFD (at byte 1024) is past the end
    assert kdc.read_kdc_mosaic(tmp_path / "cut.kdc") is None
    assert kdc.color_matrix(tmp_path / "cut.kdc") is None
    path = _write_kdc(tmp_path / "dc50.kdc", stream)
    monkeypatch.setattr(kdc, "_extension", lambda: None)
    assert not kdc.have_decoder()
    assert kdc.read_kdc_mosaic(path) is None
    with pytest.raises(ImportError, match=r"camoptics\.radiometry\._radc"):
        kdc.decode_radc(stream, 152)
    d = R.decode_raw(path, demosaic_method="half")
    assert "LibRaw" in d.steps["decoder"] and d.image.shape == (kdc.HEIGHT // 2, kdc.WIDTH // 2, 3)


@needs_extension
def test_garbage_never_crashes_the_extension():
    """Memory safety of the C decoder on what a corrupt file could hold: random bytes of any
    length, and valid streams with bytes flipped or cut, either decode or raise ValueError."""
    rng = np.random.default_rng(7)
    good = _random_stream(8)
    inputs = [b"", b"\xff" * 10, bytes(100)]
    inputs += [rng.integers(0, 256, int(n), dtype=np.uint8).tobytes() for n in rng.integers(1, 150_000, 40)]
    for _ in range(40):
        bad = np.frombuffer(good, np.uint8).copy()
        at = rng.integers(0, bad.size, 8)
        bad[at] = rng.integers(0, 256, 8)
        inputs.append(bad[: int(rng.integers(1, bad.size + 1))].tobytes())
    for data in inputs:
        try:
            out = kdc.decode_radc(data, int(rng.choice([152, 243])))
        except ValueError:
            continue  # almost always: a flipped code desynchronises the stream
        assert out.shape == (kdc.HEIGHT, kdc.WIDTH) and out.max() <= kdc.WHITE
    with pytest.raises(ValueError, match="output buffer"):
        kdc._extension().decode(good, *kdc._tables(152), kdc._CURVE, np.empty(10, np.uint16), 512, 768)
    with pytest.raises(ValueError, match="frame up to 768"):
        kdc._extension().decode(good, *kdc._tables(152), kdc._CURVE, np.empty((512, 1024), np.uint16), 512, 1024)
