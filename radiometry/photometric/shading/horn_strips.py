"""Horn's characteristic-strip expansion for shape from shading (1975), from a singular point.

Differentiating the image irradiance equation ``I(x, y) = R(p, q)`` gives ``[I_x, I_y]^T =
H [R_p, R_q]^T`` with ``H`` the Hessian of the surface (Woodham [2]_ eq. 15), so a step along the
image direction ``[dx, dy] = [R_p, R_q] ds`` changes the gradient by ``[dp, dq] = [I_x, I_y] ds``
(eq. 16), and the height by ``dz = p dx + q dy``. These five ODEs in ``(x, y, z, p, q)`` trace a
*characteristic strip*. Here ``s`` is re-parameterised by image arc length (the right-hand side
divided by ``|(R_p, R_q)|``) and all strips are integrated together with classical Runge-Kutta,
one array operation per step for all strips (no loop over strips or pixels).

Initial conditions: at a **singular point** (the brightest pixel, where ``R`` is at its maximum,
at the gradient ``(p*, q*)`` facing the light for a Lambertian surface) ``R_p = R_q = 0`` and the
strips cannot start. As in Horn 1975 [1]_ they start on a small circle around it from the local
quadratic approximation ``z = p*.d + d^T H d / 2``: the image Hessian (a quadratic fitted to
``I`` near the point) equals ``H B H`` with ``B`` the Hessian of ``R`` at its maximum, solved for
the symmetric ``H`` of a convex surface (``H = -B'^-1/2 (B'^1/2 A' B'^1/2)^1/2 B'^-1/2`` with
``A' = -A``, ``B' = -B``). A strip stops where it leaves the (eroded) object mask, enters
shadow, or the surface turns steeper than ``max_slope``.

A brightness maximum above the reflectance map's maximum (by more than 5 %, or with such a pixel
within 3 px) cannot be a Lambertian singular point: it is a specular highlight, where the
reflectance map does not hold. Such maxima are refused (counted in ``info``); when no other
singular point remains the method raises a ``ValueError`` saying so (DiLiGenT ball image 052:
the highlight is 6.3x the albedo), rather than starting strips from the highlight.

The strips are then resampled onto the pixel grid by linear interpolation of their scattered
samples; pixels between diverging strips or not reached are marked not valid. Errors accumulate
along a strip (Woodham section 3.1), which is why this method is the comparison, not the default.

References
----------
.. [1] B. K. P. Horn, "Obtaining shape from shading information", in P. H. Winston (ed.),
   *The Psychology of Computer Vision*, McGraw-Hill, 1975, 115-155.
.. [2] R. J. Woodham, "Photometric method for determining shape from shading", section 3.1,
   eqs. 15-16.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from camoptics.radiometry.photometric.gradient import gradients_to_normals, pixel_grid
from camoptics.radiometry.photometric.shading._common import Array, SFSResult, Shading

__all__ = ["horn_strips", "singular_point_initial_curve"]


def _rmap(shading: Shading, p: Array, q: Array) -> Array:
    return shading.brightness(gradients_to_normals(p, q))


def _rmap_grad(shading: Shading, p: Array, q: Array, h: float = 1e-5) -> tuple[Array, Array]:
    rp = (_rmap(shading, p + h, q) - _rmap(shading, p - h, q)) / (2 * h)
    rq = (_rmap(shading, p, q + h) - _rmap(shading, p, q - h)) / (2 * h)
    return rp, rq


def _rmap_max(shading: Shading) -> tuple[float, float, NDArray[np.float64]]:
    """Gradient (p*, q*) of the reflectance map's maximum and the Hessian B there."""
    from scipy.optimize import minimize

    u = np.linspace(-3, 3, 121)
    P, Q = np.meshgrid(u, u, indexing="ij")
    r = _rmap(shading, P, Q)
    i, j = np.unravel_index(np.argmax(r), r.shape)
    res = minimize(
        lambda x: -float(_rmap(shading, np.array(x[0]), np.array(x[1]))),
        [P[i, j], Q[i, j]],
        method="Nelder-Mead",
        options={"xatol": 1e-10, "fatol": 1e-14},
    )
    ps, qs = float(res.x[0]), float(res.x[1])
    h = 1e-3
    f = lambda a, b: float(_rmap(shading, np.array(ps + a), np.array(qs + b)))  # noqa: E731
    f0 = f(0, 0)
    bpp = (f(h, 0) - 2 * f0 + f(-h, 0)) / h**2
    bqq = (f(0, h) - 2 * f0 + f(0, -h)) / h**2
    bpq = (f(h, h) - f(h, -h) - f(-h, h) + f(-h, -h)) / (4 * h**2)
    return ps, qs, np.array([[bpp, bpq], [bpq, bqq]])


def _sqrtm_spd(a: NDArray[np.float64]) -> NDArray[np.float64]:
    w, v = np.linalg.eigh(0.5 * (a + a.T))
    return (v * np.sqrt(np.clip(w, 0, None))) @ v.T


def singular_point_initial_curve(
    image: Array,
    mask: NDArray[np.bool_],
    shading: Shading,
    *,
    radius: float = 3.0,
    strips: int = 360,
    window: int = 3,
    pixel: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """Initial strip states on a circle of ``radius`` pixels around a singular point.

    ``pixel`` (row, column) is the singular point's pixel; default the brightest pixel.

    Returns
    -------
    dict
        ``x, y, z, p, q`` arrays of shape (strips,) (viewer frame, pixels), the singular point
        ``x0, y0`` and the surface Hessian ``H`` used.

    Raises
    ------
    ValueError
        When the neighbourhood of the brightest pixel is not a brightness maximum (no convex
        quadratic fits).
    """
    h_img, w_img = image.shape
    xs, ys = pixel_grid(image.shape)
    if pixel is None:
        r0, c0 = (int(v) for v in np.unravel_index(np.argmax(np.where(mask, image, -np.inf)), image.shape))
    else:
        r0, c0 = int(pixel[0]), int(pixel[1])
    rr, cc = np.mgrid[-window : window + 1, -window : window + 1]
    rows, cols = r0 + rr.ravel(), c0 + cc.ravel()
    ok = (rows >= 0) & (rows < h_img) & (cols >= 0) & (cols < w_img)
    rows, cols = rows[ok], cols[ok]
    ok = mask[rows, cols]
    rows, cols = rows[ok], cols[ok]
    dx = xs[rows, cols] - xs[r0, c0]
    dy = ys[rows, cols] - ys[r0, c0]
    design = np.stack([np.ones_like(dx), dx, dy, 0.5 * dx * dx, dx * dy, 0.5 * dy * dy], axis=1)
    coef, *_ = np.linalg.lstsq(design, image[rows, cols], rcond=None)
    # vertex of the fitted quadratic: the sub-pixel singular point
    A = np.array([[coef[3], coef[4]], [coef[4], coef[5]]])
    if np.any(np.linalg.eigvalsh(A) >= 0):
        raise ValueError(
            "expected a brightness maximum at the brightest pixel (a singular point), "
            f"got image Hessian eigenvalues {np.linalg.eigvalsh(A).round(6).tolist()}"
        )
    shift = -np.linalg.solve(A, coef[1:3])
    if np.hypot(*shift) > window:
        shift = np.zeros(2)
    x0 = xs[r0, c0] + shift[0]
    y0 = ys[r0, c0] + shift[1]
    ps, qs, B = _rmap_max(shading)
    Bp = -B
    Bh = _sqrtm_spd(Bp)
    Bhi = np.linalg.inv(Bh)
    H = -Bhi @ _sqrtm_spd(Bh @ (-A) @ Bh) @ Bhi  # convex: z has a maximum (bulges to the viewer)
    t = np.linspace(0, 2 * np.pi, strips, endpoint=False)
    d = radius * np.stack([np.cos(t), np.sin(t)], axis=1)
    pq = np.array([ps, qs]) + d @ H.T
    z = d @ np.array([ps, qs]) + 0.5 * np.einsum("ni,ij,nj->n", d, H, d)
    return {
        "x": x0 + d[:, 0],
        "y": y0 + d[:, 1],
        "z": z,
        "p": pq[:, 0],
        "q": pq[:, 1],
        "x0": float(x0),
        "y0": float(y0),
        "H": H,
        "gradient0": (ps, qs),
    }


def singular_pixels(
    image: Array,
    mask: NDArray[np.bool_],
    shading: Shading,
    *,
    tolerance: float = 0.01,
    over: float = 0.05,
    window: int = 3,
    separation: int = 8,
    max_seeds: int = 8,
    report: dict[str, Any] | None = None,
) -> list[tuple[int, int]]:
    """Candidate singular points: local brightness maxima within ``tolerance`` (fraction) below
    the reflectance map's maximum, at least ``separation`` pixels apart, brightest first.

    A singular point of a Lambertian reflectance map is where the image reaches the albedo and
    no brighter (Woodham section 3.1): a local maximum *brighter* than ``(1 + over)`` times the
    map's maximum, or with such a pixel within ``window`` pixels, is a specular highlight (the
    reflectance map cannot produce it) and is refused, not taken as a singular point. ``report``
    (a dict), when given, receives ``"specular_maxima"`` (their count) and
    ``"brightest_over_albedo"`` (the brightest object pixel over the map's maximum).
    """
    from scipy.ndimage import binary_erosion, maximum_filter

    grid = np.meshgrid(np.linspace(-3, 3, 241), np.linspace(-3, 3, 241))
    peak = float(np.max(_rmap(shading, *grid)))
    inner = binary_erosion(mask, iterations=2)
    img = np.where(mask, image, -np.inf)
    local_max = inner & (img == maximum_filter(img, size=5)) & (img >= (1 - tolerance) * peak)
    too_bright = maximum_filter(np.where(mask, image, 0.0), size=2 * window + 1) > (1 + over) * peak
    specular = local_max & too_bright
    cand = local_max & ~too_bright
    if report is not None:
        report["specular_maxima"] = int(specular.sum())
        report["brightest_over_albedo"] = float(np.max(image[mask]) / peak)
    rows, cols = np.nonzero(cand)
    order = np.argsort(-image[rows, cols])
    chosen: list[tuple[int, int]] = []
    for r, c in zip(rows[order], cols[order], strict=True):  # a handful of candidates
        if all((r - r2) ** 2 + (c - c2) ** 2 >= separation**2 for r2, c2 in chosen):
            chosen.append((int(r), int(c)))
        if len(chosen) >= max_seeds:
            break
    return chosen


def _resample(pts: Array, qx: Array, qy: Array, reach: float, k: int = 10) -> Array:
    """``(z, p, q)`` at query points from strip samples: local linear least squares over the
    ``k`` nearest samples (second-order accurate), NaN where no sample is within ``reach``."""
    from scipy.spatial import cKDTree

    xy = np.stack([pts[0], pts[1]], axis=1)
    k = min(k, len(xy))
    dist, idx = cKDTree(xy).query(np.stack([qx, qy], axis=1), k=k)
    dist, idx = dist.reshape(len(qx), k), idx.reshape(len(qx), k)
    dx = pts[0][idx] - qx[:, None]
    dy = pts[1][idx] - qy[:, None]
    design = np.stack([np.ones_like(dx), dx, dy], axis=-1)  # (N, k, 3)
    ata = np.einsum("nki,nkj->nij", design, design) + 1e-9 * np.eye(3)
    vals = pts[2:][:, idx]  # (3, N, k)
    atb = np.einsum("nki,vnk->nvi", design, vals)  # (N, 3 values, 3 coefs)
    ok = np.linalg.cond(ata) < 1e8
    coef = np.full((len(qx), 3), np.nan)
    if ok.any():
        sol = np.linalg.solve(ata[ok][:, None], atb[ok][..., None])[..., 0]
        coef[ok] = sol[..., 0]
    coef[dist[:, 0] > reach] = np.nan
    return coef


def horn_strips(
    image: Array,
    mask: NDArray[np.bool_],
    shading: Shading,
    *,
    step: float = 0.5,
    strips: int = 360,
    radius: float = 3.0,
    max_steps: int | None = None,
    max_slope: float = 10.0,
    shadow: float = 0.02,
    erode: int = 2,
    initial: dict[str, Any] | None = None,
    reach: float = 1.5,
    seeds: int = 8,
    **_: Any,
) -> SFSResult:
    """Characteristic strips from a singular point (see the module docstring).

    Parameters
    ----------
    image : ndarray, shape (H, W)
    mask : ndarray of bool, shape (H, W)
    shading : Shading
    step : float
        Arc-length step along the strips in the image, pixels.
    strips : int
        Number of strips around the singular point.
    radius : float
        Radius of the initial circle, pixels.
    max_steps : int, optional
        Default: enough to cross the image.
    max_slope : float
        Stop a strip where ``sqrt(p^2 + q^2)`` exceeds this (near the occluding contour).
    shadow : float
        Stop where the brightness falls below this fraction of the albedo.
    erode : int
        Pixels eroded from the mask before strips are stopped at its edge (the image derivatives
        are not defined across the silhouette).
    initial : dict, optional
        Initial states ``x, y, z, p, q`` (viewer frame, pixels) instead of the singular-point
        circle.
    reach : float
        A pixel is valid when a strip sample lies within this many pixels of it.
    seeds : int
        Number of singular points to start strips from (:func:`singular_pixels`; those where no
        convex quadratic fits are skipped). With more than one, the strip heights of different
        seeds have different unknown constants, so ``height`` is None (integrate the normals).

    Returns
    -------
    SFSResult
        With ``height`` (pixels, relative to the singular point) where strips reached.
    """
    from scipy.interpolate import RectBivariateSpline
    from scipy.ndimage import binary_erosion

    h_img, w_img = image.shape
    seed_info: list[tuple[float, float]] = []
    found: dict[str, Any] = {}
    if initial is not None:
        init = initial
    elif seeds <= 1:
        init = singular_point_initial_curve(image, mask, shading, radius=radius, strips=strips)
        seed_info.append((init["x0"], init["y0"]))
    else:
        parts = []
        errors = []
        for px in singular_pixels(image, mask, shading, max_seeds=seeds, report=found):
            try:
                parts.append(
                    singular_point_initial_curve(
                        image, mask, shading, radius=radius, strips=strips, pixel=px
                    )
                )
            except ValueError as exc:
                errors.append(str(exc))
        if not parts:
            if found.get("specular_maxima"):
                raise ValueError(
                    "expected a Lambertian singular point to start strips from, got only "
                    f"{found['specular_maxima']} specular maxima (the brightest pixel is "
                    f"{found['brightest_over_albedo']:.1f}x the albedo, brighter than the "
                    "reflectance map can be): strips cannot start on a highlight; use Ikeuchi-Horn, "
                    "which needs no singular point"
                )
            raise ValueError(
                "expected at least one singular point to start strips from, got none"
                + (f" ({errors[0]})" if errors else "")
            )
        init = {k: np.concatenate([pt[k] for pt in parts]) for k in ("x", "y", "z", "p", "q")}
        seed_info = [(pt["x0"], pt["y0"]) for pt in parts]
    # Bicubic spline of I over (row, col); viewer x = col - cx, y = cy - row.
    spline = RectBivariateSpline(np.arange(h_img), np.arange(w_img), image, kx=3, ky=3)
    cx, cy = (w_img - 1) / 2.0, (h_img - 1) / 2.0
    inner = binary_erosion(mask, iterations=erode) if erode > 0 else mask

    def rhs(state: Array) -> Array:
        x, y, _z, p, q = state
        row, col = cy - y, x + cx
        ix = spline.ev(row, col, dy=1)  # d/dcol
        iy = -spline.ev(row, col, dx=1)  # d/dy = -d/drow
        rp, rq = _rmap_grad(shading, p, q)
        norm = np.maximum(np.hypot(rp, rq), 1e-12)
        return np.stack([rp, rq, p * rp + q * rq, ix, iy]) / norm

    state = np.stack([np.asarray(init[k], np.float64) for k in ("x", "y", "z", "p", "q")])
    active = np.ones(state.shape[1], bool)
    samples = [state.copy()]
    n_steps = int(max_steps or 2 * np.hypot(h_img, w_img) / step)
    for _it in range(n_steps):  # steps along all strips at once (`_` is the **kwargs)
        if not active.any():
            break
        s = state[:, active]
        k1 = rhs(s)
        k2 = rhs(s + 0.5 * step * k1)
        k3 = rhs(s + 0.5 * step * k2)
        k4 = rhs(s + step * k3)
        s = s + step / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        row = np.rint(cy - s[1]).astype(int)
        col = np.rint(s[0] + cx).astype(int)
        inside = (row >= 0) & (row < h_img) & (col >= 0) & (col < w_img)
        inside[inside] = inner[row[inside], col[inside]]
        bright = np.zeros_like(inside)
        bright[inside] = image[row[inside], col[inside]] > shadow * shading.albedo
        ok = inside & bright & (np.hypot(s[3], s[4]) < max_slope) & np.all(np.isfinite(s), axis=0)
        idx = np.flatnonzero(active)
        state[:, idx[ok]] = s[:, ok]
        active[idx[~ok]] = False
        samples.append(state[:, idx[ok]].copy())
    pts = np.concatenate(samples, axis=1)
    xs, ys = pixel_grid(image.shape)
    out = _resample(pts, xs[mask], ys[mask], reach)
    full = np.full((h_img, w_img, 3), np.nan)
    full[mask] = out
    out = full
    valid = mask & np.all(np.isfinite(out), axis=-1)
    z = np.where(valid, out[..., 0], np.nan) if len(seed_info) <= 1 else None
    n = gradients_to_normals(np.where(valid, out[..., 1], 0), np.where(valid, out[..., 2], 0))
    n[~valid] = 0.0
    r = shading.brightness(n)
    residual = float(np.mean(np.abs(image - r)[valid])) if valid.any() else float("nan")
    return SFSResult(
        n.astype(np.float32),
        mask.copy(),
        valid,
        z,
        "strips",
        len(samples) - 1,
        residual,
        {
            "strips": int(state.shape[1]),
            "step_px": step,
            "samples": int(pts.shape[1]),
            "singular_points_xy": seed_info,
            "specular_maxima_refused": int(found.get("specular_maxima", 0)),
            "coverage": float(valid[mask].mean()),
        },
    )
