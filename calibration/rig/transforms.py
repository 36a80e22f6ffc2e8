"""Rigid transforms of the rig: 4x4 matrices from rotation vectors and back, inverses, and the
robust mean of several estimates of one transform (chordal rotation mean, median translation;
Markley et al. 2007, reference [4] of :mod:`camoptics.calibration.rig`).

Conventions (``docs/conventions.md``): ``T_a_b`` maps frame-b coordinates to frame a; metres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray


def _skew(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cross-product matrices ``[v]x``, shape (..., 3, 3), of vectors (..., 3)."""
    S = np.zeros((*v.shape[:-1], 3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    S[..., 1, 0], S[..., 2, 0], S[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return S


def rotation_matrices(rvecs: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices, shape (N, 3, 3), of Rodrigues vectors (axis x angle, radians), shape (N, 3).

    One vector: Rodrigues' formula ``R = cos(t) I + a [v]x + b v v^T``, ``a = sin(t) / t``,
    ``b = (1 - cos t) / t^2``, ``t = |v|`` (their Taylor series below 1e-4 rad) in scalar maths,
    7 us where scipy's ``Rotation`` costs 25-50 us (the rig solve makes hundreds of such calls).
    Several: scipy's ``Rotation.from_rotvec``.
    """
    v = np.asarray(rvecs, dtype=np.float64).reshape(-1, 3)
    if v.shape[0] == 1:  # one pose (the common call): scalar maths, a tenth of numpy's overhead
        x, y, z = (float(c) for c in v[0])
        t2 = x * x + y * y + z * z
        if t2 < 1e-8:
            a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
        else:
            t = math.sqrt(t2)
            a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
        c = 1.0 - b * t2
        return np.array([[[c + b * x * x, b * x * y - a * z, b * x * z + a * y],
                          [b * x * y + a * z, c + b * y * y, b * y * z - a * x],
                          [b * x * z - a * y, b * y * z + a * x, c + b * z * z]]])  # fmt: skip
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(v).as_matrix()


def rotation_vectors(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rodrigues vectors, shape (N, 3), of rotation matrices, shape (N, 3, 3) or (3, 3).

    Through the unit quaternion (Shepperd's branch on the largest of the trace and the diagonal,
    S. W. Shepperd, "Quaternion from rotation matrix", J. Guidance and Control 1(3), 1978, as
    scipy's ``Rotation.from_matrix``), ``v = 2 atan2(|q_v|, q_w) q_v / |q_v|``, in scalar maths per
    matrix: 10 us where scipy took 0.3-0.6 ms a call with its orthogonality checks (30 ms of the
    rig solve of the rendered sample); ``cv2.Rodrigues`` is faster still but loses digits below
    1e-6 rad, where the uncertainty's finite differences work.
    """
    M = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    out = np.empty((M.shape[0], 3))
    for i, m in enumerate(M.tolist()):
        (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
        tr = m00 + m11 + m22
        big = max(tr, m00, m11, m22)
        if big == tr:
            w = 0.5 * math.sqrt(max(0.0, 1.0 + tr))
            f = 0.25 / w
            x, y, z = (m21 - m12) * f, (m02 - m20) * f, (m10 - m01) * f
        elif big == m00:
            x = 0.5 * math.sqrt(max(0.0, 1.0 + 2.0 * m00 - tr))
            f = 0.25 / x
            w, y, z = (m21 - m12) * f, (m01 + m10) * f, (m02 + m20) * f
        elif big == m11:
            y = 0.5 * math.sqrt(max(0.0, 1.0 + 2.0 * m11 - tr))
            f = 0.25 / y
            w, x, z = (m02 - m20) * f, (m01 + m10) * f, (m12 + m21) * f
        else:
            z = 0.5 * math.sqrt(max(0.0, 1.0 + 2.0 * m22 - tr))
            f = 0.25 / z
            w, x, y = (m10 - m01) * f, (m02 + m20) * f, (m12 + m21) * f
        if w < 0.0:
            w, x, y, z = -w, -x, -y, -z
        n = math.sqrt(x * x + y * y + z * z)
        if n < 1e-3 * w:  # 2 atan(n / w) / n by its series (relative error < 1e-18)
            t2 = (n / w) ** 2
            scale = 2.0 / w * (1.0 - t2 / 3.0 + t2 * t2 / 5.0)
        else:
            scale = 2.0 * math.atan2(n, w) / n
        out[i] = (x * scale, y * scale, z * scale)
    return out


def rotation_derivatives(rvecs: ArrayLike) -> NDArray[np.float64]:
    """``dR / dv_k``, shape (N, 3, 3, 3) (last axis k), of the rotation matrices of Rodrigues vectors.

    Gallego and Yezzi's compact form ``dR/dv_k = (v_k [v]x + [v x (I - R) e_k]x) R / |v|^2``
    (G. Gallego, A. Yezzi, "A compact formula for the derivative of a 3-D rotation in
    exponential coordinates", J. Math. Imaging Vis. 51, 2015, eq. 9); ``[e_k]x`` at ``v = 0``
    (below 1e-8 rad, where the compact form loses its digits, to first order).
    """
    v = np.asarray(rvecs, dtype=np.float64).reshape(-1, 3)
    if v.shape[0] == 1:  # one vector (the camera poses): scalar maths, 20 us against numpy's 250
        return _rotation_derivative(v[0])
    R = rotation_matrices(v)
    t2 = np.einsum("ni,ni->n", v, v)
    small = t2 < 1e-16
    # column k of I - R as row k: (n, k, 3); w_k = v x (I - R) e_k
    C = np.eye(3) - R.transpose(0, 2, 1)
    vv = v[:, None, :]
    w = np.stack([vv[..., 1] * C[..., 2] - vv[..., 2] * C[..., 1],
                  vv[..., 2] * C[..., 0] - vv[..., 0] * C[..., 2],
                  vv[..., 0] * C[..., 1] - vv[..., 1] * C[..., 0]], axis=-1)  # fmt: skip
    D = (v[:, :, None, None] * _skew(v)[:, None] + _skew(w)) @ R[:, None]  # (n, k, 3, 3)
    D /= np.where(small, 1.0, t2)[:, None, None, None]
    if np.any(small):
        D[small] = _skew(np.eye(3))
    return D.transpose(0, 2, 3, 1)


def left_jacobians(rvecs: ArrayLike) -> NDArray[np.float64]:
    """The left Jacobians of SO(3), shape (N, 3, 3), of Rodrigues vectors ``v`` (N, 3):
    ``J = I + (1 - cos t) / t^2 [v]x + (t - sin t) / t^3 [v]x^2``, ``t = |v|`` (their Taylor
    series below 1e-4 rad).

    ``d(R(v) X) / dv = -[R(v) X]x J(v)``: the derivative of a rotated point by one small matrix
    product per rotation instead of the three matrices of :func:`rotation_derivatives` per point
    (T. D. Barfoot, "State Estimation for Robotics", Cambridge University Press, 2017, eq. 7.86).
    """
    v = np.asarray(rvecs, dtype=np.float64).reshape(-1, 3)
    t2 = np.einsum("ni,ni->n", v, v)
    small = t2 < 1e-8
    t = np.sqrt(np.where(small, 1.0, t2))
    a = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(t)) / (t * t))
    b = np.where(small, 1.0 / 6.0 - t2 / 120.0, (t - np.sin(t)) / (t * t * t))
    S = _skew(v)
    return np.eye(3) + a[:, None, None] * S + b[:, None, None] * (S @ S)


def _rotation_derivative(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`rotation_derivatives` of one vector, shape (1, 3, 3, 3), in scalar maths."""
    x, y, z = (float(c) for c in v)
    t2 = x * x + y * y + z * z
    if t2 < 1e-16:
        return _skew(np.eye(3)).transpose(1, 2, 0)[None].copy()
    R = rotation_matrices(v)[0].tolist()
    out = np.empty((3, 3, 3))  # (k, a, b) = dR_ab / dv_k
    for k, vk in enumerate((x, y, z)):
        # c = column k of I - R; w = v x c
        c0, c1, c2 = (float(k == 0) - R[0][k], float(k == 1) - R[1][k], float(k == 2) - R[2][k])
        w0, w1, w2 = y * c2 - z * c1, z * c0 - x * c2, x * c1 - y * c0
        # M = v_k [v]x + [w]x
        M = ((0.0, -(vk * z + w2), vk * y + w1),
             (vk * z + w2, 0.0, -(vk * x + w0)),
             (-(vk * y + w1), vk * x + w0, 0.0))  # fmt: skip
        for a in range(3):
            ma0, ma1, ma2 = M[a]
            for b in range(3):
                out[k, a, b] = (ma0 * R[0][b] + ma1 * R[1][b] + ma2 * R[2][b]) / t2
    return out.transpose(1, 2, 0)[None]


def transform_from_rvec(rvec: ArrayLike, t: ArrayLike) -> NDArray[np.float64]:
    """The 4x4 transform of a Rodrigues vector ``rvec`` (radians) and a translation ``t`` (metres)."""
    T = np.eye(4)
    T[:3, :3] = rotation_matrices(np.asarray(rvec, dtype=np.float64))[0]
    T[:3, 3] = np.asarray(t, dtype=np.float64).ravel()
    return T


def invert_transform(T: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inverse of a 4x4 rigid transform: ``T_b_a`` from ``T_a_b`` (``R^T``, ``-R^T t``)."""
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


def mean_transform(Ts: Sequence[NDArray[np.float64]]) -> NDArray[np.float64]:
    """Chordal L2 mean of rotations (SVD projection of the summed matrices, [4]) and the median
    translation (robust to one bad pose)."""
    M = np.sum([T[:3, :3] for T in Ts], axis=0)
    U, _, Vt = np.linalg.svd(M)
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    out = np.eye(4)
    out[:3, :3] = R
    out[:3, 3] = np.median([T[:3, 3] for T in Ts], axis=0)
    return out


def relative_transform(T_a_ref: ArrayLike, T_b_ref: ArrayLike) -> NDArray[np.float64]:
    """``T_b_a = T_b_ref @ inv(T_a_ref)``: maps camera-a coordinates to camera b."""
    return np.asarray(T_b_ref, dtype=np.float64) @ invert_transform(np.asarray(T_a_ref, dtype=np.float64))
