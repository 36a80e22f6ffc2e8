"""Raw decoding: our linear decode against rawpy's postprocess with the linear recipe.

Baseline: ``rawpy.postprocess(gamma=(1, 1), no_auto_bright=True, output_bps=16,
adjust_maximum_thr=0, user_wb=[1, 1, 1, 1], output_color=raw)`` (the recipe of research notes
4.1; LibRaw's default demosaic is AHD), with ``half_size=True`` for the half-size row and
``demosaic_algorithm=LINEAR`` for the like-for-like bilinear row. DNGs are read by
:mod:`camoptics.radiometry.dng` (tifffile, libjpeg-turbo for JPEG tiles) and the Kodak DC50 KDC by
:mod:`camoptics.radiometry.kdc` (its RADC stream decoded by the C extension ``camoptics.radiometry._radc``) instead
of LibRaw's unpack; for those the "mosaic only" row compares the two readers of the mosaic.
Other formats start with LibRaw's unpack like the baseline, so for them the "minus unpack" row
shows what is left to win. Accuracy: the slope of each
output against ``(raw - black) / (white - black)`` at the CFA sites (:func:`camoptics.radiometry.raw.linearity`);
1 is exactly linear. Batch rows: the same decode over 6 files on 1 and 2 processes (full-size bilinear decodes)
(:func:`camoptics.core.batch.run_batch`); the ratio against one process on one thread is the
scaling, the ratio against one process with its threads what ``--workers 2`` gains.

Where the time goes (issue 21b, cProfile and per-function timers): the colorchart.dng half-size
decode (1182 x 1888, 14-bit packed, one uncompressed strip) was ~45 ms paired against rawpy's
~95 ms on the loaded machine (2.2x, spread 1.35-3.7; the 0.85x of the table was one best-of
timing): tifffile's unpacking of the 14-bit samples ~20 ms (imagecodecs' ``packints_decode``
14 ms of it; a numpy unpack by 7-byte groups was slower, 20 ms), the TIFF parse and tags ~7 ms,
the ActiveArea crop copy ~2 ms, and the half-size binning 14 ms, 3 ms more than needed from
adding each slot into the interleaved RGB array in place; tifffile also started a thread pool for
the single strip (3 ms). Now the binning builds contiguous planes and interleaves once
(bit-identical, 8 against 14 ms), and a single-segment page is read without a pool: paired
3.4x (2.1-5.9).

The batch rows: on this machine the scheduler groups processes by session (``autogroup``), so
while other sessions keep both cores busy a 2-worker batch gets the same CPU share as one
process: measured 2.28 CPU-s in 4.27 s for 2 workers against 2.11 CPU-s in 4.32 s for one
process on one thread (0.53 and 0.49 of a core), the ratio 0.99 (0.94-1.09). No worker-side
change can show scaling then; the CPU columns say so. The workers spend 10-20 % more CPU than
one process: about 0.1 CPU-s a worker to start (8 x colorchart.dng: 0.60 against 0.38 CPU-s),
``gc.freeze`` before the fork changed nothing; one OpenCV /
BLAS thread per worker, set in the pool's initializer, deadlocked the second batch after a
threaded in-process run (futex wait in the forked worker) and gained nothing: not kept.

Run: ``python -m benchmarks.bench_raw`` (``--quick`` for 3 pairs on the two small files;
``--batch`` for the batch rows only).
Every row runs ours and the baseline interleaved (:func:`benchmarks.common.paired`: as many
pairs as fill about a second, 5-40; 3 for the batch rows) and gives the median ratio with its
spread; single best-of timings on the loaded machine (load 5-8 on 2 cores) swung the batch
rows from 0.8x to 1.6x.
"""

from __future__ import annotations

import math
import os
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import paired, paired_row, print_rows, row, timed

SHARED = Path(os.environ.get("CAMOPTICS_SHARED_DATA",
                             Path(__file__).resolve().parents[1].parent / "shared" / "data")) / "raw"
FILES = {
    "colorchart.dng": SHARED / "tinydng_colorchart_dng" / "colorchart.dng",
    "Blackmagic.dng": SHARED / "blackmagic_pocket4k_dng" / "Blackmagic.dng",
    "RAW_KODAK_DC50.KDC": SHARED / "kodak_dc50_kdc" / "RAW_KODAK_DC50.KDC",
}


def _rawpy(path: str, half: bool = False, algo: str | None = None) -> np.ndarray:
    import rawpy

    kw: dict[str, Any] = {}
    if algo:
        kw["demosaic_algorithm"] = getattr(rawpy.DemosaicAlgorithm, algo)
    with warnings.catch_warnings():  # rawpy's fork warning in the batch rows' workers: one OpenMP thread
        warnings.filterwarnings("ignore", message="rawpy is being used in a process created by multiprocessing")
        raw = rawpy.imread(path)
    with raw:
        out = raw.postprocess(half_size=half, gamma=(1, 1), no_auto_bright=True, output_bps=16,
                              adjust_maximum_thr=0.0, user_wb=[1, 1, 1, 1],
                              output_color=rawpy.ColorSpace.raw, user_flip=0, **kw)
    return out.astype(np.float32) / np.float32(65535.0)  # the same float32 [0, 1] as ours


def _unpack(path: str) -> np.ndarray:
    import rawpy

    with rawpy.imread(path) as raw:
        return np.array(raw.raw_image_visible)


def _one_thread(fn: Any) -> Any:
    """Run ``fn`` as a batch worker would: one tile-decoding thread, one OpenCV thread."""
    import cv2

    from camoptics.core.batch import worker_mode

    n = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        with worker_mode():
            return fn()
    finally:
        cv2.setNumThreads(n)


def _decoder(path: str) -> str:
    from camoptics.radiometry.raw import decode_raw

    text = str(decode_raw(path, demosaic_method="half").steps["decoder"])
    return text.removeprefix("camoptics.radiometry.raw (").removesuffix(")")


def _ours(path: str, method: str) -> np.ndarray:
    from camoptics.radiometry.raw import decode_raw

    return decode_raw(path, demosaic_method=method).image


def _ours_bilinear_shape(path: str) -> tuple[int, ...]:
    return _ours(path, "bilinear").shape


def _rawpy_linear_shape(path: str) -> tuple[int, ...]:
    return _rawpy(path, algo="LINEAR").shape


def _slope(path: str, img: np.ndarray, method: str) -> str:
    from camoptics.radiometry.raw import linearity

    return f"slope {linearity(path, img, method)['slope']:.6f}"


def run(quick: bool = False) -> list[dict[str, Any]]:
    """The rows; LibRaw (ours and the baseline alike) on one OpenMP thread, as our decode runs it."""
    import rawpy  # noqa: F401  (loads libgomp, which the limit must see)
    from threadpoolctl import threadpool_limits

    # camoptics runs every LibRaw call on one OpenMP thread (camoptics.radiometry.raw._libraw_threads);
    # the baseline gets the same, as it did when the module set OMP_NUM_THREADS=1 at import
    with threadpool_limits(limits=1, user_api="openmp"):
        return _run(quick)


def _pairs(fn: Any, quick: bool) -> int:
    """Pairs for a row: enough that ours and the baseline together fill about a second (5-40)."""
    if quick:
        return 3
    t_once, _ = timed(fn, 1)
    return max(5, min(40, math.ceil(0.5 / max(t_once, 1e-4))))


def _run(quick: bool) -> list[dict[str, Any]]:

    rows: list[dict[str, Any]] = []
    names = ["colorchart.dng", "RAW_KODAK_DC50.KDC"] if quick else list(FILES)
    avail = {n: str(FILES[n]) for n in names if FILES[n].is_file()}
    if not avail:
        print(f"bench_raw: no raw files under {SHARED}; nothing to measure", file=sys.stderr)
        return rows
    for name, path in avail.items():
        _ours(path, "half")  # warm the imports and the file cache
        n = _pairs(lambda p=path: _rawpy(p, half=True), quick)
        pr = paired(lambda p=path: _ours(p, "half"), lambda p=path: _rawpy(p, half=True), pairs=n)
        decoder = _decoder(path)
        rows.append(paired_row("raw decode", f"{name} half-size, {decoder}", pr, "rawpy half_size linear",
                               _slope(path, pr.ours_result, "half"), _slope(path, pr.baseline_result, "half")))
        if "RADC" in decoder:
            from camoptics.radiometry.kdc import read_kdc_mosaic

            pm = paired(lambda p=path: read_kdc_mosaic(p), lambda p=path: _unpack(p), pairs=n)
            rows.append(paired_row("raw decode", f"{name} mosaic only, {decoder} + TIFF tags", pm,
                                   "rawpy imread + raw_image (LibRaw unpack)", "bit for bit equal", ""))
        if "LibRaw" in decoder:
            # Both start with LibRaw's unpack; what is left is the work each does on the mosaic.
            t_u, _ = timed(lambda p=path: _unpack(p), n)
            rows.append(row("raw decode", f"{name} half-size minus unpack ({t_u:.3g} s)", max(pr.ours_s - t_u, 1e-4),
                            "rawpy half_size minus unpack", max(pr.baseline_s - t_u, 1e-4),
                            f"LibRaw's unpack is {100 * t_u / pr.baseline_s:.0f} % of the baseline", ""))
        for method, algo, label in (("bilinear", None, "rawpy linear recipe (AHD)"),
                                    ("bilinear", "LINEAR", "rawpy linear recipe, LINEAR"),
                                    ("ea", None, "rawpy linear recipe (AHD)")):
            n = _pairs(lambda p=path, a=algo: _rawpy(p, algo=a), quick)
            pd = paired(lambda p=path, m=method: _ours(p, m), lambda p=path, a=algo: _rawpy(p, algo=a), pairs=n)
            rows.append(paired_row("raw decode", f"{name} {method} (OpenCV)", pd, label,
                                   _slope(path, pd.ours_result, method), _slope(path, pd.baseline_result, "ahd")))
    # batch: full-size decodes (heavy enough that process start-up does not dominate)
    batch_file = avail.get("Blackmagic.dng") or avail.get("colorchart.dng") or next(iter(avail.values()))
    return rows + batch_rows(batch_file, quick)


def batch_rows(batch_file: str, quick: bool = False) -> list[dict[str, Any]]:
    """The batch rows alone (``python -m benchmarks.bench_raw --batch``)."""
    from camoptics.core.batch import run_batch

    rows: list[dict[str, Any]] = []
    items = [batch_file] * (8 if quick else 6)
    name = Path(batch_file).name
    run_batch(_ours_bilinear_shape, items[:2], workers=2, progress=False)  # warm up
    n = 2 if quick else 3

    def two() -> Any:
        res = _cpu(lambda: run_batch(_ours_bilinear_shape, items, workers=2, progress=False))
        assert all(r.ok for r in res[0])
        return res

    def one() -> Any:
        return _cpu(lambda: run_batch(_ours_bilinear_shape, items, workers=1, progress=False))

    def cpu(p: Any) -> tuple[str, str]:
        return f"CPU {p.ours_result[1]:.2f} s", f"CPU {p.baseline_result[1]:.2f} s"

    p1s = paired(two, lambda: _one_thread(one), pairs=n, warmup=False)
    rows.append(paired_row("raw batch", f"{len(items)} x {name} bilinear, 2 workers", p1s,
                           "ours, 1 process, 1 thread (speed-up = scaling with 2 workers)", *cpu(p1s)))
    p1 = paired(two, one, pairs=n, warmup=False)
    rows.append(paired_row("raw batch", f"{len(items)} x {name} bilinear, 2 workers", p1,
                           "ours, 1 process (2 threads decode the JPEG tiles, OpenCV's pool)", *cpu(p1)))
    pb = paired(two, lambda: _cpu(lambda: run_batch(_rawpy_linear_shape, items, workers=2, progress=False)),
                pairs=n, warmup=False)
    rows.append(paired_row("raw batch", f"{len(items)} x {name} bilinear, 2 workers", pb,
                           "rawpy linear recipe LINEAR, 2 workers", *cpu(pb)))
    return rows


def _cpu(fn: Any) -> tuple[Any, float]:
    """``fn()`` and the CPU time (user + system, s) it took in this process and its workers."""
    import resource

    def now() -> float:
        a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime

    c0 = now()
    out = fn()
    return out, now() - c0


if __name__ == "__main__":
    if "--batch" in sys.argv:  # the batch rows only, on Blackmagic.dng
        import rawpy  # noqa: F401  (loads libgomp, which the limit must see)
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1, user_api="openmp"):
            print_rows(batch_rows(str(FILES["Blackmagic.dng"]), quick="--quick" in sys.argv))
    else:
        print_rows(run(quick="--quick" in sys.argv))
