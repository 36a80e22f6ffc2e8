"""Photometric stereo and normal integration, side by side with what a user would otherwise run.

Every speed row runs the pair interleaved (:func:`benchmarks.common.paired`: A B, B A, ...) and
reports the median of the per-pair ratios ``baseline / ours`` with their spread: a ratio whose
spread crosses 1 is not a win. Rows:

- **ls, K = 96 and 32 lights** (512 x 512 px, float32, equal lamps given): ours against one numpy
  matmul ``np.linalg.pinv(S) @ I`` (the bare least-squares solve, no normals) and against that
  matmul plus the normalisation a user needs for normals and albedo. Ours also returns the
  residuals and flags.
- **ls 1024 x 1024 x 16** against a per-pixel ``np.linalg.lstsq`` loop (timed on a subset and
  extrapolated, said in the row) and against ``images.copy()`` (the memory-bandwidth floor).
- **robust and irls on DiLiGenT ball** (15 791 px x 96 lights) against a per-pixel Tukey IRLS
  loop with ``np.linalg.lstsq`` (subset, extrapolated); accuracy = mean angular error vs the
  ground truth (``../shared/data``; the rows are skipped without it).
- **integrate 512 x 512**: ``lsq`` on the full rectangle and on a disc mask, against the
  Frankot-Chellappa FFT (a different problem: periodic boundary) and against the sparse direct
  factorisation of the same masked system (what ``lsq`` did before); ``bini`` on DiLiGenT cat
  against ``lsq`` (accuracy = mean absolute depth error, mm).

Where the time goes (cProfile, this 2-core machine):

- ls with K >= 32: the old code called a (3, K) x (K, 8192) sgemm per block under OpenBLAS's two
  threads: thread start-up and spinning on every small call made 512 x 512 x 96 take 0.73 s
  against 0.03-0.04 s for one whole-stack matmul. Then (issue 18) one whole-stack matmul, but a
  (3, K) x (K, P) product is a degenerate GEMM that OpenBLAS runs at a third of the memory
  bandwidth on this machine (16-55 ms for the 100 MB stack, with the load), and normalising,
  the transposes and ``threadpool_info()`` (1 ms: it parses the memory map) came on top. Now a
  float32 grey stack goes through the C kernel ``camoptics.radiometry.photometric._lsc``: tiles
  of 2048 pixels, the stack read once (four rows per sweep, accumulators in L1), normals written
  interleaved, the residual from the tile still in L2, on as many threads as the BLAS may use
  (persistent pool). Without the kernel: numpy blocks on threads, as before.
- robust / irls on ball: under OpenBLAS's pool, 60-70 % of the time was thread spinning in small
  (P, K) x (K, 9) products (robust 1.5 s -> 0.45 s with one BLAS thread). Then: the per-pixel
  3 x 3 solves (now closed form, adjugate), the per-pixel sorts of the readings (one sort of the
  (P, K) transposed matrix per band update, float32), and for robust the angle bins of stage 2
  (cosines compared with bin edges instead of arccos of 1.5 M readings: 0.55 -> 0.09 s).
- lsq: the sparse LU of a 512 x 512 grid (1.6 s, fill-in) -> the full rectangle is solved by
  DCT (its exact solution) and a masked domain of more than 40 000 unknowns by CG with an AMG
  (Ruge-Stuben) V-cycle preconditioner, 10-15 iterations to a 1e-12 relative residual.

Run: ``python -m benchmarks.bench_photometric`` (or ``python -m benchmarks`` for all).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import paired, paired_row, print_rows, row, timed

_SHARED = Path(os.environ.get("CAMOPTICS_SHARED_DATA",
                              Path(__file__).resolve().parents[2] / "shared" / "data"))


def _row(benchmark: str, case: str, ours: Callable[[], Any], baseline_name: str,
         baseline: Callable[[], Any], pairs: int, ours_accuracy: str = "",
         baseline_accuracy: str = "", warmup: bool = True) -> tuple[dict[str, Any], Any, Any]:
    """:func:`benchmarks.common.paired` + ``paired_row``, returning the last results too."""
    p = paired(ours, baseline, pairs=pairs, warmup=warmup)
    return (paired_row(benchmark, case, p, baseline_name, ours_accuracy, baseline_accuracy),
            p.ours_result, p.baseline_result)


def _scene(size: int, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A tiling of spheres whose normals stay within 35 deg of the view; lights within 30 deg."""
    rng = np.random.default_rng(0)
    cell = 64
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    u = ((xx % cell) - cell / 2 + 0.5) / (cell / 2) * 0.57
    v = -((yy % cell) - cell / 2 + 0.5) / (cell / 2) * 0.57
    nz = np.sqrt(np.clip(1 - u * u - v * v, 0.05, None))
    n = np.stack([u, v, nz], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    az = rng.uniform(0, 2 * np.pi, k)
    el = np.radians(rng.uniform(60, 85, k))
    S = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    albedo = 0.5 + 0.4 * rng.random((size, size)).astype(np.float32)
    images = np.einsum("kc,hwc->khw", S.astype(np.float32), n) * albedo
    return np.ascontiguousarray(images, np.float32), S, n.astype(np.float32)


def _mean_err_deg(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    from camoptics.radiometry.photometric.stereo import angular_error_deg

    return float(angular_error_deg(a, b, mask).mean())


def _ls_rows(quick: bool) -> list[dict[str, Any]]:
    from camoptics.radiometry.photometric.stereo import photometric_stereo

    rows = []
    pairs = 3 if quick else 7
    for k in (96, 32):
        images, S, n_true = _scene(512, k)
        flat = images.reshape(k, -1)
        pinv = np.linalg.pinv(S).astype(np.float32)
        equal = np.ones(k)

        def ours() -> Any:
            return photometric_stereo(images, S, method="ls", intensities=equal,  # noqa: B023
                                      residuals=False)

        def ours_res() -> Any:
            return photometric_stereo(images, S, method="ls", intensities=equal)  # noqa: B023

        def matmul() -> Any:
            return pinv @ flat  # noqa: B023

        def matmul_normals() -> Any:
            b = pinv @ flat  # noqa: B023
            rho = np.sqrt(np.einsum("ip,ip->p", b, b))
            return b / rho, rho

        def matmul_normals_residuals() -> Any:
            b = pinv @ flat  # noqa: B023
            rho = np.sqrt(np.einsum("ip,ip->p", b, b))
            r = flat - S.astype(np.float32) @ b  # noqa: B023
            return b / rho, rho, np.sqrt(np.einsum("kp,kp->p", r, r) / k)  # noqa: B023

        case = f"ls 512x512 px x {k} lights, float32"
        r1, res, _ = _row("photometric", case + ", residuals=False", ours,
                                "one numpy matmul pinv(S) @ I (no normals)", matmul, pairs)
        err = _mean_err_deg(res.normals.reshape(-1, 3), n_true.reshape(-1, 3))
        r1["ours_accuracy"] = f"{err:.1e} deg, + flags"
        r2, _, (bn, _) = _row("photometric", case + ", residuals=False", ours,
                                    "pinv(S) @ I + normalise (normals, albedo)",
                                    matmul_normals, pairs)
        r2["ours_accuracy"] = r1["ours_accuracy"]
        r2["baseline_accuracy"] = f"{_mean_err_deg(bn.T, n_true.reshape(-1, 3)):.1e} deg"
        r3, _, _ = _row("photometric", case, ours_res,
                              "pinv(S) @ I + normalise + residual pass", matmul_normals_residuals,
                              pairs, f"{err:.1e} deg, + residuals, flags", r2["baseline_accuracy"])
        rows += [r1, r2, r3]

    size, k = 1024, 16
    images, S, n_true = _scene(size, k)
    n_pix = size * size
    equal = np.ones(k)
    t_ours, res = timed(lambda: photometric_stereo(images, S, method="ls", intensities=equal),
                        repeat=2 if quick else 5)
    t_copy, _ = timed(lambda: images.copy(), repeat=2 if quick else 5)
    err_ours = _mean_err_deg(res.normals.reshape(-1, 3), n_true.reshape(-1, 3))
    subset = 2000 if quick else 20000
    rng = np.random.default_rng(1)
    idx = rng.choice(n_pix, subset, replace=False)
    M = images.reshape(k, -1)[:, idx].astype(np.float64)
    t0 = time.perf_counter()
    out = np.empty((subset, 3))
    for j in range(subset):
        b = np.linalg.lstsq(S, M[:, j], rcond=None)[0]
        out[j] = b / np.linalg.norm(b)
    t_loop = (time.perf_counter() - t0) * n_pix / subset
    err_loop = _mean_err_deg(out, n_true.reshape(-1, 3)[idx])
    rows += [
        row("photometric", f"ls {size}x{size} px x {k} lights, float32", t_ours,
            f"per-pixel np.linalg.lstsq loop ({subset} px timed, extrapolated)", t_loop,
            f"{err_ours:.2e} deg", f"{err_loop:.2e} deg"),
        row("photometric", f"ls {size}x{size} px x {k} lights, float32", t_ours,
            "images.copy() (memory-bandwidth floor; goal ratio >= 1/3)", t_copy,
            f"{err_ours:.2e} deg", "-"),
    ]
    return rows


def _irls_loop(S: np.ndarray, M: np.ndarray, iterations: int = 10) -> np.ndarray:
    """Per-pixel Tukey IRLS with np.linalg.lstsq: what one writes without batching."""
    out = np.empty((M.shape[1], 3))
    for j in range(M.shape[1]):
        y = M[:, j]
        w = np.ones_like(y)
        b = np.zeros(3)
        for _ in range(iterations):
            sw = np.sqrt(w)
            b = np.linalg.lstsq(S * sw[:, None], y * sw, rcond=None)[0]
            r = y - S @ b
            s = 1.4826 * np.median(np.abs(r)) + 1e-9
            u = r / (4.685 * s)
            w = np.where(np.abs(u) < 1, (1 - u * u) ** 2, 0.0) * (S @ b > 0)
        out[j] = b / max(np.linalg.norm(b), 1e-12)
    return out


def _ball_rows(quick: bool) -> list[dict[str, Any]]:
    from camoptics.radiometry.photometric.io import read_diligent
    from camoptics.radiometry.photometric.readings import GRAY_WEIGHTS
    from camoptics.radiometry.photometric.stereo import photometric_stereo

    folder = _SHARED / "photometric" / "diligent_ball"
    if not folder.is_dir():
        return []
    ds = read_diligent(folder)
    idx = np.flatnonzero(ds.mask)
    subset = idx[:: max(1, idx.size // (100 if quick else 600))]
    gray = (ds.images.reshape(96, -1, 3)[:, subset].astype(np.float64) / 65535.0
            / ds.intensities[:, None, :]) @ np.asarray(GRAY_WEIGHTS)
    t0 = time.perf_counter()
    n_loop = _irls_loop(ds.lights, gray)
    t_loop = (time.perf_counter() - t0) * idx.size / subset.size
    err_loop = _mean_err_deg(n_loop, ds.normals_gt.reshape(-1, 3)[subset])
    rows = []
    for method in ("robust", "irls"):
        t, res = timed(lambda m=method: photometric_stereo(
            ds.images, ds.lights, ds.mask, method=m, intensities=ds.intensities),
            repeat=1 if quick else 3)
        err = _mean_err_deg(res.normals, ds.normals_gt, ds.mask)
        rows.append(row("photometric", f"{method}, DiLiGenT ball 15791 px x 96 lights", t,
                        f"per-pixel Tukey IRLS loop ({subset.size} px timed, extrapolated)",
                        t_loop, f"{err:.2f} deg", f"{err_loop:.2f} deg (subset)"))
    return rows


def _integrate_rows(quick: bool) -> list[dict[str, Any]]:
    from camoptics.radiometry.photometric.integrate import _fft, _lsq, integrate_normals

    rows = []
    pairs = 2 if quick else 5
    h = w = 512
    yy, xx = np.mgrid[0:h, 0:w]
    rng = np.random.default_rng(0)
    z = np.sin(xx / 40.0) * np.cos(yy / 55.0) * 20
    gu = np.gradient(z, axis=1) + 0.01 * rng.normal(size=(h, w))
    gv = np.gradient(z, axis=0) + 0.01 * rng.normal(size=(h, w))
    full = np.ones((h, w), bool)
    disc = (xx - 256) ** 2 + (yy - 256) ** 2 < 250**2
    direct_full = _lsq(gu, gv, full, "direct")

    def dev(a: np.ndarray, b: np.ndarray, m: np.ndarray) -> float:
        d = (a - b)[m]
        return float(np.abs(d - d.mean()).max() / np.ptp(b[m]))

    r, z_ours, z_fft_full = _row("integrate", "lsq 512x512 px, full rectangle (DCT path)",
                              lambda: _lsq(gu, gv, full), "Frankot-Chellappa FFT (periodic)",
                              lambda: _fft(gu, gv, full), pairs)
    r["ours_accuracy"] = f"= direct factorisation to {dev(z_ours, direct_full, full):.0e} of relief"
    r["baseline_accuracy"] = f"{dev(z_fft_full, direct_full, full):.0e} of relief from it"
    rows.append(r)
    direct_disc = _lsq(gu, gv, disc, "direct")
    r, z_amg, _ = _row("integrate", "lsq 512x512 px, disc mask (AMG-CG)",
                             lambda: _lsq(gu, gv, disc), "the sparse direct factorisation (spsolve)",
                             lambda: _lsq(gu, gv, disc, "direct"), 1 if quick else 2)
    r["ours_accuracy"] = f"= factorisation to {dev(z_amg, direct_disc, disc):.0e} of relief"
    rows.append(r)
    r, _, z_fft = _row("integrate", "lsq 512x512 px, disc mask (AMG-CG)",
                       lambda: _lsq(gu, gv, disc), "Frankot-Chellappa FFT (a different, "
                       "periodic problem)", lambda: _fft(gu, gv, disc), pairs)
    r["ours_accuracy"] = f"= factorisation to {dev(z_amg, direct_disc, disc):.0e} of relief"
    r["baseline_accuracy"] = f"{dev(z_fft, direct_disc, disc):.0e} of relief from it"
    rows.append(r)

    cat = _SHARED / "photometric" / "bini_normals" / "Fig7_diligent" / "cat"
    if cat.is_dir():
        from camoptics.radiometry.photometric.io import read_mask, read_normal_map

        n = read_normal_map(cat / "normal_map.png")
        mask = read_mask(cat / "mask.png")
        K = np.loadtxt(cat / "K.txt")
        gt = np.load(cat / "depth_gt.npz")["depth_gt"]

        def made(d: np.ndarray) -> float:
            ok = mask & np.isfinite(gt) & np.isfinite(d)
            s = np.median(gt[ok] / d[ok])
            return float(np.mean(np.abs(s * d[ok] - gt[ok])))

        r, db, dl = _row("integrate", "bini, DiLiGenT cat 44319 px, perspective",
                         lambda: integrate_normals(n, mask, K=K, method="bini"),
                         "lsq (smooth; the method bini improves on)",
                         lambda: integrate_normals(n, mask, K=K, method="lsq"), 1, warmup=False)
        r["ours_accuracy"] = f"MADE {made(db):.3f} mm (BiNI paper code 0.074)"
        r["baseline_accuracy"] = f"MADE {made(dl):.3f} mm"
        rows.append(r)
    return rows


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Benchmark rows (see the module docstring)."""
    return _ls_rows(quick) + _ball_rows(quick) + _integrate_rows(quick)


if __name__ == "__main__":
    print_rows(run())
