"""Rigid transforms of the rig: 4x4 matrices from rotation vectors and back, inverses, and the
robust mean of several estimates of one transform (chordal rotation mean, median translation;
Markley et al. 2007, reference [4] of :mod:`camoptics.calibration.rig`).

Conventions (``docs/conventions.md``): ``T_a_b`` maps frame-b coordinates to frame a; metres.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray


def rotation_matrices(rvecs: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrices, shape (N, 3, 3), of Rodrigues vectors (axis x angle, radians), shape (N, 3)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.asarray(rvecs).reshape(-1, 3)).as_matrix()


def rotation_vectors(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rodrigues vectors, shape (N, 3), of rotation matrices, shape (N, 3, 3) or (3, 3)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(R).reshape(-1, 3, 3)).as_rotvec()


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
