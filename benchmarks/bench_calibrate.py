"""End-to-end chessboard calibration: camoptics vs the plain OpenCV loop, on rendered 24-MP views.

The baseline is what a user would otherwise write (the OpenCV tutorial): for each image,
sequentially, ``findChessboardCorners`` (ADAPTIVE_THRESH | NORMALIZE_IMAGE) at full resolution,
``cornerSubPix`` with the fixed 11 x 11 window, then ``calibrateCamera``. Ours is
``camoptics.calibration.detect.detect_sources`` (search on a reduced copy, adaptive refinement at full
resolution, all CPUs) + ``camoptics.calibration.intrinsics.calibrate``. The views are rendered once into a
temporary folder by :mod:`camoptics.calibration.synthetic`, so both are scored against exact corners, and
written three times: lossless grey PNG, grey JPEG at quality 95, and a 3-channel 4:2:0 JPEG at
quality 95 (what a 24-MP camera writes). The baseline reads the grey files with
``IMREAD_GRAYSCALE`` and the colour ones as the OpenCV calibration tutorial does (``imread``,
then ``cvtColor``); ours decodes JPEG straight to grey (libjpeg's luma plane) in every case.

Both pipelines have to decode every image, and that decode is most of the baseline's time (about
75 % for PNG, 40-60 % for JPEG at 24 MP). Our time cannot fall below our decode time / CPUs, so
each row also prints the ceiling ``CPUs x baseline / our decode`` that this machine allows.

Each row runs the pair interleaved (:func:`benchmarks.common.paired`, 3 pairs) and prints the
median ratio with its spread, and the CPU time of each (user + system, our batch workers
included). Why a single run said 2.15x once and 0.68x another time on grey PNG: Linux shares
the CPUs fairly between *sessions* (autogroup scheduling, ``kernel.sched_autogroup_enabled =
1`` here), not between processes, so when other sessions keep both cores busy our two batch
workers together get one session's share, as much as the single-threaded baseline; the
parallel speed-up is then gone and the ratio falls to the ratio of CPU times (measured at load
14: 2 s of CPU in one process took 6.5 s, 2 x 1 s in two workers 6.7 s, the same two workers in
sessions of their own 3.8 s). On PNG that CPU ratio was about 1.1 (both spent ~230 ms a view in
libpng and zlib, ~60 ms detecting), and taken at different moments of a changing load one run
could land anywhere from 0.7x to 2.2x. The fix is less work, not more processes: 8-bit PNGs
are decoded by :mod:`camoptics.core.png` (libdeflate's inflate, 46 ms, instead of zlib's
~95-140 ms, and a C unfilter, 50 ms; 110 ms a view against 220 ms for ``cv2.imread``), so our
CPU time is 0.6 of the baseline's and the ratio stays above 1.5 however loaded the machine
(CPU seconds are printed in the accuracy columns: their ratio is what a fully loaded machine
leaves).

Where the time goes (24 MP, per view, CPU): baseline PNG decode 220 ms, findChessboardCorners
+ cornerSubPix 55-95 ms; ours PNG decode 110 ms, the 8x reduced copy (``cv2.resize``
INTER_AREA) 33 ms, findChessboardCornersSB on it and the adaptive cornerSubPix 20-50 ms. On
JPEG both decode with libjpeg-turbo (48 ms grey; the tutorial's colour decode + cvtColor
~150 ms), so on grey JPEG the CPU ratio is near 1 and the wall ratio needs idle cores.

Run: ``python -m benchmarks.bench_calibrate`` (20 views of 6000 x 4000 px) or ``--quick``
(8 views of 3000 x 2000 px).
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import paired, paired_row, print_rows, row


def _camera(w: int, h: int) -> Any:
    from camoptics.calibration.models import CameraModel

    f = 0.85 * w  # a 24 mm lens on an APS-C sensor
    K = np.array(
        [[f, 0, (w - 1) / 2 + 0.01 * w], [0, f * 0.999, (h - 1) / 2 - 0.008 * h], [0, 0, 1]]
    )
    return CameraModel((w, h), K, np.array([-0.12, 0.05, 0.0004, -0.0003, 0.0]), "opencv5")


def _render(
    folder: Path, n: int, w: int, h: int
) -> tuple[Any, Any, dict[str, list[Path]], list[np.ndarray]]:
    import cv2

    from camoptics.calibration.synthetic import _RayField, random_poses, render_view
    from camoptics.calibration.targets import parse_board

    cam = _camera(w, h)
    board = parse_board("chessboard:9x6:25mm")
    rng = np.random.default_rng(7)
    field = _RayField(cam, 16.0)
    poses = random_poses(cam, board, n, rng=rng, fill=(0.3, 0.6))
    paths: dict[str, list[Path]] = {"png": [], "jpg": [], "colour": []}
    truths = []
    for i, T in enumerate(poses):
        v = render_view(
            cam,
            board,
            T,
            supersample=1,
            prefilter_px=0.7,
            blur_sigma_px=0.8,
            noise_sigma=1.0,
            rng=rng,
            _field=field,
        )
        p = folder / f"view{i:02d}.png"
        cv2.imwrite(str(p), v.image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        paths["png"].append(p)
        p = folder / f"view{i:02d}.jpg"
        cv2.imwrite(str(p), v.image, [cv2.IMWRITE_JPEG_QUALITY, 95])
        paths["jpg"].append(p)
        p = folder / f"view{i:02d}_colour.jpg"  # what a camera writes: 3 channels, 4:2:0
        cv2.imwrite(str(p), cv2.cvtColor(v.image, cv2.COLOR_GRAY2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
        paths["colour"].append(p)
        truths.append(v.corners_px)
    return cam, board, paths, truths


def _baseline(
    paths: list[Path], board: Any, size: tuple[int, int], tutorial_read: bool = False
) -> tuple[dict[int, np.ndarray], Any, float]:
    """The plain loop; also returns the seconds it spent decoding images.

    ``tutorial_read``: read as the OpenCV tutorial does (``imread`` in colour, then
    ``cvtColor(BGR2GRAY)``) instead of ``IMREAD_GRAYSCALE``.
    """
    import cv2

    objp = board.object_points().astype(np.float32)
    found: dict[int, np.ndarray] = {}
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)
    t_decode = 0.0
    for i, p in enumerate(paths):
        t0 = time.perf_counter()
        if tutorial_read:
            g = cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2GRAY)
        else:
            g = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        t_decode += time.perf_counter() - t0
        ok, c = cv2.findChessboardCorners(
            g, board.pattern_size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        )
        if ok:
            found[i] = cv2.cornerSubPix(g, c, (11, 11), (-1, -1), crit).reshape(-1, 2)
    if len(found) < 3:
        return found, None, t_decode
    res = cv2.calibrateCamera(
        [objp] * len(found), [c.astype(np.float32) for c in found.values()], size, None, None
    )
    return found, res, t_decode


def _errors(found: dict[int, np.ndarray], truths: list[np.ndarray]) -> np.ndarray:
    from camoptics.calibration.synthetic import match_to_truth

    if not found:
        return np.array([np.nan])
    return np.concatenate([match_to_truth(c, truths[i]) for i, c in found.items()])


def _clutter(path: Path, w: int, h: int) -> Path:
    """A frame without a board: blurred random rectangles (a desk scene stand-in) plus noise."""
    import cv2

    rng = np.random.default_rng(0)
    img = np.full((h, w), 120, np.uint8)
    for _ in range(int(400 * w * h / 24e6) + 50):
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        rw, rh = (int(v) for v in rng.integers(w // 300, w // 15, 2))
        cv2.rectangle(img, (x, y), (x + rw, y + rh), int(rng.integers(0, 255)), -1)
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    img = np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
    cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    return path


def _no_board_row(folder: Path, board: Any, w: int, h: int, cap_s: float) -> dict[str, Any]:
    """One cluttered frame without a board: the classic detector's worst case (#23558)."""
    import cv2

    from camoptics.calibration.detect import _call_with_time_limit, _DetectTimeoutError, detect_sources

    p = _clutter(folder / "clutter.png", w, h)

    def baseline() -> bool:
        g = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        return bool(cv2.findChessboardCorners(g, board.pattern_size, flags=flags)[0])

    t0 = time.perf_counter()
    try:
        _call_with_time_limit(baseline, cap_s)
        t_base, note = time.perf_counter() - t0, "finished"
    except _DetectTimeoutError:
        t_base, note = cap_s, f"stopped at {cap_s:g} s (lower bound)"
    t0 = time.perf_counter()
    rep = detect_sources([p], board, progress=False, cache=False)
    t_ours = time.perf_counter() - t0
    return row(
        "calibrate",
        f"1 cluttered {w}x{h} frame without a board",
        t_ours,
        "findChessboardCorners (no FAST_CHECK, full resolution)",
        t_base,
        f"{len(rep.detections)} false detections",
        f"baseline {note}",
    )


def _cpu_seconds() -> float:
    """CPU time of this process and of its finished children (the batch workers, the forked
    detector calls), user + system."""
    import resource

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _compare(
    fmt: str,
    paths: list[Path],
    cam: Any,
    board: Any,
    truths: list[np.ndarray],
    tutorial_read: bool = False,
    pairs: int = 3,
) -> dict[str, Any]:
    """Both pipelines on one set of files, interleaved ``pairs`` times: one row."""
    from camoptics.calibration.detect import detect_sources, read_grey
    from camoptics.calibration.intrinsics import calibrate
    from camoptics.core.batch import default_workers

    n = len(paths)
    w, h = cam.image_size
    cpu: dict[str, list[float]] = {"ours": [], "baseline": []}

    def measured(name: str, fn: Any) -> Any:
        def run() -> Any:
            c0 = _cpu_seconds()
            out = fn()
            cpu[name].append(_cpu_seconds() - c0)
            return out

        return run

    def ours() -> Any:
        rep = detect_sources(paths, board, progress=False, cache=False)
        return rep, calibrate(rep.detections, board)

    # The files were just written, so both read them from the page cache: no warm-up pair.
    p = paired(
        measured("ours", ours),
        measured("baseline", lambda: _baseline(paths, board, (w, h), tutorial_read)),
        pairs=pairs,
        warmup=False,
    )
    rep, cal = p.ours_result
    found_b, res_b, t_decode = p.baseline_result

    index = {str(q): i for i, q in enumerate(paths)}
    found_o = {index[d.source]: d.image_points for d in rep.detections}
    e_o, e_b = _errors(found_o, truths), _errors(found_b, truths)
    fx_o = abs(cal.model.fx / cam.fx - 1) * 100
    fx_b = abs(res_b[1][0, 0] / cam.fx - 1) * 100 if res_b is not None else float("nan")
    cpus = default_workers()
    t0 = time.perf_counter()
    for q in paths:  # what our pipeline spends decoding (sequentially, for the ceiling)
        read_grey(q)
    t_our_decode = time.perf_counter() - t0
    ceiling = cpus * p.baseline_s / t_our_decode if t_our_decode > 0 else float("inf")
    cpu_o, cpu_b = statistics.median(cpu["ours"]), statistics.median(cpu["baseline"])

    def acc(e: np.ndarray, k: int, fx: float) -> str:
        return (
            f"{k}/{n} views; corner err mean {np.nanmean(e):.3f} max {np.nanmax(e):.3f} px; "
            f"fx err {fx:.3f} %"
        )

    return paired_row(
        "calibrate",
        f"{n} views {w}x{h} chessboard 9x6, {fmt}",
        p,
        "OpenCV loop (findChessboardCorners + cornerSubPix 11x11 + calibrateCamera)"
        + (", read as the tutorial (imread, cvtColor)" if tutorial_read else ", IMREAD_GRAYSCALE"),
        acc(e_o, len(found_o), fx_o) + f"; CPU {cpu_o:.1f} s (workers included)",
        acc(e_b, len(found_b), fx_b)
        + f"; CPU {cpu_b:.1f} s, {cpu_b / cpu_o:.2f}x ours (the ratio a fully loaded machine leaves)"
        + f"; decoding is {100 * t_decode / p.baseline_s:.0f} % of it, ours "
        f"{1000 * t_our_decode / n:.0f} ms per view: ceiling on {cpus} CPUs {ceiling:.1f}x",
    )


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Render, run both pipelines on PNG and on JPEG files, and the no-board frame."""
    n, w, h = (8, 3000, 2000) if quick else (20, 6000, 4000)
    with tempfile.TemporaryDirectory(prefix="bench-calib-") as tmp:
        t0 = time.perf_counter()
        cam, board, paths, truths = _render(Path(tmp), n, w, h)
        print(
            f"rendered {n} views of {w}x{h} px in {time.perf_counter() - t0:.1f} s", file=sys.stderr
        )
        pairs = 1 if quick else 3
        rows = [
            _compare("PNG", paths["png"], cam, board, truths, pairs=pairs),
            _compare("grey JPEG q95", paths["jpg"], cam, board, truths, pairs=pairs),
            _compare("colour JPEG q95", paths["colour"], cam, board, truths, tutorial_read=True, pairs=pairs),
        ]
        rows.append(_no_board_row(Path(tmp), board, w, h, 20.0 if quick else 60.0))
    return rows


if __name__ == "__main__":
    print_rows(run(quick="--quick" in sys.argv))
