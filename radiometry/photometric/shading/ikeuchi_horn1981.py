"""Ikeuchi and Horn's iterative shape from shading in stereographic coordinates (1981).

Unknowns are the stereographic coordinates ``(f, g)`` of every object pixel (Woodham [2]_ eq. 7;
viewer frame, ``(f, g) = -2 (n_x, n_y) / (1 + n_z)``). The discrete functional is Woodham's
eqs. 20-22,

    e = sum_ij s_ij + lambda r_ij,
    r_ij = (I_ij - R(f_ij, g_ij))^2,
    s_ij = [(f_i+1,j - f_ij)^2 + (f_i,j+1 - f_ij)^2 + (g_i+1,j - g_ij)^2 + (g_i,j+1 - g_ij)^2] / 4.

Setting ``de/df_ij = 0``: every ``f_ij`` occurs in four of the differences, so
``de/df_ij = 2 (f_ij - fbar_ij) - 2 lambda (I_ij - R) R_f`` with ``fbar`` the mean of the four
neighbours, giving the update (Ikeuchi and Horn 1981 [1]_, eq. 28 in their numbering)

    f^(n+1) = fbar^(n) + lambda (I - R(fbar^(n), gbar^(n))) R_f(fbar^(n), gbar^(n)),

and likewise for ``g``, with ``R`` and its derivatives evaluated at the local average. All pixels
are updated at once from the previous iterate (Jacobi), with array operations only.

Boundary conditions: on the **occluding contour** the surface normal is the outward normal ``u``
of the silhouette (orthographic projection), so boundary pixels are held at ``(f, g) = -2 u``,
on the circle ``f^2 + g^2 = 4`` (in a frame with z away from the viewer this reads "(f, g) points
along u"; ours has z towards the viewer, hence the sign). ``u`` comes from the gradient of the
slightly smoothed mask. Pixels where the image reaches the brightness of a surface facing the
light (Lambertian *singular points*) can be held at the light's ``(f, g)`` too. Pixels on the
image border use a replicated (natural) boundary.

Convergence of that iteration is slow (information diffuses in from the boundary, about
``size^2`` iterations), so the problem is solved coarse to fine on an image pyramid, each level
starting from the upsampled coarser solution (a standard multiresolution acceleration [3]_, not part
of the 1981 paper; ``levels=1`` gives the plain method). The coarse levels are relaxed by the
1981 iteration; the finest level is then minimised directly by Gauss-Newton steps with a sparse
direct solve (``_gauss_newton()``), which reaches the fixed point in tens of steps instead of
thousands of sweeps: a 128 x 128 vase in 2-5 s instead of 32-55 s (measured on a loaded 2-core
machine). Starting Gauss-Newton at the coarsest level instead finds other local minima of the
non-convex functional (8.2 deg against 3.5 on the vase lit from (0.3, 0.2, 1)).

Boundary slant: a boundary pixel's centre lies inside the occluding contour, so its normal is not
yet tangent to the view; by default each is held at its own slant (:func:`boundary_slant`: the
distance to the contour over the local inscribed radius) rather than on the circle
``f^2 + g^2 = 4``. Measured (128 px renders, true albedo; mean angular error): vase lit from the
viewer 3.27 -> 3.25 deg, vase lit from (0.3, 0.2, 1) 4.15 -> 3.50, sphere 4.03 -> 2.96.

Accuracy (measured, noise-free Lambertian renders): the brightness constraint fixes one of the two
degrees of freedom of ``(f, g)`` per pixel; the other (along the iso-brightness contour) is set by
the smoothness term and the boundary, so the minimiser is exact only where the true ``(f, g)`` is
smooth in that direction. With the light at the viewer the free coordinate of a sphere is the
azimuth ``atan2(y, x)``, a harmonic function, and the result is within 0.27 deg mean; with the
light 20 deg off the view axis it is 4.2 deg, and starting the iteration from the *true* normals
drifts to the same solution: a bias of the functional, not a convergence failure.

References
----------
.. [1] K. Ikeuchi and B. K. P. Horn, "Numerical shape from shading and occluding boundaries",
   *Artificial Intelligence* 17(1-3), 141-184, 1981.
.. [2] R. J. Woodham, "Photometric method for determining shape from shading", section 3.3,
   eqs. 17-22.
.. [3] D. Terzopoulos, "Image analysis using multigrid relaxation methods", *IEEE TPAMI* 8(2),
   129-139, 1986 (coarse-to-fine relaxation).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.radiometry.photometric.gradient import normals_to_stereographic, stereographic_to_normals
from camoptics.radiometry.photometric.shading._common import Array, SFSResult, Shading

__all__ = ["boundary_pixels", "ikeuchi_horn1981", "occluding_boundary_fg", "silhouette_normals"]


def boundary_pixels(mask: ArrayLike) -> NDArray[np.bool_]:
    """Object pixels with a 4-neighbour outside the object (the image border does not count)."""
    m = np.asarray(mask, bool)
    pad = np.pad(m, 1, mode="edge")
    inner = pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:]
    return m & ~inner


def silhouette_normals(mask: ArrayLike, sigma: float = 3.0) -> tuple[Array, Array]:
    """Outward unit normals ``(u_x, u_y)`` of the silhouette, viewer frame (y up), every pixel.

    The negative gradient of the mask smoothed with a Gaussian of ``sigma`` pixels; zero where the
    smoothed mask is flat.
    """
    from scipy.ndimage import gaussian_filter

    sm = gaussian_filter(np.asarray(mask, np.float64), sigma, mode="nearest")
    d_row, d_col = np.gradient(sm)
    ux, uy = -d_col, d_row  # outward = down the mask; viewer y = -row
    norm = np.hypot(ux, uy)
    ok = norm > 1e-12
    return np.where(ok, ux / np.where(ok, norm, 1), 0.0), np.where(
        ok, uy / np.where(ok, norm, 1), 0.0
    )


def occluding_boundary_fg(
    mask: ArrayLike, radius: float | None = 2.0, sigma: float = 3.0
) -> tuple[Array, Array, NDArray[np.bool_]]:
    """Stereographic boundary values on the occluding contour: ``(f, g) = -radius u``.

    ``radius=None``: the radius ``2 tan(slant / 2)`` of each pixel's own slant
    (:func:`boundary_slant`).

    Returns
    -------
    f, g : ndarray, shape (H, W)
        Zero away from the boundary.
    boundary : ndarray of bool, shape (H, W)
    """
    b = boundary_pixels(mask)
    ux, uy = silhouette_normals(mask, sigma)
    if radius is None:
        rad = np.where(b, 2.0 * np.tan(0.5 * np.nan_to_num(boundary_slant(mask, ux, uy))), 0.0)
    else:
        rad = np.full(b.shape, float(radius))
    return np.where(b, -rad * ux, 0.0), np.where(b, -rad * uy, 0.0), b


def boundary_slant(mask: ArrayLike, ux: Array, uy: Array) -> Array:
    """Slant (radians) of the surface at the centres of the boundary pixels.

    The occluding contour lies *between* a boundary pixel's centre and its outside neighbours,
    so the centre sits at a distance ``delta`` inside it (0.5 px for an edge neighbour, 0.91 for
    a diagonal one: the Euclidean distance to the nearest outside centre less 0.5) and the
    normal there is not yet tangent to the view. Across the contour the surface is taken as
    locally circular with the radius ``R`` of the largest disc inside the silhouette that touches
    the contour at that pixel (the inscribed radius, found along the inward normal ``-u`` from
    the distance map): then ``sin(slant) = 1 - delta / R``. On a sphere this is exact up to the
    pixel's unknown sub-pixel position; a 57.6 px sphere's boundary comes out at 82.4 deg
    (stereographic radius 1.75) instead of the 90 deg (radius 2) of the contour itself.

    Returns an (H, W) array, NaN away from the boundary.
    """
    from scipy.ndimage import distance_transform_edt, map_coordinates

    m = np.asarray(mask, bool)
    b = boundary_pixels(m)
    dist = distance_transform_edt(np.pad(m, 1)) [1:-1, 1:-1] - 0.5  # ~ distance to the contour
    rows, cols = np.nonzero(b)
    delta = np.maximum(dist[rows, cols], 0.25)
    # inward direction in pixel (row, col) coordinates: viewer (ux, uy) = (col, -row)
    dr, dc = uy[rows, cols], -ux[rows, cols]
    t_max = int(np.ceil(dist.max())) + 2
    radius = delta.copy()
    for t in range(1, 2 * t_max):  # one step along all inward rays at once
        d_here = map_coordinates(dist, [rows + t * dr, cols + t * dc], order=1, mode="constant",
                                 cval=-1.0)
        radius = np.maximum(radius, np.minimum(d_here, delta + t))
    slant = np.full(m.shape, np.nan)
    slant[rows, cols] = np.arcsin(np.clip(1.0 - delta / np.maximum(radius, 1e-9), 0.0, 1.0))
    return slant


class _Table:
    """R(f, g) and its derivatives sampled on a grid, looked up bilinearly (vectorised)."""

    def __init__(self, shading: Shading, n: int = 801, extent: float = 2.0) -> None:
        u = np.linspace(-extent, extent, n)
        F, G = np.meshgrid(u, u, indexing="ij")
        r = shading.brightness(stereographic_to_normals(F, G))
        step = u[1] - u[0]
        rf, rg = np.gradient(r, step)
        self.tables = (r, rf, rg)
        self.extent, self.step = extent, step

    def __call__(self, f: Array, g: Array) -> tuple[Array, Array, Array]:
        from scipy.ndimage import map_coordinates

        idx = np.stack(
            [(f.ravel() + self.extent) / self.step, (g.ravel() + self.extent) / self.step]
        )
        return tuple(
            map_coordinates(t, idx, order=1, mode="nearest").reshape(f.shape) for t in self.tables
        )


def _avg4(a: Array) -> Array:
    p = np.pad(a, 1, mode="edge")
    return 0.25 * (p[:-2, 1:-1] + p[2:, 1:-1] + p[1:-1, :-2] + p[1:-1, 2:])


def _relax(
    image: Array,
    mask: NDArray[np.bool_],
    fixed: NDArray[np.bool_],
    f0: Array,
    g0: Array,
    table: _Table,
    lam: float,
    iterations: int,
    tol: float,
    rmax: float,
    update: str = "linearised",
) -> tuple[Array, Array, int]:
    f = np.where(mask, f0, 0.0)
    g = np.where(mask, g0, 0.0)
    ffix, gfix = f[fixed], g[fixed]
    free = mask & ~fixed
    it = 0
    for it in range(1, iterations + 1):  # iterations of the whole grid, not a pixel loop
        fb, gb = _avg4(f), _avg4(g)
        r, rf, rg = table(fb, gb)
        step = lam * (image - r)
        if update == "linearised":
            step = step / (1.0 + lam * (rf * rf + rg * rg))
        fn = fb + step * rf
        gn = gb + step * rg
        rad = np.hypot(fn, gn)
        scale = np.where(rad > rmax, rmax / np.maximum(rad, 1e-300), 1.0)
        fn, gn = fn * scale, gn * scale
        fn[~mask] = 0.0
        gn[~mask] = 0.0
        fn[fixed], gn[fixed] = ffix, gfix
        if it % 25 == 0:
            change = max(np.abs(fn - f)[free].max(initial=0), np.abs(gn - g)[free].max(initial=0))
            f, g = fn, gn
            if change < tol:
                break
        else:
            f, g = fn, gn
    return f, g, it


def _gauss_newton(
    image: Array,
    mask: NDArray[np.bool_],
    fixed: NDArray[np.bool_],
    f0: Array,
    g0: Array,
    table: _Table,
    lam: float,
    iterations: int,
    tol: float,
    rmax: float,
) -> tuple[Array, Array, int]:
    """Minimise eq. 22 directly: Gauss-Newton steps on all free ``(f, g)`` at once.

    ``e = 1/4 sum_edges |x_i - x_j|^2 + lambda sum (I - R(x))^2`` over the 4-neighbour pairs of
    the object (the discrete smoothness of eq. 21 counts each pair once); its gradient vanishes
    exactly where the Jacobi update of the 1981 paper is at a fixed point. Each step solves the
    sparse 2N x 2N system ``(L/2 + 2 lambda J^T J) dx = -grad e`` with ``R`` linearised at the
    current ``x`` (``J`` is per-pixel ``(R_f, R_g)``), then halves the step until ``e``
    decreases; the ``(f, g)`` are kept inside the disc of radius ``rmax``. Fixed pixels
    (occluding boundary, singular points) are Dirichlet values; a pixel on the image border has
    no neighbour beyond it (natural boundary).
    """
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    free = mask & ~fixed
    n = int(free.sum())
    f = np.where(mask, f0, 0.0)
    g = np.where(mask, g0, 0.0)
    if n == 0:
        return f, g, 0
    index = -np.ones(mask.shape, np.intp)
    index[free] = np.arange(n)
    # 4-neighbour pairs inside the object
    pairs = []
    for sl_a, sl_b in (((slice(None), slice(None, -1)), (slice(None), slice(1, None))),
                       ((slice(None, -1), slice(None)), (slice(1, None), slice(None)))):
        both = mask[sl_a] & mask[sl_b]
        ra, ca = np.nonzero(both)
        if sl_a[0].stop == -1:
            rb, cb = ra + 1, ca
        else:
            rb, cb = ra, ca + 1
        pairs.append((ra, ca, rb, cb))
    ra = np.concatenate([p[0] for p in pairs])
    ca = np.concatenate([p[1] for p in pairs])
    rb = np.concatenate([p[2] for p in pairs])
    cb = np.concatenate([p[3] for p in pairs])
    ia, ib = index[ra, ca], index[rb, cb]
    # Laplacian over free pixels (free-free edges off-diagonal; every edge on the diagonal)
    diag = np.bincount(ia[ia >= 0], minlength=n) + np.bincount(ib[ib >= 0], minlength=n)
    ff = (ia >= 0) & (ib >= 0)
    L = sp.coo_matrix(
        (np.r_[-np.ones(ff.sum()), -np.ones(ff.sum()), diag.astype(float)],
         (np.r_[ia[ff], ib[ff], np.arange(n)], np.r_[ib[ff], ia[ff], np.arange(n)])),
        shape=(n, n),
    ).tocsr()
    fr, fc = np.nonzero(free)
    img = image[fr, fc]
    L2 = sp.kron(0.5 * L, sp.identity(2), format="csr")

    def energy(fv: Array, gv: Array) -> float:
        smooth = 0.25 * np.sum((fv[ra, ca] - fv[rb, cb]) ** 2 + (gv[ra, ca] - gv[rb, cb]) ** 2)
        r, _, _ = table(fv[fr, fc], gv[fr, fc])
        return float(smooth + lam * np.sum((img - r) ** 2))

    def grad_smooth(v: Array) -> Array:
        # d/dv_i of 1/4 sum (v_i - v_j)^2 = 1/2 sum_j (v_i - v_j), for free i
        out = np.zeros(n)
        d = v[ra, ca] - v[rb, cb]
        np.add.at(out, ia[ia >= 0], 0.5 * d[ia >= 0])
        np.add.at(out, ib[ib >= 0], -0.5 * d[ib >= 0])
        return out

    e = energy(f, g)
    it = 0
    while it < iterations:
        it += 1
        r, rf, rg = table(f[fr, fc], g[fr, fc])
        res = img - r
        gf = grad_smooth(f) - 2 * lam * res * rf
        gg = grad_smooth(g) - 2 * lam * res * rg
        # unknowns interleaved (f_0, g_0, f_1, g_1, ...): a 2 x 2-block 5-point stencil, whose
        # LU fills in far less than the [f; g] ordering (0.4 -> 0.02 s a step at 128 px). H is
        # symmetric positive definite (a Dirichlet Laplacian plus J^T J), so the LU needs no
        # pivoting: SuperLU's symmetric mode keeps the minimum-degree order of H + H^T on the
        # diagonal, 35 % less fill and half the CPU time a step (96 -> 44 ms at 128 px).
        i2 = 2 * np.arange(n)
        jtj = sp.coo_matrix(
            (2 * lam * np.r_[rf * rf, rf * rg, rf * rg, rg * rg],
             (np.r_[i2, i2, i2 + 1, i2 + 1], np.r_[i2, i2 + 1, i2, i2 + 1])), shape=(2 * n, 2 * n))
        H = (L2 + jtj).tocsc()
        rhs = np.empty(2 * n)
        rhs[0::2], rhs[1::2] = gf, gg
        sol = -splu(H, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                    options={"SymmetricMode": True}).solve(rhs)
        step = np.r_[sol[0::2], sol[1::2]]
        alpha = 1.0
        while True:
            fn, gn = f.copy(), g.copy()
            fn[fr, fc] += alpha * step[:n]
            gn[fr, fc] += alpha * step[n:]
            rad = np.hypot(fn, gn)
            scale = np.where(rad > rmax, rmax / np.maximum(rad, 1e-300), 1.0)
            fn, gn = fn * scale, gn * scale
            en = energy(fn, gn)
            if en <= e or alpha < 1e-3:
                break
            alpha *= 0.5
        change = float(np.max(np.abs(np.r_[fn[fr, fc] - f[fr, fc], gn[fr, fc] - g[fr, fc]])))
        f, g = fn, gn
        done = abs(e - en) <= 1e-12 * max(e, 1e-300) or change < tol
        e = en
        if done:
            break
    return f, g, it


def _downsample(image: Array, mask: NDArray[np.bool_]) -> tuple[Array, NDArray[np.bool_]]:
    h, w = (image.shape[0] // 2) * 2, (image.shape[1] // 2) * 2
    im = (image * mask)[:h, :w].reshape(h // 2, 2, w // 2, 2).sum(axis=(1, 3))
    cnt = mask[:h, :w].reshape(h // 2, 2, w // 2, 2).sum(axis=(1, 3))
    return np.where(cnt > 0, im / np.maximum(cnt, 1), 0.0), cnt >= 3


def _upsample(a: Array, shape: tuple[int, int]) -> Array:
    from scipy.ndimage import zoom

    z = zoom(a, (shape[0] / a.shape[0], shape[1] / a.shape[1]), order=1, mode="nearest")
    out = np.zeros(shape)
    out[: z.shape[0], : z.shape[1]] = z[: shape[0], : shape[1]]
    return out


def ikeuchi_horn1981(
    image: Array,
    mask: NDArray[np.bool_],
    shading: Shading,
    *,
    lam: float = 10.0,
    iterations: int = 2000,
    tol: float = 1e-6,
    levels: int | None = None,
    boundary_radius: float | None = None,
    singular_points: bool | None = None,
    singular_threshold: float = 0.999,
    init: tuple[Array, Array] | None = None,
    table_size: int = 801,
    update: str = "linearised",
    silhouette_sigma: float = 3.0,
    solver: str = "gauss-newton",
    steps: int = 60,
    coarse_sweeps: int = 150,
    **_: Any,
) -> SFSResult:
    """Ikeuchi-Horn shape from shading (see the module docstring).

    Parameters
    ----------
    image : ndarray, shape (H, W)
        Linear brightness, in the units of ``shading.albedo``.
    mask : ndarray of bool, shape (H, W)
        The object; its silhouette edge is taken as the occluding contour.
    shading : Shading
        Light, reflectance function and albedo x intensity.
    lam : float
        Weight ``lambda`` of the image irradiance error against the smoothness term (eq. 22);
        dimensionless per brightness unit squared. Large when image and reflectance map are
        exact, small for noisy data.
    iterations : int
        Maximum Jacobi iterations per pyramid level (``solver="jacobi"``).
    tol : float
        Stop a level when no ``f`` or ``g`` changes by more than this (in 25 Jacobi
        iterations, or in one Gauss-Newton step).
    levels : int, optional
        Pyramid levels (default: halve until the object is about 16 pixels across).
    boundary_radius : float, optional
        Radius of the boundary values in the (f, g) plane; 2 puts them on the occluding contour
        itself. Default: each boundary pixel's own slant (:func:`boundary_slant`), since its
        centre lies inside the contour (82 deg, radius 1.75, on a 58 px sphere).
    singular_points : bool, optional
        Hold pixels at least ``singular_threshold`` times the maximum brightness at the light's
        orientation (default: on for the Lambertian reflectances "lambertian" and "phi2").
    init : (f, g), optional
        Starting values (default 0: a surface facing the viewer).
    table_size : int
        Samples per axis of the tabulated ``R(f, g)`` and its derivatives.
    update : {"linearised", "explicit"}
        ``"explicit"`` is the 1981 update ``f = fbar + lambda (I - R) R_f``, stable only for
        ``lambda |grad R|^2 < 2``; ``"linearised"`` (default) solves the local problem with
        ``R`` linearised at ``fbar``: ``f = fbar + lambda (I - R) R_f / (1 + lambda |grad R|^2)``,
        the same fixed points, stable for any ``lambda``.
    silhouette_sigma : float
        Smoothing (pixels at full resolution) of the mask before its gradient gives the
        silhouette normal: 3 px puts the boundary directions within 0.7 deg mean of the truth on
        a 29 px sphere (1.5 px: 3.0 deg).
    solver : {"gauss-newton", "jacobi"}
        ``"gauss-newton"`` (default): minimise eq. 22 on each pyramid level by Gauss-Newton
        steps with a sparse direct solve (``_gauss_newton()``); ``"jacobi"``: the 1981
        iteration (``iterations`` sweeps a level).
    steps : int
        Most Gauss-Newton steps on the finest level.
    coarse_sweeps : int
        With Gauss-Newton: most Jacobi sweeps on each coarser level (they only seed the finest).

    Returns
    -------
    SFSResult
    """
    if update not in ("linearised", "explicit"):
        raise ValueError(
            f'update: "{update}" is invalid, it must be one of ["explicit", "linearised"]'
        )
    if not lam > 0:
        raise ValueError(f"lambda: expected a positive weight, got {lam}")
    if int(iterations) < 1:
        raise ValueError(f"iterations: expected a positive count, got {iterations}")
    if solver not in ("gauss-newton", "jacobi"):
        raise ValueError(f'solver: "{solver}" is invalid, it must be one of gauss-newton, jacobi')
    rmax = 2.0 if boundary_radius is None else float(boundary_radius)
    table = _Table(shading, n=table_size)
    if singular_points is None:
        singular_points = shading.reflectance in ("lambertian", "phi2")
    if levels is None:
        extent = max(int(np.ptp(np.nonzero(mask)[0])), int(np.ptp(np.nonzero(mask)[1]))) + 1
        levels = max(1, int(np.floor(np.log2(max(extent, 16) / 16.0))) + 1)

    fs, gs = normals_to_stereographic(shading.light)
    peak = float(shading.brightness(shading.light))

    def solve(img: Array, m: NDArray[np.bool_], level: int) -> tuple[Array, Array, int]:
        if level > 1 and min(m.shape) >= 16:
            ci, cm = _downsample(img, m)
            if cm.sum() >= 9:
                cf, cg, cit = solve(ci, cm, level - 1)
                f0, g0 = _upsample(cf, m.shape), _upsample(cg, m.shape)
            else:
                f0 = g0 = np.zeros(m.shape)
                cit = 0
        else:
            f0 = g0 = np.zeros(m.shape)
            cit = 0
            if init is not None and m.shape == image.shape:
                f0, g0 = np.asarray(init[0], np.float64), np.asarray(init[1], np.float64)
        bf, bg, bnd = occluding_boundary_fg(
            m, boundary_radius, silhouette_sigma * m.shape[0] / image.shape[0]
        )
        fixed = bnd.copy()
        f0 = np.where(bnd, bf, f0)
        g0 = np.where(bnd, bg, g0)
        if singular_points:
            sing = m & ~bnd & (img >= singular_threshold * peak)
            fixed |= sing
            f0 = np.where(sing, fs, f0)
            g0 = np.where(sing, gs, g0)
        if solver == "gauss-newton" and m.shape == image.shape:
            f, g, it = _gauss_newton(img, m, fixed, f0, g0, table, lam, int(steps), tol, rmax)
        else:
            sweeps = int(iterations) if solver == "jacobi" else min(int(iterations),
                                                                     coarse_sweeps)
            f, g, it = _relax(img, m, fixed, f0, g0, table, lam, sweeps, tol, rmax, update)
        return f, g, it + cit

    f, g, its = solve(image, mask, levels)
    n = stereographic_to_normals(f, g)
    n[~mask] = 0.0
    r = shading.brightness(n)
    residual = float(np.mean(np.abs(image - r)[mask]))
    return SFSResult(
        n.astype(np.float32),
        mask.copy(),
        mask.copy(),
        None,
        "ikeuchi-horn",
        its,
        residual,
        {
            "lambda": lam,
            "levels": levels,
            "boundary_radius": "per-pixel slant" if boundary_radius is None else boundary_radius,
            "singular_points": bool(singular_points),
            "solver": solver,
        },
    )
