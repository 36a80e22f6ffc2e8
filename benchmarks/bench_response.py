"""Response calibration: our three methods vs OpenCV's two calibrators and colour-hdri.

Accuracy per case:

* ``render-*``: the six camera-like brackets of the tests (tests/radiometry/camera_brackets.py:
  noise after the clip, 5-9 exposures): worst channel's RMS of ln(inverse response) against the
  known truth over codes 10..245;
* ``memorial``: median |log2| difference of the merged radiance from Debevec's own memorial.hdr
  (blue border masked, one scale per channel removed), worst channel, in stops; ours merges
  with :func:`camoptics.radiometry.hdr.merge_hdr`, OpenCV with MergeDebevec / MergeRobertson;
* ``taipei``, ``frobisher`` (no reference radiance): decreasing steps over codes 5..250 (sum over
  channels) and, for OpenCV's Robertson, the NaN codes.

Timing is the calibration only, on the same 8-bit images. Against OpenCV's CalibrateDebevec
the pair runs interleaved (:func:`benchmarks.common.paired`, ``repeat`` pairs) and the row gives
the median of the per-pair ratios with their spread (issue 21 asks >= 2x; a spread that crosses
2 is named in the baseline column). colour-hdri (``camera_response_functions_Debevec1997`` at its
defaults: 1000 Grossberg samples, dense least squares) takes 10-100 s a bracket on this machine,
so it runs once, only on two renders and the real sets, and only where it is installed (it is an
optional benchmark dependency: ``pip install colour-hdri``).

Where our time goes. Before (cProfile of the default Debevec call on memorial, 16 frames of
512 x 768, 0.54 s a call): the clip-level detection 62 % (the clip histograms stacked every frame
at full resolution, masked and copied, 0.27 s, then 135 bincounts for the partner statistics,
0.15 s), the sampler 12 % (six runs over the 24,576-pixel population, one bincount per exposure
on F-ordered copies), the noise estimate 11 % (fancy-indexed 6 x 6 patches of all 16 frames),
the solves 7 % (the smoothness matrix through scipy.sparse, scipy.linalg.solve's checks), the
quality figures 7 %. What changed (every curve the same, bit for bit, on the six renders and the
three real sets): the clip histograms come from one joint histogram per pair of consecutive
frames (its margins are the frames' histograms, its rows the partner statistics), counted for
every channel of a pair in one pass by a small optional C kernel (radiometry/response/_histc.c;
OpenCV's calcHist otherwise); the sampler's inclusion weights and Debevec's pair products
(a weighted 2-D histogram of level pairs) are in the same kernel; the observation masks are
found once per stack; the noise estimate gathers only the observations' neighbourhoods by one
flat take per frame; the partner test's line is a closed form; the gauge-fixed solve is one
LAPACK dposv on a copy made once (memorial then ~0.12 s a call, 1.5-1.7x OpenCV).

Second pass (issue 21; again every curve, quality figure and parameter the same, bit for bit,
for all three methods on the six renders and the three real sets). Profiled on memorial and
render-hable-8 (memorial, then hable-8), the time went to the clip statistics (25 %, 10 %: a
256 x 256 joint table per pair and channel, then its float64 copy and two products), the
sampler (18 %, 31 %: run six times, three fits and three judging samples, with a branch per
observation), the reduced normal equations (12 %, 10 %: numpy passes over the observations, a
transposed 512 KB add), the noise estimate (11 %, 14 %: a gather per frame), the re-projection
residuals (9 %, 9 %), the observation masks (6 %, 6 %), the population copy (4 %, 4 %:
strided pixels), and many small numpy steps. Now the kernel
counts the partner statistics directly (count, sum and sum of squares of the shorter frame's
level per level of the longer one, packed in one 64-bit word per level: one increment per
pixel and channel, no joint table); one kernel pass per channel finds the observation mask,
each pixel's observation count and the sampler's value bins, read by the sampler candidate by
candidate without a branch; the sample's mask is the population's (no second test); the noise
estimate's Immerkaer operator runs in the kernel (integer sums, rows prefetched); the reduced
normal equations' three bincounts and the pair table's symmetrisation are in the kernel (the
same sums in the same order, no fused multiply-adds), LAPACK takes the gauge-fixed copy as its
transpose, and the L-curve's constant is computed only for the L-curve; the population is
copied by the kernel. After, the default call (process time on the loaded machine; wall time
about 0.6 of it): memorial ~0.055 s wall, of which the clip statistics ~30 % (15 pairs x 393k
pixels x 3 channels, ~1.1-1.7 ms a pair: increments bound by the table's load-add-store), the
clip detection ~5 %, the rest of the stack ~5 %, the three fit samples ~12 %, the reduced
normal equations ~11 % and the Cholesky solves ~5 % (255 x 255, ~1 ms each in OpenBLAS), the
quality report ~8 % and its judging samples ~5 %, the errors-in-variables correction ~6 %, the
noise estimate ~4 %; render-hable-8 (8 frames of 480 x 360) ~0.04 s wall: the clip statistics
~11 %, clip detection ~5 %, the fit samples ~19 %, the judging samples ~11 %, the quality
report ~11 %, the errors-in-variables correction ~11 %, the reduced normal equations ~11 %, the
Cholesky solves ~6 %, the noise estimate ~6 %. What remains is spread over many numpy steps of
0.1-1 ms (np.interp in the re-projection residuals, the sampler's random keys and partial sort,
numpy's own sums, which the kernels may not reorder). The quality report (judging samples,
re-projection error, noise) and the errors-in-variables correction are about a third of our
time; OpenCV computes neither. OpenCV's CalibrateDebevec spends its time in a dense SVD of a
(70 P + 257) x (256 + 70) system per channel, on two threads on this machine (its process time
is about twice its wall time when the second core is free; ours is single-threaded), so its
wall time, and the ratio, move with the load of the shared machine.

Real brackets are read from ../shared/data/hdr (``CAMOPTICS_SHARED_DATA`` overrides) and
skipped when absent.
"""

from __future__ import annotations

import os
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import paired, paired_row, print_rows, row

SHARED = Path(
    os.environ.get("CAMOPTICS_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
)
METHODS = ("debevec1997", "robertson2003", "mitsunaga1999")


def _cv_curve(kind: str, imgs: list[np.ndarray], times: list[float]) -> np.ndarray:
    import cv2

    bgr = [cv2.cvtColor(i, cv2.COLOR_RGB2BGR) for i in imgs]
    t = np.asarray(times, np.float32)
    cal = cv2.createCalibrateDebevec() if kind == "debevec" else cv2.createCalibrateRobertson()
    return cal.process(bgr, t)


def _rgb_curve(crf_bgr: np.ndarray) -> np.ndarray:
    c = crf_bgr[:, 0, ::-1].astype(np.float64)
    return np.where(np.isfinite(c) & (c > 0), c, 1e-12)


def _colour_hdri(imgs: list[np.ndarray], times: list[float]) -> np.ndarray | None:
    try:
        import colour_hdri
        from colour_hdri import Image, ImageStack, Metadata
    except ImportError:
        return None
    stack = ImageStack()
    for im, t in zip(imgs, times, strict=True):
        image = Image()
        image.data = im.astype(np.float64) / 255.0
        image.metadata = Metadata(f_number=8.0, exposure_time=float(t), iso=100)
        stack.append(image)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return np.maximum(colour_hdri.camera_response_functions_Debevec1997(stack), 1e-12)


def _steps(inv: np.ndarray) -> int:
    return int(np.sum(np.diff(inv[5:251], axis=0) < 0))


def _ratio_note(name: str, lo: float, hi: float, target: float = 2.0) -> str:
    return name + (f" (spread crosses {target:g}x)" if lo < target <= hi else "")


def _render_rows(quick: bool, repeat: int) -> list[dict[str, Any]]:
    from camoptics.radiometry.response import calibrate_response
    from tests.radiometry.camera_brackets import BRACKETS, render, rms_ln_error

    rows = []
    for k, spec in enumerate(BRACKETS[:2] if quick else BRACKETS):
        imgs, times, truth = render(spec)
        case = f"render-{spec.name}"
        acc = {}
        t_m = {}
        for m in METHODS:
            t0 = time.perf_counter()
            curve = calibrate_response(imgs, times, method=m)
            t_m[m] = time.perf_counter() - t0
            acc[m] = rms_ln_error(curve.inverse_response, truth).max()
        ours = ", ".join(f"{m[:-4]} {acc[m]:.4f} ({t_m[m]:.2f} s)" for m in METHODS)
        pr = paired(
            lambda imgs=imgs, times=times: calibrate_response(imgs, times),
            lambda imgs=imgs, times=times: _cv_curve("debevec", imgs, times),
            pairs=repeat,
        )
        cd = pr.baseline_result
        rows.append(
            paired_row("response", case, pr,
                       _ratio_note("cv2.CalibrateDebevec", pr.ratio_low, pr.ratio_high),
                       "RMS ln err " + ours,
                       f"RMS ln err {rms_ln_error(_rgb_curve(cd), truth).max():.4f}")
        )
        t0 = time.perf_counter()
        cr = _cv_curve("robertson", imgs, times)
        t_r = time.perf_counter() - t0
        rows.append(
            row("response", case, t_m["robertson2003"], "cv2.CalibrateRobertson", t_r,
                f"robertson RMS ln err {acc['robertson2003']:.4f}",
                f"RMS ln err {rms_ln_error(_rgb_curve(cr), truth).max():.4f}")
        )
        if not quick and k < 2:
            t0 = time.perf_counter()
            ch = _colour_hdri(imgs, times)
            t_c = time.perf_counter() - t0
            if ch is not None:
                rows.append(
                    row("response", case, t_m["debevec1997"],
                        "colour-hdri camera_response_functions_Debevec1997 (once)", t_c,
                        f"debevec RMS ln err {acc['debevec1997']:.4f}",
                        f"RMS ln err {rms_ln_error(ch, truth).max():.4f}")
                )
    return rows


def _load_listed(folder: Path) -> tuple[list[np.ndarray], list[float]]:
    from camoptics.core.io import read_image
    from camoptics.radiometry.exposure import read_times_file

    names = [
        ln.split()[0]
        for ln in (folder / "image_list.txt").read_text().splitlines()
        if ln.strip() and not ln.startswith("#")
    ]
    return [read_image(folder / n) for n in names], read_times_file(
        folder / "image_list.txt", names
    )


def _real(name: str) -> tuple[list[np.ndarray], list[float], np.ndarray | None] | None:
    from camoptics.core.io import read_image
    from camoptics.radiometry.exposure import exposure_times_for

    if name == "memorial":
        folder = SHARED / "hdr" / "memorial_debevec1997"
    elif name == "taipei":
        folder = SHARED / "hdr" / "ssarcandy_taipei"
    else:
        folder = SHARED / "hdr" / "frobisher_001"
    if not folder.is_dir():
        return None
    if name == "frobisher":
        paths = sorted(folder.glob("IMG_*.jpg"))
        times, _ = exposure_times_for(paths)
        imgs = [read_image(p) for p in paths]
    else:
        imgs, times = _load_listed(folder)
    mask = None
    if name == "memorial":
        blue = np.zeros(imgs[0].shape[:2], bool)
        for im in imgs:
            blue |= (im[..., 2] == 255) & (im[..., 1] == 0) & (im[..., 0] == 0)
        mask = ~blue
    return imgs, times, mask


def _real_rows(name: str, quick: bool, repeat: int) -> list[dict[str, Any]]:
    import cv2

    from camoptics.radiometry.hdr import merge_hdr, read_hdr
    from camoptics.radiometry.response import calibrate_response

    data = _real(name)
    if data is None:
        return []
    imgs, times, mask = data
    curves, t_m = {}, {}
    for m in METHODS:
        t0 = time.perf_counter()
        curves[m] = calibrate_response(imgs, times, method=m, mask=mask)
        t_m[m] = time.perf_counter() - t0
    ref = None
    if name == "memorial":
        ref = read_hdr(SHARED / "hdr" / "memorial_debevec1997" / "memorial.hdr")

    def merged_err(E: np.ndarray) -> float:
        ok = mask & np.all(ref > 0, axis=2) & np.all(E > 0, axis=2)
        d = np.log2(E[ok]) - np.log2(ref[ok])
        d -= np.median(d, axis=0)
        return float(np.median(np.abs(d), axis=0).max())

    def describe(m: str) -> str:
        q = curves[m].quality
        s = f"{m[:-4]} steps {sum(q.decreasing_steps)}"
        if ref is not None:
            s += f", vs memorial.hdr {merged_err(merge_hdr(imgs, times, curves[m]).radiance):.3f} stops"
        return s + f" ({t_m[m]:.2f} s)"

    ours = "; ".join(describe(m) for m in METHODS)
    bgr = [cv2.cvtColor(i, cv2.COLOR_RGB2BGR) for i in imgs]
    t32 = np.asarray(times, np.float32)
    pr = paired(
        lambda: calibrate_response(imgs, times, mask=mask),
        lambda: _cv_curve("debevec", imgs, times),
        pairs=repeat,
    )
    cd = pr.baseline_result
    base_d = f"steps {_steps(_rgb_curve(cd))}"
    if ref is not None:
        base_d += f", vs memorial.hdr {merged_err(cv2.createMergeDebevec().process(bgr, t32, cd)[..., ::-1]):.3f}"
    rows = [
        paired_row("response", name, pr,
                   _ratio_note("cv2.CalibrateDebevec", pr.ratio_low, pr.ratio_high), ours, base_d)
    ]
    t0 = time.perf_counter()
    cr = _cv_curve("robertson", imgs, times)
    t_r = time.perf_counter() - t0
    base_r = f"steps {_steps(_rgb_curve(cr))}, NaN codes {int(np.isnan(cr).any(axis=(1, 2)).sum())}"
    if ref is not None:
        base_r += (
            f", vs memorial.hdr "
            f"{merged_err(cv2.createMergeRobertson().process(bgr, t32, cr)[..., ::-1]):.3f}"
        )
    rows.append(
        row("response", name, t_m["robertson2003"], "cv2.CalibrateRobertson(+MergeRobertson)",
            t_r, describe("robertson2003"), base_r)
    )
    if not quick:
        t0 = time.perf_counter()
        ch = _colour_hdri(imgs, times)
        t_c = time.perf_counter() - t0
        if ch is not None:
            base_c = f"steps {_steps(ch)}"
            if ref is not None:
                from camoptics.radiometry.response import ResponseCurve

                cc = ResponseCurve(bit_depth=8, method="colour-hdri", inverse_response=ch)
                base_c += f", vs memorial.hdr {merged_err(merge_hdr(imgs, times, cc).radiance):.3f}"
            rows.append(
                row("response", name, t_m["debevec1997"],
                    "colour-hdri camera_response_functions_Debevec1997 (once)", t_c,
                    describe("debevec1997"), base_c)
            )
    return rows


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Rows comparing our methods with OpenCV's two calibrators and colour-hdri."""
    repeat = 3 if quick else 7
    rows = _render_rows(quick, repeat)
    for name in ("frobisher",) if quick else ("memorial", "taipei", "frobisher"):
        rows += _real_rows(name, quick, repeat)
    return rows


if __name__ == "__main__":
    print_rows(run())
