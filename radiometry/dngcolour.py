"""DNG colour: camera RGB to CIE XYZ (D50) as the DNG specification 1.6, chapter 6, maps it.

A DNG carries one or two calibrations, each a ColorMatrix (XYZ -> reference camera), an
optional ForwardMatrix (white-balanced camera -> XYZ D50) and an optional CameraCalibration
(reference -> individual camera), under a CalibrationIlluminant; AnalogBalance scales the
channels of this file. The matrices for a white balance are found as the specification says:

1. The white balance is a camera neutral (``AsShotNeutral``, or any multipliers: the neutral
   is their inverse). Its chromaticity xy is found by the specification's iteration
   ("Translating Camera Neutral Coordinates to White Balance xy Coordinates"): start from D50,
   interpolate the matrices at the current xy, map the neutral to XYZ with the inverse of
   ``XYZtoCamera = AB CC CM``, take its xy, and repeat until it moves by less than 1e-7.
2. The interpolation weight of calibration 1 is linear in inverse correlated colour
   temperature (mired) between the two calibration illuminants' temperatures, clamped to
   [0, 1] outside them: ``g = (1/T - 1/T2) / (1/T1 - 1/T2)``. T comes from xy by Robertson's [3]_
   method (``colour.temperature.uv_to_CCT_Robertson1968``). ColorMatrix, CameraCalibration
   and ForwardMatrix are each interpolated with g, and ``XYZtoCamera = AB CC CM``, as the
   specification defines CM, CC and FM (the SDK interpolates the products ``AB CC_n CM_n``
   instead, which differs when both CameraCalibrations and ColorMatrices differ; neither public
   test DNG read here, colorchart.dng and Blackmagic.dng, has a CameraCalibration other than
   identity).
3. With ForwardMatrices: ``CameraToXYZ_D50 = FM D inverse(AB CC)``, where
   ``D = inverse(diagonal(inverse(AB CC) neutral))`` white-balances the reference camera and
   FM is normalised so that FM (1, 1, 1) is the D50 white. Without them:
   ``CameraToXYZ_D50 = CA inverse(AB CC CM)``, CA the linear Bradford adaptation [4]_ from the white
   balance's xy to D50 (with the scale of ``XYZtoCamera`` fixed so that D50 white reaches 1 in
   its largest camera channel).

The scale and the details where the specification [1]_ leaves a choice follow the Adobe DNG SDK
1.6 (``dng_color_spec.cpp`` [2]_): the camera neutral is scaled so that its largest channel is 1 (a
neutral whose largest raw channel is at white maps to Y = 1), the illuminants' temperatures are
the SDK's nominal ones (Standard light A 2850 K, D65 6500 K, ...), a profile with one matrix
(or two under one temperature) is used alone, and D50 is xy (0.3457, 0.3585). One difference
is deliberate: the SDK's copy of Wyszecki & Stiles' isotemperature table has u = 0.24702 at
325 mired where the book (and colour-science) has 0.24792, so white balances near 3100 K get a
slightly different weight here than in Adobe's software.

References
----------
.. [1] Adobe, Digital Negative (DNG) Specification 1.6.0.0 (2020), chapter 6 "Mapping Camera
   Color Space to CIE XYZ Space", and the tags ColorMatrix1/2, ForwardMatrix1/2,
   CameraCalibration1/2, AnalogBalance, CalibrationIlluminant1/2, AsShotNeutral,
   AsShotWhiteXY, BaselineExposure.
.. [2] Adobe DNG SDK 1.6, ``dng_color_spec.cpp`` (``FindXYZtoCamera``, ``SetWhiteXY``,
   ``NeutralToXY``, ``MapWhiteMatrix``) and ``dng_camera_profile.cpp``
   (``IlluminantToTemperature``, ``NormalizeForwardMatrix``).
.. [3] A. R. Robertson, "Computation of correlated color temperature and distribution
   temperature", JOSA 58(11), 1968; G. Wyszecki and W. S. Stiles, *Color Science*, 2nd ed.,
   1982, p. 228 (the isotemperature lines).
.. [4] K. M. Lam, "Metamerism and colour constancy", PhD thesis, University of Bradford, 1985
   (the Bradford cone matrix, used here linearised, as in the DNG SDK).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "D50_XY",
    "DngColourProfile",
    "WhiteBalanceColour",
    "bradford_adaptation",
    "illuminant_temperature",
    "xy_to_cct",
    "xyz_d50_to",
]

#: The DNG profile connection space white (D50) as the DNG SDK writes it.
D50_XY = (0.3457, 0.3585)
#: The Bradford cone-response matrix (Lam 1985), as linearised in the DNG SDK and colour-science.
_BRADFORD = np.array([[0.8951, 0.2664, -0.1614], [-0.7502, 1.7135, 0.0367], [0.0389, -0.0685, 1.0296]])

#: Nominal temperatures (K) of the EXIF LightSource codes used as CalibrationIlluminant, as the
#: DNG SDK's ``IlluminantToTemperature`` gives them (fluorescents: the middle of their range).
_ILLUMINANT_K = {
    1: 5500.0,  # daylight
    2: (3800.0 + 4500.0) / 2,  # fluorescent
    3: 2850.0,  # tungsten
    4: 5500.0,  # flash
    9: 5500.0,  # fine weather
    10: 6500.0,  # cloudy weather
    11: 7500.0,  # shade
    12: (5700.0 + 7100.0) / 2,  # daylight fluorescent (D 5700-7100 K)
    13: (4600.0 + 5500.0) / 2,  # day white fluorescent (N 4600-5500 K)
    14: (3800.0 + 4500.0) / 2,  # cool white fluorescent (W 3800-4500 K)
    15: (3250.0 + 3800.0) / 2,  # white fluorescent (WW 3250-3800 K)
    16: (2600.0 + 3250.0) / 2,  # warm white fluorescent (L 2600-3250 K)
    17: 2850.0,  # standard light A
    18: 5500.0,  # standard light B
    19: 6500.0,  # standard light C
    20: 5500.0,  # D55
    21: 6500.0,  # D65
    22: 7500.0,  # D75
    23: 5000.0,  # D50
    24: 3200.0,  # ISO studio tungsten
}
_MAX_PASSES = 30  # of the neutral -> xy iteration, as the SDK


def illuminant_temperature(code: int | None) -> float:
    """Nominal temperature (K) of a CalibrationIlluminant code; 0 when unknown (code 0, 255, ...)."""
    return 0.0 if code is None else _ILLUMINANT_K.get(int(code), 0.0)


def xy_to_cct(xy: ArrayLike) -> float:
    """Correlated colour temperature (K) of a chromaticity by Robertson's method [3]."""
    import colour

    uv = colour.xy_to_UCS_uv(np.asarray(xy, dtype=np.float64))
    return float(colour.temperature.uv_to_CCT_Robertson1968(uv)[0])


def _xy_to_xyz(xy: ArrayLike) -> NDArray[np.float64]:
    x, y = (float(v) for v in np.asarray(xy, dtype=np.float64).ravel()[:2])
    return np.array([x / y, 1.0, (1.0 - x - y) / y])


def _xyz_to_xy(xyz: ArrayLike) -> NDArray[np.float64]:
    v = np.asarray(xyz, dtype=np.float64)
    s = float(v.sum())
    if not s > 0:
        raise ValueError(f"expected XYZ with a positive sum for a chromaticity, got {v.tolist()}")
    return v[:2] / s


def bradford_adaptation(xy_from: ArrayLike, xy_to: ArrayLike) -> NDArray[np.float64]:
    """Linear Bradford adaptation matrix between two whites (XYZ -> XYZ), as the DNG SDK.

    Cone responses are clamped at 0 and the scale of each to [0.1, 10] (the SDK's
    ``MapWhiteMatrix``); for ordinary whites this is the von Kries transform in Bradford's
    cone space (colour-science's ``matrix_chromatic_adaptation_VonKries(..., "Bradford")``).
    """
    w1 = np.maximum(_BRADFORD @ _xy_to_xyz(xy_from), 0.0)
    w2 = np.maximum(_BRADFORD @ _xy_to_xyz(xy_to), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(w1 > 0, w2 / np.where(w1 > 0, w1, 1.0), 10.0)
    return np.linalg.inv(_BRADFORD) @ np.diag(np.clip(ratio, 0.1, 10.0)) @ _BRADFORD


@dataclass(frozen=True)
class WhiteBalanceColour:
    """The colour transform of one white balance, and how it was found.

    Attributes
    ----------
    camera_to_xyz_d50 : ndarray, shape (3, 3)
        Camera RGB (not white-balanced, black 0) -> CIE XYZ D50 (the DNG PCS).
    white_xy : tuple of float
        Chromaticity of the white balance.
    cct_k : float
        Its correlated colour temperature, K.
    weight1 : float
        Interpolation weight of calibration 1 (1 - weight1 for calibration 2).
    camera_neutral : tuple of float
        The neutral, largest channel 1.
    method : str
        ``"ForwardMatrix"`` or ``"ColorMatrix + Bradford"``.
    iterations : int
        Passes of the neutral -> xy iteration (0 when the white was given as xy).
    """

    camera_to_xyz_d50: NDArray[np.float64]
    white_xy: tuple[float, float]
    cct_k: float
    weight1: float
    camera_neutral: tuple[float, float, float]
    method: str
    iterations: int

    def to_dict(self) -> dict[str, Any]:
        """Plain dict."""
        return {
            "camera_to_xyz_d50": self.camera_to_xyz_d50.tolist(),
            "white_xy": list(self.white_xy),
            "cct_k": self.cct_k,
            "calibration1_weight": self.weight1,
            "camera_neutral": list(self.camera_neutral),
            "method": self.method,
            "neutral_to_xy_passes": self.iterations,
        }


def _matrix(tags: dict[str, Any], name: str, rows: int, cols: int) -> NDArray[np.float64] | None:
    from camoptics.radiometry.dng import tag_rationals

    v = tags.get(name)
    a = None if v is None else tag_rationals(v, rows * cols)
    return None if a is None or not np.all(np.isfinite(a)) else a.reshape(rows, cols)


@dataclass(frozen=True)
class DngColourProfile:
    """The colour tags of a 3-channel DNG.

    :meth:`for_neutral` (a camera neutral) and :meth:`for_xy` (a chromaticity) give the white
    balance and colour matrices of a white balance.

    Attributes
    ----------
    colour_matrices : tuple of ndarray
        ColorMatrix (XYZ -> reference camera) per calibration, one or two, in order of rising
        temperature (as the SDK sorts them).
    forward_matrices : tuple of ndarray or None
        ForwardMatrix per calibration, normalised so FM (1, 1, 1) = D50 white; ``None`` when the
        file has none.
    camera_calibrations : tuple of ndarray
        CameraCalibration per calibration (identity when absent).
    analog_balance : ndarray, shape (3,)
    temperatures_k : tuple of float
        Calibration temperatures (equal for a single calibration).
    illuminants : tuple of int
        The CalibrationIlluminant codes, in the order of ``colour_matrices``.
    baseline_exposure_ev : float
        BaselineExposure (EV; 0 when absent): reported, not applied (the output stays
        radiometric: black 0, white 1).
    """

    colour_matrices: tuple[NDArray[np.float64], ...]
    forward_matrices: tuple[NDArray[np.float64], ...] | None
    camera_calibrations: tuple[NDArray[np.float64], ...]
    analog_balance: NDArray[np.float64]
    temperatures_k: tuple[float, ...]
    illuminants: tuple[int, ...]
    baseline_exposure_ev: float = 0.0

    @classmethod
    def from_tags(cls, tags: dict[str, Any]) -> DngColourProfile | None:
        """The profile of a DNG's tags (tifffile names), or ``None`` without a ColorMatrix1."""
        from camoptics.radiometry.dng import tag_rationals

        cm1 = _matrix(tags, "ColorMatrix1", 3, 3)
        if cm1 is None:
            return None
        ab_v = tags.get("AnalogBalance")
        ab = None if ab_v is None else tag_rationals(ab_v, 3)
        ab = np.ones(3) if ab is None or not np.all(ab > 0) else ab
        be_v = tags.get("BaselineExposure")
        be = None if be_v is None else tag_rationals(be_v, 1)
        cals = []
        for n in (1, 2):
            cm = _matrix(tags, f"ColorMatrix{n}", 3, 3)
            if cm is None:
                continue
            cc = _matrix(tags, f"CameraCalibration{n}", 3, 3)
            cc = np.eye(3) if cc is None else cc
            fm = _matrix(tags, f"ForwardMatrix{n}", 3, 3)
            if fm is not None:
                s = fm.sum(axis=1)
                fm = None if np.any(s == 0) else np.diag(_xy_to_xyz(D50_XY) / s) @ fm  # NormalizeForwardMatrix
            code = tags.get(f"CalibrationIlluminant{n}")
            code = int(np.asarray(code).ravel()[0]) if code is not None else 0
            cals.append((illuminant_temperature(code), code, cm, fm, cc))
        t = [c[0] for c in cals]
        if len(cals) == 1 or min(t) <= 0 or t[0] == t[1]:
            cals = cals[:1]  # a single-illuminant profile: the first calibration alone (SDK)
            temps: tuple[float, ...] = (5000.0,)
        else:
            cals.sort(key=lambda c: c[0])
            temps = (cals[0][0], cals[1][0])
        fms = [c[3] for c in cals]
        if all(f is None for f in fms):
            forward = None
        else:  # one ForwardMatrix of two is used at every temperature (the SDK's has1/has2)
            present = [f for f in fms if f is not None]
            forward = tuple(f if f is not None else present[0] for f in fms)
        return cls(
            colour_matrices=tuple(c[2] for c in cals),
            forward_matrices=forward,
            camera_calibrations=tuple(c[4] for c in cals),
            analog_balance=ab,
            temperatures_k=temps,
            illuminants=tuple(c[1] for c in cals),
            baseline_exposure_ev=0.0 if be is None else float(be[0]),
        )

    # --- the specification's interpolation ----------------------------------------------------

    def weight1(self, xy: ArrayLike) -> tuple[float, float]:
        """``(g, cct)``: the weight of calibration 1 at a white's chromaticity and its CCT (K)."""
        cct = xy_to_cct(xy)
        if len(self.temperatures_k) == 1:
            return 1.0, cct
        t1, t2 = self.temperatures_k
        if cct <= t1:
            return 1.0, cct
        if cct >= t2:
            return 0.0, cct
        return (1.0 / cct - 1.0 / t2) / (1.0 / t1 - 1.0 / t2), cct

    def _mix(self, mats: tuple[NDArray[np.float64], ...], g: float) -> NDArray[np.float64]:
        return mats[0] if len(mats) == 1 or g >= 1 else mats[1] if g <= 0 else g * mats[0] + (1 - g) * mats[1]

    def xyz_to_camera(self, xy: ArrayLike) -> NDArray[np.float64]:
        """``XYZtoCamera = AB CC CM`` at a white's chromaticity, CC and CM interpolated [1]."""
        g, _ = self.weight1(xy)
        cc, cm = self._mix(self.camera_calibrations, g), self._mix(self.colour_matrices, g)
        return np.diag(self.analog_balance) @ cc @ cm

    def neutral_to_xy(self, neutral: ArrayLike) -> tuple[NDArray[np.float64], int]:
        """Chromaticity of a camera neutral by the specification's iteration, and the passes."""
        n = np.asarray(neutral, dtype=np.float64).ravel()
        if n.shape != (3,) or not np.all(n > 0):
            raise ValueError(f"expected a camera neutral of 3 positive values, got {n.tolist()}")
        last = np.array(D50_XY)
        for p in range(_MAX_PASSES):
            nxt = _xyz_to_xy(np.linalg.solve(self.xyz_to_camera(last), n))
            if abs(nxt[0] - last[0]) + abs(nxt[1] - last[1]) < 1e-7:
                return nxt, p + 1
            if p == _MAX_PASSES - 1:  # a two-value oscillation: the SDK takes the mean and stops
                nxt = 0.5 * (last + nxt)
            last = nxt
        return last, _MAX_PASSES

    def xy_to_neutral(self, xy: ArrayLike) -> NDArray[np.float64]:
        """The camera neutral of a white chromaticity (largest channel 1)."""
        n = self.xyz_to_camera(xy) @ _xy_to_xyz(xy)
        return np.clip(n / n.max(), 0.001, 1.0)

    def for_xy(self, xy: ArrayLike, *, iterations: int = 0) -> WhiteBalanceColour:
        """:class:`WhiteBalanceColour` of a white balance given as a chromaticity."""
        xy = np.asarray(xy, dtype=np.float64).ravel()[:2]
        g, cct = self.weight1(xy)
        xyz_to_cam = self.xyz_to_camera(xy)
        white = self.xy_to_neutral(xy)
        if self.forward_matrices is not None:
            fm = self._mix(self.forward_matrices, g)
            cc = self._mix(self.camera_calibrations, g)
            to_ref = np.linalg.inv(np.diag(self.analog_balance) @ cc)
            ref_white = to_ref @ white
            M = fm @ np.diag(1.0 / ref_white) @ to_ref
            method = "ForwardMatrix"
        else:
            pcs_to_cam = xyz_to_cam @ bradford_adaptation(D50_XY, xy)
            pcs_to_cam = pcs_to_cam / float(np.max(pcs_to_cam @ _xy_to_xyz(D50_XY)))
            M = np.linalg.inv(pcs_to_cam)
            method = "ColorMatrix + Bradford"
        return WhiteBalanceColour(
            camera_to_xyz_d50=M,
            white_xy=(float(xy[0]), float(xy[1])),
            cct_k=float(cct),
            weight1=float(g),
            camera_neutral=tuple(float(v) for v in white),  # type: ignore[arg-type]
            method=method,
            iterations=iterations,
        )

    def for_neutral(self, neutral: ArrayLike) -> WhiteBalanceColour:
        """:class:`WhiteBalanceColour` of a white balance given as a camera neutral."""
        xy, passes = self.neutral_to_xy(neutral)
        return self.for_xy(xy, iterations=passes)

    def for_multipliers(self, multipliers: ArrayLike) -> WhiteBalanceColour:
        """:class:`WhiteBalanceColour` of white-balance multipliers (the neutral is 1 / m)."""
        m = np.asarray(multipliers, dtype=np.float64).ravel()
        if m.shape != (3,) or not np.all(m > 0):
            raise ValueError(f"expected 3 positive white-balance multipliers, got {m.tolist()}")
        return self.for_neutral(1.0 / m)

    # --- serialisation -------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-able)."""
        return {
            "colour_matrices": [m.tolist() for m in self.colour_matrices],
            "forward_matrices": None if self.forward_matrices is None else [m.tolist() for m in self.forward_matrices],
            "camera_calibrations": [m.tolist() for m in self.camera_calibrations],
            "analog_balance": self.analog_balance.tolist(),
            "temperatures_k": list(self.temperatures_k),
            "illuminants": list(self.illuminants),
            "baseline_exposure_ev": self.baseline_exposure_ev,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DngColourProfile:
        """Inverse of :meth:`to_dict`."""
        fm = d.get("forward_matrices")
        return cls(
            colour_matrices=tuple(np.asarray(m, dtype=np.float64) for m in d["colour_matrices"]),
            forward_matrices=None if fm is None else tuple(np.asarray(m, dtype=np.float64) for m in fm),
            camera_calibrations=tuple(np.asarray(m, dtype=np.float64) for m in d["camera_calibrations"]),
            analog_balance=np.asarray(d["analog_balance"], dtype=np.float64),
            temperatures_k=tuple(float(t) for t in d["temperatures_k"]),
            illuminants=tuple(int(c) for c in d["illuminants"]),
            baseline_exposure_ev=float(d.get("baseline_exposure_ev", 0.0)),
        )

    def __eq__(self, other: object) -> bool:
        return isinstance(other, DngColourProfile) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(str(self.to_dict()))


def xyz_d50_to(colour: str) -> NDArray[np.float64]:
    """Matrix from XYZ D50 to ``"xyz-d50"``, ``"xyz"`` (D65, Bradford) or ``"srgb-linear"``."""
    import colour as cs

    d65 = tuple(float(v) for v in cs.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"])
    if colour == "xyz-d50":
        return np.eye(3)
    to_d65 = bradford_adaptation(D50_XY, d65)
    if colour == "xyz":
        return to_d65
    if colour == "srgb-linear":
        return np.asarray(cs.RGB_COLOURSPACES["sRGB"].matrix_XYZ_to_RGB) @ to_d65
    raise ValueError(f"colour must be xyz-d50, xyz or srgb-linear, got {colour!r}")
