"""How time and peak memory grow with the work, ours against the baseline: ``python -m benchmarks
--scaling`` (not part of the plain ``python -m benchmarks``).

Sweeps, each on rendered data made here (so nothing is read from ``../shared/data``):

- **calibrate vs views** (10, 20, 40, 80 views of 1224 x 816 px, grey PNG; 40 distinct renders
  of :mod:`camoptics.calibration.synthetic`, the 80-view point uses each twice) and **vs image
  size** (4 views at 1, 6, 24 and 48 MP: rendered at 6 MP and resized, since rendering is ~0.4 s
  a megapixel). Ours: ``detect_sources`` (all CPUs) + ``calibrate``; the baseline: the OpenCV
  tutorial loop of :mod:`benchmarks.bench_calibrate`.
- **rig vs cameras** (2, 4, 8 pinhole cameras in a fan, 16 frames of exact corners + 0.2 px
  noise): ``calibrate_rig`` against ``cv2.calibrateMultiview``.
- **correct vs batch size** (1, 8, 64 files; 1200 x 900 RGB float32 TIFFs of the raw sample's
  card under its vignetting, :func:`camoptics.radiometry.vignetting.render_flat_field`, with a
  measured flat and the camera's undistortion) **and workers** (1, 2): ``correct_files`` against
  the loop a user writes (tifffile, divide by the flat, ``cv2.undistort``, tifffile).
- **photometric stereo vs pixels** (0.25, 1, 4 MP, 8 lights) **and lights** (8, 32, 96 at
  0.25 MP): :func:`camoptics.radiometry.photometric.render.render` of a sphere, then
  ``photometric_stereo`` (least squares, and the default robust estimator) against one numpy
  product with the lights' pseudo-inverse.
- **integrate vs pixels** (0.25, 1, 4 MP sphere normal maps): ``integrate_normals`` (its
  default ``lsq`` and ``dct``) against a plain numpy Frankot-Chellappa FFT.

Each point is one run of each (the fastest of three below :data:`REPEATS_BELOW_S`), alternating
which goes first; the growth exponent ``a`` of ``time ~ work^a`` (least squares on the log-log
points) is printed per series. A point whose
time, extrapolated from the series' previous points (:class:`_Guard`), would exceed
:data:`POINT_CAP_S` or end the run after :data:`RUN_BUDGET_S` is skipped (said in the table), so
the whole run stays within 15 minutes on this project's loaded 2-core machine.

Peak memory: the largest increase, over the memory before the call, of the proportional set size
(PSS: shared pages divided among the processes sharing them, so forked workers are not counted
twice) of this process and all its descendants, sampled every 10 ms from
``/proc/<pid>/smaps_rollup``, and of this process's own peak resident size (``VmHWM``, reset
before each call through ``/proc/self/clear_refs``, so allocations between samples are not
missed). Batches hold one image per worker, so their peak must not grow with the batch size.

Plots: ``docs/scaling_time.png`` and ``docs/scaling_memory.png`` (log-log, matplotlib's Agg
backend), written by this tool (``--plots DIR`` elsewhere, ``--no-plots`` none).

Where the time goes (the run of the committed plots, 2026-12-17 after the rig's block Jacobian
and the response kernels, 155 s at load 0.3-1.2 on 2 cores; the earlier run on the same day, 7.6
minutes at load 5-10, where it differs; and profiles of single cases):

- calibrate at 1 MP: ours 0.11-0.30x (0.07-0.14x at load 5-10). ``cv2.findChessboardCornersSB``,
  our first detector, costs ~110 ms of CPU on a 1224 x 816 view (images up to ``max_side_px`` =
  1280 get no reduced copy), where the baseline's classic detector takes 3-5 ms on these clean
  renders; a copy reduced 2x would bring SB to ~40 ms. From 24 MP up the reduced copy and the
  faster PNG decode win: 1.7x at 24 MP, 2.6x at 48 MP, and our time grows as MP^0.24 against the
  baseline's MP^1.07. A process pool costs 70-170 ms to start (measured at load 15), 1-2 % of a
  24-MP run.
- rig: 1.8-1.9x ``cv2.calibrateMultiview`` at 2-8 cameras, ours 0.06 / 0.08 / 0.14 s and 3 / 5 /
  8 MB peak at 2 / 4 / 8 cameras. Before the block Jacobian (issue 21c, see bench_rig) 0.48-0.90x
  at load 5-10, and 1.03-1.32x, 0.15 / 0.33 / 0.63 s and 9 / 23 / 44 MB in the helper's session
  at load 2-3 (the dense Jacobian).
- correct: the batch's peak memory is flat in the batch size (25-28 MB in one process, 66-68 MB
  with 2 workers, one image each); on the idle machine the plain loop is faster from 8 files on
  (ours 0.53-0.82x; 0.68-3.6x at load 5-10, where the loop had no second core); each output is
  written atomically with an fsync (~25 of the ~85 ms a file go to ``fsync`` and the rename,
  cProfile of ``correct_file``) and the disk serialises them; the plain loop does not fsync.
- photometric: least squares (masked: the C kernel gathers the mask's readings per tile, and
  forms the residuals) 0.52-0.87x one pinv product over every pixel without residuals (0.16-0.87x
  at load 5-10); the default robust estimator 20-100x the least squares. Integration: ``lsq`` on
  the sphere's mask 0.04-0.05x the FFT (11 s and 1.3 GB at 4 MP; 38 s at load 5-10), ``dct``
  0.83-0.88x.
"""

from __future__ import annotations

import gc
import itertools
import math
import os
import shutil
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

#: Skip a point whose extrapolated time exceeds this (seconds) ...
POINT_CAP_S = 150.0
#: ... or would end the whole run after this many seconds (the issue allows 15 minutes).
RUN_BUDGET_S = 780.0
#: A point faster than this many seconds is run up to this many more times (the fastest counts):
#: on a loaded machine one short run can be several times too slow.
REPEATS_BELOW_S = (2.0, 2)


@dataclass(frozen=True)
class Sizes:
    """The work of every sweep (the defaults are the full run; :func:`tiny` is the tests')."""

    views: tuple[int, ...] = (10, 20, 40, 80)
    view_size: tuple[int, int] = (1224, 816)
    distinct_views: int = 40
    megapixels: tuple[float, ...] = (1.0, 6.0, 24.0, 48.0)
    size_views: int = 4
    render_mp: float = 6.0
    cameras: tuple[int, ...] = (2, 4, 8)
    rig_frames: int = 16
    batch: tuple[int, ...] = (1, 8, 64)
    workers: tuple[int, ...] = (1, 2)
    correct_size: tuple[int, int] = (1200, 900)
    ps_megapixels: tuple[float, ...] = (0.25, 1.0, 4.0)
    ps_lights: int = 8
    lights: tuple[int, ...] = (8, 32, 96)
    lights_megapixels: float = 0.25
    integrate_megapixels: tuple[float, ...] = (0.25, 1.0, 4.0)
    cap_s: float = POINT_CAP_S


def tiny() -> Sizes:
    """Sizes for a smoke test (a few seconds)."""
    return Sizes(views=(3, 4), view_size=(320, 240), distinct_views=4, megapixels=(0.08, 0.3), size_views=3,
                 render_mp=0.08, cameras=(2, 3), rig_frames=6, batch=(1, 3), workers=(1, 2),
                 correct_size=(160, 120), ps_megapixels=(0.004, 0.016), ps_lights=8, lights=(8, 12),
                 lights_megapixels=0.004, integrate_megapixels=(0.004, 0.016))  # fmt: skip


@dataclass
class Point:
    """One measurement: a series (ours or a baseline) at one amount of work."""

    sweep: str
    work: float
    work_label: str
    series: str
    seconds: float
    peak_mb: float
    note: str = ""


# ---------------------------------------------------------------------------------------------
# Peak memory of the process tree


def _children(pid: int) -> list[int]:
    out: list[int] = []
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for t in tasks:
        try:
            with open(f"/proc/{pid}/task/{t}/children") as fh:
                out.extend(int(c) for c in fh.read().split())
        except OSError:
            continue
    return out


def _tree(pid: int) -> list[int]:
    todo, seen = [pid], []
    while todo:
        p = todo.pop()
        seen.append(p)
        todo.extend(_children(p))
    return seen


def _pss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/smaps_rollup") as fh:
            for line in fh:
                if line.startswith("Pss:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def _status_mb(key: str) -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key):
                return int(line.split()[1]) / 1024.0
    return math.nan


def _trim() -> None:
    """Give freed heap memory back to the system (glibc's ``malloc_trim``): otherwise a call that
    reuses what an earlier one freed shows no increase of its resident size at all."""
    import ctypes
    import ctypes.util

    try:
        ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def _can_sample() -> bool:
    return os.path.exists("/proc/self/smaps_rollup") and os.path.exists(f"/proc/self/task/{os.getpid()}/children")


class PeakMemory:
    """Peak memory increase of this process and its descendants during a ``with`` block, MB.

    PSS of the tree sampled every ``interval`` seconds, and this process's ``VmHWM`` (reset on
    entry); :attr:`peak_mb` is the larger increase. NaN where ``/proc`` does not offer these
    (not Linux).
    """

    def __init__(self, interval: float = 0.01) -> None:
        self.interval = interval
        self.peak_mb = math.nan
        self._stop = threading.Event()
        self._peak_tree = 0.0
        self._thread: threading.Thread | None = None

    def _tree_pss(self) -> float:
        return sum(_pss_mb(p) for p in _tree(os.getpid()))

    def _sample(self) -> None:
        while not self._stop.is_set():
            self._peak_tree = max(self._peak_tree, self._tree_pss())
            self._stop.wait(self.interval)

    def __enter__(self) -> PeakMemory:
        if not _can_sample():
            return self
        gc.collect()
        _trim()
        try:
            with open("/proc/self/clear_refs", "w") as fh:
                fh.write("5")  # resets VmHWM to the current RSS (Linux >= 4.0)
            self._hwm_ok = True
        except OSError:
            self._hwm_ok = False
        self._rss0 = _status_mb("VmRSS")
        self._tree0 = self._tree_pss()
        self._peak_tree = self._tree0
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._thread is None:
            return
        self._stop.set()
        self._thread.join()
        tree = self._peak_tree - self._tree0
        own = _status_mb("VmHWM") - self._rss0 if self._hwm_ok else 0.0
        self.peak_mb = max(tree, own, 0.0)


def measure(fn: Callable[[], Any]) -> tuple[float, float, Any]:
    """Wall seconds, peak memory increase (MB) and the result of ``fn()``."""
    with PeakMemory() as mem:
        t0 = time.perf_counter()
        out = fn()
        dt = time.perf_counter() - t0
    return dt, mem.peak_mb, out


class _Guard:
    """Skips a series' next point when its extrapolated time exceeds the cap.

    The extrapolation is ``t (work ratio)^a`` with ``a`` the growth between the series' last two
    points (at least 1, at most 2), or 1.5 after its first point.
    """

    def __init__(self, cap_s: float, budget_s: float = RUN_BUDGET_S) -> None:
        self.cap_s = cap_s
        self.end = time.perf_counter() + budget_s
        self.last: dict[str, list[tuple[float, float]]] = {}

    def predict(self, series: str, work: float) -> float:
        pts = self.last.get(series, [])
        if not pts:
            return 0.0
        w0, t0 = pts[-1]
        a = 1.5
        if len(pts) >= 2 and pts[-2][0] != w0 and pts[-2][1] > 0 and t0 > 0:
            a = min(2.0, max(1.0, math.log(t0 / pts[-2][1]) / math.log(w0 / pts[-2][0])))
        return t0 * (work / w0) ** a

    def skip(self, series: str, work: float) -> str:
        predicted = self.predict(series, work)
        if predicted > self.cap_s:
            return f"skipped: predicted {predicted:.0f} s > {self.cap_s:g} s"
        if time.perf_counter() + predicted > self.end:
            return f"skipped: predicted {predicted:.0f} s, beyond the run's {RUN_BUDGET_S:g} s"
        return ""

    def record(self, series: str, work: float, seconds: float) -> None:
        self.last.setdefault(series, []).append((work, seconds))


def _pair(sweep: str, work: float, label: str, runs: Sequence[tuple[str, Callable[[], Any]]], guard: _Guard,
          index: int) -> Iterator[Point]:  # fmt: skip
    """Run each (series, fn) once unless the guard skips it, in reverse order at odd ``index``;
    at the sweep's first point (``index`` 0) one untimed call of each first (imports, caches)."""
    order = list(runs)[::-1] if index % 2 else list(runs)
    if index == 0:
        for _, fn in order:
            fn()
    for series, fn in order:
        why = guard.skip(f"{sweep}/{series}", work)
        if why:
            yield Point(sweep, work, label, series, math.nan, math.nan, why)
            continue
        dt, mb, _ = measure(fn)
        for _ in range(REPEATS_BELOW_S[1]):  # short points again: the fastest run, the largest peak
            if dt >= REPEATS_BELOW_S[0]:
                break
            dt2, mb2, _ = measure(fn)
            dt, mb = min(dt, dt2), max(mb, mb2)
        guard.record(f"{sweep}/{series}", work, dt)
        yield Point(sweep, work, label, series, dt, mb)


# ---------------------------------------------------------------------------------------------
# Sweeps


def _render_views(folder: Path, n: int, w: int, h: int, seed: int = 7) -> tuple[Any, Any, list[Path]]:
    """``n`` rendered chessboard views as grey PNG files (compression 1, what cameras' tools
    write fast), the camera and the board."""
    import cv2

    from benchmarks.bench_calibrate import _camera
    from camoptics.calibration.synthetic import _RayField, random_poses, render_view
    from camoptics.calibration.targets import parse_board

    cam = _camera(w, h)
    board = parse_board("chessboard:9x6:25mm")
    rng = np.random.default_rng(seed)
    ray_field = _RayField(cam, 16.0)
    paths = []
    for i, T in enumerate(random_poses(cam, board, n, rng=rng, fill=(0.3, 0.6))):
        v = render_view(cam, board, T, supersample=1, prefilter_px=0.7, blur_sigma_px=0.8, noise_sigma=1.0,
                        rng=rng, _field=ray_field)  # fmt: skip
        p = folder / f"view{i:03d}.png"
        cv2.imwrite(str(p), v.image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        paths.append(p)
    return cam, board, paths


def _calibrate_runs(paths: list[Path], board: Any, size: tuple[int, int]) -> list[tuple[str, Callable[[], Any]]]:
    from benchmarks.bench_calibrate import _baseline
    from camoptics.calibration.detect import detect_sources
    from camoptics.calibration.intrinsics import calibrate

    def ours() -> Any:
        return calibrate(detect_sources(paths, board, progress=False, cache=False).detections, board)

    return [("ours", ours), ("OpenCV loop", lambda: _baseline(paths, board, size))]


def _mp_size(mp: float, aspect: float = 1.5) -> tuple[int, int]:
    h = round(math.sqrt(mp * 1e6 / aspect))
    return round(h * aspect), h


def sweep_calibrate(sizes: Sizes, tmp: Path, guard: _Guard) -> Iterator[Point]:
    """Calibration vs the number of views, then vs the image size."""
    import cv2

    folder = tmp / "views"
    folder.mkdir()
    w, h = sizes.view_size
    _, board, distinct = _render_views(folder, sizes.distinct_views, w, h)
    print(f"  rendered {len(distinct)} views of {w}x{h}", file=sys.stderr)
    for i, n in enumerate(sizes.views):
        paths = []
        for j in range(n):  # beyond the distinct renders, hard links to them under new names
            src = distinct[j % len(distinct)]
            if j < len(distinct):
                paths.append(src)
                continue
            dst = folder / f"view{j:03d}.png"
            if not dst.exists():
                try:
                    os.link(src, dst)
                except OSError:
                    shutil.copyfile(src, dst)
            paths.append(dst)
        yield from _pair("calibrate vs views", n, f"{n} views {w}x{h}", _calibrate_runs(paths, board, (w, h)),
                         guard, i)  # fmt: skip

    folder = tmp / "sizes"
    folder.mkdir()
    rw, rh = _mp_size(sizes.render_mp)
    _, board, rendered = _render_views(folder, sizes.size_views, rw, rh, seed=11)
    images = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in rendered]
    print(f"  rendered {len(images)} views of {rw}x{rh}", file=sys.stderr)
    for i, mp in enumerate(sizes.megapixels):
        size = _mp_size(mp)
        paths = []
        for j, img in enumerate(images):
            interp = cv2.INTER_AREA if size[0] < rw else cv2.INTER_CUBIC
            p = folder / f"mp{mp:g}_{j}.png"
            cv2.imwrite(str(p), cv2.resize(img, size, interpolation=interp), [cv2.IMWRITE_PNG_COMPRESSION, 1])
            paths.append(p)
        label = f"{len(paths)} views {size[0]}x{size[1]} ({mp:g} MP)"
        yield from _pair("calibrate vs image size", mp, label, _calibrate_runs(paths, board, size), guard,
                         i)  # fmt: skip
        for p in paths:
            p.unlink()


def _fan(n: int) -> tuple[list[Any], list[np.ndarray], list[str]]:
    """``n`` pinhole cameras 10 cm apart, turned from 0 to 35 degrees (the sweep of
    :func:`tests.calibration.rig_synth.simulate`'s board poses)."""
    from scipy.spatial.transform import Rotation

    from camoptics.calibration.models import CameraModel

    models, T, names = [], [], []
    for i in range(n):
        models.append(CameraModel((1280, 960), [[900 + 5 * i, 0, 640.0 + i], [0, 901 + 5 * i, 480.0 - i], [0, 0, 1]],
                                  [-0.2 + 0.01 * i, 0.07, 0.0004, -0.0003, -0.01], "opencv5"))  # fmt: skip
        M = np.eye(4)
        M[:3, :3] = Rotation.from_euler("y", -35.0 * i / max(1, n - 1), degrees=True).as_matrix()
        M[:3, 3] = [-0.1 * i, 0.002 * i, 0.01 * i]
        T.append(M)
        names.append(f"cam{i}")
    return models, T, names


def sweep_rig(sizes: Sizes, guard: _Guard) -> Iterator[Point]:
    """Rig calibration vs the number of cameras."""
    from camoptics.calibration.rig import calibrate_rig, compare_calibrate_multiview
    from tests.calibration.rig_synth import simulate

    for i, n in enumerate(sizes.cameras):
        cams, P, _ = simulate(*_fan(n), n_frames=sizes.rig_frames, noise_px=0.2, seed=7)
        views = sum(len(c.views) for c in cams)
        runs = [("ours", lambda c=cams, p=P: calibrate_rig(c, p)),
                ("cv2.calibrateMultiview", lambda c=cams, p=P: compare_calibrate_multiview(c, p))]  # fmt: skip
        yield from _pair("rig vs cameras", n, f"{n} cameras, {views} camera views", runs, guard, i)


def _correct_inputs(sizes: Sizes, folder: Path) -> tuple[list[Path], list[Path], Path, Any]:
    """The capture (hard-linked under ``max(batch)`` names), 3 flats and the camera file."""
    from camoptics.calibration.models import CameraModel
    from camoptics.core.io import write_image, write_json
    from camoptics.radiometry.pipeline import SAMPLE_CARD_LEVEL, SAMPLE_K, SAMPLE_SIZE
    from camoptics.radiometry.vignetting import render_flat_field

    w, h = sizes.correct_size
    cam = CameraModel(SAMPLE_SIZE, [[110.0, 0, 81.0], [0, 110.0, 58.5], [0, 0, 1]], [-0.18, 0.04, 0, 0, 0])
    cam = cam.scaled(w / SAMPLE_SIZE[0]).with_image_size((w, h))
    cam_file = write_json(folder / "camera.json", cam.to_dict())
    flats = []
    for i in range(3):
        flat = render_flat_field((w, h), SAMPLE_K, camera=cam, level=0.7, noise_sigma=0.004, seed=10 + i)
        flats.append(write_image(folder / f"flat_{i}.tif", flat.astype(np.float32)))
    card = render_flat_field((w, h), SAMPLE_K, camera=cam, level=SAMPLE_CARD_LEVEL, noise_sigma=0.002, seed=3)
    first = write_image(folder / "capture_000.tif", card.astype(np.float32))
    inputs = [first]
    for j in range(1, max(sizes.batch)):
        p = folder / f"capture_{j:03d}.tif"
        try:
            os.link(first, p)
        except OSError:
            shutil.copyfile(first, p)
        inputs.append(p)
    return inputs, flats, cam_file, cam


def _correct_loop(inputs: Sequence[Path], flats: Sequence[Path], cam: Any, out: Path) -> None:
    """What a user writes: read, divide by the mean flat (1 at the centre), undistort, write."""
    import cv2
    import tifffile

    flat = np.mean([tifffile.imread(f).astype(np.float32) for f in flats], axis=0)
    h, w = flat.shape[:2]
    flat /= flat[h // 2, w // 2]
    K, dist = cam.K, cam.dist
    newK, _ = cv2.getOptimalNewCameraMatrix(K, dist, (w, h), 0.0)
    out.mkdir(exist_ok=True)
    for p in inputs:
        img = tifffile.imread(p).astype(np.float32) / flat
        tifffile.imwrite(out / p.name, cv2.undistort(img, K, dist, None, newK), photometric="rgb")


def sweep_correct(sizes: Sizes, tmp: Path, guard: _Guard) -> Iterator[Point]:
    """Batch correction vs the number of files, for each worker count."""
    from camoptics.radiometry.pipeline import CorrectionSettings, correct_files

    folder = tmp / "correct"
    folder.mkdir()
    inputs, flats, cam_file, cam = _correct_inputs(sizes, folder)
    w, h = sizes.correct_size
    calls = itertools.count()
    for i, n in enumerate(sizes.batch):
        runs = []
        for k in sizes.workers:

            def ours(k: int = k, n: int = n) -> Any:
                # a new folder each call: in an old one correct_files would skip the files it did
                out = tmp / f"corrected_{next(calls)}"
                st = CorrectionSettings(out_dir=str(out), flats=tuple(map(str, flats)), camera=str(cam_file))
                res = correct_files(inputs[:n], st, workers=k, progress=False)
                bad = [r.error for r in res if not r.ok]
                if bad:
                    raise RuntimeError(f"correct failed: {bad[0]}")
                return res

            runs.append((f"ours, {k} worker{'s' if k > 1 else ''}", ours))
        runs.append(("plain loop (1 process)",
                     lambda n=n: _correct_loop(inputs[:n], flats, cam, tmp / f"loop_{next(calls)}")))  # fmt: skip
        yield from _pair("correct vs batch size", n, f"{n} files {w}x{h} RGB float32", runs, guard, i)
        for d in tmp.glob("corrected_*"):
            shutil.rmtree(d, ignore_errors=True)
        for d in tmp.glob("loop_*"):
            shutil.rmtree(d, ignore_errors=True)


def _lights(k: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    az = rng.uniform(0, 2 * np.pi, k)
    el = np.radians(rng.uniform(50, 85, k))
    return np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def _pinv_normals(images: np.ndarray, L: np.ndarray) -> np.ndarray:
    """The plain alternative: one product with the lights' pseudo-inverse, then unit normals."""
    k = images.shape[0]
    B = np.linalg.pinv(L).astype(np.float32) @ images.reshape(k, -1)
    return B / np.maximum(np.linalg.norm(B, axis=0), 1e-12)


def _side(mp: float) -> int:
    return max(16, round(math.sqrt(mp * 1e6)))


def sweep_photometric(sizes: Sizes, guard: _Guard) -> Iterator[Point]:
    """Photometric stereo vs pixels (fixed lights), then vs lights (fixed pixels)."""
    from camoptics.radiometry.photometric.render import render, sphere_scene
    from camoptics.radiometry.photometric.stereo import photometric_stereo

    def runs(images: np.ndarray, L: np.ndarray, mask: np.ndarray) -> list[tuple[str, Callable[[], Any]]]:
        equal = np.ones(len(L))  # the lamps are equal: no strengths to estimate
        return [("ours (ls)", lambda: photometric_stereo(images, L, mask, method="ls", intensities=equal)),
                ("ours (robust, the default)", lambda: photometric_stereo(images, L, mask, intensities=equal)),
                ("numpy pinv product", lambda: _pinv_normals(images, L))]  # fmt: skip

    L = _lights(sizes.ps_lights)
    for i, mp in enumerate(sizes.ps_megapixels):
        s = _side(mp)
        scene = sphere_scene(s)
        images = np.ascontiguousarray(render(scene, L).images, np.float32)
        label = f"{s}x{s} px x {len(L)} lights"
        yield from _pair("photometric vs pixels", s * s / 1e6, label, runs(images, L, scene.mask), guard,
                         i)  # fmt: skip
        del images
    s = _side(sizes.lights_megapixels)
    scene = sphere_scene(s)
    L_all = _lights(max(sizes.lights), seed=1)
    stack = np.ascontiguousarray(render(scene, L_all).images, np.float32)
    for i, k in enumerate(sizes.lights):
        images = np.ascontiguousarray(stack[:k])
        yield from _pair("photometric vs lights", k, f"{s}x{s} px x {k} lights", runs(images, L_all[:k], scene.mask),
                         guard, i)  # fmt: skip


def _frankot_chellappa(normals: np.ndarray) -> np.ndarray:
    """The plain alternative: Frankot and Chellappa's FFT integration (periodic), in numpy."""
    nz = np.where(np.abs(normals[..., 2]) > 1e-3, normals[..., 2], 1e-3)
    p, q = -normals[..., 0] / nz, normals[..., 1] / nz  # dz/dx, dz/dy with image rows downwards
    h, w = p.shape
    wx = 2 * np.pi * np.fft.fftfreq(w)[None, :]
    wy = 2 * np.pi * np.fft.fftfreq(h)[:, None]
    denom = wx * wx + wy * wy
    denom[0, 0] = 1.0
    Z = (-1j * wx * np.fft.fft2(p) - 1j * wy * np.fft.fft2(q)) / denom
    Z[0, 0] = 0.0
    return np.real(np.fft.ifft2(Z))


def sweep_integrate(sizes: Sizes, guard: _Guard) -> Iterator[Point]:
    """Normal integration vs pixels."""
    from camoptics.radiometry.photometric.integrate import integrate_normals
    from camoptics.radiometry.photometric.render import sphere_scene

    for i, mp in enumerate(sizes.integrate_megapixels):
        s = _side(mp)
        scene = sphere_scene(s)
        n, m = scene.normals, scene.mask
        runs = [("ours (lsq, the default)", lambda n=n, m=m: integrate_normals(n, m, method="lsq")),
                ("ours (dct)", lambda n=n, m=m: integrate_normals(n, m, method="dct")),
                ("numpy Frankot-Chellappa FFT", lambda n=n: _frankot_chellappa(n))]  # fmt: skip
        yield from _pair("integrate vs pixels", s * s / 1e6, f"{s}x{s} px sphere", runs, guard, i)


# ---------------------------------------------------------------------------------------------
# Table, exponents, plots

SWEEPS = ("calibrate vs views", "calibrate vs image size", "rig vs cameras", "correct vs batch size",
          "photometric vs pixels", "photometric vs lights", "integrate vs pixels")  # fmt: skip
_UNITS = {"calibrate vs views": "views", "calibrate vs image size": "MP", "rig vs cameras": "cameras",
          "correct vs batch size": "files", "photometric vs pixels": "MP", "photometric vs lights": "lights",
          "integrate vs pixels": "MP"}  # fmt: skip


def run(sizes: Sizes | None = None, only: Sequence[str] | None = None) -> list[Point]:
    """Every sweep (or those named in ``only``, by the start of their name); the points."""
    sizes = sizes or Sizes()
    guard = _Guard(sizes.cap_s)
    points: list[Point] = []
    with tempfile.TemporaryDirectory(prefix="bench-scaling-") as name:
        tmp = Path(name)
        sweeps: list[tuple[str, Callable[[], Iterator[Point]]]] = [
            ("calibrate", lambda: sweep_calibrate(sizes, tmp, guard)),
            ("rig", lambda: sweep_rig(sizes, guard)),
            ("correct", lambda: sweep_correct(sizes, tmp, guard)),
            ("photometric", lambda: sweep_photometric(sizes, guard)),
            ("integrate", lambda: sweep_integrate(sizes, guard)),
        ]
        for key, fn in sweeps:
            if only and not any(key.startswith(o) or o.startswith(key) for o in only):
                continue
            t0 = time.perf_counter()
            print(f"scaling: {key} ...", file=sys.stderr)
            for p in fn():
                points.append(p)
                t = "skipped" if math.isnan(p.seconds) else f"{p.seconds:.3g} s, {p.peak_mb:.0f} MB"
                print(f"  {p.sweep}: {p.work_label}: {p.series}: {t}", file=sys.stderr)
            print(f"  ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return points


def exponents(points: Sequence[Point]) -> dict[tuple[str, str], float]:
    """The slope of log(time) against log(work) per (sweep, series), over measured points."""
    out: dict[tuple[str, str], float] = {}
    keys = {(p.sweep, p.series) for p in points}
    for key in sorted(keys):
        pts = [p for p in points if (p.sweep, p.series) == key and p.seconds > 0 and math.isfinite(p.seconds)]
        if len(pts) >= 2 and len({p.work for p in pts}) >= 2:
            out[key] = float(np.polyfit(np.log([p.work for p in pts]), np.log([p.seconds for p in pts]), 1)[0])
    return out


def _baseline_of(sweep: str, points: Sequence[Point]) -> str:
    """The series the speed-up is taken against: the last one that is not ours."""
    names = [p.series for p in points if p.sweep == sweep and not p.series.startswith("ours")]
    return names[-1] if names else ""


def print_table(points: Sequence[Point]) -> None:
    """One Markdown table: every point, its speed-up against the sweep's baseline, exponents."""
    print("| sweep | work | series | seconds | peak MB | speedup vs baseline | note |")
    print("|---|---|---|---|---|---|---|")
    for sweep in SWEEPS:
        base = _baseline_of(sweep, points)
        for p in (p for p in points if p.sweep == sweep):
            ref = next((q for q in points if q.sweep == sweep and q.work == p.work and q.series == base), None)
            speed = ""
            if p.series != base and ref is not None and p.seconds > 0 and math.isfinite(ref.seconds):
                speed = f"{ref.seconds / p.seconds:.2f}x"
            secs = "" if math.isnan(p.seconds) else f"{p.seconds:.3g}"
            mb = "" if math.isnan(p.peak_mb) else f"{p.peak_mb:.0f}"
            print(f"| {sweep} | {p.work_label} | {p.series} | {secs} | {mb} | {speed} | {p.note} |")
    print()
    print("| sweep | series | time ~ work^a: a |")
    print("|---|---|---|")
    for (sweep, series), a in exponents(points).items():
        print(f"| {sweep} | {series} | {a:.2f} |")


def plot(points: Sequence[Point], folder: Path) -> list[Path]:
    """``scaling_time.png`` and ``scaling_memory.png`` in ``folder``: one log-log panel a sweep."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import ticker

    from camoptics.core.io import atomic_write

    sweeps = [s for s in SWEEPS if any(p.sweep == s for p in points)]
    written = []
    for metric, attr, unit in (("time", "seconds", "s"), ("memory", "peak_mb", "MB")):
        cols = min(4, len(sweeps))
        rows = math.ceil(len(sweeps) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
        for ax, sweep in zip(axes.ravel(), sweeps, strict=False):
            series = dict.fromkeys(p.series for p in points if p.sweep == sweep)
            for name in series:
                pts = [p for p in points if p.sweep == sweep and p.series == name and getattr(p, attr) > 0]
                if not pts:
                    continue
                style = "-o" if name.startswith("ours") else "--s"
                ax.plot([p.work for p in pts], [getattr(p, attr) for p in pts], style, label=name, ms=4)
            ax.set_xscale("log")
            ax.set_yscale("log")
            works = sorted({p.work for p in points if p.sweep == sweep})
            ax.set_xticks(works)
            ax.xaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
            ax.xaxis.set_minor_formatter(ticker.NullFormatter())
            ax.yaxis.set_major_locator(ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
            ax.yaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
            ax.yaxis.set_minor_formatter(ticker.NullFormatter())
            ax.set_title(sweep, fontsize=10)
            ax.set_xlabel(_UNITS[sweep])
            ax.set_ylabel(f"{'wall time' if metric == 'time' else 'peak memory increase'} ({unit})")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
        for ax in axes.ravel()[len(sweeps) :]:
            ax.set_visible(False)
        fig.suptitle(f"camoptics scaling: {metric} (python -m benchmarks --scaling)", fontsize=11)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=90)
        plt.close(fig)
        written.append(atomic_write(folder / f"scaling_{metric}.png", buf.getvalue()))
    return written


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m benchmarks --scaling [--quick] [--only NAME ...] [--plots DIR | --no-plots]``."""
    args = list(sys.argv[1:] if argv is None else argv)
    sizes = Sizes()
    if "--quick" in args:  # the smaller half of each sweep
        sizes = replace(sizes, views=(10, 20), megapixels=(1.0, 6.0), cameras=(2, 4), batch=(1, 8),
                        ps_megapixels=(0.25, 1.0), lights=(8, 32), integrate_megapixels=(0.25, 1.0))  # fmt: skip
    if "--tiny" in args:
        sizes = tiny()
    only = [a for i, a in enumerate(args) if i > 0 and args[i - 1] == "--only"]
    folder = Path(__file__).resolve().parents[1] / "docs"
    if "--plots" in args:
        folder = Path(args[args.index("--plots") + 1])
    t0 = time.perf_counter()
    points = run(sizes, only or None)
    print_table(points)
    if "--no-plots" not in args:
        for p in plot(points, folder):
            print(f"wrote {p}", file=sys.stderr)
    print(f"scaling run: {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


__all__ = ["POINT_CAP_S", "REPEATS_BELOW_S", "RUN_BUDGET_S", "PeakMemory", "Point", "Sizes", "exponents", "main",
           "measure", "plot", "print_table", "run", "tiny"]  # fmt: skip

if __name__ == "__main__":
    raise SystemExit(main())
