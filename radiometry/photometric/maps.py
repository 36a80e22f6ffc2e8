"""Reflectance maps R(p, q) and R(f, g), iso-brightness plots, and the image irradiance equation.

A reflectance map gives image brightness as a function of surface orientation for one material,
one viewer and a fixed set of distant light sources (Horn 1977 [2]_). Here it is built from any
reflectance function (Woodham's reflectance maps [1]_ are special cases) of
:mod:`camoptics.radiometry.reflectance` and any number of sources with intensities: ``R(p, q) =
sum_k E_k phi(n(p, q), s_k, v)`` (several sources as Horn and Sjoberg [3]_), in gradient space or in
stereographic coordinates (which also cover the occluding contour ``f^2 + g^2 = 4``). Viewer frame
and signs as in :mod:`camoptics.radiometry.photometric.gradient`.

References
----------
.. [1] R. J. Woodham, "Photometric method for determining shape from shading": eqs. 11 and 12
   (R2 and R3 in gradient space), eq. 13 (R2 in stereographic coordinates), eq. 14 (the image
   irradiance equation), Figures 11, 12 and 18.
.. [2] B. K. P. Horn, "Understanding image intensities", *Artificial Intelligence* 8, 201-231,
   1977 (the reflectance map).
.. [3] B. K. P. Horn and R. W. Sjoberg, "Calculating the reflectance map", *Applied Optics*
   18(11), 1770-1779, 1979 (several sources; a Lambertian surface under unshadowed point sources
   sees one effective source).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.radiometry.photometric.gradient import (
    VIEW,
    gradient_to_light,
    gradients_to_normals,
    height_to_gradients,
    light_to_gradient,
    stereographic_to_normals,
)

__all__ = [
    "ReflectanceMap",
    "effective_source",
    "image_irradiance",
    "lambertian_map_fg",
    "lambertian_map_pq",
    "maria_map_pq",
    "plot_reflectance_map",
    "plot_woodham_figures",
    "reflectance_map",
    "reflectance_map_fg",
    "reflectance_map_pq",
]

Array = NDArray[np.float64]


def _sources(lights: ArrayLike, intensities: ArrayLike | None) -> tuple[Array, Array]:
    s = np.asarray(lights, dtype=np.float64)
    if s.ndim == 1:
        s = s[None]
    if s.ndim != 2 or s.shape[1] != 3:
        raise ValueError(f"lights: expected (K, 3) directions, got shape {np.shape(lights)}")
    norm = np.linalg.norm(s, axis=1, keepdims=True)
    if np.any(norm == 0):
        raise ValueError("lights: expected non-zero directions, got a zero vector")
    e = np.ones(len(s)) if intensities is None else np.asarray(intensities, np.float64).ravel()
    if e.shape != (len(s),):
        raise ValueError(f"intensities: expected {len(s)} values (one per light), got {e.shape}")
    return s / norm, e


def _scalar_or_array(a: Array) -> Any:
    """A Python float for a scalar result (docs/conventions.md), the array otherwise."""
    return float(a) if a.ndim == 0 else a


def reflectance_map(
    normals: ArrayLike,
    lights: ArrayLike,
    intensities: ArrayLike | None = None,
    reflectance: str | Callable[..., Array] = "lambertian",
    view: ArrayLike = VIEW,
    **params: Any,
) -> Array:
    """Brightness ``sum_k E_k phi(n, s_k, v)`` of normals under K distant sources.

    Parameters
    ----------
    normals : array_like, shape (..., 3)
    lights : array_like, shape (K, 3) or (3,)
        Directions towards the sources.
    intensities : array_like, shape (K,), optional
        Source intensities (default 1 each).
    reflectance : str or callable
        Name in :data:`camoptics.radiometry.reflectance.REFLECTANCE_FUNCTIONS` or ``phi(n, s, v)``.
    **params
        Reflectance parameters (``albedo=``, ``rho=``, ``sigma=`` ...).

    Returns
    -------
    ndarray, shape (...)
        Dimensionless brightness; 0 for normals facing away from the viewer.
    """
    from camoptics.radiometry.reflectance import reflectance_function

    phi = (
        reflectance_function(reflectance, **params) if isinstance(reflectance, str) else reflectance
    )
    s, e = _sources(lights, intensities)
    n = np.asarray(normals, np.float64)
    visible = n[..., 2] > 0
    out = np.zeros(n.shape[:-1])
    for sk, ek in zip(s, e, strict=True):  # loop over sources only
        out = out + ek * np.asarray(phi(n, sk, np.asarray(view, np.float64)), np.float64)
    return np.where(visible, out, 0.0)


def reflectance_map_pq(p: ArrayLike, q: ArrayLike, lights: ArrayLike, **kwargs: Any) -> Array:
    """``R(p, q)``: :func:`reflectance_map` of the normals ``(-p, -q, 1)`` (Woodham eqs. 11-12)."""
    return reflectance_map(gradients_to_normals(p, q), lights, **kwargs)


def reflectance_map_fg(f: ArrayLike, g: ArrayLike, lights: ArrayLike, **kwargs: Any) -> Array:
    """``R(f, g)`` in stereographic coordinates (Woodham eq. 13); 0 outside ``f^2 + g^2 < 4``."""
    return reflectance_map(stereographic_to_normals(f, g), lights, **kwargs)


def lambertian_map_pq(p: ArrayLike, q: ArrayLike, ps: float, qs: float, rho: float = 1.0) -> Array:
    """Woodham eq. 11, ``R2 = rho (1 + p ps + q qs) / (sqrt(1+p^2+q^2) sqrt(1+ps^2+qs^2))``,
    clipped at 0 (self-shadowed orientations, ``i >= pi/2``).

    Examples
    --------
    >>> round(float(lambertian_map_pq(0.0, 0.0, 0.7, 0.3)), 4)   # 1 / sqrt(1.58), Figure 11
    0.7956
    """
    p, q = np.asarray(p, np.float64), np.asarray(q, np.float64)
    r = rho * (1 + p * ps + q * qs) / (np.sqrt(1 + p * p + q * q) * np.sqrt(1 + ps * ps + qs * qs))
    return _scalar_or_array(np.maximum(r, 0.0))


def maria_map_pq(p: ArrayLike, q: ArrayLike, ps: float, qs: float, rho: float = 1.0) -> Array:
    """Woodham eq. 12, ``R3 = rho (1 + p ps + q qs) / sqrt(1 + ps^2 + qs^2)``, linear in (p, q);
    clipped at 0."""
    p, q = np.asarray(p, np.float64), np.asarray(q, np.float64)
    return _scalar_or_array(np.maximum(rho * (1 + p * ps + q * qs) / np.sqrt(1 + ps * ps + qs * qs), 0.0))


def lambertian_map_fg(f: ArrayLike, g: ArrayLike, fs: float, gs: float, rho: float = 1.0) -> Array:
    """Woodham eq. 13, ``R2(f, g) = rho [16 (f fs + g gs) + (4 - f^2 - g^2)(4 - fs^2 - gs^2)]
    / [(4 + f^2 + g^2)(4 + fs^2 + gs^2)]``, clipped at 0.

    (Woodham's text prints ``16 rho (f fs + g gs) + ...``; ``rho`` multiplies the whole fraction,
    as the normal ``(-4f, -4g, 4 - f^2 - g^2) / (4 + f^2 + g^2)`` shows.)
    """
    f, g = np.asarray(f, np.float64), np.asarray(g, np.float64)
    num = 16 * (f * fs + g * gs) + (4 - f * f - g * g) * (4 - fs * fs - gs * gs)
    return _scalar_or_array(np.maximum(rho * num / ((4 + f * f + g * g) * (4 + fs * fs + gs * gs)), 0.0))


def effective_source(
    lights: ArrayLike, intensities: ArrayLike | None = None
) -> tuple[Array, float]:
    """The single point source equivalent to several for a Lambertian surface.

    ``sum_k E_k rho max(0, n.s_k) = rho n.(sum_k E_k s_k)`` wherever no source is self-shadowed,
    so the sources act as one of direction ``sum_k E_k s_k / |.|`` and intensity ``|sum_k E_k s_k|``
    (Horn and Sjoberg 1979).

    Returns
    -------
    direction : ndarray, shape (3,)
    intensity : float
    """
    s, e = _sources(lights, intensities)
    total = (e[:, None] * s).sum(axis=0)
    mag = float(np.linalg.norm(total))
    if mag == 0:
        raise ValueError("expected sources that do not cancel, got a zero resultant")
    return total / mag, mag


def image_irradiance(
    rmap: Callable[[Array, Array], Array],
    height: ArrayLike,
    mask: ArrayLike | None = None,
    spacing: float = 1.0,
) -> NDArray[np.float32]:
    """The image irradiance equation ``I(x, y) = R(p(x, y), q(x, y))`` (Woodham eq. 14).

    Parameters
    ----------
    rmap : callable
        ``R(p, q)`` on arrays, e.g. ``lambda p, q: lambertian_map_pq(p, q, 0.7, 0.3)`` or a
        :class:`ReflectanceMap` in gradient coordinates.
    height : array_like, shape (H, W)
        Height map (row 0 = top of the image), same unit as ``spacing``.
    mask : array_like of bool, optional

    Returns
    -------
    ndarray, shape (H, W), float32
        0 outside the mask.
    """
    p, q = height_to_gradients(height, spacing, mask)
    img = np.asarray(rmap(p, q), np.float64)
    if mask is not None:
        img = np.where(np.asarray(mask, bool), img, 0.0)
    return img.astype(np.float32)


@dataclass(frozen=True)
class ReflectanceMap:
    """A reflectance map sampled on a regular grid, looked up by bilinear interpolation.

    Attributes
    ----------
    coords : {"pq", "fg"}
        Gradient space or stereographic coordinates.
    u, v : ndarray, shape (Nu,), (Nv,)
        Grid of the first (p or f) and second (q or g) coordinate, increasing.
    values : ndarray, shape (Nu, Nv)
        Brightness at ``(u[i], v[j])``.
    """

    coords: str
    u: Array
    v: Array
    values: Array

    @classmethod
    def sample(
        cls,
        lights: ArrayLike,
        coords: str = "fg",
        n: int = 201,
        extent: float | None = None,
        **kwargs: Any,
    ) -> ReflectanceMap:
        """Sample :func:`reflectance_map` on an n x n grid (extent: default 2 for fg, 3 for pq)."""
        if coords not in ("pq", "fg"):
            raise ValueError(f'coords: "{coords}" is invalid, it must be one of ["pq", "fg"]')
        ext = (2.0 if coords == "fg" else 3.0) if extent is None else float(extent)
        u = np.linspace(-ext, ext, n)
        U, V = np.meshgrid(u, u, indexing="ij")
        fn = reflectance_map_fg if coords == "fg" else reflectance_map_pq
        return cls(coords, u, u.copy(), fn(U, V, lights, **kwargs))

    def __call__(self, a: ArrayLike, b: ArrayLike) -> Array:
        from scipy.interpolate import RegularGridInterpolator

        interp = RegularGridInterpolator(
            (self.u, self.v), self.values, bounds_error=False, fill_value=0.0
        )
        a, b = np.broadcast_arrays(np.asarray(a, np.float64), np.asarray(b, np.float64))
        return interp(np.stack([a, b], axis=-1))

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain JSON-able dict."""
        return {
            "coords": self.coords,
            "u": self.u.tolist(),
            "v": self.v.tolist(),
            "values": self.values.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ReflectanceMap:
        """Inverse of :meth:`to_dict`."""
        return cls(d["coords"], *(np.asarray(d[k], np.float64) for k in ("u", "v", "values")))


def plot_reflectance_map(
    path: str | os.PathLike[str],
    values: ArrayLike,
    u: ArrayLike,
    v: ArrayLike,
    *,
    coords: str = "pq",
    levels: ArrayLike | None = None,
    spacing: float = 0.1,
    sources: Sequence[tuple[float, float]] = (),
    extra: Sequence[tuple[ArrayLike, Sequence[float], str]] = (),
    points: Sequence[tuple[float, float]] = (),
    title: str = "",
) -> Path:
    """Iso-brightness contours of a reflectance map, saved as a PNG (matplotlib Agg).

    Parameters
    ----------
    values : array_like, shape (Nu, Nv)
        Brightness on the grid ``u`` (horizontal axis: p or f) x ``v`` (vertical: q or g).
    levels : sequence of float, optional
        Contour levels; default every ``spacing`` from 0 (the terminator) to the maximum.
    sources : sequence of (u, v)
        Source positions to mark.
    extra : sequence of (values, levels, colour)
        More maps on the same grid to superimpose (Woodham Figure 18).
    points : sequence of (u, v)
        Points to mark (e.g. the common intersection).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from camoptics.core.io import atomic_path

    vals = np.asarray(values, np.float64)
    U, V = np.meshgrid(np.asarray(u), np.asarray(v), indexing="ij")
    fig, ax = plt.subplots(figsize=(6, 6), dpi=100)
    if levels is None:
        top = float(np.nanmax(vals))
        levels = np.arange(0.0, top + 1e-9, spacing) if top > 0 else [0.0]
    cs = ax.contour(U, V, vals, levels=levels, colors="k", linewidths=0.8)
    ax.clabel(cs, fmt="%.1f", fontsize=7)
    for vals_k, lev_k, colour in extra:
        ax.contour(U, V, np.asarray(vals_k), levels=list(lev_k), colors=colour, linewidths=1.5)
    if coords == "fg":
        t = np.linspace(0, 2 * np.pi, 361)
        ax.plot(2 * np.cos(t), 2 * np.sin(t), "b--", lw=0.8, label="occluding contour")
    for su, sv in sources:
        ax.plot(su, sv, "r*", ms=12)
    for pu, pv in points:
        ax.plot(pu, pv, "ko", ms=6, mfc="none")
    names = ("p", "q") if coords == "pq" else ("f", "g")
    ax.axhline(0, color="0.6", lw=0.5)
    ax.axvline(0, color="0.6", lw=0.5)
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    out = Path(path)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    plt.close(fig)
    return out


def plot_woodham_figures(folder: str | os.PathLike[str], n: int = 401) -> dict[str, Any]:
    """Draw the analogues of Woodham's Figures 11, 12 and 18 (and R2 in f, g) into ``folder``.

    - ``fig11_R2_pq.png``: R2(p, q), Lambertian, source gradient (0.7, 0.3), rho = 1, contours
      0.1 apart (Woodham eq. 11);
    - ``fig12_R3_pq.png``: R3(p, q), lunar maria, same source, contours 0.2 apart (eq. 12);
    - ``fig13_R2_fg.png``: R2(f, g) in stereographic coordinates with the occluding contour
      (eq. 13);
    - ``fig18_three_sources.png``: the iso-brightness contours of one surface orientation under
      three sources, meeting in one point (photometric stereo). Woodham's caption gives the
      measured values 0.942, 0.723 and 0.505 but not the sources; we place the orientation at
      (p, q) = (0, 0) and the sources at the gradient distances that give exactly those values
      for a Lambertian surface, ``|(ps, qs)| = sqrt(1 / I^2 - 1)``, at azimuths 0, 120 and 240 deg.

    Returns
    -------
    dict
        The file paths and, for Figure 18, the three intensities.
    """
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    ext = 3.0
    u = np.linspace(-ext, ext, n)
    P, Q = np.meshgrid(u, u, indexing="ij")
    ps, qs = 0.7, 0.3
    light = gradient_to_light(ps, qs)
    r2 = reflectance_map_pq(P, Q, light, reflectance="phi2")
    r3 = reflectance_map_pq(P, Q, light, reflectance="phi3")
    files = {
        "fig11": plot_reflectance_map(
            out / "fig11_R2_pq.png",
            r2,
            u,
            u,
            spacing=0.1,
            sources=[(ps, qs)],
            title="R2(p,q) Lambertian, source (ps,qs)=(0.7,0.3), contours 0.1 (Woodham Fig. 11)",
        ),
        "fig12": plot_reflectance_map(
            out / "fig12_R3_pq.png",
            r3,
            u,
            u,
            levels=np.arange(0, 4.01, 0.2),
            sources=[(ps, qs)],
            title="R3(p,q) lunar maria, source (0.7,0.3), contours 0.2 (Woodham Fig. 12)",
        ),
    }
    uf = np.linspace(-2.2, 2.2, n)
    F, G = np.meshgrid(uf, uf, indexing="ij")
    r2fg = reflectance_map_fg(F, G, light, reflectance="phi2")
    r2fg = np.where(F * F + G * G < 4, r2fg, np.nan)
    fs = 2 * ps / (1 + np.sqrt(1 + ps * ps + qs * qs))
    gs = 2 * qs / (1 + np.sqrt(1 + ps * ps + qs * qs))
    files["fig13"] = plot_reflectance_map(
        out / "fig13_R2_fg.png",
        r2fg,
        uf,
        uf,
        coords="fg",
        spacing=0.1,
        sources=[(fs, gs)],
        title="R2(f,g) Lambertian in stereographic coordinates (Woodham eq. 13)",
    )
    woodham = (0.942, 0.723, 0.505)  # Woodham's Figure 18 caption
    srcs = [
        (float(np.sqrt(1 / i**2 - 1) * np.cos(a)), float(np.sqrt(1 / i**2 - 1) * np.sin(a)))
        for i, a in zip(woodham, np.deg2rad([0.0, 120.0, 240.0]), strict=True)
    ]
    target = (0.0, 0.0)
    maps = [reflectance_map_pq(P, Q, gradient_to_light(*g_), reflectance="phi2") for g_ in srcs]
    vals = [
        float(reflectance_map_pq(*target, gradient_to_light(*g_), reflectance="phi2"))
        for g_ in srcs
    ]
    colours = ["r", "g", "b"]
    files["fig18"] = plot_reflectance_map(
        out / "fig18_three_sources.png",
        maps[0],
        u,
        u,
        levels=[vals[0]],
        extra=[(m, [val], c) for m, val, c in zip(maps, vals, colours, strict=True)],
        sources=srcs,
        points=[target],
        title="Iso-brightness contours of 3 sources: I = "
        + ", ".join(f"{val:.3f}" for val in vals)
        + " meet at (p,q) = (0, 0) (Woodham Fig. 18)",
    )
    return {
        "files": {k: str(v) for k, v in files.items()},
        "fig18_sources_pq": srcs,
        "fig18_gradient_pq": target,
        "fig18_intensities": vals,
        "fig11_source_light": light.tolist(),
        "fig11_source_gradient": list(map(float, light_to_gradient(light))),
    }
