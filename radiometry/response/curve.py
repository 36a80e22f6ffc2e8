"""The :class:`ResponseCurve`: a camera's inverse radiometric response, its quality, its file.

A response curve maps recorded pixel codes back to relative linear exposure (irradiance times
exposure time). It is stored as ``inverse_response``, an array of shape ``(levels, channels)``:
row ``k`` is the relative linear exposure that produces code level ``k``. For 8-bit data there is
one level per code (256); deeper data is binned (``levels`` < ``2**bit_depth``) and
:meth:`ResponseCurve.linearize` interpolates between level centres.

Normalisation (the same for every method, :func:`normalize_inverse_response`): each channel is
scaled so that its value at the middle level is the same (a neutral grey at mid-code stays
neutral), then all channels by one common factor so that the largest value at the top level is 1
(white = 1, ``docs/conventions.md``). Only the shape of each channel's curve is identifiable from a
bracket; its absolute scale is not.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "SCHEMA",
    "ResponseCurve",
    "ResponseQuality",
    "code_range_levels",
    "level_positions",
    "normalize_inverse_response",
]

#: Schema name and version written into ``response.json``.
SCHEMA = "camoptics.response_curve"
SCHEMA_VERSION = 2


def code_range_levels(levels: int, lo8: float = 5.0, hi8: float = 250.0) -> tuple[int, int]:
    """Level indices equivalent to 8-bit codes ``lo8..hi8`` (inclusive) for ``levels`` levels."""
    lo = round(lo8 / 255.0 * (levels - 1))
    hi = round(hi8 / 255.0 * (levels - 1))
    return lo, hi


def level_positions(codes: ArrayLike, bit_depth: int, levels: int) -> NDArray[np.float64]:
    """Continuous level coordinate of integer codes (level centres at integers).

    With ``levels == 2**bit_depth`` this is the code itself; otherwise code ``c`` falls in bin
    ``c // (2**bit_depth / levels)`` whose centre is at that integer.
    """
    c = np.asarray(codes, dtype=np.float64)
    n_codes = 2**bit_depth
    if levels == n_codes:
        return c
    return (c + 0.5) * (levels / n_codes) - 0.5


def normalize_inverse_response(inv: ArrayLike) -> NDArray[np.float64]:
    """Apply the common normalisation (equal at mid-level, max top value 1) to ``(L, C)``."""
    a = np.asarray(inv, dtype=np.float64).copy()
    if a.ndim != 2:
        raise ValueError(f"expected inverse response of shape (levels, channels), got {a.shape}")
    mid = a.shape[0] // 2
    a = a / a[mid][None, :]
    a = a / np.max(a[-1])
    return a


@dataclass(frozen=True)
class ResponseQuality:
    """Figures of merit of a fitted response curve (one entry per channel where it applies).

    Attributes
    ----------
    decreasing_steps : tuple of int
        Count of levels ``k`` in the 8-bit-equivalent code range 5..250 with
        ``inverse_response[k+1] < inverse_response[k]`` (0 = monotone).
    roughness : tuple of float
        RMS second difference of ``ln inverse_response`` over codes 10..245 (8-bit equivalent),
        in natural-log units per level squared.
    reprojection_rms_codes : tuple of float
        RMS difference, in codes of the input bit depth, between the observed sample codes and the
        codes the curve predicts from the merged sample exposures (codes 10..245 equivalent).
    n_pixels : tuple of int
        Sample pixels used per channel.
    n_observations : tuple of int
        Sample observations (pixel x exposure, between the clipping levels) per channel.
    unobserved_levels : tuple of int
        Levels in codes 5..250 that no sample observed (their values are interpolated).
    smoothness_lambda : tuple of float or None
        Smoothness weight used per channel (Debevec's lambda), ``None`` for methods without one.
    weighting : str
        Name of the weighting function.
    warnings : tuple of str
        Reasons the data may not constrain the curve, or that it does not explain them.
    noise_codes : tuple of float
        Noise standard deviation of the images at the sample pixels, in input codes, measured
        on the images (:func:`camoptics.radiometry.response.quality.estimate_noise_codes`).
    reprojection_noise_ratio : tuple of float
        Robust re-projection residual over the residual the noise alone leaves (about 1 when
        the curve explains the data).
    smoothness_kappa : tuple of float or None
        The smoothness-to-data ratio per channel (cross-validated by default).
    black_code, saturation_code : tuple of int
        Clipping levels per channel as input codes: a code ``<= black_code`` or
        ``>= saturation_code`` was not an observation.
    clip_sources : tuple of str
        How the black and saturation levels were found (``"histogram spike"``, ``"user"``,
        ``"end level"``).
    """

    decreasing_steps: tuple[int, ...]
    roughness: tuple[float, ...]
    reprojection_rms_codes: tuple[float, ...]
    n_pixels: tuple[int, ...]
    n_observations: tuple[int, ...]
    unobserved_levels: tuple[int, ...]
    smoothness_lambda: tuple[float, ...] | None
    weighting: str
    warnings: tuple[str, ...] = ()
    noise_codes: tuple[float, ...] = ()
    reprojection_noise_ratio: tuple[float, ...] = ()
    smoothness_kappa: tuple[float, ...] | None = None
    black_code: tuple[int, ...] = ()
    saturation_code: tuple[int, ...] = ()
    clip_sources: tuple[str, ...] = ()

    @property
    def monotone(self) -> bool:
        """True when every channel has no decreasing step over codes 5..250."""
        return all(s == 0 for s in self.decreasing_steps)

    @property
    def explains_data(self) -> bool:
        """False when a channel's re-projection error is far above the image noise.

        The threshold is :data:`camoptics.radiometry.response.quality.EXPLAIN_RATIO`; channels whose
        noise could not be measured do not count.
        """
        from camoptics.radiometry.response.quality import EXPLAIN_RATIO

        return not any(r > EXPLAIN_RATIO for r in self.reprojection_noise_ratio)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "decreasing_steps": list(self.decreasing_steps),
            "monotone": self.monotone,
            "roughness": list(self.roughness),
            "reprojection_rms_codes": _finite_or_none(self.reprojection_rms_codes),
            "noise_codes": _finite_or_none(self.noise_codes),
            "reprojection_noise_ratio": _finite_or_none(self.reprojection_noise_ratio),
            "explains_data": self.explains_data,
            "n_pixels": list(self.n_pixels),
            "n_observations": list(self.n_observations),
            "unobserved_levels": list(self.unobserved_levels),
            "smoothness_lambda": None
            if self.smoothness_lambda is None
            else list(self.smoothness_lambda),
            "smoothness_kappa": None if self.smoothness_kappa is None else list(self.smoothness_kappa),
            "black_code": list(self.black_code),
            "saturation_code": list(self.saturation_code),
            "clip_sources": list(self.clip_sources),
            "weighting": self.weighting,
            "warnings": list(self.warnings),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ResponseQuality:
        """Inverse of :meth:`to_dict` (also reads schema version 1, with one lambda)."""

        def floats(key: str) -> tuple[float, ...] | None:
            v = d.get(key)
            if v is None:
                return None
            return (float(v),) if np.ndim(v) == 0 else tuple(float(x) for x in v)  # a number or a list

        return cls(
            decreasing_steps=tuple(int(v) for v in d["decreasing_steps"]),
            roughness=tuple(float(v) for v in d["roughness"]),
            reprojection_rms_codes=_nan_for_none(d["reprojection_rms_codes"]),
            n_pixels=tuple(int(v) for v in d["n_pixels"]),
            n_observations=tuple(int(v) for v in d["n_observations"]),
            unobserved_levels=tuple(int(v) for v in d.get("unobserved_levels", ())),
            smoothness_lambda=floats("smoothness_lambda"),
            weighting=str(d["weighting"]),
            warnings=tuple(str(w) for w in d.get("warnings", ())),
            noise_codes=_nan_for_none(d.get("noise_codes", ())),
            reprojection_noise_ratio=_nan_for_none(d.get("reprojection_noise_ratio", ())),
            smoothness_kappa=floats("smoothness_kappa"),
            black_code=tuple(int(v) for v in d.get("black_code", ())),
            saturation_code=tuple(int(v) for v in d.get("saturation_code", ())),
            clip_sources=tuple(str(v) for v in d.get("clip_sources", ())),
        )


@dataclass(frozen=True, eq=False)
class ResponseCurve:
    """Inverse camera response: code level -> relative linear exposure, per channel.

    Attributes
    ----------
    bit_depth : int
        Bits per sample of the images the curve applies to (8 for JPEG, 10-16 for TIFF/PNG).
    method : str
        Registry name of the method that produced it (``"debevec1997"``, ...).
    inverse_response : ndarray, shape (levels, channels)
        Relative linear exposure (dimensionless; see the module notes for the normalisation) of
        each code level; level ``k`` covers codes ``k * 2**bit_depth / levels`` onwards.
    channels : tuple of str
        Channel names in array order (``("R", "G", "B")`` or ``("Y",)``).
    quality : ResponseQuality or None
        Figures of merit from the fit.
    exposure_times_s : tuple of float
        Exposure times used in the fit, in seconds (refined ones for self-calibrating methods).
    parameters : dict
        Method parameters (JSON-able), e.g. the polynomial coefficients of Mitsunaga-Nayar.
    """

    bit_depth: int
    method: str
    inverse_response: NDArray[np.float64]
    channels: tuple[str, ...] = ("R", "G", "B")
    quality: ResponseQuality | None = None
    exposure_times_s: tuple[float, ...] = ()
    parameters: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        inv = np.array(self.inverse_response, dtype=np.float64)
        if inv.ndim == 1:
            inv = inv[:, None]
        if inv.ndim != 2 or inv.shape[0] < 2:
            raise ValueError(
                f"expected inverse_response of shape (levels, channels), got {inv.shape}"
            )
        if inv.shape[1] != len(self.channels):
            raise ValueError(
                f"expected {len(self.channels)} channels ({', '.join(self.channels)}) "
                "in inverse_response, "
                f"got {inv.shape[1]}"
            )
        if not (1 <= self.bit_depth <= 32):
            raise ValueError(f"expected a bit depth in 1..32, got {self.bit_depth}")
        if inv.shape[0] > 2**self.bit_depth:
            raise ValueError(
                f"expected at most {2**self.bit_depth} levels for {self.bit_depth}-bit data, "
                f"got {inv.shape[0]}"
            )
        if not np.all(np.isfinite(inv)) or np.any(inv <= 0):
            raise ValueError("expected a finite, positive inverse response at every level")
        inv.setflags(write=False)
        object.__setattr__(self, "inverse_response", inv)
        object.__setattr__(self, "_lut_cache", {})

    @property
    def levels(self) -> int:
        """Number of code levels stored."""
        return int(self.inverse_response.shape[0])

    @property
    def n_channels(self) -> int:
        """Number of channels."""
        return int(self.inverse_response.shape[1])

    def lut(self) -> NDArray[np.float32]:
        """Look-up table of shape ``(2**bit_depth, channels)``: every code to relative exposure.

        Between level centres the curve is interpolated linearly in ``ln`` exposure.
        """
        cache: dict[str, NDArray[np.float32]] = self._lut_cache  # type: ignore[attr-defined]
        if "lut" not in cache:
            codes = np.arange(2**self.bit_depth)
            pos = level_positions(codes, self.bit_depth, self.levels)
            grid = np.arange(self.levels, dtype=np.float64)
            log_inv = np.log(self.inverse_response)
            out = np.empty((codes.size, self.n_channels), dtype=np.float32)
            for c in range(self.n_channels):
                out[:, c] = np.exp(_interp_extrap(pos, grid, log_inv[:, c]))
            cache["lut"] = out
        return cache["lut"]

    def linearize(self, image: ArrayLike) -> NDArray[np.float32]:
        """Map an image's codes to relative linear exposure (float32, same shape).

        Parameters
        ----------
        image : array_like, shape (H, W, channels) or (H, W) for one channel
            Integer codes of ``bit_depth`` bits.

        Returns
        -------
        ndarray of float32
            Relative linear exposure; divide by the exposure time (s) for relative irradiance.
        """
        img = np.asarray(image)
        if not np.issubdtype(img.dtype, np.integer):
            raise ValueError(
                f"expected integer codes of {self.bit_depth}-bit data, got dtype {img.dtype}"
            )
        if self.n_channels == 1:
            if img.ndim == 3 and img.shape[2] == 1:
                img = img[..., 0]
            if img.ndim != 2:
                raise ValueError(
                    "expected a single-channel image (H, W) for a 1-channel curve, "
                    f"got shape {img.shape}"
                )
        elif img.ndim != 3 or img.shape[2] != self.n_channels:
            raise ValueError(
                f"expected an image of shape (H, W, {self.n_channels}), got {img.shape}"
            )
        top = 2**self.bit_depth - 1
        if img.size and (int(img.max()) > top or int(img.min()) < 0):
            raise ValueError(
                f"expected codes in 0..{top} for {self.bit_depth}-bit data, "
                f"got {int(img.min())}..{int(img.max())}"
            )
        lut = self.lut()
        idx = img.astype(np.intp, copy=False)
        if self.n_channels == 1:
            return lut[idx, 0]
        return np.stack([lut[idx[..., c], c] for c in range(self.n_channels)], axis=-1)

    def forward(self, exposure: ArrayLike, channel: int = 0) -> NDArray[np.float64]:
        """Continuous input code that a relative linear exposure maps to (the curve inverted)."""
        x = np.log(np.clip(np.asarray(exposure, dtype=np.float64), 1e-300, None))
        log_inv = np.log(self.inverse_response[:, channel])
        # a monotone-ised copy so that np.interp is well defined on non-monotone fits
        log_inv = np.maximum.accumulate(log_inv)
        grid = np.arange(self.levels, dtype=np.float64)
        pos = np.interp(x, log_inv, grid)
        scale = 2**self.bit_depth / self.levels
        return (pos + 0.5) * scale - 0.5 if self.levels != 2**self.bit_depth else pos

    # --- files -----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (the content of ``response.json``)."""
        return {
            "schema": SCHEMA,
            "schema_version": SCHEMA_VERSION,
            "method": self.method,
            "bit_depth": self.bit_depth,
            "levels": self.levels,
            "channels": list(self.channels),
            "inverse_response": self.inverse_response.tolist(),
            "inverse_response_meaning": "relative linear exposure per code level, "
            "rows = levels, columns = channels",
            "exposure_times_s": list(self.exposure_times_s),
            "quality": None if self.quality is None else self.quality.to_dict(),
            "parameters": self.parameters,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ResponseCurve:
        """Inverse of :meth:`to_dict`; checks the schema and version."""
        if d.get("schema") != SCHEMA:
            raise ValueError(
                f"expected a response curve with schema {SCHEMA!r}, got {d.get('schema')!r}"
            )
        if int(d.get("schema_version", -1)) > SCHEMA_VERSION:
            raise ValueError(
                f"expected schema_version <= {SCHEMA_VERSION}, got {d.get('schema_version')}"
            )
        q = d.get("quality")
        return cls(
            bit_depth=int(d["bit_depth"]),
            method=str(d["method"]),
            inverse_response=np.asarray(d["inverse_response"], dtype=np.float64),
            channels=tuple(d.get("channels", ("R", "G", "B"))),
            quality=None if q is None else ResponseQuality.from_dict(q),
            exposure_times_s=tuple(float(t) for t in d.get("exposure_times_s", ())),
            parameters=dict(d.get("parameters", {})),
        )

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write ``response.json`` atomically."""
        from camoptics.core.io import write_json

        return write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ResponseCurve:
        """Read a file written by :meth:`save`."""
        from camoptics.core.io import read_json

        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"response file not found: {p}")
        d = read_json(p)
        if not isinstance(d, dict):
            raise ValueError(f"{p}: expected a JSON object, got {type(d).__name__}")
        from camoptics.core.errors import reading

        with reading(p, "a response curve (camoptics response)"):  # its errors name the file
            return cls.from_dict(d)

    def to_json(self) -> str:
        """The JSON text of :meth:`to_dict`."""
        return json.dumps(self.to_dict())


def _finite_or_none(values: tuple[float, ...]) -> list[float | None]:
    """JSON has no NaN: a figure that could not be measured is ``null``."""
    return [float(v) if np.isfinite(v) else None for v in values]


def _nan_for_none(values: Any) -> tuple[float, ...]:
    return tuple(float("nan") if v is None else float(v) for v in values)


def _interp_extrap(
    x: NDArray[np.float64], xp: NDArray[np.float64], fp: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Linear interpolation with linear extrapolation from the end segments."""
    y = np.interp(x, xp, fp)
    lo = x < xp[0]
    hi = x > xp[-1]
    if np.any(lo):
        s = (fp[1] - fp[0]) / (xp[1] - xp[0])
        y[lo] = fp[0] + s * (x[lo] - xp[0])
    if np.any(hi):
        s = (fp[-1] - fp[-2]) / (xp[-1] - xp[-2])
        y[hi] = fp[-1] + s * (x[hi] - xp[-1])
    return y
