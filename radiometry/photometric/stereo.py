"""Photometric stereo: normals and albedo from K >= 3 images under known (or unknown) lights.

Model (Woodham 1980 [1]_; Woodham 1984 [2]_ section 4, eqs. 23-24): a Lambertian pixel seen under a
distant light ``s_k`` (unit, viewer frame, from the surface towards the light) of intensity ``e_k``
reads

    I_k = e_k * rho * max(0, n . s_k)

so with ``b = rho n`` the lit readings are linear in ``b``: ``I / e = S b``. One entry point,
:func:`photometric_stereo`, dispatches by ``method=`` to solvers that work on all pixels at once
(no Python loop over pixels):

``"robust"`` (:mod:`.robust`; the default)
    shadow-aware band of readings, widened where the held-out readings show the material follows
    Lambert's law: DiLiGenT ball 1.58 deg, RPS bunny 2.52, the tests' 16- and 10-light renders
    with highlights and shadows 0.40 / 0.64 (least squares: 4.18 / 18.47 / 13.2 / 12.2); the
    best of our methods on each of them.
``"ls"``
    least squares with one pseudo-inverse ``S^+`` (3 x K) applied to the whole image stack
    (Woodham 1980): the exact answer for Lambertian data, and the fastest. A float32 grey stack
    is solved in one pass by the optional C kernel (:func:`have_extension`), masked or not; other
    stacks in cache-sized numpy blocks; both spread over the BLAS thread budget.
``"shadow"``, ``"trimmed"``, ``"irls"`` (:mod:`.solvers`)
    a shadow threshold; 30 % / 30 % rank trimming; an M-estimator (Tukey, Cauchy or L1 by IRLS).
``"lookup"`` (:mod:`.lookup`)
    Woodham's table lookup, calibrated on a sphere of the same material.
``"hayakawa"`` (:mod:`.hayakawa1994`)
    uncalibrated: lights estimated, normals **up to an unknown rotation**
    (``PhotometricResult.ambiguity`` says so).

Light intensities: given (``intensities=``, DiLiGenT ``light_intensities.txt``), estimated with
the normals (``estimate_intensities=True``, :mod:`.intensities`), or neither: then a warning is
issued when the images suggest lamps differing by more than 25 %. Two lights
(:mod:`.two_light`) and one RGB image under three coloured lights (:mod:`.colour_multiplexed`)
have their own functions.

The DiLiGenT figures are on the benchmark of Shi et al. [3]_. Pixels with fewer than 3 usable
readings are flagged (:data:`FLAG_FEW_READINGS`) and keep the
plain least-squares normal; nothing is ever NaN.

References
----------
.. [1] R. J. Woodham, "Photometric method for determining surface orientation from multiple
   images", Optical Engineering 19(1), 139-144, 1980.
.. [2] R. J. Woodham, "Photometric methods for determining shape from shading", in *Image
   Understanding 1984*, section 4 (eqs. 23-24).
.. [3] B. Shi et al., "A Benchmark Dataset and Evaluation for Non-Lambertian and Uncalibrated
   Photometric Stereo", IEEE TPAMI 41(2), 2019 (DiLiGenT; the least-squares baseline, the mean
   angular error).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.core.batch import single_threaded_blas, threadpool_controller
from camoptics.radiometry.photometric.hayakawa1994 import AMBIGUITY, hayakawa_factorisation
from camoptics.radiometry.photometric.intensities import (
    estimate_intensities as _estimate_strengths,
)
from camoptics.radiometry.photometric.intensities import (
    lamp_strengths_closed_form,
    lamp_strengths_from_fit,
    unequal_lamps_message,
)
from camoptics.radiometry.photometric.lookup import LookupTable, lookup_normals
from camoptics.radiometry.photometric.readings import (
    GRAY_WEIGHTS,
    as_image_stack,
    channel_gains,
    check_lights,
    dtype_scale,
    gather_readings,
)
from camoptics.radiometry.photometric.robust import solve_robust
from camoptics.radiometry.photometric.solvers import (
    ReadingFit,
    solve_irls,
    solve_ls,
    solve_shadow,
    solve_trimmed,
)

__all__ = [
    "FLAG_DARK",
    "FLAG_FEW_READINGS",
    "FLAG_ILL_CONDITIONED",
    "FLAG_OUTSIDE",
    "GRAY_WEIGHTS",
    "METHODS",
    "PhotometricResult",
    "angular_error_deg",
    "photometric_stereo",
]

#: Pixel outside the mask (normal and albedo are 0).
FLAG_OUTSIDE = 1
#: Fewer than 3 usable readings after shadow/highlight rejection: the plain least-squares normal
#: is kept.
FLAG_FEW_READINGS = 2
#: All readings (near) zero: no normal can be found (normal 0).
FLAG_DARK = 4
#: The per-pixel 3 x 3 system of the kept readings is ill-conditioned (near-coplanar kept lights).
FLAG_ILL_CONDITIONED = 8

_SOLVERS: dict[str, Callable[..., ReadingFit]] = {
    "ls": solve_ls,
    "robust": solve_robust,
    "shadow": solve_shadow,
    "trimmed": solve_trimmed,
    "irls": solve_irls,
}

#: Every method name :func:`photometric_stereo` accepts.
METHODS = (*_SOLVERS, "lookup", "hayakawa")

_CHECK_PIXELS = 20000  # pixels sampled to check missing intensities


# --------------------------------------------------------------------------------------------
# Result
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PhotometricResult:
    """Normals, albedo and diagnostics of one photometric-stereo solve.

    Attributes
    ----------
    normals : ndarray, shape (H, W, 3), float32
        Unit normals in the viewer frame (x right, y up, z towards the viewer); 0 where flagged
        :data:`FLAG_OUTSIDE` or :data:`FLAG_DARK`.
    albedo : ndarray, shape (H, W) or (H, W, C), float32
        Albedo ``rho`` per colour channel, in units of the (intensity-normalised) image values.
    flags : ndarray, shape (H, W), uint8
        Bitwise OR of the ``FLAG_*`` constants; 0 = solved cleanly.
    residuals : ndarray, shape (H, W), float32
        RMS over the used readings of ``I / e - rho n . s`` (grey, image units).
    n_used : ndarray, shape (H, W), int16
        Number of readings used per pixel.
    method : str
        The method that produced it.
    lights : ndarray, shape (K, 3)
        The light directions used (estimated ones for ``"hayakawa"``).
    ambiguity : str
        ``""`` for calibrated methods; what the normals are defined up to otherwise.
    info : dict
        Method diagnostics (``"hayakawa"``: ``singular_value_ratio_4_1``, how far the readings
        are from rank 3; estimated intensities: ``intensity_iterations``).
    intensities : ndarray, shape (K,), or None
        Relative lamp strengths estimated with the normals (geometric mean 1), when asked for.
    """

    normals: NDArray[np.float32]
    albedo: NDArray[np.float32]
    flags: NDArray[np.uint8]
    residuals: NDArray[np.float32]
    n_used: NDArray[np.int16]
    method: str
    lights: NDArray[np.float64]
    ambiguity: str = ""
    info: dict[str, Any] = field(default_factory=dict)
    intensities: NDArray[np.float64] | None = None

    @property
    def mask(self) -> NDArray[np.bool_]:
        """Pixels inside the mask (solved or flagged for another reason)."""
        return (self.flags & FLAG_OUTSIDE) == 0

    @property
    def solved(self) -> NDArray[np.bool_]:
        """Pixels with a normal (inside the mask and not dark)."""
        return (self.flags & (FLAG_OUTSIDE | FLAG_DARK)) == 0

    def summary(self) -> dict[str, Any]:
        """Counts and mean residual (the CLI's ``--json`` summary)."""
        inside = self.mask
        solved = self.solved
        clean = self.flags == 0
        out = {
            "method": self.method,
            "pixels_in_mask": int(inside.sum()),
            "pixels_solved": int(solved.sum()),
            "pixels_flagged": int((inside & ~clean).sum()),
            "pixels_few_readings": int(((self.flags & FLAG_FEW_READINGS) > 0).sum()),
            "pixels_dark": int(((self.flags & FLAG_DARK) > 0).sum()),
            "pixels_ill_conditioned": int(((self.flags & FLAG_ILL_CONDITIONED) > 0).sum()),
            "mean_residual": float(np.nan_to_num(self.residuals[solved].mean()))
            if solved.any() else 0.0,
            "n_lights": int(self.lights.shape[0]),
            "ambiguity": self.ambiguity,
        }
        if self.intensities is not None:
            out["estimated_intensities"] = [round(float(e), 6) for e in self.intensities]
        return out

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (arrays as nested lists via ``camoptics.core.io.to_jsonable``)."""
        return {
            "normals": self.normals,
            "albedo": self.albedo,
            "flags": self.flags,
            "residuals": self.residuals,
            "n_used": self.n_used,
            "method": self.method,
            "lights": self.lights,
            "ambiguity": self.ambiguity,
            "info": dict(self.info),
            "intensities": self.intensities,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PhotometricResult:
        """Inverse of :meth:`to_dict` (accepts arrays or nested lists)."""
        inten = d.get("intensities")
        return cls(
            normals=np.asarray(d["normals"], dtype=np.float32),
            albedo=np.asarray(d["albedo"], dtype=np.float32),
            flags=np.asarray(d["flags"], dtype=np.uint8),
            residuals=np.asarray(d["residuals"], dtype=np.float32),
            n_used=np.asarray(d["n_used"], dtype=np.int16),
            method=str(d["method"]),
            lights=np.asarray(d["lights"], dtype=np.float64),
            ambiguity=str(d.get("ambiguity", "")),
            info=dict(d.get("info", {})),
            intensities=None if inten is None else np.asarray(inten, np.float64),
        )


# --------------------------------------------------------------------------------------------
# The one entry point
# --------------------------------------------------------------------------------------------


def photometric_stereo(
    images: ArrayLike | Sequence[ArrayLike],
    lights: ArrayLike | None,
    mask: ArrayLike | None = None,
    *,
    method: str = "robust",
    intensities: ArrayLike | None = None,
    estimate_intensities: bool = False,
    gray_weights: Sequence[float] = GRAY_WEIGHTS,
    table: LookupTable | None = None,
    chunk: int | None = None,
    residuals: bool = True,
    **options: Any,
) -> PhotometricResult:
    """Recover normals and albedo from K >= 3 images under distant lights.

    Parameters
    ----------
    images : (K, H, W) or (K, H, W, C) array, or a sequence of K images of one size
        Linear images (uint8 / uint16 are scaled to [0, 1]; floats taken as they are).
    lights : (K, 3) array, or None for ``method="hayakawa"``
        Light directions in the viewer frame (from the surface towards the light); normalised
        here (give strengths through ``intensities``).
    mask : (H, W) bool array, optional
        Object pixels; default all pixels.
    method : str
        One of :data:`METHODS`: ``"robust"`` (the default: the shadow- and highlight-aware
        estimator of :mod:`.robust`, the best of these methods on every data set tried, see the
        module docstring), ``"ls"`` (least squares: exact for Lambertian data and 10-40x
        faster), ``"shadow"``, ``"trimmed"`` (30 % / 30 % rank trimming), ``"irls"`` (an
        M-estimator by iteratively reweighted least squares, Tukey by default), ``"lookup"``,
        ``"hayakawa"``.
    intensities : (K,) or (K, C) array, optional
        Relative light intensities per channel (DiLiGenT ``light_intensities.txt``); each channel
        of image k is divided by them. Forgetting them costs 4 -> 17 deg on DiLiGenT ball.
    estimate_intensities : bool
        Estimate one relative strength per light with the normals (:mod:`.intensities`) instead
        of taking the lamps as equal; not with ``intensities``. Without either, a
        ``UserWarning`` says when the images suggest unequal lamps.
    gray_weights : sequence of C floats
        Colour-to-grey weights for the normals (default Matlab ``rgb2gray``); albedo is per channel.
    table : LookupTable
        Required for ``method="lookup"``.
    chunk : int, optional
        Pixels per block of the least-squares path (default: about 512 kB of readings).
    residuals : bool
        ``method="ls"`` only: False skips the residual pass (``residuals`` are then NaN), which
        is as costly as the solve itself with many lights.
    **options
        Method parameters: ``shadow_threshold`` (fraction of the brightest reading, default
        0.005), ``shadow_reference`` ("global": of all masked pixels, or "pixel") and
        ``saturation`` for ``"shadow"``; ``trim_low`` (0.3) and ``trim_high`` (0.3), fractions
        of the K readings, for ``"trimmed"`` / ``"irls"``; ``loss`` ("tukey", "cauchy", "l1"),
        ``tukey_c`` (in units of the MAD scale) and ``iterations`` (10) for ``"irls"``;
        ``band_low``, ``band_high``, ``darken``, ``min_band``, ``consistency`` for ``"robust"``
        (:func:`.robust.solve_robust`).

    Returns
    -------
    PhotometricResult

    Raises
    ------
    ValueError
        Fewer than 3 lights, coplanar lights (with the condition number of S^T S), images of
        different sizes, shapes that disagree, or an unknown method.

    Examples
    --------
    >>> import numpy as np
    >>> S = np.array([[0, 0, 1], [0.6, 0, 0.8], [0, 0.6, 0.8]])
    >>> n = np.array([0.0, 0.6, 0.8])
    >>> imgs = (0.5 * np.clip(S @ n, 0, None))[:, None, None] * np.ones((3, 2, 2))
    >>> r = photometric_stereo(imgs, S, method="ls")
    >>> (r.normals[0, 0].astype(float).round(6) + 0.0).tolist(), round(float(r.albedo[0, 0]), 6)
    ([0.0, 0.6, 0.8], 0.5)

    References
    ----------
    See the module docstring.
    """
    if method not in METHODS:
        raise ValueError(f'"{method}" method is invalid, it must be one of {", ".join(METHODS)}')
    stack = as_image_stack(images)
    k, h, w = stack.shape[:3]
    c = 1 if stack.ndim == 3 else stack.shape[3]
    if method == "hayakawa":
        if k < 3:
            raise ValueError(f"photometric stereo needs at least 3 lights, got {k}")
        S = np.zeros((k, 3)) if lights is None else check_lights(lights, k)
    else:
        if lights is None:
            raise ValueError(f'method "{method}" needs light directions, got None')
        S = check_lights(lights, k)
    if estimate_intensities and intensities is not None:
        raise ValueError("expected intensities or estimate_intensities=True, got both")
    if estimate_intensities and method in ("lookup", "hayakawa"):
        raise ValueError(f'estimate_intensities: expected a calibrated solver, got "{method}"')
    gw = np.asarray(gray_weights, np.float32)[:c]
    if c > 1 and gw.shape[0] != c:
        raise ValueError(f"expected {c} grey weights, got {len(gray_weights)}")
    if c > 1:
        gw = gw / gw.sum()
    gains = channel_gains(intensities, k, c, dtype_scale(stack.dtype))
    if mask is None:
        m = np.ones((h, w), bool)
    else:
        m = np.asarray(mask, bool)
        if m.shape != (h, w):
            raise ValueError(
                f"expected a mask of {w}x{h} px like the images, got {m.shape[1]}x{m.shape[0]} px"
            )
    if chunk is None:
        chunk = max(1024, (1 << 17) // k)

    full = bool(m.all())
    streamed = method == "ls" and not estimate_intensities
    if streamed and full:  # no gather: stream the stack as it lies in memory
        flags = np.zeros(h * w, np.uint8)
        albedo = np.empty((h * w, c), np.float32)
        resid = np.empty(h * w, np.float32)
        n_used = np.full(h * w, k, np.int16)
        idx_all: NDArray[np.intp] | slice = slice(0, h * w)
    else:
        flags = np.full(h * w, FLAG_OUTSIDE, np.uint8)
        albedo = np.zeros((h * w, c), np.float32)
        resid = np.zeros(h * w, np.float32)
        n_used = np.zeros(h * w, np.int16)
        idx_all = np.flatnonzero(m.ravel())
        flags[idx_all] = 0
    ambiguity = ""
    info: dict[str, Any] = {}
    strengths = None

    kernel = _ls_kernel() if streamed and c == 1 else None
    if kernel is not None and stack.dtype == np.float32 and stack.flags.c_contiguous:
        normals = (np.empty if full else np.zeros)((h * w, 3), np.float32)
        sel = None if full else np.ascontiguousarray(idx_all, np.int64)
        _ls_c(kernel, stack.reshape(k, -1), S, gains, normals, albedo.reshape(-1),
              resid if residuals else None, sel)
        if not residuals:
            resid[idx_all] = np.nan
        inside = albedo[idx_all, 0]
        fl = flags[idx_all]
        fl[inside == 0] |= FLAG_DARK
        flags[idx_all] = fl
        n_used[idx_all] = k
    elif streamed:
        # normals are written per block as contiguous rows of a (3, N) array, transposed once
        normals_t = np.zeros((3, h * w), np.float32)
        _ls_streamed(stack, S, idx_all, gains, gw, chunk, normals_t, albedo, resid, flags,
                     residuals)
        normals = np.ascontiguousarray(normals_t.T)
        n_used[idx_all] = k
    else:
        normals = np.zeros((h * w, 3), np.float32)
        # The solvers' BLAS calls are small ((K, P) x (P, 9)-sized): one BLAS thread is 2-4x
        # faster than OpenBLAS's pool on a shared 2-core machine (DiLiGenT ball, robust 1.5 ->
        # 0.45 s), and the caller's own limits are restored on exit.
        with single_threaded_blas():
            sol, S, gray, col, ambiguity, info, strengths = _solve_gathered(
                stack, S, idx_all, gains, gw, method, table, estimate_intensities, options
            )
            _finish(sol, S, gray, col, idx_all, normals, albedo, resid, flags, n_used)
    if intensities is None and not estimate_intensities and method != "hayakawa":
        msg = _check_lamps(stack, S, m, gains, gw)
        if msg is not None:
            warnings.warn(msg, UserWarning, stacklevel=2)

    shape3 = (h, w, 3)
    alb = albedo.reshape(h, w, c)
    return PhotometricResult(
        normals=normals.reshape(shape3),
        albedo=alb[..., 0] if c == 1 else alb,
        flags=flags.reshape(h, w),
        residuals=resid.reshape(h, w),
        n_used=n_used.reshape(h, w),
        method=method,
        lights=S,
        ambiguity=ambiguity,
        info=info,
        intensities=strengths,
    )


def _solve_gathered(
    stack: NDArray[Any], S: NDArray[np.float64], idx: NDArray[np.intp] | slice,
    gains: NDArray[np.float32], gw: NDArray[np.float32], method: str,
    table: LookupTable | None, estimate: bool, options: dict[str, Any],
) -> tuple[ReadingFit, NDArray[np.float64], NDArray[np.float32], NDArray[np.float32], str,
           dict[str, Any], NDArray[np.float64] | None]:
    """Gather the masked readings and run one solver on them."""
    k = stack.shape[0]
    rd = gather_readings(stack, idx, gains, gw)
    gray, col = rd.gray, rd.colour
    ambiguity = ""
    info: dict[str, Any] = {}
    strengths = None
    if method == "lookup":
        if table is None:
            raise ValueError('method "lookup" needs a LookupTable (calibrate_lookup_table), got None')
        if table.keys.shape[1] != k:
            raise ValueError(
                f"lookup table was calibrated with {table.keys.shape[1]} lights, got {k} images"
            )
        b = lookup_normals(table, gray, S)
        sol = ReadingFit(b, None, np.zeros(b.shape[0], bool))
    elif method == "hayakawa":
        S_est, b, ratio = hayakawa_factorisation(gray)
        S = S_est / np.linalg.norm(S_est, axis=1, keepdims=True)
        sol = ReadingFit(b, None, np.zeros(b.shape[0], bool))
        ambiguity = AMBIGUITY
        info["singular_value_ratio_4_1"] = ratio
    elif estimate:
        strengths, sol, its = _estimate_strengths(
            S, gray, _SOLVERS[method], saturated=rd.saturated, **options
        )
        gray = (gray / strengths[:, None]).astype(np.float32)
        col = (col / strengths[:, None, None]).astype(np.float32)
        info["intensity_iterations"] = its
    else:
        sol = _SOLVERS[method](S, gray, saturated=rd.saturated, **options)
    return sol, S, gray, col, ambiguity, info, strengths


def _check_lamps(
    stack: NDArray[Any], S: NDArray[np.float64], mask: NDArray[np.bool_],
    gains: NDArray[np.float32], gw: NDArray[np.float32],
) -> str | None:
    """The unequal-lamps warning: lamp strengths estimated (two closed-form rounds on rank-trimmed
    fits, :mod:`.intensities`) from up to 20 000 strided object pixels."""
    idx = np.flatnonzero(mask.ravel())
    if idx.size < 10 or len(S) < 5:  # 30 % / 30 % trimming needs 5 readings
        return None
    idx = idx[:: max(1, idx.size // _CHECK_PIXELS)]
    gray = gather_readings(stack, idx, gains, gw).gray
    if not np.any(gray > 0):
        return None
    with single_threaded_blas():
        e = np.ones(len(S))
        for _ in range(2):  # two closed-form rounds on the rank-trimmed inliers
            Me = (gray / e[:, None]).astype(np.float32)
            fit = solve_trimmed(S, Me)
            step = lamp_strengths_closed_form(S, Me, fit.weights)  # type: ignore[arg-type]
            e = e * (lamp_strengths_from_fit(S, Me, fit) if step is None else step)
        return unequal_lamps_message(e)


def _finish(
    sol: ReadingFit, S: NDArray[np.float64], gray: NDArray[np.float32],
    col: NDArray[np.float32], idx: NDArray[np.intp] | slice, normals: NDArray[np.float32],
    albedo: NDArray[np.float32], resid: NDArray[np.float32], flags: NDArray[np.uint8],
    n_used: NDArray[np.int16],
) -> None:
    """Turn b = rho n into normals, per-channel albedo, residuals and flags (in place)."""
    k = gray.shape[0]
    b = sol.b
    fl = np.zeros(b.shape[0], np.uint8)
    if sol.weights is not None:
        count = (sol.weights > 0).sum(axis=0)
        few = (count < 3) | sol.ill_conditioned
        fl[count < 3] |= FLAG_FEW_READINGS
        fl[sol.ill_conditioned & (count >= 3)] |= FLAG_ILL_CONDITIONED
        if few.any():  # fall back to plain least squares, flagged
            b_ls = (np.linalg.pinv(S) @ gray[:, few].astype(np.float64)).T
            b = b.copy()
            b[few] = b_ls
            W = sol.weights.copy()
            W[:, few] = 1.0
        else:
            W = sol.weights
    else:
        W = np.ones_like(gray)
        count = np.full(b.shape[0], k)
    rho = np.linalg.norm(b, axis=1)
    peak = float(np.abs(gray).max()) if gray.size else 0.0
    dark = ~(rho > 1e-9 * max(peak, 1e-30))
    fl[dark] |= FLAG_DARK
    n = np.where(dark[:, None], 0.0, b / np.maximum(rho, 1e-300)[:, None])
    shade = S @ n.T  # (K, P): n . s_k
    w64 = W.astype(np.float64)
    sw = np.maximum(w64.sum(axis=0), 1.0)
    r = (gray - shade * rho) * w64
    resid[idx] = np.sqrt((r * r).sum(axis=0) / sw)
    # Per-channel albedo given the normal: rho_c = sum w I_c (n.s) / sum w (n.s)^2.
    den = np.maximum((w64 * shade * shade).sum(axis=0), 1e-30)
    alb = np.einsum("kp,kpc->pc", w64 * shade, col) / den[:, None]
    alb[dark] = 0
    normals[idx] = n
    albedo[idx] = alb
    flags[idx] |= fl
    n_used[idx] = np.where(fl & FLAG_FEW_READINGS, k, count)


def _blas_threads() -> int:
    """How many threads the BLAS may use now (respects ``threadpoolctl`` limits), >= 1.

    The libraries are found once (``threadpool_info()`` parses the process's memory map, about
    1 ms a call); their thread counts are read on every call, so a caller's limits count.
    """
    controller = threadpool_controller()
    if controller is None:  # pragma: no cover
        return 1
    counts = [lib.num_threads for lib in controller.lib_controllers if lib.user_api == "blas"]
    return max(1, min(min(counts) if counts else 1, os.cpu_count() or 1))


#: Use the compiled least-squares kernel when it was built (tests switch it off to compare).
_USE_EXTENSION = True
_KERNEL_PIXELS = 1 << 16  # pixels per thread below which the kernel runs on one thread


def _ls_kernel() -> Any | None:
    """The compiled kernel ``camoptics.radiometry.photometric._lsc``, or ``None`` (not built at
    install, or switched off by :data:`_USE_EXTENSION`)."""
    if not _USE_EXTENSION:
        return None
    try:
        from camoptics.radiometry.photometric import _lsc
    except ImportError:
        return None
    return _lsc


def have_extension() -> bool:
    """Whether least squares on a float32 grey stack runs in the one-pass C kernel
    ``camoptics.radiometry.photometric._lsc``; without it the same solve runs in numpy blocks."""
    return _ls_kernel() is not None


def _ls_c(
    kernel: Any, flat: NDArray[np.float32], S: NDArray[np.float64], gains: NDArray[np.float32],
    normals: NDArray[np.float32], rho: NDArray[np.float32], resid: NDArray[np.float32] | None,
    idx: NDArray[np.int64] | None = None,
) -> None:
    """Least squares over a whole (K, P) float32 stack in one pass (the C kernel): ``b = S^+
    diag(g) I`` per pixel (every pixel, or the pixels ``idx`` of a mask, written in place), its
    norm and direction, and the residual ``|diag(g) I - S b| / sqrt K``.

    A (3, K) x (K, P) product is a degenerate GEMM: OpenBLAS ran it at a third of the memory
    bandwidth (512 x 512 x 96 lights: 30-55 ms), and normalising and the residual were further
    passes. The kernel reads each tile of 2048 pixels once (the residual re-reads it from the
    cache) on as many threads as the BLAS may use (one inside a batch worker), GIL released.
    """
    from camoptics.core.batch import in_worker, thread_pool

    k = flat.shape[0]
    n_pix = flat.shape[1] if idx is None else idx.size
    g = gains[:, 0].astype(np.float64)
    A = np.ascontiguousarray(np.linalg.pinv(S) * g[None, :], np.float32)
    B = np.ascontiguousarray(S, np.float32)
    wg = np.ascontiguousarray(g, np.float32)
    threads = 1 if in_worker() else max(1, min(_blas_threads(), n_pix // _KERNEL_PIXELS))
    step = -(-n_pix // threads)

    def part(p0: int) -> None:
        kernel.ls_solve(A, B, wg, flat, k, p0, min(n_pix, p0 + step), normals, rho, resid, idx)

    if n_pix == 0:
        return
    if threads == 1:
        part(0)
    else:
        list(thread_pool(threads, "camoptics-lsc").map(part, range(0, n_pix, step)))


def _ls_streamed(
    stack: NDArray[Any], S: NDArray[np.float64], idx: NDArray[np.intp] | slice,
    gains: NDArray[np.float32], gw: NDArray[np.float32], chunk: int,
    normals: NDArray[np.float32], albedo: NDArray[np.float32], resid: NDArray[np.float32],
    flags: NDArray[np.uint8], with_residuals: bool = True,
) -> None:
    # normals: (3, H * W), filled column by column
    """Least squares streamed over pixel blocks: one (3, K) pseudo-inverse, one matmul per block.

    ``idx`` is a slice (all pixels: blocks are views of the stack, nothing gathered) or the
    flat indices of the masked pixels. With one channel the intensity gains are folded into the
    pseudo-inverse (``b = S^+ diag(1/e) I``) and into the residual's weights, so a float32 stack
    is read once and never scaled.

    Threads: a (3, K) x (K, block) product is too small for a threaded BLAS (OpenBLAS's two
    threads made 512 x 512 x 96 lights 15-45x slower than one whole-stack matmul). Instead the
    blocks (about 512 kB of readings, cache-resident while the residual is formed) are handed to
    as many Python threads as the BLAS was allowed, each calling a single-threaded BLAS; numpy
    releases the GIL in both the products and the element-wise passes.
    """
    from concurrent.futures import ThreadPoolExecutor

    k = stack.shape[0]
    c = 1 if stack.ndim == 3 else stack.shape[3]
    flat = stack.reshape(k, -1, c) if stack.ndim == 4 else stack.reshape(k, -1)
    n_pix = flat.shape[1] if isinstance(idx, slice) else idx.size
    pinv = np.linalg.pinv(S)
    S32 = S.astype(np.float32)
    G = (S.T @ S).astype(np.float32)
    g1 = gains[:, 0].astype(np.float64)
    unit = bool(np.all(g1 == 1.0))
    if c == 1:
        pinv_g = (pinv * g1[None, :]).astype(np.float32)
        # r_k = g_k I_k - s_k . b = g_k (I_k - (s_k / g_k) . b)
        S_g = (S / g1[:, None]).astype(np.float32)
        w2 = (g1 * g1).astype(np.float32)
    else:
        pinv_g = pinv.astype(np.float32)

    def block(start: int) -> None:
        stop = min(start + chunk, n_pix)
        sel = slice(start, stop) if isinstance(idx, slice) else idx[start:stop]
        raw_block = flat[:, sel]
        if c == 1:
            raw = raw_block if raw_block.dtype == np.float32 else raw_block.astype(np.float32)
            b = pinv_g @ raw  # (3, P): Woodham's least squares, one matmul
            if with_residuals:
                tmp = S_g @ b
                np.subtract(raw, tmp, out=tmp)
                if not unit:
                    tmp *= np.sqrt(w2)[:, None]
        else:
            colb = raw_block.astype(np.float32) * gains[:, None, :]
            gray = np.tensordot(colb, gw, axes=([2], [0]))
            b = pinv_g @ gray
            if with_residuals:
                tmp = gray - S32 @ b
        if with_residuals:
            res_blk = np.sqrt(np.einsum("kp,kp->p", tmp, tmp) / k)
        else:
            res_blk = np.full(b.shape[1], np.nan, np.float32)
        rho = np.sqrt(np.einsum("ip,ip->p", b, b))
        dark = ~(rho > 1e-12)  # also catches NaN readings
        n = b / np.where(dark, np.float32(1), rho)
        if dark.any():
            n[:, dark] = 0
            rho[dark] = 0
            if with_residuals:  # else NaN like every pixel: no residual was formed
                res_blk[dark] = 0
            fl = flags[sel]
            fl[dark] |= FLAG_DARK
            flags[sel] = fl
        resid[sel] = res_blk
        normals[:, sel] = n
        if c == 1:
            albedo[sel, 0] = rho
        else:
            nGn = np.maximum(np.einsum("ip,ij,jp->p", n, G, n), 1e-30)
            for ch in range(c):
                StIc = S32.T @ colb[..., ch]
                albedo[sel, ch] = np.einsum("ip,ip->p", n, StIc) / nGn

    if c == 1 and isinstance(idx, slice) and not with_residuals:
        # Nothing to form per reading: one whole-stack matmul on the BLAS's own threads.
        raw = flat if flat.dtype == np.float32 else flat.astype(np.float32)
        b = pinv_g @ raw
        rho = np.sqrt(np.einsum("ip,ip->p", b, b))
        dark = ~(rho > 1e-12)
        normals[:] = b / np.where(dark, np.float32(1), rho)
        if dark.any():
            normals[:, dark] = 0
            rho[dark] = 0
            flags[dark] |= FLAG_DARK
        albedo[:, 0] = rho
        resid[:] = np.nan
        return
    starts = list(range(0, n_pix, chunk))
    workers = min(_blas_threads(), len(starts))

    def run(part: list[int]) -> None:
        for s in part:
            block(s)

    with single_threaded_blas():
        if workers <= 1:
            run(starts)
        else:  # one contiguous run of blocks per thread: no per-block hand-over
            parts = [starts[i::workers] for i in range(workers)]
            with ThreadPoolExecutor(max_workers=workers) as pool:
                list(pool.map(run, parts))


def angular_error_deg(
    normals: ArrayLike, reference: ArrayLike, mask: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Angle between two normal maps in degrees, per masked pixel (1-D array).

    The DiLiGenT metric is its mean over the object mask (Shi et al. 2019). A zero vector in
    either map (an unsolved pixel) counts as 90 deg.
    """
    a = np.asarray(normals, np.float64)
    b = np.asarray(reference, np.float64)
    if a.shape != b.shape or a.shape[-1] != 3:
        raise ValueError(
            f"expected two normal maps of one shape (..., 3), got {a.shape} and {b.shape}"
        )
    m = np.ones(a.shape[:-1], bool) if mask is None else np.asarray(mask, bool)
    x, y = a[m], b[m]
    # atan2(|x cross y|, x . y): accurate for small angles, where arccos loses digits. A zero
    # vector (no normal) counts as 90 deg, so unsolved pixels are not rewarded.
    ang = np.degrees(np.arctan2(np.linalg.norm(np.cross(x, y), axis=-1), np.sum(x * y, axis=-1)))
    zero = (np.abs(x).sum(axis=-1) == 0) | (np.abs(y).sum(axis=-1) == 0)
    return np.where(zero, 90.0, ang)
