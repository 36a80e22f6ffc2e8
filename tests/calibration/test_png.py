"""camoptics.core.png: the fast 8-bit PNG reader gives libpng's pixels (OpenCV's decoder is the
oracle), on files written by OpenCV and on files this test filters by hand (each of the five
filter types of the PNG specification, section 9.2, mixed line by line), and declines what it
does not handle so that OpenCV decodes it."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from camoptics.calibration import detect
from camoptics.core import png
from tests.conftest import shared_path

needs_fast = pytest.mark.skipif(
    not png.have_fast_png(), reason="camoptics.core._pngc was not built (no C compiler at install)"
)


def _chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def _encode(img: np.ndarray, filters: np.ndarray, *, interlace: int = 0, idat_size: int = 5000) -> bytes:
    """A PNG of ``img`` (8-bit; 1-4 channels) with line ``y`` filtered by ``filters[y]``.

    The filters are the specification's (section 9.2), applied to the original bytes as an
    encoder does: Sub x - a, Up x - b, Average x - floor((a + b) / 2), Paeth x - PaethPredictor.
    """
    h, w = img.shape[:2]
    c = 1 if img.ndim == 2 else img.shape[2]
    x = img.reshape(h, w * c).astype(np.int32)
    a = np.zeros_like(x)
    a[:, c:] = x[:, :-c]
    b = np.zeros_like(x)
    b[1:] = x[:-1]
    cc = np.zeros_like(x)
    cc[1:, c:] = x[:-1, :-c]
    p = a + b - cc
    pa, pb, pc = np.abs(p - a), np.abs(p - b), np.abs(p - cc)
    paeth = np.where((pa <= pb) & (pa <= pc), a, np.where(pb <= pc, b, cc))
    pred = np.stack([np.zeros_like(x), a, b, (a + b) // 2, paeth])[filters, np.arange(h)]
    lines = np.hstack([filters[:, None], (x - pred) % 256]).astype(np.uint8)
    z = zlib.compress(lines.tobytes(), 6)
    colour = {1: 0, 2: 4, 3: 2, 4: 6}[c]
    out = b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, colour, 0, 0, interlace))
    for s in range(0, len(z), idat_size):  # several IDAT chunks, as encoders write
        out += _chunk(b"IDAT", z[s : s + idat_size])
    return out + _chunk(b"IEND", b"")


def _images(rng: np.random.Generator) -> list[np.ndarray]:
    """Noise (the Paeth choice is random), a smooth ramp, and odd sizes, for 1-4 channels."""
    out = []
    for c in (1, 2, 3, 4):
        shape = (37, 53) if c == 1 else (37, 53, c)
        out.append(rng.integers(0, 256, shape, dtype=np.uint8))
        ramp = (np.add.outer(np.arange(37), 3 * np.arange(53)) % 256).astype(np.uint8)
        out.append(ramp if c == 1 else np.repeat(ramp[..., None], c, -1))
    out.append(rng.integers(0, 256, (5, 1), dtype=np.uint8))  # one pixel wide
    return out


def _opencv(path: Path) -> np.ndarray:
    """libpng's samples in the file's order (OpenCV returns BGR(A), and expands grey + alpha)."""
    img = cv2.imdecode(np.fromfile(path, np.uint8), cv2.IMREAD_UNCHANGED)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA if img.shape[2] == 4 else cv2.COLOR_BGR2RGB)
    return img


@needs_fast
def test_every_filter_type_matches_libpng(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    for i, img in enumerate(_images(rng)):
        for name, filters in [(f"only{t}", np.full(img.shape[0], t)) for t in range(5)] + [
            ("mixed", rng.integers(0, 5, img.shape[0]))
        ]:
            p = tmp_path / f"{i}_{name}.png"
            p.write_bytes(_encode(img, filters))
            got = png.read_png_u8(p)
            ref = _opencv(p)
            if img.ndim == 3 and img.shape[2] == 2:  # OpenCV gives grey + alpha as RGBA
                ref = ref[..., [0, 3]]
            assert got is not None and got.dtype == np.uint8
            np.testing.assert_array_equal(got, ref, err_msg=f"{i} {name}")
            np.testing.assert_array_equal(got, img)


@needs_fast
@pytest.mark.parametrize("level", [0, 1, 6, 9])
def test_opencv_written_files_read_as_opencv_reads_them(tmp_path: Path, level: int) -> None:
    rng = np.random.default_rng(level)
    board = np.kron((np.indices((12, 16)).sum(0) % 2) * 200 + 30, np.ones((25, 25))).astype(np.uint8)
    noisy = np.clip(cv2.GaussianBlur(board, (0, 0), 1.2) + rng.normal(0, 3, board.shape), 0, 255).astype(np.uint8)
    colour = np.dstack([noisy, np.roll(noisy, 7, 1), 255 - noisy])
    for name, img in (("grey", noisy), ("colour", colour)):
        p = tmp_path / f"{name}.png"
        cv2.imwrite(str(p), img, [cv2.IMWRITE_PNG_COMPRESSION, level])
        want = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        got = png.read_png_u8(p)
        np.testing.assert_array_equal(got, want if want.ndim == 2 else want[..., ::-1])
        # read_grey gives what it gave through OpenCV (cvtColor of the RGB image)
        np.testing.assert_array_equal(detect.read_grey(p), detect._to_grey_u8(_opencv(p)))


@needs_fast
def test_what_it_does_not_handle_is_left_to_opencv(tmp_path: Path) -> None:
    img = np.arange(60, dtype=np.uint8).reshape(6, 10)
    sixteen = tmp_path / "sixteen.png"
    cv2.imwrite(str(sixteen), img.astype(np.uint16) * 257)
    interlaced = tmp_path / "interlaced.png"
    interlaced.write_bytes(_encode(img, np.zeros(6, int), interlace=1))
    good = _encode(img, np.full(6, 4))
    truncated = tmp_path / "truncated.png"
    truncated.write_bytes(good[: len(good) // 2])
    start = good.index(b"IDAT") + 4  # the zlib stream
    damaged = tmp_path / "damaged.png"  # a flipped bit: the chunk's CRC no longer matches
    bad = bytearray(good)
    bad[start + 5] ^= 0x10
    damaged.write_bytes(bytes(bad))
    recrc = tmp_path / "recrc.png"  # the same with a valid CRC: zlib's Adler-32 no longer matches
    ln = struct.unpack(">I", good[start - 8 : start - 4])[0]
    body = bytes(bad[start - 4 : start + ln])
    bad[start + ln : start + ln + 4] = struct.pack(">I", zlib.crc32(body))
    recrc.write_bytes(bytes(bad))
    for p in (sixteen, interlaced, truncated, damaged, recrc):
        assert png.read_png_u8(p) is None, p.name
    assert png.read_png_u8(tmp_path / "missing.png") is None
    # the 16-bit file still reads through OpenCV, scaled to its 99.9 %
    assert detect.read_grey(sixteen).dtype == np.uint8
    with pytest.raises(ValueError, match="expected an image file"):
        detect.read_grey(truncated)


@needs_fast
def test_a_line_with_an_unknown_filter_type_is_declined(tmp_path: Path) -> None:
    img = np.arange(60, dtype=np.uint8).reshape(6, 10)
    lines = np.hstack([np.array([[0], [1], [7], [0], [0], [0]]), img]).astype(np.uint8)
    z = zlib.compress(lines.tobytes())
    data = b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", struct.pack(">IIBBBBB", 10, 6, 8, 0, 0, 0, 0))
    p = tmp_path / "filter7.png"
    p.write_bytes(data + _chunk(b"IDAT", z) + _chunk(b"IEND", b""))
    assert png.read_png_u8(p) is None


@needs_fast
@pytest.mark.shared_data
def test_real_pngs_of_the_shared_data() -> None:
    files = sorted(shared_path("photometric").rglob("*.png"))[:40]
    assert files
    decoded = 0
    for p in files:
        got = png.read_png_u8(p)
        if got is None:  # 16-bit or palette files: OpenCV's
            continue
        want = _opencv(p)
        if got.ndim == 3 and got.shape[2] == 2:
            want = want[..., [0, 3]]
        np.testing.assert_array_equal(got, want, err_msg=str(p))
        decoded += 1
    assert decoded > 0


def test_without_the_extension_opencv_decodes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    img = (np.add.outer(np.arange(30), np.arange(40)) % 256).astype(np.uint8)
    p = tmp_path / "grey.png"
    cv2.imwrite(str(p), img)
    monkeypatch.setattr(png, "_extension", lambda: None)
    assert not png.have_fast_png() and png.read_png_u8(p) is None
    np.testing.assert_array_equal(detect.read_grey(p), img)
