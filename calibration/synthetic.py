"""Render calibration-board views through a known camera, with exact ground-truth corners.

Rendering is by inverse mapping: for each output sample, the pixel is unprojected to a ray
(:meth:`camoptics.calibration.models.CameraModel.unproject`), the ray is intersected with the board plane,
and the board texture is sampled there. Every pixel is supersampled (``supersample`` x
``supersample`` samples on a regular sub-pixel grid, box-filtered [1]_), which is the antialiasing
that keeps edges, and so corners, where the geometry puts them. Blur, vignetting and noise are
applied afterwards. The ground truth is the forward projection of the board points, so it is
exact by construction.

The unprojection is evaluated exactly on a coarse pixel grid (every ``ray_step_px`` pixels, with
a margin) and interpolated with a bicubic spline: the ray field is smooth, so the error is
below 1e-5 px at the default step (measured: 3e-6 px max at 8 px, 2e-5 px at 16 px on a
640x480 opencv5 camera with k1 = -0.28), while an exact Newton unprojection of every sample
would cost ~4 microseconds each. Pixels whose rays cannot be unprojected (beyond a fold of the
distortion map, i.e. outside a circular fisheye's image circle) are rendered black.

Write the bundled sample set with::

    python -m camoptics.calibration.synthetic --write-sample data/calib_sample

References
----------
.. [1] M. Pharr, W. Jakob, G. Humphreys, "Physically Based Rendering", 3rd ed., 2016,
   chapter 7 (sampling and reconstruction: supersampling with a box filter).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from camoptics.calibration.models import CameraModel
from camoptics.calibration.targets import Board, Chessboard, CircleGrid, parse_board

__all__ = [
    "SAMPLE_BOARD",
    "RenderedView",
    "match_to_truth",
    "random_poses",
    "render_set",
    "render_view",
    "sample_camera",
    "write_sample",
]


@dataclass(frozen=True)
class RenderedView:
    """One rendered view.

    Attributes
    ----------
    image : ndarray, shape (H, W), uint8
    corners_px : ndarray, shape (N, 2)
        True pixel position of every board point (``board.object_points()`` order).
    T_cam_board : ndarray, shape (4, 4)
    """

    image: NDArray[np.uint8]
    corners_px: NDArray[np.float64]
    T_cam_board: NDArray[np.float64]


class _RayField:
    """Unit rays of a camera on a coarse grid, interpolated by bicubic splines."""

    def __init__(self, model: CameraModel, step: float, margin: int = 10) -> None:
        from scipy.interpolate import RectBivariateSpline
        from scipy.ndimage import binary_dilation, distance_transform_edt

        w, h = model.image_size
        self.xs = np.arange(-0.5 - margin * step, w - 0.5 + (margin + 1) * step, step)
        self.ys = np.arange(-0.5 - margin * step, h - 0.5 + (margin + 1) * step, step)
        gx, gy = np.meshgrid(self.xs, self.ys)
        R = model.unproject(np.stack([gx, gy], axis=-1))
        bad = ~np.isfinite(R).all(axis=-1)
        self.unsafe: NDArray[np.bool_] = np.asarray(binary_dilation(bad, iterations=4) if bad.any() else bad)
        if bad.any():
            if bad.all():
                raise ValueError("the camera model cannot unproject any pixel")
            idx = distance_transform_edt(bad, return_distances=False, return_indices=True)
            R = R[idx[0], idx[1]]
        self.splines = [
            RectBivariateSpline(self.ys, self.xs, R[..., c], kx=3, ky=3) for c in range(3)
        ]
        self.step = step
        self._cache: dict[tuple[float, ...], tuple[NDArray[np.float64], NDArray[np.bool_]]] = {}
        self._cached = 0

    def safe(self, points: NDArray[np.float64]) -> NDArray[np.bool_]:
        """True for scattered pixels ``(N, 2)`` whose rays interpolate exactly."""
        p = np.asarray(points, np.float64).reshape(-1, 2)
        if not self.unsafe.any():
            return np.ones(len(p), bool)
        iy = np.clip(np.rint((p[:, 1] - self.ys[0]) / self.step).astype(int), 0, len(self.ys) - 1)
        ix = np.clip(np.rint((p[:, 0] - self.xs[0]) / self.step).astype(int), 0, len(self.xs) - 1)
        return ~self.unsafe[iy, ix]

    def rays(
        self, xf: NDArray[np.float64], yf: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Rays ``(len(yf), len(xf), 3)`` on the grid ``xf x yf`` and the valid mask.

        The blocks of a whole image are kept (up to ~100 MB), so that every further view
        rendered through the same field reuses them (the spline evaluation was 40 % of a
        640x480 render)."""
        key = (xf.size, float(xf[0]), float(xf[-1]), yf.size, float(yf[0]), float(yf[-1]))
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        out = self._rays(xf, yf)
        if self._cached + out[0].size <= 12_000_000:
            self._cache[key] = out
            self._cached += out[0].size
        return out

    def _rays(
        self, xf: NDArray[np.float64], yf: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        r = np.stack([s(yf, xf) for s in self.splines], axis=-1)
        ok = np.ones(r.shape[:2], bool)
        if self.unsafe.any():
            iy = np.clip(np.rint((yf - self.ys[0]) / self.step).astype(int), 0, len(self.ys) - 1)
            ix = np.clip(np.rint((xf - self.xs[0]) / self.step).astype(int), 0, len(self.xs) - 1)
            ok = ~self.unsafe[np.ix_(iy, ix)]
        return r, ok


def _texture_for(
    board: Board,
    model: CameraModel,
    T: NDArray[np.float64],
    supersample: int,
    max_side: int = 12000,
) -> Any:
    """A board texture fine enough that a texel is below half a sample."""
    pts = board.object_points()
    p = model.project(pts @ T[:3, :3].T + T[:3, 3])
    unit = board.spacing_m if isinstance(board, CircleGrid) else board.square_m
    span = np.ptp(pts[:, :2], axis=0).max() / unit
    img_px_per_unit = np.nanmax(np.ptp(p, axis=0)) / max(span, 1.0) * 1.5
    want = math.ceil(2 * supersample * img_px_per_unit)
    w_units = board.size_m[0] / unit + 2
    h_units = board.size_m[1] / unit + 2
    cap = int(max_side / max(w_units, h_units))
    ppu = int(np.clip(want, 16, max(16, cap)))
    return board.texture(ppu), ppu / img_px_per_unit * 1.5


def render_view(
    model: CameraModel,
    board: Board,
    T_cam_board: NDArray[np.float64],
    *,
    supersample: int = 3,
    blur_sigma_px: float = 0.0,
    noise_sigma: float = 0.0,
    vignetting: float = 0.0,
    background: float = 110.0,
    black: float = 20.0,
    white: float = 235.0,
    ray_step_px: float = 8.0,
    prefilter_px: float = 0.5,
    rng: np.random.Generator | None = None,
    _field: _RayField | None = None,
) -> RenderedView:
    """Render one view of ``board`` at pose ``T_cam_board`` through ``model``.

    Parameters
    ----------
    model : CameraModel
    board : Board
    T_cam_board : ndarray, shape (4, 4)
        Board frame to camera frame, metres.
    supersample : int
        Samples per pixel along each axis (antialiasing box filter).
    blur_sigma_px : float
        Gaussian blur (optics/defocus), px.
    noise_sigma : float
        Additive Gaussian noise, grey levels (0-255).
    vignetting : float
        Relative fall-off at the image corner (0.3: corners at 70 %), quadratic in radius.
    background, black, white : float
        Grey levels of the scene behind the board and of the printed black and white.
    prefilter_px : float
        Antialiasing prefilter of the texture (Gaussian sigma in output pixels, at the board's
        mean scale) applied before the supersampled box filter.
    ray_step_px : float
        Coarse-grid spacing of the exact unprojection (see the module notes), px.
    rng : numpy Generator, optional
        For the noise.

    Returns
    -------
    RenderedView
        The 8-bit grey image and the exact corners.
    """
    import cv2

    T = np.asarray(T_cam_board, np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T_cam_board must be 4x4, got {T.shape}")
    ss = int(supersample)
    if ss < 1:
        raise ValueError(f"supersample must be >= 1, got {supersample}")
    w, h = model.image_size
    field = _field or _RayField(model, ray_step_px)
    tex, texels_per_px = _texture_for(board, model, T, ss)
    texf = (black + (white - black) * (tex.image.astype(np.float32) / 255.0)).astype(np.float32)
    if prefilter_px > 0:
        # band-limit the texture to about the pixel footprint, so that ss x ss samples suffice
        # (a symmetric blur keeps every corner where it is)
        texf = cv2.GaussianBlur(texf, (0, 0), prefilter_px * texels_per_px)
    R, t = T[:3, :3], T[:3, 3]
    n = R[:, 2]
    d0 = float(n @ t)
    offs = (np.arange(ss) + 0.5) / ss - 0.5
    xf = (np.arange(w)[:, None] + offs[None, :]).ravel()
    out = np.empty((h, w), np.float32)
    rows_per_block = max(1, int(2_000_000 // (w * ss * ss)))
    for r0 in range(0, h, rows_per_block):
        r1 = min(h, r0 + rows_per_block)
        yf = (np.arange(r0, r1)[:, None] + offs[None, :]).ravel()
        rays, in_lens = field.rays(xf, yf)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = d0 / (rays @ n)
            X = s[..., None] * rays - t
            xb = X @ R[:, 0]
            yb = X @ R[:, 1]
        ok = in_lens & np.isfinite(s) & (s > 0)
        u = np.where(ok, xb * tex.px_per_m + tex.origin_px[0], -1e6).astype(np.float32)
        v = np.where(ok, yb * tex.px_per_m + tex.origin_px[1], -1e6).astype(np.float32)
        sample = cv2.remap(
            texf,
            u,
            v,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=float(background),
        )
        sample[~in_lens] = 0.0  # outside a fisheye's image circle
        out[r0:r1] = sample.reshape(r1 - r0, ss, w, ss).mean(axis=(1, 3))
    if vignetting:
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        rr = ((xx - model.cx) ** 2 + (yy - model.cy) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
        out *= (1.0 - float(vignetting) * rr).astype(np.float32)
    if blur_sigma_px > 0:
        out = cast("NDArray[np.float32]", cv2.GaussianBlur(out, (0, 0), float(blur_sigma_px)))  # stubs: MatLike
    if noise_sigma > 0:
        rng = rng or np.random.default_rng(0)
        out += rng.normal(0.0, noise_sigma, out.shape).astype(np.float32)
    img = np.clip(np.rint(out), 0, 255).astype(np.uint8)
    corners = model.project(board.object_points() @ R.T + t)
    return RenderedView(image=img, corners_px=corners, T_cam_board=T)


def _rot(axis: NDArray[np.float64], angle: float) -> NDArray[np.float64]:
    import cv2

    return cast("NDArray[np.float64]", cv2.Rodrigues(np.asarray(axis, np.float64) * angle)[0])  # stubs: MatLike


def random_poses(
    model: CameraModel,
    board: Board,
    n: int,
    *,
    rng: np.random.Generator | None = None,
    max_tilt_deg: float = 50.0,
    min_tilt_deg: float = 25.0,
    fill: tuple[float, float] = (0.35, 0.7),
    margin_px: float = 10.0,
    max_tries: int = 20000,
    region: tuple[float, float, float, float] | None = None,
) -> list[NDArray[np.float64]]:
    """Poses ``T_cam_board`` that keep the whole board (and its white margin) in the image.

    The board centre is placed at a random pixel, its distance chosen so that it spans ``fill``
    of the image width, and it is tilted by ``min_tilt_deg``..``max_tilt_deg`` about a random
    in-plane axis (tilt makes the focal length observable; Zhang 2000, section 3.3).

    ``region = (x0, y0, x1, y1)``, fractions of the width and height, keeps the whole board
    outline inside that box instead (``(0.25, 0.25, 0.75, 0.75)``: boards only in the image
    centre, the set whose extrapolation to the corners a calibration must not overstate); the
    centre is then drawn inside the box.
    """
    rng = rng or np.random.default_rng(0)
    w, h = model.image_size
    unit = board.spacing_m if isinstance(board, CircleGrid) else board.square_m
    bw, bh = board.size_m
    # the printed outline including one unit of margin, in board coordinates
    if isinstance(board, Chessboard):
        x0, y0 = -unit, -unit
    elif isinstance(board, CircleGrid):
        x0, y0 = -unit / 2, -unit / 2
    else:
        x0, y0 = 0.0, 0.0
    outline = np.array(
        [
            [x0 - unit, y0 - unit, 0],
            [x0 + bw + unit, y0 - unit, 0],
            [x0 + bw + unit, y0 + bh + unit, 0],
            [x0 - unit, y0 + bh + unit, 0],
        ]
    )
    t_edges = np.linspace(0, 1, 9)[:, None]
    ring = np.concatenate(
        [outline[i] + t_edges * (outline[(i + 1) % 4] - outline[i]) for i in range(4)]
    )
    centre_b = np.array([x0 + bw / 2, y0 + bh / 2, 0.0])
    field = _RayField(model, 16.0)
    poses: list[NDArray[np.float64]] = []
    for _ in range(max_tries):
        if len(poses) >= n:
            break
        if region is None:
            px = rng.uniform([0.2 * w, 0.2 * h], [0.8 * w, 0.8 * h])
        else:
            px = rng.uniform([region[0] * w, region[1] * h], [region[2] * w, region[3] * h])
        ray, ok = field.rays(np.array([px[0]]), np.array([px[1]]))
        if not ok[0, 0]:
            continue
        ray = ray[0, 0] / np.linalg.norm(ray[0, 0])
        frac = rng.uniform(*fill)
        f_guess = model.fx if not model.is_fisheye else model.fx * 1.2
        dist = bw * f_guess / (frac * w)
        tilt = math.radians(rng.uniform(min_tilt_deg, max_tilt_deg))
        phi = rng.uniform(0, 2 * math.pi)
        R = _rot(np.array([math.cos(phi), math.sin(phi), 0.0]), tilt) @ _rot(
            np.array([0, 0, 1.0]), rng.uniform(-0.3, 0.3)
        )
        t = ray * dist - R @ centre_b
        pc = ring @ R.T + t
        if np.any(pc[:, 2] <= 0):
            continue
        p = model.project(pc)
        if not np.all(np.isfinite(p)):
            continue
        if (
            np.any(p < margin_px)
            or np.any(p[:, 0] > w - 1 - margin_px)
            or np.any(p[:, 1] > h - 1 - margin_px)
        ):
            continue
        if region is not None and (
            np.any(p[:, 0] < region[0] * w) or np.any(p[:, 0] > region[2] * w)
            or np.any(p[:, 1] < region[1] * h) or np.any(p[:, 1] > region[3] * h)
        ):  # fmt: skip
            continue
        if not np.all(model.valid_mask(p)):
            continue
        if not np.all(field.safe(p)):
            continue
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        poses.append(T)
    if len(poses) < n:
        raise ValueError(
            f"could place only {len(poses)} of {n} board views inside the image; "
            "lower the fill fraction or the tilt"
        )
    return poses


def match_to_truth(
    detected: NDArray[np.float64], truth: NDArray[np.float64], ids: NDArray[np.int64] | None = None
) -> NDArray[np.float64]:
    """Per-point error (px) of detected corners against the truth.

    Chessboard detectors may return the grid starting from either end (a 180-degree symmetric
    board); the ordering with the smaller error is used. With ``ids`` (ChArUco), points are
    matched by id.
    """
    d = np.asarray(detected, np.float64).reshape(-1, 2)
    if ids is not None:
        return np.linalg.norm(d - truth[np.asarray(ids)], axis=1)
    if d.shape != truth.shape:
        raise ValueError(f"expected {truth.shape[0]} corners, got {d.shape[0]}")
    e1 = np.linalg.norm(d - truth, axis=1)
    e2 = np.linalg.norm(d[::-1] - truth, axis=1)
    return e1 if e1.mean() <= e2.mean() else e2


# -- the bundled sample set ---------------------------------------------------------------------


#: The camera of data/calib_sample (an opencv5 lens with moderate barrel distortion).
def sample_camera() -> CameraModel:
    """The true camera of the bundled sample: 640x480, opencv5."""
    K = np.array([[610.0, 0.0, 322.3], [0.0, 608.5, 241.7], [0.0, 0.0, 1.0]])
    return CameraModel((640, 480), K, np.array([-0.28, 0.09, 0.0008, -0.0005, -0.01]), "opencv5")


SAMPLE_BOARD = "chessboard:9x6:25mm"


def render_set(
    model: CameraModel, board: Board, n: int, *, seed: int = 1, **kw: Any
) -> list[RenderedView]:
    """``n`` views at random poses (:func:`random_poses`), rendered with ``render_view``.

    The keywords of :func:`random_poses` (``fill``, ``region``, ``min_tilt_deg``,
    ``max_tilt_deg``, ``margin_px``) go to it; the others to :func:`render_view`.
    """
    rng = np.random.default_rng(seed)
    field = _RayField(model, float(kw.pop("ray_step_px", 8.0)))
    pose_kw = {k: kw.pop(k) for k in ("fill", "region", "min_tilt_deg", "max_tilt_deg", "margin_px") if k in kw}
    poses = random_poses(model, board, n, rng=rng, **pose_kw)
    return [render_view(model, board, T, rng=rng, _field=field, **kw) for T in poses]


def write_sample(folder: str | Path, *, n_views: int = 14, seed: int = 1) -> Path:
    """Render the bundled sample set: PNG views and ``truth.json`` (camera, board, poses, corners).

    Settings: supersample 3, blur 0.7 px, noise 0.5 grey levels, vignetting 0.25.
    """
    import cv2

    from camoptics.core.io import atomic_path, write_json

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    cam = sample_camera()
    board = parse_board(SAMPLE_BOARD)
    views = render_set(
        cam,
        board,
        n_views,
        seed=seed,
        supersample=3,
        blur_sigma_px=0.7,
        noise_sigma=0.5,
        vignetting=0.25,
    )
    names = []
    for i, v in enumerate(views):
        name = f"view{i:02d}.png"
        with atomic_path(out / name) as tmp:  # PNG at full compression: the set stays small
            cv2.imwrite(str(tmp), v.image, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        names.append(name)
    write_json(
        out / "truth.json",
        {
            "description": "synthetic chessboard views rendered by camoptics.calibration.synthetic "
            "(python -m camoptics.calibration.synthetic --write-sample data/calib_sample)",
            "board": board.spec,
            "camera": cam.to_dict(),
            "images": names,
            "render": {
                "supersample": 3,
                "blur_sigma_px": 0.7,
                "noise_sigma": 0.5,
                "vignetting": 0.25,
                "seed": seed,
            },
            "T_cam_board": [v.T_cam_board.tolist() for v in views],
            "corners_px": [v.corners_px.tolist() for v in views],
        },
    )
    return out


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m camoptics.calibration.synthetic --write-sample DIR``."""
    ap = argparse.ArgumentParser(
        prog="python -m camoptics.calibration.synthetic", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--write-sample", metavar="DIR", required=True, help="folder to write")
    ap.add_argument("--views", type=int, default=14)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    print(write_sample(a.write_sample, n_views=a.views, seed=a.seed))


if __name__ == "__main__":  # pragma: no cover
    main()
