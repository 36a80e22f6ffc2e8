"""Surface curvature as the Hessian of z(x, y), from displacement pairs (Woodham eqs. 8-10).

The Hessian ``H = [[z_xx, z_xy], [z_yx, z_yy]]`` (eq. 8) is the curvature representation of
Woodham (1981) [1]_: it maps a small image displacement ``[dx, dy]`` to the change of gradient
``[dp, dq] = H [dx, dy]`` (eq. 9). Conversely two linearly independent displacements and the
gradient changes they produce determine it,

    H = [[dp_1, dp_2], [dq_1, dq_2]] [[dx_1, dx_2], [dy_1, dy_2]]^-1        (eq. 10),

which is what :func:`hessian_from_displacements` computes (for any number of points at once).
:func:`hessian_map` applies it to a gradient field (from photometric stereo, say) with the two
displacements one pixel along x and along y (central differences); for a ``C^2`` surface ``H``
is symmetric (``z_xy = z_yx``) and the map can be symmetrised. :func:`principal_curvatures`
gives the principal curvatures and directions (the shape operator [2]_) from ``H`` and the
gradient (Woodham 1978: H and
(p, q) determine them).

Frames: the viewer frame of ``docs/conventions.md`` (x right, y up; ``p = dz/dx``,
``q = dz/dy``).

References
----------
.. [1] R. J. Woodham, "Photometric method for determining shape from shading", in *Image
   Understanding 1984*, section 2.4, eqs. 8-10.
.. [2] M. P. do Carmo, *Differential Geometry of Curves and Surfaces*, 1976, section 3-3
   (the shape operator of a graph z = f(x, y)).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["hessian_from_displacements", "hessian_map", "principal_curvatures"]


def hessian_from_displacements(
    dxy_1: ArrayLike, dpq_1: ArrayLike, dxy_2: ArrayLike, dpq_2: ArrayLike, *,
    min_det: float = 1e-12,
) -> NDArray[np.float64]:
    """Woodham's eq. 10: the Hessian from two displacements and their gradient changes.

    Parameters
    ----------
    dxy_1, dxy_2 : (..., 2)
        Two image displacements ``[dx, dy]`` (lengths, e.g. pixels).
    dpq_1, dpq_2 : (..., 2)
        The gradient changes ``[dp, dq]`` they produce (dimensionless).
    min_det : float
        Smallest ``|dx_1 dy_2 - dx_2 dy_1|`` accepted (relative to the product of the lengths).

    Returns
    -------
    (..., 2, 2) Hessian, in 1 / length units.

    Raises
    ------
    ValueError
        When a pair of displacements is (near) linearly dependent.

    Examples
    --------
    >>> import numpy as np
    >>> # z = x^2 + 3 x y: H = [[2, 3], [3, 0]]; displacements (1, 0) and (1, 1)
    >>> H = hessian_from_displacements([1, 0], [2, 3], [1, 1], [5, 3])
    >>> H.round(12).tolist()
    [[2.0, 3.0], [3.0, 0.0]]
    """
    d1, d2 = np.asarray(dxy_1, np.float64), np.asarray(dxy_2, np.float64)
    g1, g2 = np.asarray(dpq_1, np.float64), np.asarray(dpq_2, np.float64)
    for name, a in (("dxy_1", d1), ("dpq_1", g1), ("dxy_2", d2), ("dpq_2", g2)):
        if a.shape[-1:] != (2,):
            raise ValueError(f"{name}: expected vectors of 2 components (..., 2), got {a.shape}")
    X = np.stack([d1, d2], axis=-1)  # columns: the displacements
    G = np.stack([g1, g2], axis=-1)
    det = X[..., 0, 0] * X[..., 1, 1] - X[..., 0, 1] * X[..., 1, 0]
    scale = np.linalg.norm(d1, axis=-1) * np.linalg.norm(d2, axis=-1)
    if np.any(~(np.abs(det) > min_det * np.maximum(scale, 1e-300))):
        raise ValueError(
            "expected two linearly independent displacements [dx, dy], got a parallel pair"
        )
    inv = np.stack([np.stack([X[..., 1, 1], -X[..., 0, 1]], -1),
                    np.stack([-X[..., 1, 0], X[..., 0, 0]], -1)], -2) / det[..., None, None]
    return G @ inv


def hessian_map(
    p: ArrayLike, q: ArrayLike, *, spacing: float = 1.0, symmetric: bool = True,
) -> NDArray[np.float64]:
    """The Hessian at every pixel of a gradient field, by eq. 10 with the displacements one
    pixel along x and one along y.

    Parameters
    ----------
    p, q : (H, W)
        Gradient ``p = dz/dx``, ``q = dz/dy`` (viewer frame: y up, rows down).
    spacing : float
        Pixel size (the Hessian is per this length unit).
    symmetric : bool
        Average ``z_xy`` and ``z_yx`` (a ``C^2`` surface has them equal; their difference is the
        field's non-integrability).

    Returns
    -------
    (H, W, 2, 2) float64; NaN where the gradient is NaN nearby.
    """
    P = np.asarray(p, np.float64)
    Q = np.asarray(q, np.float64)
    if P.ndim != 2 or P.shape != Q.shape:
        raise ValueError(f"expected p and q of one shape (H, W), got {P.shape} and {Q.shape}")
    # displacement 1: dx = 2 spacing (central difference along columns); displacement 2:
    # dy = 2 spacing upwards (rows decrease).
    dpx = (np.roll(P, -1, axis=1) - np.roll(P, 1, axis=1))
    dqx = (np.roll(Q, -1, axis=1) - np.roll(Q, 1, axis=1))
    dpy = (np.roll(P, 1, axis=0) - np.roll(P, -1, axis=0))
    dqy = (np.roll(Q, 1, axis=0) - np.roll(Q, -1, axis=0))
    H = hessian_from_displacements(
        np.broadcast_to([2 * spacing, 0.0], (*P.shape, 2)), np.stack([dpx, dqx], -1),
        np.broadcast_to([0.0, 2 * spacing], (*P.shape, 2)), np.stack([dpy, dqy], -1),
    )
    H[0, :] = H[-1, :] = np.nan  # no central difference across the image border
    H[:, 0] = H[:, -1] = np.nan
    if symmetric:
        off = 0.5 * (H[..., 0, 1] + H[..., 1, 0])
        H[..., 0, 1] = H[..., 1, 0] = off
    return H


def principal_curvatures(
    H: ArrayLike, p: ArrayLike, q: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Principal curvatures ``k1 >= k2`` and the unit direction of ``k1`` (3-D, viewer frame).

    The shape operator of ``z = f(x, y)`` is ``S = I^-1 II`` with the first fundamental form
    ``I = [[1 + p^2, p q], [p q, 1 + q^2]]`` and the second ``II = H / sqrt(1 + p^2 + q^2)``;
    its eigenvalues are the principal curvatures (positive where the surface curves away from
    the viewer's side, as ``z_xx > 0``). A sphere of radius r bulging towards the viewer has
    ``k1 = k2 = -1 / r``.

    Returns
    -------
    k1, k2 : (...) arrays, 1 / length; direction : (..., 3) unit vectors.
    """
    Hm = np.asarray(H, np.float64)
    P = np.asarray(p, np.float64)
    Q = np.asarray(q, np.float64)
    w = np.sqrt(1 + P * P + Q * Q)
    first = np.stack([np.stack([1 + P * P, P * Q], -1), np.stack([P * Q, 1 + Q * Q], -1)], -2)
    shape_op = np.linalg.solve(first, Hm / w[..., None, None])
    # S is self-adjoint with respect to I, so its eigenvalues are real (up to rounding).
    ev, evec = np.linalg.eig(shape_op)
    ev = np.real(ev)
    order = np.argsort(-ev, axis=-1)
    k = np.take_along_axis(ev, order, axis=-1)
    v = np.take_along_axis(np.real(evec), order[..., None, :], axis=-1)[..., :, 0]  # (.., 2)
    d3 = np.stack([v[..., 0], v[..., 1], P * v[..., 0] + Q * v[..., 1]], -1)
    d3 /= np.linalg.norm(d3, axis=-1, keepdims=True)
    return k[..., 0], k[..., 1], d3
