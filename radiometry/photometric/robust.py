"""The default robust photometric-stereo estimator: a shadow-aware band of readings, widened where
the data show the material is Lambertian.

Real readings depart from ``M = rho max(0, S n)`` in ways with a sign: **highlights only
brighten, shadows only darken** (cast shadows; and real diffuse materials fall below Lambert's law
near the terminator: DiLiGenT's ball reads 9 % dark at 70 deg incidence, the RPS bunny 24 %).
The estimator uses that in two stages, every pixel at once:

1. **Shadow-aware band** (per pixel). From the current normal, readings predicted in attached
   shadow (``s . n <= 0``) and readings darker than ``1 - darken`` times their prediction (cast
   shadows) are excluded; of the rest, the darkest ``band_low`` and brightest ``band_high``
   fractions by value are trimmed (a trimmed estimator [4]_), keeping at least ``min_band`` readings
   (the trimming shrinks, in the same ratio, where fewer are lit). Least squares on the band gives
   the next normal; started from 30 % / 30 % rank trimming, repeated until the band stops changing.
2. **Lambertian re-admission** (global). The trimmed readings are *held out*: predicted from the
   band's normals, they show where the material follows Lambert's law. They are binned by
   incidence angle and by the angle between the normal and the half vector of light and view
   (10 deg x 10 deg); in a bin whose held-out readings agree with the prediction to within
   ``consistency`` (median ratio within 1 %, at least ``min_bin`` readings), the trimmed readings
   are taken back, except single outliers beyond ``outlier_scale`` robust standard deviations of
   the band's residuals. A last least squares gives the normals.

On a Lambertian material with highlights stage 2 returns every reading outside the specular lobe
(efficiency of least squares); on a real material it keeps the band where the held-out readings
show a bias. Both stages use array operations over all pixels and readings.

Assumptions: one material over the object (the albedo may vary; the departures from Lambert's law
depend on the incidence and half-vector angles only, as for an isotropic BRDF); distant lights and
an orthographic view along +z; at least ``min_band`` readings lit per pixel for the band (fewer:
all lit readings); an initial rank-trimmed normal within the basin of the band's fixed point.

Measured (mean angular error, degrees; the renders are the tests' own, means over 8 seeds):

===================================  ======  =======  ======  =====  ============
data                                 ls      trimmed  shadow  irls   **robust**
===================================  ======  =======  ======  =====  ============
DiLiGenT ball (96 lights, real)      4.18    1.91     3.19    1.96   **1.58**
RPS bunny (50 lights, broad lobes)   18.47   2.91     21.50   4.13   **2.52**
16-light vase render, cast shadows   13.2    3.1      11.2    0.44   **0.39**
10-light sphere render               12.2    2.9      7.7     1.14   **0.65**
===================================  ======  =======  ======  =====  ============

(published non-learning methods on DiLiGenT ball: Wu et al. 2010 [1]_ 2.06, Ikehata et al. 2012 [2]_
2.54, Ikehata and Aizawa 2014 3.34, Shi et al. 2014 [3]_ 1.74.) Known weakness: a rough material
with broad lobes under only 10 lights (``sigma`` 0.25 rad Torrance-Sparrow): 2.08 deg against 1.90
for ``irls``, the band keeping lobe-lifted readings.

References
----------
.. [1] L. Wu, A. Ganesh, B. Shi, Y. Matsushita, Y. Wang, Y. Ma, "Robust photometric stereo via
   low-rank matrix completion and recovery", ACCV 2010.
.. [2] S. Ikehata, D. Wipf, Y. Matsushita, K. Aizawa, "Robust photometric stereo using sparse
   regression", CVPR 2012; S. Ikehata, K. Aizawa, "Photometric stereo using constrained bivariate
   regression for general isotropic surfaces", CVPR 2014.
.. [3] B. Shi, P. Tan, Y. Matsushita, K. Ikeuchi, "Bi-polynomial modeling of low-frequency
   reflectances", IEEE TPAMI 36(6), 2014 (the half-vector / incidence parameterisation of an
   isotropic BRDF used for the bins).
.. [4] P. J. Rousseeuw, A. M. Leroy, *Robust Regression and Outlier Detection*, Wiley, 1987
   (trimmed estimators re-weighted by their own residual scale).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from camoptics.radiometry.photometric.solvers import ReadingFit, rank_trim_weights, weighted_least_squares

__all__ = ["angle_bins", "band_weights", "solve_robust"]

_VIEW = np.array([0.0, 0.0, 1.0])
_REL_STEP = 0.0025  # resolution of the held-out ratio histogram (well below the 1 % test)


def band_weights(
    M: NDArray[np.float32], use: NDArray[np.bool_], band_low: float, band_high: float,
    min_band: int,
) -> NDArray[np.bool_]:
    """Per pixel, the readings of ``use`` ranked by value between the darkest ``band_low`` and the
    brightest ``band_high`` fractions, at least ``min_band`` of them (ties at the ends are kept).
    """
    n = use.sum(axis=0)
    keep_n = np.minimum(np.maximum(np.ceil((1.0 - band_low - band_high) * n), min_band), n)
    trim = n - keep_n
    a = np.floor(trim * band_low / max(band_low + band_high, 1e-12)).astype(np.intp)
    z = (a + keep_n).astype(np.intp)
    srt = np.sort(np.where(use, M, np.inf).T, axis=1)  # (P, K)
    cols = np.arange(M.shape[1])
    k = M.shape[0]
    low = srt[cols, np.clip(a, 0, k - 1)]
    high = srt[cols, np.clip(z - 1, 0, k - 1)]
    return use & (M >= low) & (M <= high) & (n > 0)


def angle_bins(S: NDArray[np.float64], n: NDArray[np.float64], bin_deg: float) -> NDArray[np.uint8]:
    """(K, P) bin code ``i_inc * nb + i_half`` of the incidence angle and of the angle between the
    unit normals ``n`` (P, 3) and the half vectors of the lights and the view, ``bin_deg`` wide.

    The cosines are compared with the cosines of the bin edges (no arccos of every reading).
    """
    nb = int(np.ceil(90.0 / bin_deg))
    H = S + _VIEW
    H /= np.linalg.norm(H, axis=1, keepdims=True)
    n32 = n.astype(np.float32)
    # cos decreases with the angle: bin i holds cos(edge_{i+1}) < c <= cos(edge_i)
    cos_edges = np.cos(np.radians(bin_deg * np.arange(1, nb))).astype(np.float32)[::-1]
    bi = nb - 1 - np.searchsorted(cos_edges, S.astype(np.float32) @ n32.T, side="left")
    bh = nb - 1 - np.searchsorted(cos_edges, H.astype(np.float32) @ n32.T, side="left")
    return (bi * nb + bh).astype(np.uint8)


def solve_robust(
    S: NDArray[np.float64], M: NDArray[np.float32], *,
    saturated: NDArray[np.bool_] | None = None, band_low: float = 0.2, band_high: float = 0.4,
    darken: float = 0.2, min_band: int = 6, iterations: int = 6, bin_deg: float = 10.0,
    consistency: float = 0.01, min_bin: int = 30, outlier_scale: float = 5.0,
    chunk: int = 65536, **_: Any,
) -> ReadingFit:
    """The default robust estimator (see the module docstring).

    Parameters
    ----------
    S : (K, 3) unit light directions.
    M : (K, P) readings under unit lights (:mod:`.readings`).
    saturated : (K, P) bool, optional
        Readings the sensor clipped: never used.
    band_low, band_high : float
        Fractions of the lit readings trimmed from the dark and bright ends (stage 1).
    darken : float
        A reading below ``(1 - darken)`` times its prediction is in a cast shadow (excluded).
    min_band : int
        Least number of readings kept in a pixel's band.
    iterations : int
        Most band updates.
    bin_deg, consistency, min_bin : float, float, int
        Stage 2: bin width (degrees), the largest ``|median ratio - 1|`` of a trusted bin, and
        the least number of held-out readings in one.
    outlier_scale : float
        Stage 2 takes no reading whose residual exceeds this many robust standard deviations of
        the band's residuals (1.4826 x their median absolute value over the object).
    chunk : int
        Pixels per block (memory stays ~ K x chunk).
    """
    k, p = M.shape
    valid = M > 0
    if saturated is not None:
        valid &= ~saturated
    b = np.zeros((p, 3))
    kept = np.zeros((k, p), bool)
    bad = np.zeros(p, bool)
    # Stage 1, per pixel block.
    for start in range(0, p, chunk):
        sl = slice(start, min(start + chunk, p))
        Mc, vc = M[:, sl], valid[:, sl]
        W = rank_trim_weights(Mc, 0.3, 0.3) * vc
        bc, badc = weighted_least_squares(S, Mc, W)
        keep = W > 0
        for _it in range(iterations):  # `_` is the **kwargs
            pred = (S @ bc.T).astype(np.float32)
            lit = vc & (pred > 0) & (Mc >= (1.0 - darken) * pred)
            new = band_weights(Mc, lit, band_low, band_high, min_band)
            few = new.sum(axis=0) < 3
            new[:, few] = keep[:, few]
            if np.array_equal(new, keep):
                break
            keep = new
            bc, badc = weighted_least_squares(S, Mc, keep.astype(np.float32))
        b[sl], kept[:, sl], bad[sl] = bc, keep, badc
    # Stage 2: which trimmed readings follow Lambert's law, judged from all held-out readings.
    nb = int(np.ceil(90.0 / bin_deg))
    n_rel = int(np.ceil(2.0 / _REL_STEP)) + 1  # ratios 1 - darken ... beyond, clipped
    hist: NDArray[np.int64] = np.zeros(nb * nb * n_rel, np.int64)
    stride = max(1, p // 20000)
    resid_sample = []
    codes = np.zeros((k, p), np.uint8)
    for start in range(0, p, chunk):
        sl = slice(start, min(start + chunk, p))
        Mc, vc, kc, bc = M[:, sl], valid[:, sl], kept[:, sl], b[sl]
        rho = np.linalg.norm(bc, axis=1)
        n = bc / np.maximum(rho, 1e-300)[:, None]
        pred = (S @ bc.T).astype(np.float32)
        held = vc & ~kc & (pred > 0) & (Mc >= (1.0 - darken) * pred)
        codes[:, sl] = angle_bins(S, n, bin_deg)
        code = codes[:, sl][held].astype(np.intp)
        rel = Mc[held] / pred[held]
        q = np.clip(np.round((rel - (1.0 - darken)) / _REL_STEP), 0, n_rel - 1).astype(np.intp)
        hist += np.bincount(code * n_rel + q, minlength=hist.size)
        sub = slice(None, None, stride)
        resid_sample.append(np.abs(Mc[:, sub] - pred[:, sub])[kc[:, sub]])
    hist = hist.reshape(nb * nb, n_rel)
    count = hist.sum(axis=1)
    cum = np.cumsum(hist, axis=1)
    med_idx = np.argmax(cum >= (count[:, None] + 1) // 2, axis=1)
    med = (1.0 - darken) + med_idx * _REL_STEP
    trusted = (count >= min_bin) & (np.abs(med - 1.0) < consistency)
    res = np.concatenate(resid_sample) if resid_sample else np.zeros(0)
    sigma = 1.4826 * float(np.median(res)) if res.size else 0.0
    W_all = np.zeros((k, p), np.float32)
    for start in range(0, p, chunk):
        sl = slice(start, min(start + chunk, p))
        Mc, vc, kc, bc = M[:, sl], valid[:, sl], kept[:, sl], b[sl]
        pred = (S @ bc.T).astype(np.float32)
        held = vc & ~kc & (pred > 0) & (Mc >= (1.0 - darken) * pred)
        add = held & trusted[codes[:, sl]]
        if sigma > 0:
            add &= np.abs(Mc - pred) < outlier_scale * sigma
        Wc = (kc | add).astype(np.float32)
        if add.any():
            bc, badc = weighted_least_squares(S, Mc, Wc)
            b[sl], bad[sl] = bc, badc
        W_all[:, sl] = Wc
    return ReadingFit(b, W_all, bad)
