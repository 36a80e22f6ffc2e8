"""Vignetting: cos^4 natural falloff x Lensfun's radial polynomial, fitted from flat fields.

The model of the relative illumination of pixel (x, y), channel c, is

    V_c(x, y) = [cos^4(alpha(x, y))] * (1 + k1_c r^2 + k2_c r^4 + k3_c r^6)

(the cos^4 law [2]_ times a radial polynomial, as d'Angelo [3]_) where alpha is the pixel's ray
angle to the optical axis from a calibrated :class:`camoptics.calibration.models.CameraModel`
(optional term, :func:`camoptics.radiometry.falloff.natural_falloff`) and the polynomial is
Lensfun's [1]_ ``pa`` model (Pablo d'Angelo, Hugin): ``C_d = C_s * (1 + k1 r^2 + k2 r^4 + k3 r^6)``.
**r is normalised to the half-diagonal**: r = 1 at the centre of the corner pixel, measured from the
centre (principal point, image centre or fitted). Lensfun's distortion radius is normalised
differently (half the short side); only the vignetting convention is used here. Measured against
lensfunpy 1.18's ``Modifier``: centre ((W-1)/2, (H-1)/2) and half-diagonal ``hypot(W-1, H-1)/2``
reproduce it to 7.3e-5 (float32); the alternatives (W/2, hypot(W, H)/2) are off by 1-4e-2.

Calibrations are keyed by (focal length, f-number, focus distance) and interpolated as Lensfun's
``lfLens::InterpolateVignetting`` does: inverse-distance weighting with power 3.5 in the space
(focal normalised to the focal range, 4 / N, 0.1 / distance_m); the lensfunpy test reproduces
``interpolate_vignetting`` to 1e-6.

A vignetting JSON file is self-contained: it carries the camera intrinsics its cos^4 term used.
Without calibrated intrinsics the fit uses the cos^4 of a distortion-free pinhole of fitted focal
length, ``(1 + a r^2)^-2``, and stores that pinhole as the camera.

The fit's quality figure is the residual of the corrected flats over every tile, and the worst
tile (:func:`flat_field_residual`); dust is left out by :func:`dust_mask`, which looks for small
dark local dips (hysteresis thresholds, as Canny's [4]_) after removing everything radial and
smooth, so it cannot take a falloff the
model misses for dust (the earlier Tukey reweighting of the model's own residual did, and
reported 1.3 % where the corrected flats were 7 % off).

References
----------
.. [1] Lensfun, ``include/lensfun/lensfun.h.in`` (LF_VIGNETTING_MODEL_PA) and
   ``libs/lensfun/mod-color.cpp``, ``libs/lensfun/lens.cpp`` (v0.3.4).
.. [2] B. K. P. Horn, *Robot Vision*, 1986, eq. 10.6 (cos^4 law).
.. [3] P. d'Angelo, "Radiometric alignment and vignetting calibration", ICVS 2007 workshop.
.. [4] J. Canny, "A computational approach to edge detection", IEEE PAMI 8(6), 1986 (the
   hysteresis thresholds of the dust mask).
"""

from __future__ import annotations

import functools
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "SCHEMA",
    "FlatFieldResidual",
    "VignettingEntry",
    "VignettingModel",
    "average_frames",
    "dust_mask",
    "fit_vignetting",
    "flat_field_residual",
    "from_lensfun",
    "measured_flat",
    "pa_polynomial",
    "plot_profile",
    "radius_normalised",
    "render_flat_field",
]

SCHEMA = "camoptics.vignetting/1"
_IDW_POWER = 3.5  # Lensfun lens.cpp, InterpolateVignetting
#: Dust hysteresis thresholds (noise standard deviations) and the largest area (fraction of the
#: frame) one dust region may cover; chosen on the renders of tests/radiometry/test_vignetting.py.
DUST_STRONG_SIGMA = 5.0
DUST_WEAK_SIGMA = 2.0
DUST_MAX_AREA = 0.05
#: Refuse a fit whose corrected flats stay off by more than this (relative RMS beyond noise).
MAX_RESIDUAL = 0.01
#: A residual cell counts when at least this fraction of its tiles is free of dust.
_MIN_CLEAN_CELL = 0.25


def pa_polynomial(r2: ArrayLike, k: ArrayLike) -> NDArray[np.float64]:
    """Lensfun's pa vignetting polynomial ``1 + k1 r^2 + k2 r^4 + k3 r^6``.

    Parameters
    ----------
    r2 : array_like
        Squared normalised radius (r = 1 at the half-diagonal).
    k : array_like
        ``(3,)`` coefficients, or ``(C, 3)`` for C channels (then the result gets a last axis C).

    Returns
    -------
    ndarray
        Relative illumination (1 at the centre).
    """
    r2 = np.asarray(r2, dtype=np.float64)
    k = np.asarray(k, dtype=np.float64)
    if k.shape[-1] != 3:
        raise ValueError(f"expected k with 3 coefficients (k1, k2, k3) in the last axis, got {k.shape}")
    if k.ndim == 1:
        return 1.0 + r2 * (k[0] + r2 * (k[1] + r2 * k[2]))
    r2e = r2[..., None]
    return 1.0 + r2e * (k[:, 0] + r2e * (k[:, 1] + r2e * k[:, 2]))


def _half_diagonal(image_size: tuple[int, int]) -> float:
    w, h = image_size
    return 0.5 * math.hypot(w - 1, h - 1)


def radius_normalised(
    image_size: tuple[int, int],
    centre_px: tuple[float, float] | None = None,
    *,
    out_size: tuple[int, int] | None = None,
) -> NDArray[np.float64]:
    """Squared radius r^2 of every pixel, r = 1 at the corner pixel centre (Lensfun pa).

    Parameters
    ----------
    image_size : tuple of int
        ``(width, height)`` of the image the model was made for, pixels.
    centre_px : tuple of float, optional
        Centre (x, y) in those pixels; default the image centre ((W - 1) / 2, (H - 1) / 2).
    out_size : tuple of int, optional
        Evaluate on a resampled grid of this size (e.g. a half-size decode): the pixel centres
        of the smaller image are mapped to full-size coordinates ``(x + 0.5) W / w - 0.5``.

    Returns
    -------
    ndarray
        ``(h, w)`` float64 squared normalised radius.
    """
    w, h = image_size
    cx, cy = ((w - 1) / 2.0, (h - 1) / 2.0) if centre_px is None else centre_px
    ow, oh = image_size if out_size is None else out_size
    xs = (np.arange(ow, dtype=np.float64) + 0.5) * (w / ow) - 0.5
    ys = (np.arange(oh, dtype=np.float64) + 0.5) * (h / oh) - 0.5
    hd2 = _half_diagonal(image_size) ** 2
    return ((xs[None, :] - cx) ** 2 + (ys[:, None] - cy) ** 2) / hd2


@dataclass(frozen=True)
class VignettingEntry:
    """One calibration: the pa coefficients per channel at one (focal, f-number, distance).

    Attributes
    ----------
    k : tuple of tuple of float
        ``(C, 3)`` pa coefficients (k1, k2, k3) per channel (C = 1 applies to every channel).
    centre_px : tuple of float
        Centre of the polynomial (x, y), pixels of the model's image size.
    focal_length_m, f_number, distance_m : float or None
        The lens setting; ``None`` when not known (distance ``None`` means infinity).
    camera : dict or None
        ``CameraModel.to_dict()`` of the intrinsics whose ray angles gave the cos^4 term, or
        ``None`` when the model has no cos^4 term.
    rms_relative : float or None
        RMS residual of the fit relative to the flat's level (dimensionless).
    """

    k: tuple[tuple[float, float, float], ...]
    centre_px: tuple[float, float]
    focal_length_m: float | None = None
    f_number: float | None = None
    distance_m: float | None = None
    camera: dict[str, Any] | None = None
    rms_relative: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (``distance_m`` infinity becomes ``null``)."""
        return {
            "focal_length_m": self.focal_length_m,
            "f_number": self.f_number,
            "distance_m": None if self.distance_m is None or math.isinf(self.distance_m) else self.distance_m,
            "centre_px": list(self.centre_px),
            "k": [list(r) for r in self.k],
            "camera": self.camera,
            "rms_relative": self.rms_relative,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> VignettingEntry:
        """Inverse of :meth:`to_dict`."""
        k = np.asarray(d["k"], dtype=np.float64)
        if k.ndim != 2 or k.shape[1] != 3:
            raise ValueError(f"vignetting entry k must be (channels, 3), got shape {k.shape}")
        return cls(
            k=tuple(tuple(float(v) for v in r) for r in k),  # type: ignore[misc]
            centre_px=(float(d["centre_px"][0]), float(d["centre_px"][1])),
            focal_length_m=d.get("focal_length_m"),
            f_number=d.get("f_number"),
            distance_m=d.get("distance_m"),
            camera=d.get("camera"),
            rms_relative=d.get("rms_relative"),
        )


def _camera_from_dict(d: dict[str, Any]) -> Any:
    from camoptics.calibration.models import CameraModel

    return CameraModel.from_dict(d)


@functools.lru_cache(maxsize=4)
def _cos4_cached(camera_json: str) -> NDArray[np.float64]:
    from camoptics.radiometry.falloff import natural_falloff

    out = natural_falloff(_camera_from_dict(json.loads(camera_json)))
    out.setflags(write=False)
    return out


def _cos4_map(camera: Any) -> NDArray[np.float64]:
    """cos^4 map of a camera, cached (the ray angles of every pixel take a Newton solve)."""
    return _cos4_cached(json.dumps(camera.to_dict(), sort_keys=True))


@dataclass(frozen=True)
class VignettingModel:
    """Vignetting calibrations of one camera + lens, interpolated between lens settings.

    Attributes
    ----------
    image_size : tuple of int
        ``(width, height)`` in pixels the coefficients refer to.
    entries : tuple of VignettingEntry
    cos4 : bool
        Multiply the polynomial by the cos^4 falloff of the entry's camera.
    focal_range_m : tuple of float or None
        (min, max) focal length used to normalise focal lengths in the interpolation (Lensfun
        uses the lens's range); default the range of the entries.
    source : str
        How it was made ("fit from 5 flats", "lensfun: Canon EF 24-105mm ...").
    """

    image_size: tuple[int, int]
    entries: tuple[VignettingEntry, ...]
    cos4: bool = False
    focal_range_m: tuple[float, float] | None = None
    source: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.entries:
            raise ValueError("a vignetting model needs at least one entry, got none")
        if self.cos4 and any(e.camera is None for e in self.entries):
            raise ValueError("cos4=True needs the camera intrinsics in every entry, got an entry without")
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))

    # --- interpolation -------------------------------------------------------------------------

    def _coords(self, focal: float | None, fnum: float | None, dist: float | None) -> tuple[Any, ...]:
        fr = self.focal_range_m
        if fr is None:
            fs = [e.focal_length_m for e in self.entries if e.focal_length_m is not None]
            fr = (min(fs), max(fs)) if fs else None
        f = None
        if focal is not None and fr is not None:
            f = (focal - fr[0]) / (fr[1] - fr[0]) if fr[1] > fr[0] else focal / fr[0]
        a = None if fnum is None else 4.0 / fnum
        d = 0.0 if dist is None or math.isinf(dist) else 0.1 / dist
        return f, a, d

    def weights(
        self,
        focal_length_m: float | None = None,
        f_number: float | None = None,
        distance_m: float | None = None,
    ) -> NDArray[np.float64]:
        """Interpolation weights of the entries at a lens setting (sum 1).

        Inverse-distance weighting with power 3.5 in (focal / focal range, 4 / N, 0.1 / d), as
        Lensfun's ``InterpolateVignetting`` [1]; an entry within 1e-4 of the setting is used
        alone. A coordinate unknown on either side does not contribute.
        """
        q = self._coords(focal_length_m, f_number, distance_m)
        d2 = np.zeros(len(self.entries))
        for i, e in enumerate(self.entries):
            p = self._coords(e.focal_length_m, e.f_number, e.distance_m)
            d2[i] = sum((a - b) ** 2 for a, b in zip(p, q, strict=True) if a is not None and b is not None)
        dist = np.sqrt(d2)
        if dist.min() < 1e-4:
            w = (dist == dist.min()).astype(float)
        else:
            w = dist ** (-_IDW_POWER)
        return w / w.sum()

    def entry_at(
        self,
        focal_length_m: float | None = None,
        f_number: float | None = None,
        distance_m: float | None = None,
    ) -> VignettingEntry:
        """The entry interpolated at a lens setting (SI units; distance ``None`` = infinity)."""
        if len(self.entries) == 1:
            return self.entries[0]
        w = self.weights(focal_length_m, f_number, distance_m)
        ks = [np.asarray(e.k) for e in self.entries]
        nch = max(k.shape[0] for k in ks)
        k = sum(wi * np.broadcast_to(ki, (nch, 3)) for wi, ki in zip(w, ks, strict=True))
        c = sum(wi * np.asarray(e.centre_px) for wi, e in zip(w, self.entries, strict=True))
        near = self.entries[int(np.argmax(w))]
        return VignettingEntry(
            k=tuple(tuple(float(v) for v in r) for r in np.asarray(k)),  # type: ignore[misc]
            centre_px=(float(c[0]), float(c[1])),
            focal_length_m=focal_length_m,
            f_number=f_number,
            distance_m=distance_m,
            camera=near.camera,
        )

    # --- evaluation ----------------------------------------------------------------------------

    def falloff(
        self,
        focal_length_m: float | None = None,
        f_number: float | None = None,
        distance_m: float | None = None,
        *,
        out_size: tuple[int, int] | None = None,
        channels: int | None = None,
    ) -> NDArray[np.float32]:
        """Relative illumination ``(h, w, C)`` (1 at the centre, < 1 towards the corners).

        Parameters
        ----------
        focal_length_m, f_number, distance_m : float, optional
            Lens setting (metres, dimensionless, metres).
        out_size : tuple of int, optional
            ``(w, h)`` of the image to correct when it differs from the model's (a half-size
            decode); the map is evaluated at that grid's pixel centres.
        channels : int, optional
            Broadcast a one-channel model to this many channels.
        """
        e = self.entry_at(focal_length_m, f_number, distance_m)
        size = self.image_size if out_size is None else (int(out_size[0]), int(out_size[1]))
        sx, sy = size[0] / self.image_size[0], size[1] / self.image_size[1]
        if abs(sx - sy) > 2.0 / min(size):  # a half-size decode drops an odd row/column at most
            raise ValueError(
                f"vignetting model for {self.image_size[0]}x{self.image_size[1]} px cannot correct a "
                f"{size[0]}x{size[1]} image; expected that size or a uniform scale of it"
            )
        r2 = radius_normalised(self.image_size, e.centre_px, out_size=size)
        v = pa_polynomial(r2, np.asarray(e.k))
        if self.cos4:
            cam = _camera_from_dict(e.camera)  # type: ignore[arg-type]
            if size != tuple(cam.image_size):
                cam = cam.scaled(size[0] / cam.image_size[0])
                if tuple(cam.image_size) != size:
                    cam = type(cam)(size, cam.K, cam.dist, cam.lens_model)  # rounding of odd sizes
            v = v * _cos4_map(cam)[..., None]
        if channels is not None and v.shape[-1] == 1:
            v = np.repeat(v, channels, axis=-1)
        return v.astype(np.float32)

    def correct(
        self,
        image: NDArray[np.floating[Any]],
        focal_length_m: float | None = None,
        f_number: float | None = None,
        distance_m: float | None = None,
    ) -> NDArray[np.float32]:
        """Divide a linear ``(H, W[, C])`` image by the falloff (flat-field it)."""
        img = np.asarray(image, dtype=np.float32)
        h, w = img.shape[:2]
        c = img.shape[2] if img.ndim == 3 else 1
        v = self.falloff(focal_length_m, f_number, distance_m, out_size=(w, h), channels=c)
        if v.shape[-1] != c:
            raise ValueError(f"the model has {v.shape[-1]} channels, the image {c}")
        return img / (v if img.ndim == 3 else v[..., 0])

    # --- serialisation -------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict with the schema version."""
        return {
            "schema": SCHEMA,
            "model": "pa (Lensfun): 1 + k1 r^2 + k2 r^4 + k3 r^6, r = 1 at the half-diagonal",
            "image_size": list(self.image_size),
            "cos4": self.cos4,
            "focal_range_m": None if self.focal_range_m is None else list(self.focal_range_m),
            "source": self.source,
            "meta": self.meta,
            "entries": [e.to_dict() for e in self.entries],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> VignettingModel:
        """Inverse of :meth:`to_dict`; refuses other schemas."""
        if d.get("schema") != SCHEMA:
            raise ValueError(f"expected a vignetting file with schema {SCHEMA!r}, got {d.get('schema')!r}")
        fr = d.get("focal_range_m")
        return cls(
            image_size=(int(d["image_size"][0]), int(d["image_size"][1])),
            entries=tuple(VignettingEntry.from_dict(e) for e in d["entries"]),
            cos4=bool(d.get("cos4", False)),
            focal_range_m=None if fr is None else (float(fr[0]), float(fr[1])),
            source=str(d.get("source", "")),
            meta=dict(d.get("meta", {})),
        )

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the model as JSON (atomically)."""
        from camoptics.core.io import write_json

        return write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> VignettingModel:
        """Read a model written by :meth:`save`."""
        from camoptics.core.io import read_json

        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"vignetting file not found: {p}")
        from camoptics.core.errors import reading

        d = read_json(p)
        with reading(p, "a vignetting model (camoptics vignetting)"):  # its errors name the file
            model = cls.from_dict(d)
            w, h = model.image_size
            if not (int(w) == w > 0 and int(h) == h > 0):
                raise ValueError(f"expected a positive image size, got {model.image_size}")
        return model

    def merged(self, other: VignettingModel) -> VignettingModel:
        """A model holding the entries of both (same image size and cos^4 choice)."""
        if other.image_size != self.image_size or other.cos4 != self.cos4:
            raise ValueError(
                f"cannot merge models for {other.image_size} (cos4={other.cos4}) into "
                f"{self.image_size} (cos4={self.cos4})"
            )
        return VignettingModel(
            self.image_size,
            self.entries + other.entries,
            self.cos4,
            self.focal_range_m,
            self.source,
            self.meta,
        )


# ------------------------------------------------------------------------------------------------
# flat fields


def average_frames(frames: Sequence[ArrayLike], darks: Sequence[ArrayLike] | None = None) -> NDArray[np.float32]:
    """Mean of flat frames minus the mean of dark frames, float32 ``(H, W[, C])``."""
    if len(frames) == 0:
        raise ValueError("expected at least one flat-field frame, got none")
    acc = np.zeros(np.shape(frames[0]), dtype=np.float64)
    for f in frames:
        a = np.asarray(f, dtype=np.float64)
        if a.shape != acc.shape:
            raise ValueError(f"flat frames must share one shape, got {a.shape} and {acc.shape}")
        acc += a
    acc /= len(frames)
    if darks:
        d = np.mean([np.asarray(x, dtype=np.float64) for x in darks], axis=0)
        if d.shape != acc.shape:
            raise ValueError(f"dark frames must have the flats' shape {acc.shape}, got {d.shape}")
        acc -= d
    return acc.astype(np.float32)


def measured_flat(
    frames: Sequence[ArrayLike],
    darks: Sequence[ArrayLike] | None = None,
    *,
    centre_fraction: float = 0.05,
) -> NDArray[np.float32]:
    """A measured flat for division: averaged, dark-subtracted, 1 at the image centre.

    ``corrected = image / flat``. Each channel is normalised by the median of a central window
    (``centre_fraction`` of each side), so the centre keeps its level, as with the fitted model.
    """
    flat = average_frames(frames, darks)
    h, w = flat.shape[:2]
    hh, ww = max(1, int(h * centre_fraction)), max(1, int(w * centre_fraction))
    win = flat[(h - hh) // 2 : (h + hh) // 2 + 1, (w - ww) // 2 : (w + ww) // 2 + 1]
    ref = np.median(win.reshape(-1, *flat.shape[2:]), axis=0)
    if np.any(ref <= 0):
        raise ValueError(f"expected a positive flat field at the centre, got {ref}")
    out = flat / ref
    return np.maximum(out, np.float32(1e-6)).astype(np.float32)


def _block_median(
    img: NDArray[np.float32], block: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Median of ``block x block`` tiles (robust to dust and noise) and the tile centres (px)."""
    h, w = img.shape[:2]
    hb, wb = h // block, w // block
    tiles = img[: hb * block, : wb * block].reshape(hb, block, wb, block, -1)
    med = np.median(tiles.transpose(0, 2, 4, 1, 3).reshape(hb, wb, -1, block * block), axis=-1)
    xs = np.arange(wb) * block + (block - 1) / 2.0
    ys = np.arange(hb) * block + (block - 1) / 2.0
    gx, gy = np.meshgrid(xs, ys)
    return med.astype(np.float64), gx, gy


def _default_block(h: int, w: int) -> int:
    return max(2, min(h, w) // 64)


def _ring_statistic(values: NDArray[np.float64], rings: NDArray[np.int64], stat: Any) -> NDArray[np.float64]:
    """``stat`` (an ``scipy.ndimage`` labelled statistic) of ``values`` over each ring, per element."""
    labels = np.unique(rings)
    out = np.asarray(stat(values, labels=rings, index=labels), dtype=np.float64)
    lut = np.zeros(int(rings.max()) + 1)
    lut[labels] = out
    return lut[rings]


def dust_mask(
    corrected: ArrayLike,
    radius: ArrayLike,
    ring_width: float,
    *,
    strong: float = DUST_STRONG_SIGMA,
    weak: float = DUST_WEAK_SIGMA,
    max_area: float = DUST_MAX_AREA,
) -> NDArray[np.bool_]:
    """Dust shadows in a grid of tile values of a flat divided by its vignetting (about 1).

    Dust is small, local and dark; vignetting is smooth, global and radial. So the test for
    dust never looks at the vignetting model's residual itself: first the median of each ring
    of equal radius is subtracted (anything radially symmetric, such as a falloff the model
    has not yet fitted, is gone, however strong), then a median filter a quarter of the short
    side wide (smooth non-radial structure, such as an off-centre falloff, is gone), and what
    is left is compared with the noise of the tiles (1.4826 x the median absolute value in
    rings five tiles wide). Tiles below ``-weak`` sigma that are connected to one below
    ``-strong`` sigma (hysteresis, as Canny's edge linking) are dust, unless the connected
    region covers more than ``max_area`` of the frame (that is not dust but a large-scale
    shading the model must explain, so it stays in the fit and in its residual); the mask is
    grown by one tile to take the shadow's faint rim.

    Parameters
    ----------
    corrected : array_like
        ``(rows, cols)`` tile values of flat / fitted falloff (channels averaged), near 1.
    radius : array_like
        ``(rows, cols)`` normalised radius of each tile from the falloff's centre.
    ring_width : float
        Ring width in the units of ``radius`` (one tile).
    strong, weak : float
        Hysteresis thresholds in noise standard deviations (defaults: module constants).
    max_area : float
        Largest fraction of the tiles one dust region may cover.

    Returns
    -------
    ndarray of bool
        ``(rows, cols)``: True on dust.

    References
    ----------
    .. [1] J. Canny, "A computational approach to edge detection", IEEE PAMI 8(6), 1986
       (hysteresis thresholding).
    """
    from scipy import ndimage

    q = np.asarray(corrected, dtype=np.float64)
    r = np.asarray(radius, dtype=np.float64)
    if q.shape != r.shape or q.ndim != 2:
        raise ValueError(f"expected tile values and radii of one (rows, cols) shape, got {q.shape} and {r.shape}")
    rings = np.floor(r / ring_width).astype(np.int64)
    d = q - _ring_statistic(q, rings, ndimage.median)
    win = max(3, round(min(q.shape) / 4) | 1)
    d = d - ndimage.median_filter(d, size=win, mode="reflect")
    sigma = 1.4826 * _ring_statistic(np.abs(d), rings // 5, ndimage.median) + 1e-12
    lab, n = ndimage.label(d < -weak * sigma)
    if n == 0:
        return np.zeros(q.shape, dtype=bool)
    idx = np.arange(1, n + 1)
    has_strong = np.asarray(ndimage.maximum(d < -strong * sigma, lab, index=idx)) > 0
    area = np.bincount(lab.ravel(), minlength=n + 1)[1:]
    keep = np.r_[False, has_strong & (area <= max_area * q.size)]
    return ndimage.binary_dilation(keep[lab], iterations=1)


@dataclass(frozen=True)
class FlatFieldResidual:
    """How flat the flats come out after a vignetting correction: the model's quality figure.

    Every value is relative to the corrected flat's level (dimensionless). The frame is cut into
    cells (about 16 across the short side); a cell's value is the mean of its pixels outside
    the dusty tiles (tiles of about 1/64 of the short side), and every cell at least a quarter
    free of dust counts: the corners, where a falloff model fails first, are never left out.

    Attributes
    ----------
    rms : float
        RMS over the cells and channels of (cell / level - 1).
    max : float
        The worst cell's ``|cell / level - 1|``.
    max_radius : float
        Normalised radius (1 = corner) of the worst cell.
    noise_rms : float
        The RMS that noise alone gives the cells (from the pixels' second differences, which a
        smooth falloff does not move): ``rms`` near ``noise_rms`` means the model fits to the
        noise; ``beyond_noise_rms = sqrt(rms^2 - noise_rms^2)`` is the model's own error.
    beyond_noise_rms : float
    cells : int
        Cells counted.
    cell_px : int
        Cell side in pixels of the flats.
    dust_fraction : float
        Fraction of tiles found dusty (:func:`dust_mask`) and left out.
    """

    rms: float
    max: float
    max_radius: float
    noise_rms: float
    beyond_noise_rms: float
    cells: int
    cell_px: int
    dust_fraction: float

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (``_relative``: fractions of the level)."""
        return {
            "rms_relative": self.rms,
            "max_relative": self.max,
            "max_at_radius": self.max_radius,
            "noise_rms_relative": self.noise_rms,
            "beyond_noise_rms_relative": self.beyond_noise_rms,
            "cells": self.cells,
            "cell_px": self.cell_px,
            "dust_tile_fraction": self.dust_fraction,
        }


def _residual_of_corrected(
    q: NDArray[np.float64],
    r_tiles: NDArray[np.float64],
    ring_width: float,
    block: int,
    dust: NDArray[np.bool_] | None = None,
) -> FlatFieldResidual:
    """:class:`FlatFieldResidual` of a corrected flat ``q`` (pixels, (h, w, C))."""
    h, w, nch = q.shape
    med, _, _ = _block_median(q.astype(np.float32), block)
    hb, wb = med.shape[:2]
    levels = np.median(med.reshape(-1, nch), axis=0)
    if np.any(levels <= 0):
        raise ValueError(f"expected a positive corrected flat, got levels {levels.tolist()}")
    if dust is None:
        dust = dust_mask((med / levels).mean(axis=-1), r_tiles, ring_width)
    if not dust.all():  # the level of the clean tiles: dust would pull it down and offset every cell
        levels = np.median(med[~dust], axis=0)
    # cell values are pixel means over the tiles outside dust (a mean is 1.25x less noisy than a
    # median, and the dust is masked already)
    tmean = q[: hb * block, : wb * block].reshape(hb, block, wb, block, nch).mean(axis=(1, 3)) / levels
    # pixel noise from second differences along rows: a smooth falloff does not move them
    d2 = np.abs(q[:, 2:] - 2 * q[:, 1:-1] + q[:, :-2])
    m = max(1, round(min(h, w) / 16 / block))
    vals, sig2, radii = [], [], []
    for i0 in range(0, hb - m + 1 if hb >= m else 1, m):
        for j0 in range(0, wb - m + 1 if wb >= m else 1, m):
            ok = ~dust[i0 : i0 + m, j0 : j0 + m]
            if ok.sum() < _MIN_CLEAN_CELL * ok.size:
                continue  # mostly dust: a few tiles would make a noisy cell, not a measure of the fit
            vals.append(tmean[i0 : i0 + m, j0 : j0 + m][ok].mean(axis=0) - 1.0)
            y0, x0 = i0 * block, j0 * block
            patch = d2[y0 : y0 + m * block, x0 : max(x0 + 1, min(x0 + m * block, w - 2))]
            s_px = 1.4826 * np.median(patch.reshape(-1, nch), axis=0) / math.sqrt(6) / levels
            sig2.append(s_px**2 / (ok.sum() * block * block))
            radii.append(float(r_tiles[i0 : i0 + m, j0 : j0 + m][ok].mean()))
    if not vals:
        raise ValueError("every tile of the flat looks dusty; expected a flat field of a uniform target")
    res = np.abs(np.array(vals))
    worst = np.unravel_index(int(np.argmax(res)), res.shape)
    rms = float(np.sqrt(np.mean(res**2)))
    noise = float(np.sqrt(np.mean(sig2)))
    return FlatFieldResidual(
        rms=rms,
        max=float(res.max()),
        max_radius=radii[worst[0]],
        noise_rms=noise,
        beyond_noise_rms=float(math.sqrt(max(0.0, rms**2 - noise**2))),
        cells=len(vals),
        cell_px=m * block,
        dust_fraction=float(dust.mean()),
    )


def flat_field_residual(
    model: VignettingModel,
    flats: Sequence[ArrayLike] | ArrayLike,
    *,
    darks: Sequence[ArrayLike] | None = None,
    focal_length_m: float | None = None,
    f_number: float | None = None,
    distance_m: float | None = None,
    block: int | None = None,
) -> FlatFieldResidual:
    """How flat a vignetting model makes flat fields: the residual over every tile, dust aside.

    The flats (averaged, darks subtracted) are divided by the model's falloff at the lens
    setting; the result is measured cell by cell against its own level (the median), with dust
    found by :func:`dust_mask` (which cannot take a smooth falloff for dust). Use it to check
    a model on flats it was not fitted to; :func:`fit_vignetting` reports it for its own flats.

    Parameters
    ----------
    model : VignettingModel
    flats : sequence of ndarray, or one ndarray
        Linear flat-field frames ``(H, W[, C])`` at that lens setting (the model's size or a
        uniform scale of it).
    darks : sequence of ndarray, optional
        Matching dark frames.
    focal_length_m, f_number, distance_m : float, optional
        The lens setting (metres, -, metres).
    block : int, optional
        Tile side in pixels (default about 1/64 of the short side).

    Returns
    -------
    FlatFieldResidual
    """
    frames = ([np.asarray(flats)] if isinstance(flats, np.ndarray)
              else [np.asarray(f) for f in cast("Sequence[ArrayLike]", flats)])
    flat = average_frames(frames, darks).astype(np.float64)
    if flat.ndim == 2:
        flat = flat[..., None]
    h, w, nch = flat.shape
    fall = model.falloff(focal_length_m, f_number, distance_m, out_size=(w, h), channels=nch)
    if fall.shape[-1] != nch:
        raise ValueError(f"the model has {fall.shape[-1]} channels, the flats {nch}")
    b = block or _default_block(h, w)
    e = model.entry_at(focal_length_m, f_number, distance_m)
    s = w / model.image_size[0]
    hb, wb = h // b, w // b
    xs = (np.arange(wb) * b + (b - 1) / 2.0 + 0.5) / s - 0.5
    ys = (np.arange(hb) * b + (b - 1) / 2.0 + 0.5) / s - 0.5
    hd = _half_diagonal(model.image_size)
    r_t = np.hypot(xs[None, :] - e.centre_px[0], ys[:, None] - e.centre_px[1]) / hd
    return _residual_of_corrected(flat / fall, r_t, b / s / hd, b)


def _pinhole_camera(size: tuple[int, int], centre: tuple[float, float], a: float) -> Any:
    """The distortion-free camera whose cos^4 is ``(1 + a r^2)^-2`` (r = 1 at the half-diagonal)."""
    from camoptics.calibration.models import CameraModel

    f = _half_diagonal(size) / math.sqrt(a)
    K = [[f, 0.0, centre[0]], [0.0, f, centre[1]], [0.0, 0.0, 1.0]]
    return CameraModel(size, K, [0.0, 0.0, 0.0, 0.0, 0.0], "opencv5")


def _fit_tiles(
    med: NDArray[np.float64],
    fx: NDArray[np.float64],
    fy: NDArray[np.float64],
    hd: float,
    c0: tuple[float, float],
    *,
    fit_centre: bool,
    pinhole: bool,
    ring_width: float,
    iterations: int = 3,
) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple[float, float], float, NDArray[np.bool_]]:
    """Least-squares fit of ``level_c (1 + a r^2)^-2 (1 + k1 r^2 + k2 r^4 + k3 r^6)`` to tile medians.

    Variable projection: for given centre and ``a`` (the nonlinear parameters, when fitted) the
    level and ``level * k`` of each channel are a linear least-squares solution. Residuals are
    relative (divided by the previous prediction), so the dark corners count as much as the
    centre. Dust is found after each pass by :func:`dust_mask` and left out of the next.

    Returns
    -------
    k : (C, 3), levels : (C,), centre, a, dust : (rows, cols) bool
    """
    from scipy.optimize import least_squares

    nch = med.shape[-1]
    X, Y = fx.ravel(), fy.ravel()
    T = med.reshape(-1, nch)
    use = np.ones(X.size, dtype=bool)
    weight = 1.0 / np.maximum(np.abs(T), 1e-12)

    def unpack(p: NDArray[np.float64]) -> tuple[float, float, float]:
        cx, cy = (float(p[0]), float(p[1])) if fit_centre else c0
        return cx, cy, (float(p[-1]) ** 2 if pinhole else 0.0)  # a = t^2 >= 0 without bounds

    def design(p: NDArray[np.float64], sel: Any = slice(None)) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        cx, cy, a = unpack(p)
        r2 = ((X[sel] - cx) ** 2 + (Y[sel] - cy) ** 2) / hd**2
        g = 1.0 / (1.0 + a * r2) ** 2
        return np.stack([g, g * r2, g * r2**2, g * r2**3], axis=-1), r2

    def solve(p: NDArray[np.float64], sel: NDArray[np.bool_]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        A, _ = design(p, sel)
        coefs, res = [], []
        for c in range(nch):
            wc = weight[sel, c]
            cf, *_ = np.linalg.lstsq(A * wc[:, None], T[sel, c] * wc, rcond=None)
            coefs.append(cf)
            res.append((T[sel, c] - A @ cf) * wc)
        return np.array(coefs), np.concatenate(res)

    # the two or three nonlinear parameters are found on every other tile in each direction
    # (plenty for them, and 4x faster); the linear ones then on every tile
    sub: NDArray[np.bool_] = np.zeros(med.shape[:2], dtype=bool)
    sub[::2, ::2] = True
    sub = sub.ravel()
    p = np.array([*(c0 if fit_centre else ()), *((0.5,) if pinhole else ())], dtype=np.float64)
    dust = np.zeros(med.shape[:2], dtype=bool)
    for _ in range(iterations):
        if p.size:
            sel = use & sub
            p = least_squares(lambda q, sel=sel: solve(q, sel)[1], p, method="lm", x_scale="jac").x
        coefs, _ = solve(p, use)
        A, r2 = design(p)
        pred = A @ coefs.T
        if np.any(pred <= 0):
            raise ValueError("the vignetting fit went non-positive; expected flat fields of a uniform target")
        weight = 1.0 / pred
        q = (T / pred).mean(axis=1).reshape(med.shape[:2])
        dust = dust_mask(q, np.sqrt(r2).reshape(med.shape[:2]), ring_width)
        use = ~dust.ravel()
        if use.sum() < 16:
            raise ValueError(f"only {int(use.sum())} tiles are free of dust; expected a flat field of a uniform target")
    if p.size:
        p = least_squares(lambda q: solve(q, use & sub)[1], p, method="lm", x_scale="jac").x
    coefs, _ = solve(p, use)
    cx, cy, a = unpack(p)
    return coefs[:, 1:] / coefs[:, :1], coefs[:, 0], (cx, cy), a, dust


def fit_vignetting(
    flats: Sequence[ArrayLike] | ArrayLike,
    *,
    darks: Sequence[ArrayLike] | None = None,
    camera: Any = None,
    cos4: bool | None = None,
    centre: str | tuple[float, float] = "principal",
    focal_length_m: float | None = None,
    f_number: float | None = None,
    distance_m: float | None = None,
    block: int | None = None,
    image_size: tuple[int, int] | None = None,
    max_residual: float | None = MAX_RESIDUAL,
) -> VignettingModel:
    """Fit the vignetting model to flat-field frames, per channel, with dust left out.

    Steps: average the flats and subtract the averaged darks; divide by the camera's cos^4
    falloff (when given); take medians of ``block x block`` tiles (specks smaller than half a
    tile do not move a median); fit ``level_c (1 + k1 r^2 + k2 r^4 + k3 r^6)`` per channel by
    least squares on relative residuals, after each pass leaving out the dust that
    :func:`dust_mask` finds (small, local and dark: it cannot take a smooth falloff for dust);
    then measure the corrected flats over every tile (:func:`flat_field_residual`).

    Without a camera the natural falloff is unknown, and the polynomial alone cannot follow a
    strong one (the cos^4 of a wide lens with a 0.2 corner is off by 6-10 % in the polynomial's
    best fit, measured on the renders of tests/radiometry/test_vignetting.py). So the fit then
    includes the cos^4 of a distortion-free pinhole camera of fitted focal length,
    ``(1 + a r^2)^-2``, and fits the centre (a principal point a few pixels off the image
    centre costs several percent on a strong falloff); the model stores that pinhole as its
    camera. ``cos4=False`` fits the polynomial alone.

    Parameters
    ----------
    flats : sequence of ndarray, or one ndarray
        Linear flat-field frames ``(H, W[, C])`` of a uniform diffuse target (e.g. decoded with
        :func:`camoptics.radiometry.raw.decode_raw`), all at one lens setting.
    darks : sequence of ndarray, optional
        Matching dark frames in the same units.
    camera : camoptics.calibration.models.CameraModel, optional
        Calibrated intrinsics: gives the principal point and the cos^4 term.
    cos4 : bool, optional
        Include a cos^4 term: the camera's (default when a camera is given), or without a camera
        a fitted pinhole's (default without one); ``False``: the polynomial alone.
    centre : "principal", "image", "fit" or (x, y)
        Polynomial centre: the camera's principal point (fitted when there is no camera), the
        image centre, fitted, or given in pixels.
    focal_length_m, f_number, distance_m : float, optional
        The lens setting, stored as the entry's key (metres, -, metres).
    block : int, optional
        Tile size for the medians, pixels (default: about 1/64 of the short side, >= 2).
    image_size : tuple of int, optional
        ``(w, h)`` the model refers to when the flats are a resampled (e.g. half-size) decode
        of it; default the flats' own size.
    max_residual : float or None
        Refuse a model whose corrected flats stay off by more than this beyond noise
        (``FlatFieldResidual.beyond_noise_rms``, relative; default 1 %); ``None`` accepts
        any fit.

    Returns
    -------
    VignettingModel
        One entry; ``meta`` holds the fit diagnostics and ``meta["residual"]`` the
        :class:`FlatFieldResidual` of the corrected flats.

    Raises
    ------
    ValueError
        Bad input, or a fit whose residual beyond noise exceeds ``max_residual`` (the message
        says whether a camera model (``--camera``) or a measured flat is the remedy).
    """
    frames = ([np.asarray(flats)] if isinstance(flats, np.ndarray)
              else [np.asarray(f) for f in cast("Sequence[ArrayLike]", flats)])
    flat = average_frames(frames, darks)
    if flat.ndim == 2:
        flat = flat[..., None]
    h, w, nch = flat.shape
    size = (w, h) if image_size is None else (int(image_size[0]), int(image_size[1]))
    s = w / size[0]
    if cos4 and camera is None:
        raise ValueError("cos4=True needs a camera model for the ray angles, got camera=None")
    use_cam_cos4 = camera is not None and cos4 is not False
    pinhole = camera is None and cos4 is not False
    if camera is not None and tuple(camera.image_size) != size:
        raise ValueError(f"camera image size {tuple(camera.image_size)} does not match the model size {size}")
    if use_cam_cos4:
        cam_s = camera if s == 1 else camera.scaled(s)
        # np.divide: numpy 2.4's stubs type this float32 / float32 as complex128
        flat = np.divide(flat, _cos4_map(cam_s)[..., None].astype(np.float32))
    b = block or _default_block(h, w)
    med, gx, gy = _block_median(flat, b)
    # tile centres in the model's pixel coordinates
    fx, fy = (gx + 0.5) / s - 0.5, (gy + 0.5) / s - 0.5
    hd = _half_diagonal(size)
    fit_centre = centre == "fit" or (centre == "principal" and camera is None)
    if isinstance(centre, str):
        if centre not in ("principal", "image", "fit"):
            raise ValueError(f"centre must be 'principal', 'image', 'fit' or (x, y), got {centre!r}")
        if centre == "principal" and camera is not None:
            c0 = (float(camera.K[0, 2]), float(camera.K[1, 2]))
        else:
            c0 = ((size[0] - 1) / 2.0, (size[1] - 1) / 2.0)
    else:
        c0 = (float(centre[0]), float(centre[1]))
    k, levels, (cx, cy), a, dust = _fit_tiles(
        med, fx, fy, hd, c0, fit_centre=fit_centre, pinhole=pinhole, ring_width=b / s / hd
    )
    cam_dict = None
    natural = "none"
    if use_cam_cos4:
        cam_dict, natural = camera.to_dict(), "cos^4 of the given camera's ray angles"
    elif pinhole and a > 1e-9:
        cam_dict = _pinhole_camera(size, (cx, cy), a).to_dict()
        natural = f"cos^4 of a distortion-free pinhole of fitted focal length {hd / math.sqrt(a):.1f} px (no camera)"
    k3 = cast("tuple[tuple[float, float, float], ...]", tuple(tuple(float(v) for v in r) for r in k))
    provisional = VignettingModel(
        size,
        (VignettingEntry(k=k3, centre_px=(cx, cy), camera=cam_dict),),
        cos4=cam_dict is not None,
    )
    fall = provisional.falloff(out_size=(w, h), channels=nch).astype(np.float64)
    raw_flat = average_frames(frames, darks).astype(np.float64)
    raw_flat = raw_flat[..., None] if raw_flat.ndim == 2 else raw_flat
    r_t = np.hypot(fx - cx, fy - cy) / hd
    resid = _residual_of_corrected(raw_flat / fall, r_t, b / s / hd, b, dust=dust)
    if max_residual is not None and resid.beyond_noise_rms > max_residual:
        if camera is not None:
            remedy = (
                "the falloff is not cos^4 x a radial polynomial (mechanical vignetting?): use a measured flat "
                "(correct --flat) instead"
            )
        elif cos4 is False:
            remedy = "the polynomial alone does not follow this falloff: fit a cos^4 term too, or give --camera"
        else:
            remedy = "give the calibrated camera (--camera) so the natural falloff comes from its ray angles"
        raise ValueError(
            f"vignetting fit leaves the corrected flats off by {100 * resid.beyond_noise_rms:.2f} % RMS beyond noise "
            f"(worst tile {100 * resid.max:.2f} % at r = {resid.max_radius:.2f}), expected at most "
            f"{100 * max_residual:.2g} %; {remedy}"
        )
    entry = VignettingEntry(
        k=tuple(tuple(float(v) for v in r) for r in k),  # type: ignore[misc]
        centre_px=(float(cx), float(cy)),
        focal_length_m=focal_length_m,
        f_number=f_number,
        distance_m=distance_m,
        camera=cam_dict,
        rms_relative=resid.rms,
    )
    meta = {
        "frames": len(frames),
        "dark_frames": len(darks) if darks else 0,
        "tile_px": b,
        "tiles": int(med.shape[0] * med.shape[1]),
        "dust_tile_fraction": float(dust.mean()),
        "centre": ("fit" if fit_centre else centre) if isinstance(centre, str) else "given",
        "natural_falloff": natural,
        "levels": levels.tolist(),
        "residual": resid.to_dict(),
    }
    return VignettingModel(
        size, (entry,), cos4=cam_dict is not None, source=f"fit from {len(frames)} flat frame(s)", meta=meta
    )


def render_flat_field(
    image_size: tuple[int, int],
    k: ArrayLike,
    *,
    camera: Any = None,
    centre_px: tuple[float, float] | None = None,
    level: float = 0.7,
    noise_sigma: float = 0.0,
    dust: int = 0,
    seed: int = 0,
) -> NDArray[np.float32]:
    """Render a flat field with a known vignetting model (ground truth for tests and the demo).

    ``level * cos^4(alpha) * (1 + k1 r^2 + k2 r^4 + k3 r^6)`` per channel, plus Gaussian noise of
    ``noise_sigma`` (relative to 1) and ``dust`` dark specks (Gaussian blobs of 0.5-2 % of the
    diagonal in radius that absorb 10-40 %).

    Parameters
    ----------
    image_size : tuple of int
        ``(w, h)`` pixels.
    k : array_like
        ``(3,)`` or ``(C, 3)`` pa coefficients.
    camera : CameraModel, optional
        Adds its cos^4 term; its principal point is the default centre.
    centre_px : tuple of float, optional
        Polynomial centre (default: principal point, else image centre).
    level, noise_sigma : float
        Centre level and noise standard deviation (dimensionless, linear units).
    dust : int
        Number of dust specks.
    seed : int
        Random seed.

    Returns
    -------
    ndarray
        ``(h, w, C)`` float32.
    """
    w, h = image_size
    if centre_px is None and camera is not None:
        centre_px = (float(camera.K[0, 2]), float(camera.K[1, 2]))
    kk = np.atleast_2d(np.asarray(k, dtype=np.float64))
    v = pa_polynomial(radius_normalised(image_size, centre_px), kk)
    if camera is not None:
        v = v * _cos4_map(camera)[..., None]
    img = level * v
    rng = np.random.default_rng(seed)
    if dust:
        yy, xx = np.mgrid[0:h, 0:w]
        shade = np.ones((h, w))
        for _ in range(dust):
            x0, y0 = rng.uniform(0, w), rng.uniform(0, h)
            rad = rng.uniform(0.005, 0.02) * math.hypot(w, h)  # 3-12 px at 640 x 480
            depth = rng.uniform(0.1, 0.4)
            shade *= 1 - depth * np.exp(-((xx - x0) ** 2 + (yy - y0) ** 2) / (2 * rad**2))
        img = img * shade[..., None]
    if noise_sigma:
        img = img + rng.normal(0.0, noise_sigma, img.shape)
    return img.astype(np.float32)


# ------------------------------------------------------------------------------------------------
# Lensfun


def from_lensfun(
    camera_maker: str,
    camera_model: str,
    lens_maker: str,
    lens_model: str,
    image_size: tuple[int, int],
) -> VignettingModel:
    """Import a lens's pa vignetting calibrations from Lensfun's database (via lensfunpy).

    Every pa entry becomes a :class:`VignettingEntry` (focal mm -> m, distance m), centred at the
    image centre; the interpolation then matches Lensfun's own. Not carried over: the lens's
    optical-centre offsets (``center_x``, ``center_y``; 0 for most lenses) and a rescaling for a
    camera whose crop factor differs from the calibration's (the source string notes it). Needs the optional extra
    ``lensfun`` (``pip install lensfunpy``).

    Raises
    ------
    ValueError
        lensfunpy missing, camera or lens not found, or no pa vignetting data.
    """
    try:
        import lensfunpy
    except ImportError:
        raise ValueError(
            "importing from Lensfun needs lensfunpy; install the extra: pip install 'camoptics[lensfun]'"
        ) from None
    db = lensfunpy.Database()
    cams = db.find_cameras(camera_maker, camera_model)
    if not cams:
        raise ValueError(
            f"camera {camera_maker!r} {camera_model!r} not in Lensfun's database (note: Nikon is 'Nikon Corporation')"
        )
    lenses = db.find_lenses(cams[0], lens_maker, lens_model)
    if not lenses:
        raise ValueError(f"lens {lens_maker!r} {lens_model!r} not found for {cams[0].model}")
    lens = lenses[0]
    entries = []
    for c in lens.calib_vignetting:
        if c.model != lensfunpy.VignettingModel.PA:
            continue
        entries.append(
            VignettingEntry(
                k=(tuple(float(t) for t in c.terms[:3]),),  # type: ignore[arg-type]
                centre_px=((image_size[0] - 1) / 2.0, (image_size[1] - 1) / 2.0),
                focal_length_m=float(c.focal) * 1e-3,
                f_number=float(c.aperture),
                distance_m=float(c.distance),
            )
        )
    if not entries:
        raise ValueError(f"Lensfun has no pa vignetting calibration for {lens.model}")
    note = ""
    if abs(cams[0].crop_factor - lens.crop_factor) > 1e-3:
        note = f"; lens calibrated at crop {lens.crop_factor:g}, camera crop {cams[0].crop_factor:g}"
    return VignettingModel(
        image_size=image_size,
        entries=tuple(entries),
        cos4=False,
        focal_range_m=(float(lens.min_focal) * 1e-3, float(lens.max_focal) * 1e-3),
        source=f"lensfun: {cams[0].maker} {cams[0].model} + {lens.maker} {lens.model}{note}",
    )


# ------------------------------------------------------------------------------------------------
# plot


def plot_profile(
    model: VignettingModel,
    path: str | os.PathLike[str],
    *,
    flat: NDArray[np.floating[Any]] | None = None,
    focal_length_m: float | None = None,
    f_number: float | None = None,
    distance_m: float | None = None,
) -> Path:
    """Plot the falloff along the diagonal from the centre to the corner (PNG, atomic)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from camoptics.core.io import atomic_path

    v = model.falloff(focal_length_m, f_number, distance_m)
    h, w = v.shape[:2]
    n = min(h, w) // 2
    t = np.linspace(0, 1, n)
    ys = np.round((h - 1) / 2 + t * (h - 1) / 2).astype(int)
    xs = np.round((w - 1) / 2 + t * (w - 1) / 2).astype(int)
    fig, ax = plt.subplots(figsize=(6, 4))
    colours = ["tab:red", "tab:green", "tab:blue"] if v.shape[-1] == 3 else ["k"] * v.shape[-1]
    for c in range(v.shape[-1]):
        ax.plot(t, v[ys, xs, c], color=colours[c], label=f"model ch{c}")
        if flat is not None:
            f = np.asarray(flat, dtype=np.float64)
            f = f[..., None] if f.ndim == 2 else f
            fc = f[..., min(c, f.shape[-1] - 1)]
            ref = np.median(fc[(h - 1) // 2 - 2 : (h - 1) // 2 + 3, (w - 1) // 2 - 2 : (w - 1) // 2 + 3])
            ax.plot(t, fc[ys, xs] / ref, ".", ms=2, color=colours[c], alpha=0.4)
    ax.set_xlabel("r (1 = corner, along the diagonal)")
    ax.set_ylabel("relative illumination")
    ax.set_title(model.source or "vignetting")
    ax.grid(alpha=0.3)
    ax.legend()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)
    return Path(path)
