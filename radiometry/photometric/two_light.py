"""Photometric stereo from two images (K = 2), with integrability choosing between the two
solutions.

Woodham's [1]_ eqs. 23-24: two readings give two equations ``R_a(p, q) = alpha``, ``R_b(p, q) =
beta``; for a Lambertian surface of known albedo ``rho`` they are ``n . s_1 = I_1 / rho`` and
``n . s_2 = I_2 / rho``. Writing ``n = a s_1 + b s_2 + c u`` with ``u = s_1 x s_2 / |s_1 x s_2|``,

    [a, b] = G^-1 [I_1, I_2] / rho,  G = [[1, s_1.s_2], [s_1.s_2, 1]],
    c = +-sqrt(1 - [a, b] . [I_1, I_2] / rho):

two solutions, mirror images in the plane of the two lights (the intersections of the two
iso-brightness conics; Woodham: "there may be more than one solution"). Where only one faces the
viewer (``n_z > 0``) the solution is unique. Elsewhere the image splits into regions separated by
the curve ``c = 0`` (normals in the plane of the lights, where both solutions meet); inside a
region the true solution keeps the sign of ``c``, and of the two sign choices the one whose
gradient field ``(p, q)`` is integrable (zero curl, ``p_y = q_x``: it is the gradient of a
surface, the constraint of Frankot and Chellappa [2]_) is taken. A region where both choices are
about equally integrable (a plane, whose mirror image is a plane too) is reported as ambiguous.

Albedo: given, or estimated as the largest ``rho_min = sqrt([I_1, I_2] G^-1 [I_1, I_2]^T)``
(the least albedo that gives a real solution), which a smooth object attains where its normal
lies in the plane of the lights (the 99.5th percentile, against noise).

Limits (measured on noise-free 96 px renders): sphere 0.36 deg mean (two regions, both decided);
vase under lights (0.4, 0.1, 0.9) / (-0.3, 0.35, 0.88) 0.44 deg, but under (0.5, 0, 0.85) /
(0, 0.5, 0.85) one region takes the mirror solution (9.4 deg). With 0.3 % noise the estimated
albedo rises 0.9 %, ``|c|`` no longer falls below ``separation`` along the fold, the regions merge
and half the object takes the wrong sign (15-20 deg): two-image photometric stereo needs
noise-free data and a known albedo, as Woodham's "additional information, such as a third
image, may be needed" warns.

References
----------
.. [1] R. J. Woodham, "Photometric method for determining shape from shading", in *Image
   Understanding 1984*, section 4, eqs. 23-24 and Figure 16.
.. [2] R. T. Frankot, R. Chellappa, "A method for enforcing integrability in shape from shading
   algorithms", IEEE TPAMI 10(4), 1988 (integrability as the constraint that picks a surface).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.radiometry.photometric.readings import (
    GRAY_WEIGHTS,
    as_image_stack,
    channel_gains,
    check_lights,
    dtype_scale,
    gather_readings,
)

__all__ = ["TwoLightResult", "two_light_stereo"]


@dataclass(frozen=True)
class TwoLightResult:
    """Normals from two images.

    Attributes
    ----------
    normals : (H, W, 3) float32 unit normals (viewer frame), 0 outside the mask.
    albedo : float
        The albedo used (given or estimated), in intensity-normalised image units.
    unique : (H, W) bool
        Pixels where only one solution faces the viewer (or both coincide).
    by_integrability : (H, W) bool
        Pixels whose solution was chosen by the integrability of their region.
    ambiguous : (H, W) bool
        Pixels of regions where integrability could not tell the two solutions apart.
    no_solution : (H, W) bool
        Pixels brighter than the albedo allows (clipped onto the plane of the lights).
    info : dict
        ``regions`` (count), per-region curl energies ``curl_chosen`` / ``curl_other``.
    """

    normals: NDArray[np.float32]
    albedo: float
    unique: NDArray[np.bool_]
    by_integrability: NDArray[np.bool_]
    ambiguous: NDArray[np.bool_]
    no_solution: NDArray[np.bool_]
    info: dict[str, Any] = field(default_factory=dict)


def _curl_cells(n: NDArray[np.float64], ok: NDArray[np.bool_]) -> tuple[NDArray[np.float64],
                                                                           NDArray[np.bool_]]:
    """Discrete curl ``p_y - q_x`` of the gradient of normals on 2x2 cells (trapezoid), and the
    cells whose four pixels are all ``ok``."""
    nz = np.maximum(n[..., 2], 1e-3)
    p, q = -n[..., 0] / nz, -n[..., 1] / nz
    # y is up, rows go down: p_y ~ p(row) - p(row + 1)
    py = 0.5 * ((p[:-1, :-1] - p[1:, :-1]) + (p[:-1, 1:] - p[1:, 1:]))
    qx = 0.5 * ((q[:-1, 1:] - q[:-1, :-1]) + (q[1:, 1:] - q[1:, :-1]))
    cells = ok[:-1, :-1] & ok[1:, :-1] & ok[:-1, 1:] & ok[1:, 1:]
    return py - qx, cells


def two_light_stereo(
    images: ArrayLike, lights: ArrayLike, mask: ArrayLike | None = None, *,
    albedo: float | None = None, intensities: ArrayLike | None = None,
    gray_weights: tuple[float, ...] = GRAY_WEIGHTS, separation: float = 0.1,
    smooth: float = 1.5, decisive: float = 2.0,
) -> TwoLightResult:
    """Normals of a Lambertian surface of uniform albedo from two images (module docstring).

    Parameters
    ----------
    images : (2, H, W) or (2, H, W, C)
        The two linear images.
    lights : (2, 3)
        Their (non-parallel) light directions, viewer frame.
    mask : (H, W) bool, optional
        The object.
    albedo : float, optional
        Albedo x intensity in image units (0-1 of full scale); default estimated.
    intensities : (2,) or (2, C), optional
        Relative light intensities.
    separation : float
        Pixels with ``|c| < separation`` (the two solutions within 11 deg) count as the
        boundary between regions (both solutions nearly agree there).
    smooth : float
        Gaussian smoothing (pixels) of ``|c|`` before it is thresholded.
    decisive : float
        A region is decided when one sign's median ``|curl|`` is at least this factor below the
        other's.

    Returns
    -------
    TwoLightResult
    """
    from scipy.ndimage import gaussian_filter, label

    stack = as_image_stack(images)
    k, h, w = stack.shape[:3]
    if k != 2:
        raise ValueError(f"expected 2 images for two-light photometric stereo, got {k}")
    S = check_lights(lights, 2, minimum=2)
    s12 = float(S[0] @ S[1])
    if abs(s12) > 1 - 1e-9:
        raise ValueError("expected two lights in different directions, got parallel lights")
    c = 1 if stack.ndim == 3 else stack.shape[3]
    gw = np.asarray(gray_weights, np.float32)[:c]
    gw = gw / gw.sum()
    m = np.ones((h, w), bool) if mask is None else np.asarray(mask, bool)
    if m.shape != (h, w):
        raise ValueError(f"expected a mask of shape {(h, w)}, got {m.shape}")
    idx = np.flatnonzero(m)
    rd = gather_readings(stack, idx, channel_gains(intensities, 2, c, dtype_scale(stack.dtype)),
                         gw).gray.astype(np.float64)  # (2, P)
    G_inv = np.linalg.inv(np.array([[1.0, s12], [s12, 1.0]]))
    quad = np.einsum("ip,ij,jp->p", rd, G_inv, rd)  # rho_min^2
    if albedo is None:
        albedo = float(np.sqrt(np.percentile(np.maximum(quad, 0), 99.5)))
    if not albedo > 0:
        raise ValueError(f"albedo: expected a positive albedo, got {albedo}")
    ab = (G_inv @ rd) / albedo
    c2 = 1.0 - quad / albedo**2
    no_sol = c2 < 0
    cval = np.sqrt(np.maximum(c2, 0.0))
    u = np.cross(S[0], S[1])
    u /= np.linalg.norm(u)
    base = ab[0][:, None] * S[0] + ab[1][:, None] * S[1]  # (P, 3)
    n_plus = base + cval[:, None] * u
    n_minus = base - cval[:, None] * u
    full_p = np.zeros((h * w, 3))
    full_m = np.zeros((h * w, 3))
    full_p[idx], full_m[idx] = n_plus, n_minus
    full_p = full_p.reshape(h, w, 3)
    full_m = full_m.reshape(h, w, 3)
    cmap = np.zeros(h * w)
    cmap[idx] = cval
    # |c| smoothed (normalised within the mask) before it separates the regions: noise near
    # c = 0, where c = sqrt(...) is steep, would otherwise bridge two regions.
    wsum = gaussian_filter(m.astype(np.float64), smooth)
    cmap = np.where(m, gaussian_filter(cmap.reshape(h, w) * m, smooth) / np.maximum(wsum, 1e-12),
                    0.0)
    vis_p = full_p[..., 2] > 0
    vis_m = full_m[..., 2] > 0
    # +1: the plus solution, -1: minus, 0: undecided yet
    choice = np.zeros((h, w), np.int8)
    near = m & (cmap < separation)
    choice[near] = 1  # both solutions (nearly) agree
    only_p = m & ~near & vis_p & ~vis_m
    only_m = m & ~near & vis_m & ~vis_p
    choice[only_p] = 1
    choice[only_m] = -1
    unique = near | only_p | only_m
    open_ = m & (choice == 0)
    regions, count = label(open_)
    by_int = np.zeros((h, w), bool)
    ambiguous = np.zeros((h, w), bool)
    curl_chosen, curl_other = [], []
    for r in range(1, count + 1):  # one test per region (a handful)
        reg = regions == r
        energies = []
        for sign in (1, -1):
            trial = np.where(choice[..., None] == 1, full_p, np.where(choice[..., None] == -1,
                             full_m, 0.0))
            trial = np.where(reg[..., None], full_p if sign == 1 else full_m, trial)
            curl, cells = _curl_cells(trial, m & ((choice != 0) | reg))
            touch = reg[:-1, :-1] | reg[1:, :-1] | reg[:-1, 1:] | reg[1:, 1:]
            sel = cells & touch
            # The median |curl| of the region's cells: finite differences of p = -n_x / n_z blow
            # up at a few cells near the occluding contour, which would dominate a mean.
            energies.append(float(np.median(np.abs(curl[sel]))) if sel.any() else 0.0)
        best = 0 if energies[0] <= energies[1] else 1
        choice[reg] = 1 if best == 0 else -1
        lo, hi = sorted(energies)
        curl_chosen.append(lo)
        curl_other.append(hi)
        if hi >= decisive * max(lo, 1e-300) and hi > 0:
            by_int |= reg
        else:
            ambiguous |= reg
    normals = np.where(choice[..., None] == -1, full_m, full_p)
    normals = normals / np.maximum(np.linalg.norm(normals, axis=-1, keepdims=True), 1e-12)
    normals[~m] = 0.0
    ns = np.zeros(h * w, bool)
    ns[idx] = no_sol
    return TwoLightResult(
        normals.astype(np.float32), float(albedo), unique, by_int, ambiguous, ns.reshape(h, w),
        {"regions": int(count), "curl_chosen": curl_chosen, "curl_other": curl_other},
    )
