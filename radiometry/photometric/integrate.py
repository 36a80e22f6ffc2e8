"""Normal integration: a height (orthographic) or depth (perspective) map from a normal field.

Three solvers share one least-squares view of the problem, ``min_z sum (D z - g)^2`` over
neighbouring pixel pairs, where ``g`` is the gradient averaged over the pair (trapezoid rule):

``"fft"``
    Frankot-Chellappa [1]_: project the gradient field onto the integrable (Fourier) basis; periodic
    boundary on the whole rectangle. Fast, but periodic wrap-around biases non-periodic and
    non-rectangular domains (13.4 depth units RMSE on Quéau's [3]_ cropped vase).
``"dct"``
    Poisson with natural (Neumann) boundary on the whole rectangle, solved exactly with the
    discrete cosine transform (Simchony, Chellappa, Shao 1990 [2]_): it is the least-squares
    solution of the forward-difference system above on the full rectangle (the Neumann Laplacian is
    diagonalised by DCT-II).
``"lsq"``
    The same least-squares system restricted to pixel pairs **inside the mask**, i.e. a free
    boundary on a non-rectangular domain (Quéau, Durou, Aujol 2018, "smooth integration").
    On the full rectangle it *is* the DCT problem and is solved so; otherwise by conjugate
    gradients preconditioned with algebraic multigrid (:mod:`pyamg`, the sparse direct
    factorisation for small domains), to the direct solution's accuracy.
``"bini"``
    Bilateral normal integration (Cao et al. 2022 [4]_, :mod:`.bini2022`): one-sided differences
    with weights that switch off the equations across depth discontinuities; the smooth
    methods above blur a discontinuity into a slope. Orthographic and perspective.

Frames (``docs/conventions.md``): normals in the viewer frame (x right, y up, z towards the
viewer); ``p = dz/dx = -n_x / n_z``, ``q = dz/dy = -n_y / n_z``; image rows go down, so
``dz/d(row) = -q``. Orthographic output is the height ``z`` (towards the viewer) in units of
the pixel ``spacing``, with zero mean over the mask. Perspective output (intrinsics ``K`` given)
is the camera depth ``d`` (along the optical axis, > 0) from the log-depth gradients

    d(log d)/du = -(n_x / f_x) / (n_c . r),    d(log d)/dv = (n_y / f_y) / (n_c . r),
    n_c . r = n_x (u - c_x) / f_x - n_y (v - c_y) / f_y - n_z,

(``n_c = (n_x, -n_y, -n_z)`` is the normal in the camera frame, ``r`` the pixel's ray with unit
z), up to one global scale: ``d`` is normalised to median 1 over the mask unless
``depth_scale`` is given (compare with median scale alignment, as the BiNI evaluation does).

Outside the mask the output is NaN (no surface there).

References
----------
.. [1] R. T. Frankot, R. Chellappa, "A method for enforcing integrability in shape from shading
   algorithms", IEEE TPAMI 10(4), 439-451, 1988.
.. [2] T. Simchony, R. Chellappa, M. Shao, "Direct analytical methods for solving Poisson
   equations in computer vision problems", IEEE TPAMI 12(5), 435-446, 1990.
.. [3] Y. Quéau, J.-D. Durou, J.-F. Aujol, "Normal integration: a survey" and "Variational
   methods for normal integration", J. Math. Imaging Vis. 60(4), 576-593 and 609-632, 2018.
.. [4] X. Cao, H. Santo, B. Shi, F. Okura, Y. Matsushita, "Bilateral normal integration",
   ECCV 2022 (perspective log-depth formulation; median-scale evaluation).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "ITERATIVE_FROM",
    "METHODS",
    "integrate_gradients",
    "integrate_normals",
    "log_depth_gradients",
    "lsq_system",
]


def _check_mask(mask: ArrayLike | None, shape: tuple[int, int]) -> NDArray[np.bool_]:
    if mask is None:
        return np.ones(shape, bool)
    m = np.asarray(mask, bool)
    if m.shape != shape:
        raise ValueError(f"expected a mask of shape {shape}, got {m.shape}")
    if not m.any():
        raise ValueError("expected a mask with at least one pixel, got an empty mask")
    return m


def _fft(
    gu: NDArray[np.float64], gv: NDArray[np.float64], mask: NDArray[np.bool_]
) -> NDArray[np.float64]:
    """Frankot-Chellappa on the rectangle (periodic); gu = dz/d(col), gv = dz/d(row)."""
    h, w = gu.shape
    wu = 2 * np.pi * np.fft.fftfreq(w)[None, :]
    wv = 2 * np.pi * np.fft.fftfreq(h)[:, None]
    Gu, Gv = np.fft.fft2(gu), np.fft.fft2(gv)
    den = wu * wu + wv * wv
    den[0, 0] = 1.0
    Z = (-1j * wu * Gu - 1j * wv * Gv) / den  # Frankot-Chellappa 1988, eq. 22
    Z[0, 0] = 0.0
    return np.real(np.fft.ifft2(Z))


def _dct(
    gu: NDArray[np.float64], gv: NDArray[np.float64], mask: NDArray[np.bool_]
) -> NDArray[np.float64]:
    """Neumann Poisson on the rectangle via DCT-II (Simchony et al. 1990).

    Right-hand side ``D^T g`` of the forward-difference least-squares system with
    trapezoid-averaged gradients; the 1-D Neumann Laplacian ``D^T D`` has eigenvalues
    ``4 sin^2(pi k / (2 N))`` with DCT-II eigenvectors.
    """
    from scipy.fft import dctn, idctn

    h, w = gu.shape
    tu = 0.5 * (gu[:, 1:] + gu[:, :-1])  # target of z[:, j+1] - z[:, j]
    tv = 0.5 * (gv[1:, :] + gv[:-1, :])
    rhs = np.zeros((h, w))
    rhs[:, 1:] += tu
    rhs[:, :-1] -= tu
    rhs[1:, :] += tv
    rhs[:-1, :] -= tv
    lam_u = 4 * np.sin(np.pi * np.arange(w) / (2 * w)) ** 2
    lam_v = 4 * np.sin(np.pi * np.arange(h) / (2 * h)) ** 2
    den = lam_v[:, None] + lam_u[None, :]
    den[0, 0] = 1.0
    Z = dctn(rhs, type=2, norm="ortho") / den
    Z[0, 0] = 0.0
    return idctn(Z, type=2, norm="ortho")


def lsq_system(
    gu: NDArray[np.float64], gv: NDArray[np.float64], mask: NDArray[np.bool_]
) -> tuple[Any, NDArray[np.float64]]:
    """The masked least-squares system ``A z = r`` (``A = D^T D`` over the neighbour pairs inside
    the mask, plus a 1e-9 ridge; ``r = D^T t`` with trapezoid-averaged targets), CSR."""
    import scipy.sparse as sp

    h, w = mask.shape
    index = -np.ones((h, w), np.int64)
    n = int(mask.sum())
    index[mask] = np.arange(n)
    pu = mask[:, 1:] & mask[:, :-1]
    pv = mask[1:, :] & mask[:-1, :]
    a = np.concatenate([index[:, :-1][pu], index[:-1, :][pv]])
    b = np.concatenate([index[:, 1:][pu], index[1:, :][pv]])
    t = np.concatenate([0.5 * (gu[:, 1:] + gu[:, :-1])[pu], 0.5 * (gv[1:, :] + gv[:-1, :])[pv]])
    m = a.size
    eq = np.arange(m)
    vals = np.concatenate([-np.ones(m), np.ones(m)])
    D = sp.csr_matrix((vals, (np.concatenate([eq, eq]), np.concatenate([a, b]))), shape=(m, n))
    # A tiny Tikhonov term fixes each connected component's constant (towards 0) without
    # biasing the shape (weight 1e-9 of the Laplacian's scale).
    A = (D.T @ D + 1e-9 * sp.identity(n)).tocsr()
    return A, D.T @ t


#: Above this many unknowns the masked system is solved iteratively (AMG-preconditioned CG).
ITERATIVE_FROM = 40000


def _lsq(
    gu: NDArray[np.float64], gv: NDArray[np.float64], mask: NDArray[np.bool_],
    solver: str = "auto",
) -> NDArray[np.float64]:
    """Least squares over neighbour pairs inside the mask (free boundary).

    On the full rectangle the system is the Neumann Poisson problem the DCT solves exactly
    (:func:`_dct`). Otherwise: a sparse direct factorisation (``solver="direct"``) or conjugate
    gradients preconditioned by a Ruge-Stuben algebraic multigrid V-cycle (``"amg"``), stopped at
    a relative residual of 1e-12: the same answer as the factorisation to rounding (1e-8 of the
    relief on a 512 x 512 disc), 2-4x faster there. ``"auto"``: DCT on the rectangle, direct
    below :data:`ITERATIVE_FROM` unknowns, AMG above.
    """
    if solver == "auto" and bool(mask.all()):
        return _dct(gu, gv, mask)
    A, rhs = lsq_system(gu, gv, mask)
    n = A.shape[0]
    if solver == "direct" or (solver == "auto" and n < ITERATIVE_FROM):
        from scipy.sparse.linalg import spsolve

        # Minimum-degree ordering on A^T + A suits the symmetric 5-point system (~30 % faster
        # than the default COLAMD on a 400 x 400 grid).
        z = spsolve(A.tocsc(), rhs, permc_spec="MMD_AT_PLUS_A")
    elif solver in ("amg", "auto"):
        import pyamg
        from scipy.sparse.linalg import cg

        from camoptics.core.batch import single_threaded_blas

        with single_threaded_blas():
            ml = pyamg.ruge_stuben_solver(A, max_coarse=400, coarse_solver="splu")
            z, _ = cg(A, rhs, M=ml.aspreconditioner(cycle="V"), rtol=1e-12, maxiter=500)
    else:
        raise ValueError(f'"{solver}" solver is invalid, it must be one of auto, direct, amg')
    out = np.zeros(mask.shape)
    out[mask] = z
    return out


_SOLVERS: dict[str, Callable[..., NDArray[np.float64]]] = {"fft": _fft, "dct": _dct, "lsq": _lsq}
#: The integration methods.
METHODS = ("lsq", "bini", "dct", "fft")


def _solve(gu: NDArray[np.float64], gv: NDArray[np.float64], mask: NDArray[np.bool_],
           method: str, scale: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
           k: float = 2.0) -> NDArray[np.float64]:
    if method not in METHODS:
        raise ValueError(f'"{method}" method is invalid, it must be one of {", ".join(METHODS)}')
    gu = np.where(mask, np.nan_to_num(gu), 0.0)
    gv = np.where(mask, np.nan_to_num(gv), 0.0)
    if method == "bini":
        from camoptics.radiometry.photometric.bini2022 import bilateral_integration

        if scale is None:  # orthographic from gradients: n_z = 1 / sqrt(1 + p^2 + q^2)
            nz = 1.0 / np.sqrt(1.0 + gu * gu + gv * gv)
            scale = (nz, nz)
        z, _ = bilateral_integration(np.stack([gu, gv]), np.stack(scale), mask, k=k)
    else:
        z = _SOLVERS[method](gu, gv, mask)
    z = z - z[mask].mean()
    return np.where(mask, z, np.nan)


def integrate_gradients(
    p: ArrayLike, q: ArrayLike, mask: ArrayLike | None = None, *, method: str = "lsq",
    spacing: float = 1.0, k: float = 2.0,
) -> NDArray[np.float64]:
    """Height map z(x, y) from its gradient (orthographic).

    Parameters
    ----------
    p, q : (H, W) arrays
        ``p = dz/dx`` (x right, along columns), ``q = dz/dy`` (y up, against the rows),
        dimensionless (height per lateral length).
    mask : (H, W) bool, optional
        The domain; default the whole image.
    method : {"lsq", "bini", "dct", "fft"}
        See the module docstring.
    spacing : float
        Lateral size of one pixel, in the unit wanted for z (default 1: z in pixels).
    k : float
        ``"bini"`` only: the sigmoid sharpness of Cao et al. (2; 0 = smooth).

    Returns
    -------
    (H, W) float64 height towards the viewer, zero mean over the mask, NaN outside.
    """
    P = np.asarray(p, np.float64)
    Q = np.asarray(q, np.float64)
    if P.ndim != 2 or P.shape != Q.shape:
        raise ValueError(f"expected p and q of one shape (H, W), got {P.shape} and {Q.shape}")
    m = _check_mask(mask, P.shape)
    if method == "bini":  # weights in normal units: solve in pixels, then scale
        return _solve(P, -Q, m, method, k=k) * spacing
    return _solve(P * spacing, -Q * spacing, m, method)


def log_depth_gradients(
    normals: ArrayLike, K: ArrayLike, *, min_cos: float = 1e-3
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gradients of log camera depth along columns and rows for a perspective camera.

    Parameters
    ----------
    normals : (H, W, 3)
        Unit normals in the viewer frame.
    K : (3, 3)
        Camera intrinsics in pixels (OpenCV; pixel centre (0, 0) convention).
    min_cos : float
        Floor on ``-n_c . r`` (grazing pixels), to keep the gradients finite.

    Returns
    -------
    d(log d)/du, d(log d)/dv : (H, W) arrays, per pixel (u = column, v = row).
    """
    n = np.asarray(normals, np.float64)
    Km = np.asarray(K, np.float64)
    if n.ndim != 3 or n.shape[2] != 3 or Km.shape != (3, 3):
        raise ValueError(f"expected normals (H, W, 3) and K (3, 3), got {n.shape} and {Km.shape}")
    fx, fy, cx, cy = Km[0, 0], Km[1, 1], Km[0, 2], Km[1, 2]
    h, w = n.shape[:2]
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    nx, ny, nz = n[..., 0], n[..., 1], n[..., 2]
    dot = nx * (u - cx) / fx - ny * (v - cy) / fy - nz  # n_c . r, negative when facing the camera
    dot = np.minimum(dot, -min_cos)
    return -(nx / fx) / dot, (ny / fy) / dot


def integrate_normals(
    normals: ArrayLike, mask: ArrayLike | None = None, *, method: str = "lsq",
    K: ArrayLike | None = None, spacing: float = 1.0, depth_scale: float | None = None,
    min_nz: float = 1e-3, k: float = 2.0,
) -> NDArray[np.float64]:
    """Integrate a normal map into a height map (orthographic) or a depth map (perspective).

    Parameters
    ----------
    normals : (H, W, 3) array
        Normals in the viewer frame (x right, y up, z towards the viewer); need not be unit.
    mask : (H, W) bool, optional
        The domain; default the pixels with a non-zero normal.
    method : {"lsq", "bini", "dct", "fft"}
        Masked sparse least squares with free boundary, bilateral normal integration
        (discontinuity-preserving), DCT Poisson (Neumann) or Frankot-Chellappa (periodic); see
        the module docstring.
    K : (3, 3) array, optional
        Intrinsics in pixels: perspective integration in log-depth (then ``spacing`` is unused).
    spacing : float
        Orthographic: lateral size of one pixel in the unit of the output (default 1 = pixels).
    depth_scale : float, optional
        Perspective: the median depth over the mask, in the unit wanted (default 1).
    min_nz : float
        Floor on n_z for the orthographic gradients (grazing pixels).
    k : float
        ``"bini"`` only: the sigmoid sharpness (2 as in Cao et al.; 0 = smooth).

    Returns
    -------
    (H, W) float64: orthographic height z towards the viewer (zero mean over the mask), or
    perspective camera depth (> 0); NaN outside the mask.

    Examples
    --------
    >>> import numpy as np
    >>> n = np.zeros((4, 5, 3)); n[..., 0] = -0.6; n[..., 2] = 0.8   # plane z = 0.75 x
    >>> z = integrate_normals(n)
    >>> round(float(z[0, 1] - z[0, 0]), 6)
    0.75
    """
    n = np.asarray(normals, np.float64)
    if n.ndim != 3 or n.shape[2] != 3:
        raise ValueError(f"expected a normal map of shape (H, W, 3), got {n.shape}")
    length = np.linalg.norm(n, axis=2)
    m = (length > 0) if mask is None else _check_mask(mask, n.shape[:2])
    if not m.any():
        raise ValueError("expected a normal map with at least one non-zero normal, got none")
    n = n / np.maximum(length, 1e-12)[..., None]
    if K is None:
        nz = np.maximum(n[..., 2], min_nz)
        p, q = -n[..., 0] / nz, -n[..., 1] / nz
        return integrate_gradients(p, q, m, method=method, spacing=spacing, k=k)
    gu, gv = log_depth_gradients(n, K)
    scale = None
    if method == "bini":  # f |n_c . r|: the log-depth equations in normal units (Cao et al.)
        Km = np.asarray(K, np.float64)
        h, w = m.shape
        v, u = np.mgrid[0:h, 0:w].astype(np.float64)
        dot = n[..., 0] * (u - Km[0, 2]) / Km[0, 0] - n[..., 1] * (v - Km[1, 2]) / Km[1, 1]
        dot = np.abs(np.minimum(dot - n[..., 2], -1e-3))
        scale = (Km[0, 0] * dot, Km[1, 1] * dot)
    logd = _solve(gu, gv, m, method, scale=scale, k=k)
    d = np.exp(logd - np.nanmedian(logd[m]))
    return d * (1.0 if depth_scale is None else float(depth_scale))
