"""The single-camera bundle adjustment behind :func:`camoptics.calibration.intrinsics.calibrate`: every lens
model (OpenCV's pinhole family, Kannala-Brandt, the splined stereographic model), a Gaussian prior
on the distortion terms (regularisation), and the board's deformation, on scipy's sparse least
squares.

OpenCV's ``calibrateCamera`` / ``fisheye.calibrate`` find the starting point; this solve
(Marquardt's damped normal equations [4]_ on sparse Jacobians) then minimises::

    sum_i |q_i - project(theta, T_i, P_i(w))|^2  +  sum_j (sigma (L theta - b)_j)^2

over the intrinsics ``theta``, the board poses ``T_i`` and the board warp ``w``, where ``sigma``
is the observation noise per coordinate (pixels). The second sum is the negative log of a
Gaussian prior ``L theta - b ~ N(0, I)`` scaled to the data term (both are ``-2 sigma^2 log p``),
so the solution is the posterior mode [2]_, and
:func:`camoptics.calibration.uncertainty.parameter_covariance` with the same prior gives its
posterior covariance (the spread *and* the bias the prior can introduce, on average over lenses the
prior describes).

The priors (:func:`distortion_prior`):

- **pinhole and fisheye models**: each distortion coefficient ``~ N(0, s^2)`` (mrcal [1]_
  regularises the same terms, each in its own unit; its rational denominator terms ``k4..k6``
  five times harder); the principal point ``~ N(image centre, (0.1 W)^2)`` (mrcal's "centre
  pixel" term);
- **the splined model**: each control value's radial and tangential parts (mrcal's directional
  regularisation: tangential ten times harder, which removes curl from the correction field), a
  smoothness penalty on the second differences of the control grid along x and y (a discrete
  thin-plate energy [3]_: in data-free regions the field continues as a plane instead of wiggling),
  and the same principal-point term. Both the magnitude and the smoothness terms are centred on
  the parametric fit the solve starts from (``spline_center``; mrcal centres them on zero, the
  plain stereographic projection). Measured on the real sets, cross-validation of two halves of
  the views (even / odd), default 12 x 9 knots: on the dyfcalid fisheye (1280 x 1024, ~180 deg)
  the zero-centred prior ends at RMS 0.909 px with 101 outliers and halves 42 px apart inside
  the data (10x their predicted sigma); centred, RMS 0.251 px (fisheye model: 0.256), no
  outliers, halves 1.85 px apart (median inside 95 % of the image circle; p95 5.8, max 21 px;
  1.5x the predicted sigma), against the fisheye model's 0.79 px (p95 4.3, max 9.9): ten images
  do not pin down 216 control values as well as the four terms of a model that fits the lens.
  On left*.jpg the halves differ by at most 3.55 px at the corners (opencv5 with its default
  prior: 4.18 px, without: 7.9 px; centred on OpenCV's unregularised opencv5 fit instead of the
  regularised one the spline gave 5.4 px). mrcal 2.2's own splined model, same knots and
  fov_x_deg, on the same corners and halves: 21.3 px at a corner of left*.jpg (its OPENCV5:
  6.05 px) and 3.2 px median inside the fisheye's data (1.3 px with 12 x 12 knots).
  The smoothness 1-sigma is 0.005 (0.01 gave the same on dyfcalid, 1.1 sigma,
  but 8.3 px at a corner of left*.jpg; 0.02: 11.3 px; centring only the magnitude or only the
  smoothness term: 25 and 17 px inside the dyfcalid data). Stiffer priors bring the fisheye's
  halves to the fisheye model's (smoothness 0.001: 1.31 px; 0.0002 with a magnitude 1-sigma of
  0.01: 0.77 px, left*.jpg 3.29 px) but leave the reported uncertainty too small on renders of
  a Kannala-Brandt fisheye (within 3 sigma at 92-94 % of the in-data grid, three seeds, against
  97-98 % at the default) and make one of the three 29 % worse than the default: not adopted.
  The 12 x 9 knots of the fisheye span fov_x_deg = 233 (the vertical field sets the spacing), so
  the starting spline reproduces the fisheye fit only to 0.15 px (median at the corners; 12 x 12
  knots: 0.02 px). The spline's own posterior
  covariance is then over-confident on the fisheye (the halves' difference within 3 predicted
  sigma at 80 % of the in-data grid inside 95 % of the image circle, median ratio 1.6; at 0.8 of
  the circle's radius on the diagonals up to 5 sigma), honest on left*.jpg (100 %, 1.24). The
  reported uncertainty (:func:`camoptics.calibration.uncertainty.covariance_with_model_error`)
  loosens both smoothness 1-sigmas :data:`SPLINE_UNCERTAINTY_FACTOR` = 3 times and adds the
  squared shift to that solution: dyfcalid 98 %, median ratio 0.82; left*.jpg 100 %, 0.85
  (5x: 100 %, 0.49 and 0.35, twice too wide); with the centre's own covariance added (the
  centre is the initial parametric fit, an estimate; ``uncertainty._with_uncertain_center``)
  98.5 %, 0.81 and 100 %, 0.80. Re-checked against the truth of renders (projected corners,
  0.15 px noise; tests/calibration/test_splined.py's lenses): a Kannala-Brandt fisheye, 10 views,
  seeds 0-2, within 3 reported sigma at 95.8 / 95.5 / 96.4 % of the in-data grid with the factor
  1, 96.9 / 96.5 / 97.6 % with 2, 97.4 / 96.7 / 98.8 % with 3, 98.3 / 97.4 / 99.8 % with 5; a
  left-like opencv8 lens, 12 views, seeds 0-2: 100 % with every factor (median error / sigma
  0.43 / 0.40 / 1.09 at 1, 0.27 / 0.25 / 0.78 at 3). The renders alone would allow 1-2; the real
  fisheye's own posterior (80 %) needs the 3. Beyond the observed field the fisheye renders are not covered
  (87-90 % of the image circle's grid with a finite sigma, 10 % without one): the prior's centre
  stops following the parametric fit at the largest observed field angle, and 70-85 deg off axis
  that alone is up to 65 px off the lens.

How mrcal scales its regularisation (``mrcal.c``, ``optimizer_callback``): on its master after
2.5.2 (the commit "Reworked regularization", June 2026), a fixed penalty, residual ``0.1 k_j`` per
distortion coefficient (``nominal_pixel_error / nominal_err`` with 0.1 px and 1), five times harder
for the rational denominator, ``0.1 (c - c_centre) / (0.1 W)`` for the principal point, against
data residuals in pixels. As a prior that is ``k_j ~ N(0, (10 sigma)^2)`` with ``sigma`` the corner
noise: the cleaner the corners, the tighter the prior (0.2 at the 0.02 px of clean renders, 1-2 on
real sets). In the releases 2.2 to 2.5.2 (the 2.2 of issue 19's "8.4 px", the 2.5 of its
uncertainty comparison) the penalty was sized to 0.5 % of the expected data cost, split between the
distortion and the centre terms: residual ``s k_j`` with ``s^2 = N_meas 0.005 / 2 / (N_d 2^2)``,
i.e. ``k_j ~ N(0, (40 sigma sqrt(N_d / N_meas))^2)`` and the principal point ``~ N(centre, (500
sigma sqrt(800 / N_meas))^2)`` px, a penalty that grows with the data as the data's own weight does
(1-sigma 0.05 and 7.9 px for 12 views of 54 corners at 0.02 px). Neither version scales with the
focal length or the observed field, nor penalises the higher radial orders harder: every numerator
coefficient, tangential and thin-prism term gets the same weight, the denominator ``k4..k6`` five
times more. mrcal's uncertainty then propagates only the corner noise (the sandwich ``(J^T J)^-1
J_obs^T J_obs (J^T J)^-1``, ``mrcal.projection_uncertainty``), not the bias the penalty brings.
Here the prior is a prior on the lens, the same whatever the noise, ``k_j ~ N(0, s^2)`` with ``s
=`` :data:`DISTORTION_PRIOR_SIGMA` = 0.1, and the reported uncertainty is the mean square error of
the estimate under a weak prior ``N(0, 0.5^2)`` (:data:`UNCERTAINTY_PRIOR_SIGMA`;
:func:`camoptics.calibration.uncertainty.covariance_with_model_error`): that posterior's covariance
plus the squared shift between its solution and the reported one, so the shrinkage is part of the
error bars.

Measured (``calibrate`` defaults otherwise). Renders of :mod:`camoptics.calibration.synthetic` made
for the measurement (12 views of a 9x6 20 mm board, SB corners, blur 0.7 px, noise 1 grey level,
vignetting 0.25): true projection error at the worst point of a 16 x 12 grid over the image,
after the mean-frames mapping, median / max over the seeds, px. "Exact" re-solves the same poses
from the exact projections plus 0.02 px i.i.d. noise (the detector's measured error on these
renders: RMS 0.020 px per coordinate, mean 0.0005 px), which separates the detector from the
model's extrapolation: the two agree in size, so the failures are extrapolation, not detection.

=====================================  ==========  ==========  ==========  ==========  ==========  ==========
set (lens)                             no prior    s 0.05      s 0.1       s 0.25      s 0.5       mrcal-like
=====================================  ==========  ==========  ==========  ==========  ==========  ==========
centre 60 %, 6 seeds, k3 -0.01         24 / 334    1.9 / 4.1   3.6 / 10    5.2 / 17    8.3 / 31    5.1 / 16
the same poses, exact corners          10 / 187    5.2 / 13    2.2 / 13    4.0 / 14    7.4 / 22    3.1 / 14
centre 60 %, 6 seeds, k3 0.25          39 / 44     41 / 47     39 / 46     35 / 55     32 / 82     33 / 52
the same poses, exact corners          47 / 57     47 / 57     47 / 58     50 / 63     50 / 74     49 / 60
centre 60 %, 6 seeds, k3 0             19 / 321    1.9 / 5.2   2.4 / 8.2   4.8 / 13    8.9 / 29    4.7 / 13
the same poses, exact corners          7.1 / 132   4.4 / 12    1.8 / 11    3.6 / 12    5.8 / 20    2.8 / 12
spread over the image, 3 seeds, -0.01  1.6 / 3.9   1.7 / 2.8   1.6 / 3.3   1.6 / 3.8   1.6 / 3.9
spread, k3 0.25                        0.8 / 1.4   3.2 / 11    1.4 / 4.5   0.9 / 2.0   0.8 / 1.6
spread, k3 0                           3.6 / 5.1   0.3 / 0.3   1.8 / 2.1   3.2 / 4.3   3.5 / 4.9
=====================================  ==========  ==========  ==========  ==========  ==========  ==========

("no prior" is the old default, which fixes k3 at 0 when the boards cover under 25 % of the
image and leaves it free above: the 300 px failures are sets at 25-26 %. "mrcal-like" is
``N(0, (10 sigma)^2)``.) The focal length of the spread renders is within 0.025 % of the truth
with every setting. Real sets, K-fold (10 folds over views) cross-validated RMS on held-out views
(px): left*.jpg 0.1806 / 0.1804 / 0.1804 / 0.1805 / 0.1806, right*.jpg 0.1879 / 0.1878 /
0.1878 / 0.1879 / 0.1879, ChArUco videos cam_0 0.1493 / 0.1495 / 0.1494 / 0.2426 / 0.2426 (one
held-out view beyond the others' field: a free k3 extrapolates to it 1.76 px off), cam_1 0.1661 /
0.1663 / 0.1662 / - / 0.1661, cam_2 0.1792 / 0.1788 / 0.1788 / - / 0.1791, cam_3 0.1809 / 0.1823
/ 0.1817 / - / 0.1810, the dyfcalid fisheye 0.2825 with every setting.

No setting is the best or within 5 % of the best on every set: a prior centred on zero helps
every lens whose higher terms are small and costs the lens whose k3 is large (0.25 here, as
OpenCV's fit of left*.jpg's tutorial corners), most where the data are good enough to see it.
``s = 0.1`` is the default: it never fails by hundreds of pixels, is within 1 % of the best on
every real set (0.4 % on cam_3), and its worst loss (a factor 6 on the spread k3 = 0 renders,
1.8 against 0.3 px; a factor 1.75 on the spread k3 = 0.25 ones) is smaller than the worst loss
of the others (no prior: 13x; 0.05: 4-8x; 0.25: 11x). The 5 px line of issue 19 ("true error <=
5 px everywhere on centre-only renders") is met by ``s = 0.1`` on 4 of 6 seeds of the k3 = -0.01
lens and 5 of 6 of the k3 = 0 lens; on the k3 = 0.25 lens by nothing (mrcal 2.2's defaults:
28-47 px): with boards in the central 60 % the data determine k3 to +-0.145 even from exact
corners (12 noise draws: z-scores of mean 0.19, spread 0.98), which is +-40 px at the corners.
The reported uncertainty covers the truth within 3 sigma at >= 95 % of the grid on every
centre-only set above (exact and detected corners, 36 sets, 95-100 %), where the estimate's own
posterior covariance covers 62-100 % on the k3 = 0.25 lens. Re-measured for the k3 = -0.01
lens (seeds 1-6, detected corners): worst point 4.29 / 1.20 / 0.32 / 10.0 / 8.52 / 2.95 px,
the reported 3-sigma covering 100 % of the grid on all six (no prior: 4.8 / 43 / 2.3 / 289 /
334 / 5.5 px, 66-100 %), fx within 0.025 %.

Sixteen seeds and two more lenses (detected corners, the renders above; the boards reach 33-40 % of
the half-diagonal at the 99th percentile of the corners' radius, the spread renders 57-66 %,
left*.jpg 68 %): worst point of the grid, px, the largest over the seeds and (in brackets) how many
exceed 5 px; the worst point after mrcal's best rotation over the central disc
(:func:`camoptics.calibration.crossval.projection_diff`) is within 0.1 px of these (s 0.1).
"Field-scaled" tightens k2 and k3 as ``s (rho / 0.55)^5`` and ``s (rho / 0.55)^7`` below ``rho =
0.55`` (``rho`` that radius over the half-diagonal: each term's 1-sigma displacement at the edge of
the data held at what ``s`` gives at 0.55), centred on zero or on the continuation of the
one-parameter division model [5]_ ``k2 = k1^2, k3 = -k1^3`` (k1 of the true lens); "mrcal 2.2" (to
2.5.2) and "master" are the two scalings above at 0.02 px (master with our centre term).

==========================  ========  =========  =========  =========  =========  =========  ==========
set (k1, k2, k3), seeds     s 0.1     k2, k3     all 0.05   mrcal 2.2  master     field,     field,
                                      at 0.05                                     zero       division
==========================  ========  =========  =========  =========  =========  =========  ==========
centre, sample lens, 16     10.0 (4)  7.9 (4)    8.5 (5)    8.6 (5)    15.0 (4)   12.0 (16)  2.3 (0)
centre, -0.28 0.09 0, 8     8.8 (3)   8.0 (1)    8.9 (1)    8.9 (2)    13.6 (3)   12.2 (8)   1.4 (0)
centre, -0.28 0 0, 6        13.6 (3)  9.0 (3)    8.1 (1)    8.0 (1)    18.5 (4)   1.6 (0)    17.6 (6)
centre, -0.12 0.03 0, 6     3.4 (0)   2.9 (0)    3.1 (0)    3.1 (0)    4.8 (0)    3.1 (0)    1.8 (0)
spread, k3 0.25, 6          4.5 (0)   11.2 (2)   11.0 (2)   11.1 (2)   2.3 (0)    4.5 (0)    4.6 (0)
==========================  ========  =========  =========  =========  =========  =========  ==========

The failing sets fail through k2 (the r^5 term): the estimate's k2 is 0.035-0.061 off the truth on
each of them, the principal point within 1.1 px (a centre prior of 0.02 W moves no figure of seeds
1-6 by more than 0.01 px), p1 and p2 within 3e-4, and holding k3 alone at ``N(0, 0.01^2)`` only
moves seed 4 from 10.0 to 8.0 px. No prior that does not know the lens reaches the 5 px line on all
of these: a prior at the right k2 does (the division-centred one on the two lenses with k2 = 0.09,
the zero-centred one on the lens with k2 = 0) and costs 12-18 px on the other, because the
centre-only corners do not see k2: with it held at 0, the sample lens refits its exact corners (no
noise) to 0.0012-0.0018 px RMS, a tenth of the detector's noise, and projects 12.5-12.8 px from the
truth at the worst grid point (seeds 1-6; tests/calibration/test_solver.py). Any estimate from such
corners is >= 6.3 px off on one of the two lenses; the halfway prior (division centre halved,
field-scaled) is 9.4 px at worst. ``s = 0.05`` (and mrcal 2.2's 0.05 at these renders' noise) is
within 5 px on the first six seeds of the sample lens (4.1 px) but not on seeds 7-16 (8.1 / 5.2 /
8.0 / 8.1 / 8.5 px on seeds 7, 10, 12, 15, 16) and puts 11 px of bias into well-spread views of the
k3 = 0.25 lens (0.1: 4.5 px; no prior: 1.4 px): a loss where the data are good is worse than one
where they are missing, so 0.1 stays. Its reported 3-sigma covers the truth at >= 99 % of the grid
on 34 of the 36 centre-only sets of the small-k3 lenses and at 77 % on seed 8 of the two lenses
with k2 = 0.09: there the detector's corner errors are correlated (fx 0.10 % off with every prior,
inside the data 3.5 sigma); the same poses with the exact corners plus i.i.d. 0.02 px noise: fx
0.014 % off, 100 % covered. The default applies to the pinhole family only: these measurements say
nothing about Kannala-Brandt's k1..k4, and the fisheye model is solved without a prior unless
``calibrate(regularization=<1-sigma>)`` asks for one.

The board warp is mrcal's two-parameter flex: the board's z in its own frame is
``w_x 4 x_r (1 - x_r) + w_y 4 y_r (1 - y_r)`` with ``x_r, y_r`` in ``[0, 1]`` across the outer
points, so ``w`` is the deflection at the centre in metres.

References
----------
.. [1] D. Kogan, mrcal documentation, "Formulation" (formulation.html: the regularisation terms,
   "calobject_warp" board deformation) and ``mrcal.c`` (``optimizer_callback``: the distortion,
   spline and centre-pixel regularisation; the parabolic board flex).
.. [2] A. Tarantola, *Inverse Problem Theory*, SIAM, 2005, sec. 3.2 (least squares with a Gaussian
   prior; the posterior covariance ``(J^T C_d^-1 J + C_m^-1)^-1``).
.. [3] G. Wahba, *Spline Models for Observational Data*, SIAM, 1990, chapter 2 (the second-
   derivative roughness penalty).
.. [4] D. W. Marquardt, "An algorithm for least-squares estimation of nonlinear parameters",
   J. SIAM 11(2), 1963 (the damped normal equations of :func:`refine`; Jacobians are
   ``scipy.sparse`` matrices).
.. [5] A. W. Fitzgibbon, "Simultaneous linear estimation of multiple view geometry and lens
   distortion", CVPR 2001 (the one-parameter division model).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.calibration.models import CameraModel
from camoptics.core.batch import single_threaded_blas

__all__ = [
    "DISTORTION_PRIOR_SIGMA",
    "SPLINE_UNCERTAINTY_FACTOR",
    "UNCERTAINTY_PRIOR_SIGMA",
    "Prior",
    "RefineResult",
    "board_extent",
    "distortion_prior",
    "refine",
    "warp_basis",
    "warped",
]

#: Prior 1-sigma of each distortion coefficient in the solve (dimensionless; see
#: :func:`distortion_prior` and the measurements in the module docstring).
DISTORTION_PRIOR_SIGMA = 0.1
#: 1-sigma of each distortion coefficient in the weak prior of the reported uncertainty
#: (:func:`camoptics.calibration.uncertainty.covariance_with_model_error`).
UNCERTAINTY_PRIOR_SIGMA = 0.5
#: How many times the splined model's smoothness prior is loosened for the reported uncertainty
#: (:func:`camoptics.calibration.uncertainty.covariance_with_model_error`; measured in the module
#: docstring).
SPLINE_UNCERTAINTY_FACTOR = 3.0
#: Prior 1-sigma of the principal point about the image centre, as a fraction of the width.
CENTER_PRIOR_FRACTION = 0.1


@dataclass(frozen=True, eq=False)
class Prior:
    """A Gaussian prior ``L @ params - b ~ N(0, I)`` on a model's intrinsics (``model.params``).

    Attributes
    ----------
    L : ndarray, shape (R, P)
        One row per prior term, in units of the term's own 1-sigma.
    b : ndarray, shape (R,)
    spec : dict
        The settings that built it (JSON-able; :func:`distortion_prior` ``(model, **spec)``
        rebuilds it).
    """

    L: NDArray[np.float64]
    b: NDArray[np.float64]
    spec: dict[str, Any] = field(default_factory=dict)

    def residuals(self, params: ArrayLike) -> NDArray[np.float64]:
        """``L @ params - b``."""
        return self.L @ np.asarray(params, dtype=np.float64) - self.b


def distortion_prior(
    model: CameraModel,
    *,
    coefficient_sigma: float = DISTORTION_PRIOR_SIGMA,
    center_fraction: float = CENTER_PRIOR_FRACTION,
    spline_sigma: float = 0.1,
    spline_curvature_sigma: float = 0.005,
    spline_center: ArrayLike | None = None,
    spline_center_from: str | None = None,
    spline_center_fit: dict[str, Any] | None = None,
    scale: float = 1.0,
) -> Prior:
    """The regularisation of ``model``'s intrinsics as a Gaussian prior.

    Parameters
    ----------
    model : CameraModel
        Any lens model; only its kind, size and configuration are used.
    coefficient_sigma : float
        Pinhole and fisheye models: 1-sigma of each distortion coefficient (k1.., p1, p2, s1..,
        tx, ty; dimensionless); the rational denominator terms k4..k6 get a fifth of it (mrcal
        favours a denominator near 1 the same way: a ratio ~ 0/0 is ill-conditioned).
    center_fraction : float
        1-sigma of the principal point about the image centre, as a fraction of the image width.
    spline_sigma : float
        Splined model: 1-sigma of the radial part of each control value (normalised
        stereographic units; times fx gives pixels); the tangential part gets a tenth.
    spline_curvature_sigma : float
        Splined model: 1-sigma of each second difference of the control grid along x and y.
    spline_center : array_like, optional
        Splined model: the control values the prior is centred on (the magnitude and the
        smoothness terms penalise ``c - spline_center``); default zero, mrcal's choice (the
        plain stereographic projection).
    spline_center_from : str, optional
        What ``spline_center`` is (recorded in ``spec`` only).
    spline_center_fit : dict, optional
        The parametric fit ``spline_center`` reproduces (``lens_model``, ``params``,
        ``max_angle_rad``; recorded in ``spec`` only, for the uncertainty of the centre).
    scale : float
        Multiplies every 1-sigma above (the calibration's noise-floor weighting).

    Returns
    -------
    Prior
    """
    P = len(model.param_names)
    rows: list[NDArray[np.float64]] = []
    b: list[float] = []
    w, _h = model.image_size
    sc = center_fraction * w
    if sc > 0:
        for k, c in ((2, (w - 1) / 2.0), (3, (model.height - 1) / 2.0)):
            r = np.zeros(P)
            r[k] = 1.0 / sc
            rows.append(r)
            b.append(c / sc)
    if model.is_splined:
        from camoptics.calibration.splined import SplineConfig

        cfg = SplineConfig.parse(model.lens_model)
        nx, ny = cfg.nx, cfg.ny

        def col(ix: int, iy: int, k: int) -> int:
            return 4 + 2 * (iy * nx + ix) + k

        for iy in range(ny):
            for ix in range(nx):
                ux, uy = 2 * ix - nx + 1.0, 2 * iy - ny + 1.0
                mag = math.hypot(ux, uy)
                ex, ey = (1.0, 0.0) if mag == 0 else (ux / mag, uy / mag)
                tang = 1.0 if mag == 0 else 10.0
                r = np.zeros(P)
                r[col(ix, iy, 0)], r[col(ix, iy, 1)] = ex / spline_sigma, ey / spline_sigma
                rows.append(r)
                r = np.zeros(P)
                r[col(ix, iy, 0)] = tang * ey / spline_sigma
                r[col(ix, iy, 1)] = -tang * ex / spline_sigma
                rows.append(r)
        if spline_curvature_sigma > 0:
            for k in (0, 1):
                for iy in range(ny):
                    for ix in range(1, nx - 1):
                        r = np.zeros(P)
                        r[col(ix - 1, iy, k)] = r[col(ix + 1, iy, k)] = 1.0 / spline_curvature_sigma
                        r[col(ix, iy, k)] = -2.0 / spline_curvature_sigma
                        rows.append(r)
                for ix in range(nx):
                    for iy in range(1, ny - 1):
                        r = np.zeros(P)
                        r[col(ix, iy - 1, k)] = r[col(ix, iy + 1, k)] = 1.0 / spline_curvature_sigma
                        r[col(ix, iy, k)] = -2.0 / spline_curvature_sigma
                        rows.append(r)
        n_core = len(b)
        b += [0.0] * (len(rows) - len(b))
        if spline_center is not None:
            c0 = np.asarray(spline_center, dtype=np.float64).ravel()
            if c0.size != P - 4:
                raise ValueError(f"expected {P - 4} spline control values for spline_center, got {c0.size}")
            Ls = np.array(rows[n_core:])
            b[n_core:] = (Ls[:, 4:] @ c0).tolist()
        spec: dict[str, Any] = {
            "center_fraction": center_fraction,
            "spline_sigma": spline_sigma,
            "spline_curvature_sigma": spline_curvature_sigma,
        }
        if spline_center is not None:
            spec["spline_center"] = np.asarray(spline_center, dtype=np.float64).ravel().tolist()
            spec["spline_center_from"] = spline_center_from
            if spline_center_fit is not None:
                spec["spline_center_fit"] = spline_center_fit
    else:
        if coefficient_sigma > 0:
            for j, name in enumerate(model.coefficient_names):
                rational = name in ("k4", "k5", "k6") and not model.is_fisheye
                s = coefficient_sigma / 5.0 if rational else coefficient_sigma
                r = np.zeros(P)
                r[4 + j] = 1.0 / s
                rows.append(r)
                b.append(0.0)
        spec = {"coefficient_sigma": coefficient_sigma, "center_fraction": center_fraction}
    if not scale > 0:
        raise ValueError(f"scale must be > 0, got {scale}")
    spec["scale"] = scale
    L = np.array(rows) / scale if rows else np.zeros((0, P))
    return Prior(L, np.asarray(b, dtype=np.float64) / scale, spec)


# --------------------------------------------------------------------------------------------
# Board warp


def board_extent(object_points: Sequence[ArrayLike]) -> tuple[float, float, float, float]:
    """``(x_min, x_max, y_min, y_max)`` of the board points over all views, metres."""
    allp = np.concatenate([np.asarray(o, dtype=np.float64).reshape(-1, 3) for o in object_points])
    return (
        float(allp[:, 0].min()),
        float(allp[:, 0].max()),
        float(allp[:, 1].min()),
        float(allp[:, 1].max()),
    )


def warp_basis(object_points: ArrayLike, extent: Sequence[float]) -> NDArray[np.float64]:
    """``d z / d w`` (N, 2) of the board points: ``4 x_r (1 - x_r)`` and ``4 y_r (1 - y_r)``
    (mrcal's parabolic flex, 1 at the board centre, 0 on the outer points)."""
    P = np.asarray(object_points, dtype=np.float64).reshape(-1, 3)
    x0, x1, y0, y1 = extent
    xr = (P[:, 0] - x0) / (x1 - x0) if x1 > x0 else np.zeros(len(P))
    yr = (P[:, 1] - y0) / (y1 - y0) if y1 > y0 else np.zeros(len(P))
    return np.stack([4 * xr * (1 - xr), 4 * yr * (1 - yr)], axis=-1)


def warped(object_points: ArrayLike, basis: NDArray[np.float64], warp: ArrayLike) -> NDArray[np.float64]:
    """Board points with the warp applied to their z (metres)."""
    P = np.array(object_points, dtype=np.float64).reshape(-1, 3)
    P[:, 2] += basis @ np.asarray(warp, dtype=np.float64)
    return P


# --------------------------------------------------------------------------------------------
# The solve


@dataclass(frozen=True, eq=False)
class RefineResult:
    """Result of :func:`refine`.

    Attributes
    ----------
    model : CameraModel
    rvecs, tvecs : ndarray, shape (M, 3)
        ``T_cam_board`` of each view.
    warp_m : ndarray, shape (2,)
        Board deflection at the centre along x and y, metres (zeros when not estimated).
    cost : float
        Final value of the objective (data plus prior), px^2.
    n_iterations : int
        Function evaluations.
    """

    model: CameraModel
    rvecs: NDArray[np.float64]
    tvecs: NDArray[np.float64]
    warp_m: NDArray[np.float64]
    cost: float
    n_iterations: int


def refine(
    model: CameraModel,
    rvecs: ArrayLike,
    tvecs: ArrayLike,
    object_points: Sequence[ArrayLike],
    image_points: Sequence[ArrayLike],
    *,
    free: Sequence[str] | None = None,
    fix_aspect_ratio: bool = False,
    prior: Prior | None = None,
    sigma_px: float = 1.0,
    warp: bool = False,
    warp_m: ArrayLike | None = None,
    extent: Sequence[float] | None = None,
    max_nfev: int = 200,
) -> RefineResult:
    """Minimise the reprojection error (plus the prior) over intrinsics, poses and board warp.

    Parameters
    ----------
    model : CameraModel
        Starting intrinsics (any lens model).
    rvecs, tvecs : array_like, shape (M, 3)
        Starting ``T_cam_board`` per view (Rodrigues radians, metres).
    object_points, image_points : sequences of (N_i, 3) and (N_i, 2) arrays
        The (inlier) observations of each view, metres and pixels.
    free : sequence of str, optional
        Intrinsic parameters to estimate (default all of ``model.param_names``).
    fix_aspect_ratio : bool
        Keep ``fy / fx`` at its starting value (``fy`` must then not be in ``free``).
    prior : Prior, optional
        Regularisation; its rows are weighted by ``sigma_px``.
    sigma_px : float
        Observation noise per coordinate, pixels (weights the prior against the data).
    warp : bool
        Estimate the board warp.
    warp_m : array_like (2,), optional
        Starting (or, with ``warp=False``, fixed) warp, metres.
    extent : sequence of 4 floats, optional
        Board extent for the warp (:func:`board_extent` of the object points by default).
    max_nfev : int
        Most function evaluations of the trust-region solver.

    Returns
    -------
    RefineResult
    """
    from scipy.sparse import coo_matrix

    from camoptics.calibration.uncertainty import project_with_jacobians, rotate_jacobian

    names = list(model.param_names)
    free = names if free is None else list(free)
    if fix_aspect_ratio and "fy" in free:
        free = [n for n in free if n != "fy"]
    fidx = np.array([names.index(n) for n in free], dtype=np.int64)
    ratio = model.fy / model.fx
    objs = [np.asarray(o, dtype=np.float64).reshape(-1, 3) for o in object_points]
    imgs = [np.asarray(i, dtype=np.float64).reshape(-1, 2) for i in image_points]
    m = len(objs)
    ext = board_extent(objs) if extent is None else tuple(extent)
    bases = [warp_basis(o, ext) for o in objs]
    w0 = np.zeros(2) if warp_m is None else np.asarray(warp_m, dtype=np.float64).copy()
    nf, nw = fidx.size, 2 if warp else 0
    n_obs = sum(len(o) for o in objs)
    Lp = np.zeros((0, len(names))) if prior is None else prior.L * sigma_px
    bp = np.zeros(0) if prior is None else prior.b * sigma_px
    theta0 = model.params.copy()

    def unpack(x: NDArray[np.float64]) -> tuple[CameraModel, NDArray[Any], NDArray[Any], NDArray[Any]]:
        th = theta0.copy()
        th[fidx] = x[:nf]
        if fix_aspect_ratio:
            th[1] = ratio * th[0]
        poses = x[nf : nf + 6 * m].reshape(m, 6)
        w = x[nf + 6 * m :] if warp else w0
        return model.with_params(th), poses[:, :3], poses[:, 3:], w

    cache: dict[str, Any] = {}

    def evaluate(x: NDArray[np.float64]) -> None:
        try:
            cam, rv, tv, w = unpack(x)
        except ValueError:  # a trial step left the model's domain (fx <= 0): reject it
            cache["x"] = x.copy()
            cache["r"] = np.full(2 * n_obs + Lp.shape[0], 1e4)
            return
        res = np.empty(2 * n_obs + Lp.shape[0])
        rows, cols, vals = [], [], []
        P_int = len(names)
        # every view's points in the camera frame, projected in one call
        Rs = [_rodrigues(rv[i]) for i in range(m)]
        Pw = [objs[i] + np.outer(bases[i] @ w, [0.0, 0.0, 1.0]) for i in range(m)]
        pc = np.concatenate([Pw[i] @ Rs[i].T + tv[i] for i in range(m)])
        q, d_int, _, dq_dp = project_with_jacobians(cam, np.zeros(3), np.zeros(3), pc)
        k = 2 * n_obs
        res[:k] = (q - np.concatenate(imgs)).ravel()
        Ji = d_int.reshape(k, P_int)
        Jf = Ji[:, fidx].copy()
        if fix_aspect_ratio:
            Jf[:, free.index("fx")] += ratio * Ji[:, 1]
        rr, cc = np.nonzero(Jf)
        rows.append(rr)
        cols.append(cc)
        vals.append(Jf[rr, cc])
        start = 0
        for i in range(m):
            n_i = len(Pw[i])
            sl = slice(start, start + n_i)
            d_r = np.einsum("nij,njk->nik", dq_dp[sl], rotate_jacobian(rv[i], Pw[i]))
            Jp = np.concatenate([d_r, dq_dp[sl]], axis=2).reshape(2 * n_i, 6)
            r0 = 2 * start
            rows.append(np.repeat(np.arange(r0, r0 + 2 * n_i), 6))
            cols.append(np.tile(np.arange(nf + 6 * i, nf + 6 * i + 6), 2 * n_i))
            vals.append(Jp.ravel())
            if warp:
                dz = dq_dp[sl] @ Rs[i][:, 2]  # dq / d(board z)
                Jw = (dz[:, :, None] * bases[i][:, None, :]).reshape(2 * n_i, 2)
                rows.append(np.repeat(np.arange(r0, r0 + 2 * n_i), 2))
                cols.append(np.tile(np.arange(nf + 6 * m, nf + 6 * m + 2), 2 * n_i))
                vals.append(Jw.ravel())
            start += n_i
        row = k
        if Lp.shape[0]:
            th = cam.params
            res[row:] = Lp @ th - bp
            Lf = Lp[:, fidx].copy()
            if fix_aspect_ratio:
                Lf[:, free.index("fx")] += ratio * Lp[:, 1]
            rr, cc = np.nonzero(Lf)
            rows.append(rr + row)
            cols.append(cc)
            vals.append(Lf[rr, cc])
        n = nf + 6 * m + nw
        J = coo_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(res.size, n),
        ).tocsr()
        cache["x"] = x.copy()
        cache["r"] = np.nan_to_num(res, nan=1e4, posinf=1e4, neginf=-1e4)
        cache["J"] = J

    def fun(x: NDArray[np.float64]) -> NDArray[np.float64]:
        if "x" not in cache or not np.array_equal(cache["x"], x):
            evaluate(x)
        return cache["r"]

    def jac(x: NDArray[np.float64]) -> Any:
        if "x" not in cache or not np.array_equal(cache["x"], x):
            evaluate(x)
        return cache["J"]

    x0 = np.concatenate(
        [
            theta0[fidx],
            np.concatenate(
                [np.asarray(rvecs, float).reshape(m, 3), np.asarray(tvecs, float).reshape(m, 3)], axis=1
            ).ravel(),
            w0 if warp else np.zeros(0),
        ]
    )
    with single_threaded_blas():
        x, cost, nfev = _levenberg_marquardt(fun, jac, x0, max_nfev)
    cam, rv, tv, w = unpack(x)
    return RefineResult(cam, rv.copy(), tv.copy(), np.asarray(w, float).copy(), cost, nfev)


def _levenberg_marquardt(
    fun: Any, jac: Any, x0: NDArray[np.float64], max_nfev: int, *, rtol: float = 1e-10
) -> tuple[NDArray[np.float64], float, int]:
    """Levenberg-Marquardt on the normal equations of a sparse Jacobian.

    Each step solves ``(J^T J + lambda diag(J^T J)) dx = -J^T r`` by a Cholesky factorisation
    (Marquardt's scaling: invariant to the units of the parameters); ``lambda`` is divided by
    3 after a step that lowers the cost and multiplied by 4 otherwise. Stops when a step lowers
    the cost by less than ``rtol`` relatively, or moves no parameter by more than ``rtol`` of
    its size. The normal matrix of a camera calibration is small (intrinsics plus six per view):
    solving it exactly converges in a few steps where an iterative trust-region solver (scipy's
    ``least_squares`` with ``lsmr``) crawled (41 s against 1.6 s for a splined model on 13
    views, measured).

    References
    ----------
    .. [1] D. W. Marquardt, "An algorithm for least-squares estimation of nonlinear parameters",
       J. SIAM 11(2), 1963.
    """
    from scipy.linalg import cho_factor, cho_solve

    x = x0.copy()
    r = fun(x)
    cost = float(r @ r)
    lam = 1e-3
    nfev = 1
    while nfev < max_nfev:
        J = jac(x)
        N = (J.T @ J).toarray() if hasattr(J, "toarray") else J.T @ J
        g = J.T @ r
        d = np.diag(N).copy()
        d[d <= 0] = 1.0
        improved = False
        while nfev < max_nfev:
            A = N + lam * np.diag(d)
            try:
                dx = -cho_solve(cho_factor(A), g)
            except np.linalg.LinAlgError:
                lam *= 4.0
                continue
            xn = x + dx
            rn = fun(xn)
            nfev += 1
            cn = float(rn @ rn)
            if np.isfinite(cn) and cn < cost:
                small = cost - cn <= rtol * cost or np.all(np.abs(dx) <= rtol * (np.abs(x) + rtol))
                x, r, cost = xn, rn, cn
                lam = max(lam / 3.0, 1e-12)
                improved = True
                if small:
                    return x, cost, nfev
                break
            lam *= 4.0
            if lam > 1e12:
                return x, cost, nfev
        if not improved:
            break
    return x, cost, nfev


def _rodrigues(rvec: NDArray[np.float64]) -> NDArray[np.float64]:
    import cv2

    # cast: OpenCV's stubs type arrays as MatLike, without the dtype
    return cast("NDArray[np.float64]", cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3))[0])
