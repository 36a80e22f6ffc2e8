"""Rendering, reflectance maps and Ikeuchi-Horn iterations: vectorised vs per-pixel loops.

- **render**: a 512 x 512 Lambertian+Torrance-Sparrow sphere under 8 lights with
  :func:`camoptics.radiometry.photometric.render.render` (every pixel at once, loop over lights only)
  against the per-pixel loop a first implementation writes (the same reflectance functions called
  on one normal at a time); the loop is timed on a subset and **extrapolated** (said in the row).
  Accuracy: the maximum difference between the two images.
- **ikeuchi-horn iteration**: one Jacobi sweep of the 1981 update on a 256 x 256 sphere, array
  operations vs a Python double loop over pixels (subset, extrapolated); both apply the same
  update and must agree to rounding.
- **ikeuchi-horn, 128 x 128 vase** (lit from (0.3, 0.2, 1), true albedo): ours (boundary pixels
  at their own slant, coarse levels relaxed, the finest level minimised by Gauss-Newton) against
  the 1981 Jacobi iteration with the boundary on the contour circle (this module's previous
  default), interleaved pairs, median ratio with spread; accuracy = mean angular error, and our
  CPU time (the largest of the runs: process time, which the machine's load does not inflate as
  it does the wall time). Where the time went (cProfile): the Jacobi sweeps of the finest level,
  1000-3000 of them at ~10 ms (three bilinear table look-ups each); Gauss-Newton needs 10-30
  steps of one sparse LU there, and the coarse levels' sweeps are 4-16x cheaper. Of the
  Gauss-Newton's 2.4 s CPU, 1.5 s were the 16 LU factorisations with partial pivoting; the
  matrix is symmetric positive definite, so SuperLU's symmetric mode without pivoting (44 ms a
  step instead of 96, 35 % less fill) leaves 1.5 s in all, the same answer.

Run: ``python -m benchmarks.bench_shading`` (or ``python -m benchmarks`` for all).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from benchmarks.common import print_rows, row, timed


def _render_rows(quick: bool) -> list[dict[str, Any]]:
    from camoptics.radiometry.photometric import render as R  # noqa: N812
    from camoptics.radiometry.reflectance import reflectance_function

    size = 128 if quick else 512
    sc = R.sphere_scene(size)
    rng = np.random.default_rng(0)
    lights = np.column_stack([rng.uniform(-0.5, 0.5, 8), rng.uniform(-0.5, 0.5, 8), np.ones(8)])
    kw = {"albedo": 0.6, "rho_s": 0.3, "sigma": 0.2}
    name = "lambertian+torrance-sparrow"
    t_ours, res = timed(
        lambda: R.render(sc, lights, reflectance=name, reflectance_params=kw), repeat=2
    )
    phi = reflectance_function(name, **kw)
    idx = np.flatnonzero(sc.mask)
    sub = idx[:: max(1, idx.size // 2000)]
    nflat = sc.normals.reshape(-1, 3).astype(np.float64)
    s_unit = lights / np.linalg.norm(lights, axis=1, keepdims=True)

    def loop() -> np.ndarray:
        out = np.zeros((len(lights), sub.size))
        for j, s in enumerate(s_unit):
            for k, i in enumerate(sub):
                out[j, k] = float(phi(nflat[i], s))
        return out

    t_loop, vals = timed(loop)
    t_loop_full = t_loop * idx.size / sub.size
    diff = float(np.abs(res.images.reshape(len(lights), -1)[:, sub] - vals).max())
    return [
        row(
            "render",
            f"{size}x{size} px x 8 lights, Lambertian+Torrance-Sparrow",
            t_ours,
            f"per-pixel loop (extrapolated from {sub.size} px)",
            t_loop_full,
            f"max |diff| {diff:.1e}",
            "reference",
        )
    ]


def _ih_rows(quick: bool) -> list[dict[str, Any]]:
    from camoptics.radiometry.photometric import render as R  # noqa: N812
    from camoptics.radiometry.photometric.shading._common import make_shading
    from camoptics.radiometry.photometric.shading.ikeuchi_horn1981 import _avg4, _Table

    size = 96 if quick else 256
    sc = R.sphere_scene(size)
    light = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
    img = R.render(sc, light).images[0].astype(np.float64)
    table = _Table(make_shading(light))
    rng = np.random.default_rng(1)
    f = np.where(sc.mask, rng.uniform(-1, 1, img.shape), 0.0)
    g = np.where(sc.mask, rng.uniform(-1, 1, img.shape), 0.0)
    lam = 1.0

    def sweep() -> tuple[np.ndarray, np.ndarray]:
        fb, gb = _avg4(f), _avg4(g)
        r, rf, rg = table(fb, gb)
        return fb + lam * (img - r) * rf, gb + lam * (img - r) * rg

    t_ours, (fn, _) = timed(sweep, repeat=5)
    rows_, cols_ = np.nonzero(sc.mask)
    pick = np.arange(0, rows_.size, max(1, rows_.size // 1500))
    fp = np.pad(f, 1, mode="edge")
    gp = np.pad(g, 1, mode="edge")

    def loop() -> list[float]:
        out = []
        for k in pick:
            r0, c0 = rows_[k] + 1, cols_[k] + 1
            fb = 0.25 * (fp[r0 - 1, c0] + fp[r0 + 1, c0] + fp[r0, c0 - 1] + fp[r0, c0 + 1])
            gb = 0.25 * (gp[r0 - 1, c0] + gp[r0 + 1, c0] + gp[r0, c0 - 1] + gp[r0, c0 + 1])
            r, rf, _rg = table(np.array([fb]), np.array([gb]))
            out.append(fb + lam * (img[r0 - 1, c0 - 1] - r[0]) * rf[0])
        return out

    t_loop, vals = timed(loop)
    t_full = t_loop * rows_.size / pick.size
    diff = float(np.abs(fn[rows_[pick], cols_[pick]] - np.asarray(vals)).max())
    return [
        row(
            "ikeuchi-horn sweep",
            f"{size}x{size} sphere, one Jacobi iteration",
            t_ours,
            f"per-pixel loop (extrapolated from {pick.size} px)",
            t_full,
            f"max |diff| {diff:.1e}",
            "reference",
        )
    ]


def _ih_solve_rows(quick: bool) -> list[dict[str, Any]]:
    from benchmarks.common import paired, paired_row
    from camoptics.radiometry.photometric import render as R  # noqa: N812
    from camoptics.radiometry.photometric.shading import evaluate_sfs, shape_from_shading

    size = 96 if quick else 128
    sc = R.vase_scene(size)
    light = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
    img = R.render(sc, light).images[0]
    cpu: list[float] = []

    def ours() -> Any:
        c0 = time.process_time()
        out = shape_from_shading(img, light, sc.mask, albedo=1.0)
        cpu.append(time.process_time() - c0)
        return out

    p = paired(
        ours,
        lambda: shape_from_shading(img, light, sc.mask, albedo=1.0, solver="jacobi",
                                   boundary_radius=2.0),
        pairs=1 if quick else 2, warmup=False,
    )
    err = evaluate_sfs(p.ours_result, sc.normals, sc.height).mean_angular_error_deg
    old = evaluate_sfs(p.baseline_result, sc.normals, sc.height).mean_angular_error_deg
    return [paired_row("ikeuchi-horn", f"{size}x{size} vase, light (0.3, 0.2, 1)", p,
                       "the 1981 Jacobi iteration, boundary on f^2+g^2=4",
                       f"{err:.2f} deg; CPU {max(cpu):.2f} s (issue 18 goal: < 5 s)",
                       f"{old:.2f} deg")]


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Benchmark rows (see the module docstring)."""
    return _render_rows(quick) + _ih_rows(quick) + _ih_solve_rows(quick)


if __name__ == "__main__":
    print_rows(run())
