"""The joint rig solve: one bundle adjustment over every camera's intrinsics, every camera pose
and one board pose per frame, alternated with outlier rejection, and the 1-sigma uncertainties
from the Jacobian at the solution (steps 3 and 4 of :func:`calibrate_rig`; the references [1]
and [2] cited here are those of :mod:`camoptics.calibration.rig`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.calibration import distortion as _dist
from camoptics.calibration.models import CameraModel
from camoptics.calibration.rig.bundle import (
    BlockJacobian,
    BlockLayout,
    JacobianBlock,
    LMResult,
    levenberg_marquardt,
    solution_covariance,
)
from camoptics.calibration.rig.init import camera_spanning_tree, init_camera
from camoptics.calibration.rig.model import RigCalibration, RigCamera
from camoptics.calibration.rig.observations import CameraObservations, natural_key
from camoptics.calibration.rig.transforms import (
    invert_transform,
    left_jacobians,
    mean_transform,
    rotation_derivatives,
    rotation_matrices,
    rotation_vectors,
    transform_from_rvec,
)
from camoptics.core.batch import single_threaded_blas


class _Problem:
    """Parameter packing, residuals and the Jacobian sparsity of the rig bundle adjustment.

    x = [intrinsics of camera 0..C-1 (model.params)] + [rvec, t of T_cam_ref, c != ref]
        + [rvec, t of T_ref_board per frame] + [the board warp (w_x, w_y), metres, when estimated].

    The board warp is that of the single-camera solve (:func:`camoptics.calibration.solver.warp_basis`,
    mrcal's two-parameter flex): board point ``i`` sits at ``P_i + (basis_i @ w) e_z`` in the board
    frame, the same deformation in every frame.
    """

    def __init__(
        self,
        models: Sequence[CameraModel],
        reference: int,
        frame_keys: Sequence[str],
        object_points: NDArray[np.float64],
        cam_idx: NDArray[np.int64],
        frame_idx: NDArray[np.int64],
        point_idx: NDArray[np.int64],
        observed: NDArray[np.float64],
        warp_basis: NDArray[np.float64] | None = None,
    ) -> None:
        self.models = list(models)
        self.C = len(models)
        self.ref = reference
        self.keys = list(frame_keys)
        self.F = len(frame_keys)
        self.P = object_points
        self.n_intr = [len(m.param_names) for m in models]
        self.intr_off = np.concatenate([[0], np.cumsum(self.n_intr)]).astype(int)
        self.ext_cams = [c for c in range(self.C) if c != reference]
        self.ext_off = {c: int(self.intr_off[-1] + 6 * i) for i, c in enumerate(self.ext_cams)}
        self.board_off = int(self.intr_off[-1] + 6 * len(self.ext_cams))
        self.warp_off = self.board_off + 6 * self.F
        self.basis = None if warp_basis is None else np.asarray(warp_basis, np.float64).reshape(-1, 2)
        self.n = self.warp_off + (0 if self.basis is None else 2)
        self.set_observations(cam_idx, frame_idx, point_idx, observed)

    def set_observations(
        self,
        cam_idx: NDArray[np.int64],
        frame_idx: NDArray[np.int64],
        point_idx: NDArray[np.int64],
        observed: NDArray[np.float64],
    ) -> None:
        self.cam, self.frame, self.point, self.obs = cam_idx, frame_idx, point_idx, observed
        self.by_cam = [np.flatnonzero(cam_idx == c) for c in range(self.C)]
        # each camera's observations by frame: the rows of its Jacobian block
        self.by_cam_frame = [sel[np.argsort(frame_idx[sel], kind="stable")] for sel in self.by_cam]
        self._blocks: dict[int, BlockLayout] = {}

    def pack(
        self,
        models: Sequence[CameraModel],
        T_cam_ref: Sequence[NDArray[np.float64]],
        T_ref_board: Sequence[NDArray[np.float64]],
    ) -> NDArray[np.float64]:
        x = np.zeros(self.n)
        for c, m in enumerate(models):
            x[self.intr_off[c] : self.intr_off[c + 1]] = m.params
        for c in self.ext_cams:
            T = T_cam_ref[c]
            x[self.ext_off[c] : self.ext_off[c] + 6] = np.r_[rotation_vectors(T[:3, :3])[0], T[:3, 3]]
        for f, T in enumerate(T_ref_board):
            o = self.board_off + 6 * f
            x[o : o + 6] = np.r_[rotation_vectors(T[:3, :3])[0], T[:3, 3]]
        return x

    def unpack_models(self, x: NDArray[np.float64]) -> list[CameraModel]:
        return [
            m.with_params(x[self.intr_off[c] : self.intr_off[c + 1]])
            for c, m in enumerate(self.models)
        ]

    def cam_pose(self, x: NDArray[np.float64], c: int) -> NDArray[np.float64]:
        if c == self.ref:
            return np.eye(4)
        o = self.ext_off[c]
        return transform_from_rvec(x[o : o + 3], x[o + 3 : o + 6])

    def warp(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The board warp ``(w_x, w_y)``, metres (zeros when not estimated)."""
        return np.zeros(2) if self.basis is None else x[self.warp_off : self.warp_off + 2]

    def board_points(self, x: NDArray[np.float64], points: NDArray[np.int64]) -> NDArray[np.float64]:
        """Board-frame coordinates of the given point ids, warped."""
        P = self.P[points]
        if self.basis is None:
            return P
        P = P.copy()
        P[:, 2] += self.basis[points] @ self.warp(x)
        return P

    def board_poses(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        b = x[self.board_off : self.warp_off].reshape(self.F, 6)
        T = np.tile(np.eye(4), (self.F, 1, 1))
        T[:, :3, :3] = rotation_matrices(b[:, :3])
        T[:, :3, 3] = b[:, 3:]
        return T

    def project(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Predicted pixels (m, 2) of every observation."""
        b = x[self.board_off : self.warp_off].reshape(self.F, 6)
        X_ref = np.einsum("nij,nj->ni", rotation_matrices(b[:, :3])[self.frame], self.board_points(x, self.point))
        X_ref += b[self.frame, 3:]
        out = np.empty((self.cam.size, 2))
        for c in range(self.C):
            sel = self.by_cam[c]
            if sel.size == 0:
                continue
            Tc = self.cam_pose(x, c)
            Xc = X_ref[sel] @ Tc[:3, :3].T + Tc[:3, 3]
            p = x[self.intr_off[c] : self.intr_off[c + 1]]
            m = self.models[c]
            q = _dist.rays_to_distorted(Xc, p[4:], m.lens_model)
            out[sel, 0] = p[0] * q[:, 0] + m.skew * q[:, 1] + p[2]
            out[sel, 1] = p[1] * q[:, 1] + p[3]
        return out

    def residuals(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        r = (self.project(x) - self.obs).ravel()
        # a point pushed behind a pinhole camera gives NaN; a large finite value keeps the
        # trust-region solver stepping back instead of failing
        return np.nan_to_num(r, nan=1e4, posinf=1e4, neginf=-1e4)

    def jacobian(self, x: NDArray[np.float64], free: NDArray[np.bool_] | None = None) -> BlockJacobian:
        """Analytic Jacobian of :meth:`residuals` (``(2 m, n)``, rows x/y interleaved; only the
        ``free`` columns when given), as one
        :class:`~camoptics.calibration.rig.bundle.JacobianBlock` per camera: its observations'
        rows sorted by frame, the camera's intrinsics, extrinsics and the board warp their fixed
        columns, the frame's board pose their group's.

        One projection with derivatives per camera, of all its observations at once
        (``cv2.projectPoints`` / ``cv2.fisheye.projectPoints`` at the identity pose, as
        :func:`camoptics.calibration.uncertainty.project_with_jacobians`, so its ``d/dtvec`` is
        ``dq/dX_cam``), chained in numpy to the poses through
        ``X_cam = R_c (R_b X_board + t_b) + t_c``: ``dX_cam/dt_c = I``, ``dX_cam/dr_c =
        -[R_c X_ref]x J(r_c)``, ``dX_cam/dt_b = R_c``, ``dX_cam/dr_b = -R_c [R_b X_board]x J(r_b)``
        and ``dX_cam/dw = R_c R_b e_z basis`` (``J`` the left Jacobian of SO(3):
        :func:`camoptics.calibration.rig.transforms.left_jacobians`). Before issue 21 it
        made one ``cv2.projectPoints`` and one ``cv2.composeRT`` call per view (27 on the
        rendered sample, 12 ms a Jacobian against 1.6 ms now).
        """
        b = x[self.board_off : self.warp_off].reshape(self.F, 6)
        Rb = rotation_matrices(b[:, :3])  # (F, 3, 3)
        Jb = left_jacobians(b[:, :3])  # d(R_b X)/dv_b = -[R_b X]x J_b
        blocks = []
        for c in range(self.C):
            sel = self.by_cam_frame[c]
            k = sel.size
            if k == 0:
                continue
            fs = self.frame[sel]
            Xb = self.board_points(x, self.point[sel])  # (k, 3)
            Y = np.einsum("nij,nj->ni", Rb[fs], Xb)  # R_b X_board
            X_ref = Y + b[fs, 3:]
            if c == self.ref:
                Rc = np.eye(3)
                Xc = X_ref
            else:
                o = self.ext_off[c]
                rc = x[o : o + 3]
                Rc = rotation_matrices(rc)[0]
                Yc = X_ref @ Rc.T  # R_c X_ref
                Xc = Yc + x[o + 3 : o + 6]
            d_int, A = _project_derivatives(self.models[c], x[self.intr_off[c] : self.intr_off[c + 1]], Xc)
            AR = (A.reshape(-1, 3) @ Rc).reshape(k, 2, 3)  # dq/dX_ref (one BLAS call, not k small ones)
            parts = [d_int]
            if c != self.ref:  # dq/dr_c = A (-[R_c X_ref]x) J_c: one product for every row
                parts += [(_cross_rows(Yc, A).reshape(-1, 3) @ left_jacobians(rc)[0]).reshape(k, 2, 3), A]
            if self.basis is not None:
                ez = np.einsum("nij,nj->ni", AR, Rb[fs, :, 2])  # dq/d(board z)
                parts.append(ez[:, :, None] * self.basis[self.point[sel]][:, None, :])
            parts += [_cross_rows(Y, AR) @ Jb[fs], AR]  # dq/dr_b, dq/dt_b (the group)
            blocks.append(JacobianBlock(self._block_layout(c), np.concatenate(parts, axis=2).reshape(2 * k, -1)))
        fidx = np.arange(self.n) if free is None else np.flatnonzero(free)
        return BlockJacobian(tuple(blocks), 2 * self.cam.size, self.n, fidx)

    def _block_layout(self, c: int) -> BlockLayout:
        """The layout of camera ``c``'s block of :meth:`jacobian` (its rows, fixed columns,
        frames and their board-pose columns); made once per set of observations."""
        hit = self._blocks.get(c)
        if hit is not None:
            return hit
        sel = self.by_cam_frame[c]
        fixed = list(range(self.intr_off[c], self.intr_off[c + 1]))
        if c != self.ref:
            fixed += list(range(self.ext_off[c], self.ext_off[c] + 6))
        if self.basis is not None:
            fixed += [self.warp_off, self.warp_off + 1]
        rows = np.stack([2 * sel, 2 * sel + 1], axis=1).ravel()
        fr = np.repeat(self.frame[sel], 2)
        starts = np.flatnonzero(np.r_[True, fr[1:] != fr[:-1]])
        group_cols = self.board_off + 6 * fr[starts][:, None] + np.arange(6)
        out = BlockLayout(rows.astype(np.int64), np.array(fixed, np.int64), starts.astype(np.int64),
                          group_cols.astype(np.int64), self.n)  # fmt: skip
        self._blocks[c] = out
        return out


def _cross_rows(Y: NDArray[np.float64], A: NDArray[np.float64]) -> NDArray[np.float64]:
    """``A_n (-[Y_n]x)`` for every ``n``: the rows of ``A`` (n, 2, 3) crossed into ``Y`` (n, 3),
    ``a^T (-[y]x) = (y x a)^T``."""
    y0, y1, y2 = Y[:, None, 0], Y[:, None, 1], Y[:, None, 2]
    a0, a1, a2 = A[:, :, 0], A[:, :, 1], A[:, :, 2]
    return np.stack([y1 * a2 - y2 * a1, y2 * a0 - y0 * a2, y0 * a1 - y1 * a0], axis=-1)


def _project_derivatives(
    model: CameraModel, params: NDArray[np.float64], X_cam: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``dq/dparams`` (k, 2, P) and ``dq/dX_cam`` (k, 2, 3) of camera-frame points through
    ``model`` with its ``params`` replaced: :func:`camoptics.calibration.uncertainty.project_with_jacobians`
    at the identity pose, without building the model (its checks cost 0.15 ms a camera) for
    OpenCV's models."""
    from camoptics.calibration.uncertainty import project_with_jacobians

    zero = np.zeros(3)
    if model.is_splined:
        _, d_int, _, A = project_with_jacobians(model.with_params(params), zero, zero, X_cam)
        return d_int, A
    import cv2

    K = model.K.copy()
    K[0, 0], K[1, 1], K[0, 2], K[1, 2] = params[:4]
    dist = np.ascontiguousarray(params[4:])
    P = np.ascontiguousarray(X_cam)
    n = P.shape[0]
    J: NDArray[np.float64]  # OpenCV's stubs type arrays as MatLike, without the dtype
    if model.is_fisheye:
        _, J = cv2.fisheye.projectPoints(P[:, None, :], zero, zero, K, dist, alpha=model.skew / float(params[0]))  # type: ignore[assignment]
        J = J.reshape(n, 2, -1)
        return J[:, :, 0:8], J[:, :, 11:14]
    _, J = cv2.projectPoints(P, zero, zero, K, dist)  # type: ignore[assignment]
    J = J.reshape(n, 2, -1)
    return J[:, :, 6 : 6 + params.size], J[:, :, 3:6]


def _stack_observations(
    cameras: Sequence[CameraObservations], keys: Sequence[str]
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    kidx = {k: i for i, k in enumerate(keys)}
    ci, fi, pi, ob = [], [], [], []
    for c, cam in enumerate(cameras):
        for k, (ids, px) in cam.views.items():
            if k not in kidx:
                continue
            ci.append(np.full(ids.size, c))
            fi.append(np.full(ids.size, kidx[k]))
            pi.append(ids)
            ob.append(px)
    return (
        np.concatenate(ci).astype(np.int64),
        np.concatenate(fi).astype(np.int64),
        np.concatenate(pi).astype(np.int64),
        np.concatenate(ob),
    )


def calibrate_rig(
    cameras: Sequence[CameraObservations],
    object_points: ArrayLike,
    *,
    reference: int | str = 0,
    board: str = "",
    fix_intrinsics: bool = False,
    outlier_rejection: bool = True,
    outlier_sigma: float = 4.0,
    outlier_floor_px: float = 0.1,
    max_rounds: int = 10,
    uncertainty: str = "cluster",
    board_warp: bool = False,
) -> RigCalibration:
    """Calibrate a rig of cameras that see one board, jointly.

    Parameters
    ----------
    cameras : sequence of CameraObservations
        One per camera, in the order results are reported. Frames are matched by their keys;
        a board may be seen by any subset of the cameras in a frame.
    object_points : array_like, shape (N, 3)
        The board's corners in the board frame, metres (``Board.object_points()``); the ids of
        the observations index this array.
    reference : int or str
        The camera whose frame is the rig frame (``T_cam_ref`` = identity). Default camera 0.
    board : str
        Board spec, recorded in the result.
    fix_intrinsics : bool
        Keep every camera's intrinsics at their initial values (``CameraObservations.initial``
        or the single-camera solve) and solve only extrinsics and board poses.
    outlier_rejection : bool
        As in the single-camera solve (:func:`camoptics.calibration.intrinsics.calibrate`): drop points
        whose residual exceeds ``max(outlier_sigma * sigma, outlier_floor_px)`` (``sigma`` the
        robust per-point scale 1.4826 x median absolute coordinate residual x sqrt(2)) and
        re-solve, until no point changes. Points the single-camera solves rejected start out
        rejected.
    outlier_sigma : float
        Threshold in robust sigmas.
    outlier_floor_px : float
        Smallest threshold, pixels.
    max_rounds : int
        At most this many solve/reject rounds.
    uncertainty : {"cluster", "jackknife", "iid"}
        How the 1-sigma figures allow for corner errors that are correlated within a frame (a
        board a little off its pose in every camera at once; detector biases shared by
        neighbouring corners): ``"cluster"`` (default) takes, for every reported figure, the
        larger of the i.i.d. ``sigma^2 (J^T J)^-1`` and the cluster-robust sandwich over frames
        (:func:`camoptics.calibration.rig.bundle.solution_covariance`); ``"jackknife"`` the larger of the
        i.i.d. figure and the leave-one-frame-out jackknife (one re-solve per frame);
        ``"iid"`` independent errors only. ``RigCalibration.uncertainty_method`` names it.
        Measured on left*/right*.jpg (13 pairs): baseline 1-sigma 0.039 mm i.i.d., 0.11 mm
        leave-one-pair-out jackknife.
    board_warp : bool
        Also estimate the board's flex, jointly with everything else: mrcal's two-parameter
        ``calobject_warp`` (:func:`camoptics.calibration.solver.warp_basis` over the board's outer
        corners), one deformation for every frame and camera; ``RigCalibration.board_warp_m``
        and its 1-sigma.

    Returns
    -------
    RigCalibration

    Raises
    ------
    ValueError
        Fewer than two cameras, a camera without enough views, or a camera that never shares a
        frame with another (named in the message).

    Notes
    -----
    The solve is Levenberg-Marquardt on the analytic sparse Jacobian
    (:func:`camoptics.calibration.rig.bundle.levenberg_marquardt`, ``_Problem.jacobian()``). The
    covariance of the parameters is ``sigma^2 (J^T J)^-1`` ([2] eq. 5.10; [1] sec. 10) with
    ``J`` the Jacobian at the solution and ``sigma^2 = sum r^2 / (m - n)`` (per coordinate), or
    the robust forms of ``uncertainty``. ``J`` is the solve's last, evaluated one step before the
    solution: that step met the stopping test (a relative cost decrease below 1e-10), and the
    1-sigma figures agree with those of a Jacobian at the solution to 3e-5 relative (measured on
    the rendered rig sample, 1e-7, and on three synthetic rigs of the tests' generator).
    The gauge is fixed by holding the reference camera at identity. Rotation uncertainties are
    those of the small rotation ``dtheta`` left-multiplying ``R_cam_ref``.
    """
    if uncertainty not in ("cluster", "jackknife", "iid"):
        raise ValueError(f"uncertainty must be one of cluster, jackknife, iid, got {uncertainty!r}")
    cams = list(cameras)
    if len(cams) < 2:
        raise ValueError(f"expected at least 2 cameras for a rig, got {len(cams)}")
    names = [c.name for c in cams]
    if len(set(names)) != len(names):
        raise ValueError(f"expected distinct camera names, got {names}")
    P = np.asarray(object_points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"object_points must have shape (N, 3), got {P.shape}")
    ref = names.index(reference) if isinstance(reference, str) else int(reference)
    if not 0 <= ref < len(cams):
        raise ValueError(f"expected a reference camera among {names}, got {reference!r}")
    for c in cams:
        if not c.views:
            raise ValueError(f"camera {c.name}: the board was not found in any of its images")
        bad = [k for k, (ids, _) in c.views.items() if ids.size and ids.max() >= P.shape[0]]
        if bad:
            raise ValueError(
                f"camera {c.name} frame {bad[0]}: corner ids must be < {P.shape[0]} (the board's "
                f"corner count), got {int(c.views[bad[0]][0].max())}"
            )

    # the camera graph first: a camera that shares no frame is an error before any solving
    tree = camera_spanning_tree(
        names, [{k for k, (ids, _) in c.views.items() if ids.size >= 4} for c in cams], ref
    )

    # 1. single-camera initialisation
    with single_threaded_blas():  # small decompositions in each solve: threads only contend
        inits = [init_camera(c, P) for c in cams]
    models = [it.model for it in inits]
    poses = [it.poses for it in inits]

    # 2. chain the cameras along the spanning tree
    frame_sets = [set(ps) for ps in poses]
    T_cam_ref: list[NDArray[np.float64] | None] = [None] * len(cams)
    T_cam_ref[ref] = np.eye(4)
    for parent, child in tree:
        shared = sorted(frame_sets[parent] & frame_sets[child], key=natural_key)
        if not shared:
            raise ValueError(
                f"cameras {names[parent]} and {names[child]} share frames, but the single-camera "
                f"solve kept none of them for both; expected at least one usable shared view"
            )
        T_child_parent = mean_transform(
            [poses[child][k] @ invert_transform(poses[parent][k]) for k in shared]
        )
        T_cam_ref[child] = T_child_parent @ T_cam_ref[parent]  # type: ignore[operator]

    # board pose per frame, from the camera that saw most of its corners
    keys = sorted(set().union(*frame_sets), key=natural_key)
    T_ref_board = []
    for k in keys:
        best = max(
            (c for c in range(len(cams)) if k in poses[c]),
            key=lambda c: cams[c].views[k][0].size,
        )
        T_ref_board.append(invert_transform(T_cam_ref[best]) @ poses[best][k])  # type: ignore[arg-type]

    # 3. joint bundle adjustment with outlier rejection
    ci, fi, pi, ob = _stack_observations(cams, keys)
    basis = None
    if board_warp:
        from camoptics.calibration.solver import board_extent, warp_basis

        basis = warp_basis(P, board_extent([P]))
    prob = _Problem(models, ref, keys, P, ci, fi, pi, ob, basis)
    x = prob.pack(models, T_cam_ref, T_ref_board)  # type: ignore[arg-type]
    fixed = np.zeros(prob.n, dtype=bool)
    for ic, it in enumerate(inits):
        fixed[prob.intr_off[ic] : prob.intr_off[ic + 1]] = fix_intrinsics | ~it.free
    inlier = np.ones(ci.size, dtype=bool)
    if outlier_rejection:
        kidx = {k: i for i, k in enumerate(keys)}
        for ic, it in enumerate(inits):
            for k, bad_ids in it.outliers.items():
                inlier[(ci == ic) & (fi == kidx[k]) & np.isin(pi, bad_ids)] = False
    free = ~fixed

    rounds = 0
    while True:
        rounds += 1
        sel = np.flatnonzero(inlier)
        prob.set_observations(ci[sel], fi[sel], pi[sel], ob[sel])
        with single_threaded_blas():
            # the covariance's Jacobian is the last one the solve evaluated, one step before its
            # solution: that step met the stopping test (a cost decrease below 1e-10 relative),
            # and a Jacobian at the solution would cost one more evaluation
            res = _solve(prob, x, free, final_jacobian=False)
        r_xy: NDArray[np.float64] | None = None
        if not outlier_rejection or rounds >= max_rounds:
            break
        if sel.size == ci.size and np.all(np.abs(res.fun) < 1e4):  # every point in: the solve's residuals
            r_xy = res.fun.reshape(-1, 2)
        else:
            prob.set_observations(ci, fi, pi, ob)
            r_xy = prob.project(x) - ob
        # the single-camera solve's rule: robust per-point sigma from the coordinate MAD
        sigma_rob = 1.4826 * float(np.median(np.abs(r_xy[inlier]))) * math.sqrt(2.0)
        thr = max(outlier_sigma * sigma_rob, outlier_floor_px)
        new_inlier = np.linalg.norm(r_xy, axis=1) <= thr
        if np.array_equal(new_inlier, inlier):
            break
        inlier = new_inlier
    sel = np.flatnonzero(inlier)
    prob.set_observations(ci[sel], fi[sel], pi[sel], ob[sel])

    # 4. covariance from the solve's last Jacobian (one converged step before the solution)
    with single_threaded_blas():
        cov_iid, cov_cl, sigma = solution_covariance(res.jac, res.fun, np.repeat(prob.frame, 2))
        fidx = np.flatnonzero(free)
        grads: dict[Any, Any] = {}  # the figures' gradients at x, shared by both covariances
        stds = [_stds(prob, x, _embed(cov_iid, fidx, prob.n), grads)]
        method = "i.i.d. corner errors: sigma^2 (J^T J)^-1"
        if uncertainty == "cluster":
            stds.append(_stds(prob, x, _embed(cov_cl, fidx, prob.n), grads))
            method = ("the larger of the i.i.d. sigma^2 (J^T J)^-1 and the cluster-robust sandwich over "
                      "frames (CR1; Liang and Zeger 1986)")  # fmt: skip
        elif uncertainty == "jackknife":
            stds.append(_jackknife_stds(prob, x, free))
            method = "the larger of the i.i.d. sigma^2 (J^T J)^-1 and the leave-one-frame-out jackknife"
    best_stds = _max_stds(stds)
    return _result(prob, x, best_stds, sigma, cams, (ci, fi, pi, ob), inlier, tree, rounds, board, method,
                   stds[0]["baseline"], stds[1]["baseline"] if len(stds) > 1 else {}, r_xy)  # fmt: skip


def _solve(
    prob: _Problem, x: NDArray[np.float64], free: NDArray[np.bool_], tol: float = 1e-10, final_jacobian: bool = True
) -> LMResult:
    """Levenberg-Marquardt over the free entries of ``x`` (updated in place to the solution);
    ``final_jacobian``: as :func:`camoptics.calibration.rig.bundle.levenberg_marquardt`'s."""

    def fun(xf: NDArray[np.float64]) -> NDArray[np.float64]:
        xx = x.copy()
        xx[free] = xf
        return prob.residuals(xx)

    def jac(xf: NDArray[np.float64]) -> Any:
        xx = x.copy()
        xx[free] = xf
        return prob.jacobian(xx, free)

    res = levenberg_marquardt(fun, jac, x[free], ftol=tol, xtol=tol, final_jacobian=final_jacobian)
    x[free] = res.x
    return res


def solve_single(
    model: CameraModel,
    object_points: Sequence[NDArray[np.float64]],
    image_points: Sequence[NDArray[np.float64]],
    rvecs: Sequence[NDArray[np.float64]],
    tvecs: Sequence[NDArray[np.float64]],
    held: set[str] | frozenset[str] = frozenset(),
) -> tuple[CameraModel, list[NDArray[np.float64]], list[NDArray[np.float64]]]:
    """One camera's intrinsics and board poses refined from a start, by the rig's
    Levenberg-Marquardt on its analytic Jacobian (a rig of one camera; the parameters named in
    ``held`` stay at their start). For the quick single-camera initialisation
    (:func:`camoptics.calibration.rig.init.init_camera`)."""
    n = object_points[0].shape[0]
    if any(o.shape[0] != n for o in object_points):  # one board array per view: stack them
        P = np.concatenate(object_points)
        starts = np.cumsum([0] + [o.shape[0] for o in object_points])
        pi = np.concatenate([np.arange(a, b) for a, b in itertools.pairwise(starts)])
    else:
        P = np.concatenate(object_points)
        pi = np.arange(P.shape[0])
    fi = np.concatenate([np.full(o.shape[0], f) for f, o in enumerate(object_points)])
    keys = [str(f) for f in range(len(object_points))]
    prob = _Problem([model], 0, keys, P, np.zeros(fi.size, np.int64), fi.astype(np.int64), pi.astype(np.int64),
                    np.concatenate(image_points))  # fmt: skip
    x = prob.pack([model], [np.eye(4)], [transform_from_rvec(r, t) for r, t in zip(rvecs, tvecs, strict=True)])
    free = np.ones(prob.n, dtype=bool)
    free[: prob.intr_off[1]] = [name not in held for name in model.param_names]
    with single_threaded_blas():  # a start for the joint solve: 1e-6 relative is enough
        res = _solve(prob, x, free, tol=1e-6, final_jacobian=False)
    if not res.converged and not np.all(np.isfinite(res.fun)):
        raise ValueError("the single-camera solve did not converge")
    b = x[prob.board_off : prob.warp_off].reshape(prob.F, 6)
    return prob.unpack_models(x)[0], list(b[:, :3]), list(b[:, 3:])


def _embed(cov_free: NDArray[np.float64], fidx: NDArray[np.int64], n: int) -> NDArray[np.float64]:
    cov = np.zeros((n, n))
    cov[np.ix_(fidx, fidx)] = cov_free
    return cov


def _stds(
    prob: _Problem, x: NDArray[np.float64], cov: NDArray[np.float64], grads: dict[Any, Any] | None = None
) -> dict[str, Any]:
    """1-sigma of every reported figure from a covariance of ``x``: per camera the intrinsics,
    the rotation (deg, small rotation left-multiplying R_cam_ref) and the translation (m) of
    T_cam_ref, and every baseline (m). ``grads`` keeps the figures' gradients at ``x`` for the
    next covariance."""
    grads = {} if grads is None else grads
    out: dict[str, Any] = {"intrinsics": [], "rotation": [], "translation": [], "baseline": {}}
    io = prob.intr_off
    d = np.diag(cov)
    out["warp"] = np.sqrt(np.clip(d[prob.warp_off : prob.warp_off + 2], 0, None)) if prob.basis is not None else None
    for c in range(prob.C):
        out["intrinsics"].append(np.sqrt(np.clip(np.diag(cov)[io[c] : io[c + 1]], 0, None)))
        if c == prob.ref:
            out["rotation"].append(np.zeros(3))
            out["translation"].append(np.zeros(3))
            continue
        o = prob.ext_off[c]
        if ("rotation", c) not in grads:
            grads[("rotation", c)] = _rotation_jacobian(x[o : o + 3])
        G = grads[("rotation", c)]
        cr = G @ cov[o : o + 3, o : o + 3] @ G.T
        out["rotation"].append(np.degrees(np.sqrt(np.clip(np.diag(cr), 0, None))))
        out["translation"].append(np.sqrt(np.clip(np.diag(cov)[o + 3 : o + 6], 0, None)))
    for a in range(prob.C):
        for b in range(a + 1, prob.C):
            if ("baseline", a, b) not in grads:
                grads[("baseline", a, b)] = _baseline_gradient(prob, x, a, b)
            idx, g = grads[("baseline", a, b)]
            out["baseline"][(a, b)] = float(math.sqrt(max(0.0, float(g @ cov[np.ix_(idx, idx)] @ g)))) if idx else 0.0
    return out


def _max_stds(stds: Sequence[dict[str, Any]]) -> dict[str, Any]:
    best = stds[0]
    for s in stds[1:]:
        best = {
            "intrinsics": [np.maximum(p, q) for p, q in zip(best["intrinsics"], s["intrinsics"], strict=True)],
            "rotation": [np.maximum(p, q) for p, q in zip(best["rotation"], s["rotation"], strict=True)],
            "translation": [np.maximum(p, q) for p, q in zip(best["translation"], s["translation"], strict=True)],
            "baseline": {k: max(v, s["baseline"][k]) for k, v in best["baseline"].items()},
            "warp": None if best.get("warp") is None else np.maximum(best["warp"], s["warp"]),
        }
    return best


def _jackknife_stds(prob: _Problem, x: NDArray[np.float64], free: NDArray[np.bool_]) -> dict[str, Any]:
    """Leave-one-frame-out jackknife of every reported figure: one warm-started re-solve per
    frame (its board pose held), variance ``(F - 1) / F sum (theta_f - mean)^2`` (Efron and
    Stein 1981)."""
    cam, frame, point, obs = prob.cam, prob.frame, prob.point, prob.obs
    reps: list[NDArray[np.float64]] = []
    for f in range(prob.F):
        keep = frame != f
        if not keep.any():
            continue
        prob.set_observations(cam[keep], frame[keep], point[keep], obs[keep])
        xf = x.copy()
        fr = free.copy()
        fr[prob.board_off + 6 * f : prob.board_off + 6 * f + 6] = False
        try:
            _solve(prob, xf, fr, final_jacobian=False)
        except np.linalg.LinAlgError:
            continue
        vals = [xf[: prob.intr_off[-1]]]
        for c in prob.ext_cams:
            o = prob.ext_off[c]
            dR = rotation_matrices(xf[o : o + 3])[0] @ rotation_matrices(x[o : o + 3])[0].T
            vals += [np.degrees(rotation_vectors(dR)[0]), xf[o + 3 : o + 6]]
        vals.append(np.array([float(np.linalg.norm(_centre(prob, xf, a) - _centre(prob, xf, b)))
                              for a in range(prob.C) for b in range(a + 1, prob.C)]))  # fmt: skip
        vals.append(prob.warp(xf))
        reps.append(np.concatenate(vals))
    prob.set_observations(cam, frame, point, obs)
    R = np.array(reps)
    n = R.shape[0]
    sd = np.sqrt((n - 1) / n * np.sum((R - R.mean(axis=0)) ** 2, axis=0)) if n > 1 else np.zeros(R.shape[1])
    out: dict[str, Any] = {"intrinsics": [], "rotation": [], "translation": [], "baseline": {}}
    io = prob.intr_off
    for c in range(prob.C):
        out["intrinsics"].append(sd[io[c] : io[c + 1]])
    k = int(io[-1])
    for c in range(prob.C):
        if c == prob.ref:
            out["rotation"].append(np.zeros(3))
            out["translation"].append(np.zeros(3))
        else:
            out["rotation"].append(sd[k : k + 3])
            out["translation"].append(sd[k + 3 : k + 6])
            k += 6
    for a in range(prob.C):
        for b in range(a + 1, prob.C):
            out["baseline"][(a, b)] = float(sd[k])
            k += 1
    out["warp"] = sd[k : k + 2] if prob.basis is not None else None
    return out


def _centre(prob: _Problem, x: NDArray[np.float64], c: int) -> NDArray[np.float64]:
    T = prob.cam_pose(x, c)
    return -T[:3, :3].T @ T[:3, 3]


def _rotation_jacobian(rvec: NDArray[np.float64]) -> NDArray[np.float64]:
    """d(dtheta)/d(rvec) at ``rvec``, where ``R(rvec + e) = exp([dtheta]x) R(rvec)`` (the left
    Jacobian inverse of SO(3)), by central differences."""
    R0 = rotation_matrices(rvec)[0]
    G = np.zeros((3, 3))
    h = 1e-7
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        plus = rotation_vectors(rotation_matrices(rvec + e)[0] @ R0.T)[0]
        minus = rotation_vectors(rotation_matrices(rvec - e)[0] @ R0.T)[0]
        G[:, j] = (plus - minus) / (2 * h)
    return G


def _result(
    prob: _Problem,
    x: NDArray[np.float64],
    stds: dict[str, Any],
    sigma: float,
    cams: Sequence[CameraObservations],
    all_obs: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]],
    inlier: NDArray[np.bool_],
    tree: Sequence[tuple[int, int]],
    rounds: int,
    board: str,
    method: str,
    baseline_iid: dict[tuple[int, int], float],
    baseline_robust: dict[tuple[int, int], float],
    r_xy: NDArray[np.float64] | None = None,
) -> RigCalibration:
    """The result; ``r_xy``: the residuals of every observation at ``x`` when the outlier
    rejection's last round computed them."""
    models = prob.unpack_models(x)
    # residual norms of every observation (outliers included, for the counts)
    ci, fi, pi, ob = all_obs
    if r_xy is None:
        prob.set_observations(ci, fi, pi, ob)
        r_xy = prob.project(x) - ob
    err = np.linalg.norm(r_xy, axis=1)
    out = []
    for c, cam in enumerate(cams):
        mine = ci == c
        good = mine & inlier
        # per view: its inliers' errors in observation order (a stable sort by frame), split
        idx = np.flatnonzero(good)
        idx = idx[np.argsort(fi[idx], kind="stable")]
        frames, starts = np.unique(fi[idx], return_index=True)
        per_view = {prob.keys[int(f)]: float(np.sqrt(np.mean(e**2)))
                    for f, e in zip(frames, np.split(err[idx], starts[1:]), strict=True)}  # fmt: skip
        intr_std, rot_sd, t_sd = stds["intrinsics"][c], stds["rotation"][c], stds["translation"][c]
        out.append(
            RigCamera(
                name=cam.name,
                model=models[c],
                T_cam_ref=prob.cam_pose(x, c),
                rotation_std_deg=rot_sd,
                translation_std_m=t_sd,
                intrinsics_std=intr_std,
                rms_px=float(np.sqrt(np.mean(err[good] ** 2))) if good.any() else math.nan,
                n_views=len(per_view),
                n_points=int(good.sum()),
                n_outliers=int((mine & ~inlier).sum()),
                per_view_rms_px=per_view,
                outliers=tuple(
                    (prob.keys[int(fi[j])], int(pi[j]), float(err[j]))
                    for j in np.flatnonzero(mine & ~inlier)[np.argsort(-err[mine & ~inlier])]
                ),
            )
        )
    # per-pair residuals and baseline uncertainty
    pair_rms, base_sd, base_iid, base_rob = {}, {}, {}, {}
    for a in range(len(cams)):
        for b in range(a + 1, len(cams)):
            key = f"{cams[a].name}-{cams[b].name}"
            shared = np.intersect1d(fi[(ci == a) & inlier], fi[(ci == b) & inlier])
            s = inlier & np.isin(fi, shared) & ((ci == a) | (ci == b))
            pair_rms[key] = float(np.sqrt(np.mean(err[s] ** 2))) if s.any() else math.nan
            base_sd[key] = stds["baseline"][(a, b)]
            base_iid[key] = baseline_iid[(a, b)]
            if baseline_robust:
                base_rob[key] = baseline_robust[(a, b)]
    Tb = prob.board_poses(x)
    warp = stds.get("warp")
    return RigCalibration(
        cameras=tuple(out),
        reference=prob.ref,
        rms_px=float(np.sqrt(np.mean(err[inlier] ** 2))),
        sigma_px=sigma,
        pair_rms_px=pair_rms,
        baseline_std_m=base_sd,
        T_ref_board={k: Tb[i] for i, k in enumerate(prob.keys)},
        board=board,
        spanning_tree=tuple((int(p), int(c)) for p, c in tree),
        n_iterations=rounds,
        uncertainty_method=method,
        baseline_std_iid_m=base_iid,
        baseline_std_robust_m=base_rob,
        board_warp_m=None if prob.basis is None else (float(prob.warp(x)[0]), float(prob.warp(x)[1])),
        board_warp_std_m=None if warp is None else (float(warp[0]), float(warp[1])),
    )


def _baseline_gradient(
    prob: _Problem, x: NDArray[np.float64], a: int, b: int
) -> tuple[list[int], NDArray[np.float64]]:
    """The gradient of the baseline ``|C_a - C_b|`` over both cameras' extrinsics (their indices
    in ``x`` and the values), for its 1-sigma by first-order propagation: ``C = -R^T t``,
    ``dC/dt = -R^T``, ``dC/dr_k = -(dR/dr_k)^T t``
    (:func:`camoptics.calibration.rig.transforms.rotation_derivatives`)."""
    idx: list[int] = []
    grads: list[NDArray[np.float64]] = []
    d = _centre(prob, x, a) - _centre(prob, x, b)
    u = d / max(float(np.linalg.norm(d)), 1e-300)
    for c, sign in ((a, 1.0), (b, -1.0)):
        if c == prob.ref:
            continue
        o = prob.ext_off[c]
        R = rotation_matrices(x[o : o + 3])[0]
        dR = rotation_derivatives(x[o : o + 3])[0]  # (3, 3, k)
        dC = np.concatenate([-np.einsum("jik,j->ik", dR, x[o + 3 : o + 6]), -R.T], axis=1)  # (3, 6)
        idx += list(range(o, o + 6))
        grads.append(sign * (u @ dC))
    return idx, (np.concatenate(grads) if grads else np.zeros(0))
