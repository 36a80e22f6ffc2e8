"""Reflectance models: BRDFs, Woodham's reflectance functions, and the dichromatic model.

Two kinds of quantity live here, and their names say which:

- ``*_brdf(normals, light, view, ...)``: the bidirectional reflectance distribution function
  ``f`` in **1/sr** (radiance out per unit irradiance in), symmetric in ``light`` and ``view``
  (Helmholtz reciprocity).
- reflectance functions ``phi(normals, light, view, ...)``: Woodham's [1]_ dimensionless
  ``phi(i, e, g)``, the image brightness of a surface element lit by a distant source of unit
  intensity, scaled so that a white (albedo 1) Lambertian surface facing the light gives 1. For a
  BRDF, ``phi = pi * f * cos(i)``. These are what a renderer and a reflectance map use:
  ``I = E * phi`` for a source of intensity ``E``.

All vectors are in the viewer frame (x right, y up, z towards the viewer), in the last axis, and
broadcast against each other; they are normalised here. ``light`` points from the surface to the
light, ``view`` from the surface to the viewer (default ``(0, 0, 1)``). Angles are radians.

:data:`REFLECTANCE_FUNCTIONS` maps a name (``"lambertian"``, ``"phi3"``, ``"oren-nayar"``, ...) to
its reflectance function; :func:`reflectance_function` binds parameters, as
``reflectance_function("torrance-sparrow", sigma=0.2)``.

The models: Torrance-Sparrow [2]_, Oren-Nayar [3]_, Lommel-Seeliger (Hapke [6]_), and Shafer's
dichromatic model [4]_ with the separation of Klinker et al. [5]_.

References
----------
.. [1] R. J. Woodham, "Photometric method for determining shape from shading", eqs. 1-4.
.. [2] K. E. Torrance and E. M. Sparrow, "Theory for off-specular reflection from roughened
   surfaces", *J. Opt. Soc. Am.* 57(9), 1105-1114, 1967.
.. [3] M. Oren and S. K. Nayar, "Generalization of Lambert's reflectance model", SIGGRAPH 1994,
   69-78 (full model eqs. with C1, C2, C3 and the interreflection term; qualitative model).
.. [4] S. A. Shafer, "Using color to separate reflection components", *Color Research and
   Application* 10(4), 210-218, 1985 (dichromatic model).
.. [5] G. J. Klinker, S. A. Shafer and T. Kanade, "The measurement of highlights in color
   images", *IJCV* 2, 7-32, 1988 (the dichromatic plane, body-only pixels on its edge).
.. [6] B. Hapke, *Theory of Reflectance and Emittance Spectroscopy*, 1993, ch. 8
   (Lommel-Seeliger law ``w / (4 pi) / (cos i + cos e)``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.radiometry.photometric.gradient import VIEW, normalize

__all__ = [
    "REFLECTANCE_FUNCTIONS",
    "DichromaticSeparation",
    "dichromatic",
    "directional_albedo",
    "lambertian",
    "lambertian_brdf",
    "lommel_seeliger",
    "lommel_seeliger_brdf",
    "mirror",
    "mirror_brdf",
    "oren_nayar",
    "oren_nayar_brdf",
    "phi1_specular",
    "phi2_diffuse",
    "phi3_maria",
    "phi4_sem",
    "reflectance_function",
    "separate_dichromatic",
    "torrance_sparrow",
    "torrance_sparrow_brdf",
]

Array = NDArray[np.float64]
ReflectanceFunction = Callable[..., Array]


def _geometry(normals: ArrayLike, light: ArrayLike, view: ArrayLike) -> tuple[Array, Array, Array]:
    n = normalize(normals)
    s = normalize(light)
    v = normalize(view)
    n, s, v = np.broadcast_arrays(n, s, v)
    return n, s, v


def _dot(a: Array, b: Array) -> Array:
    return np.sum(a * b, axis=-1)


def _check_fraction(name: str, value: Any) -> Array:
    a = np.asarray(value, dtype=np.float64)
    if np.any(a < 0):
        raise ValueError(f"{name}: expected a non-negative reflectance factor, got {value}")
    return a


# ---------------------------------------------------------------------------------- BRDFs (1/sr)


def lambertian_brdf(
    normals: ArrayLike, light: ArrayLike, view: ArrayLike = VIEW, albedo: ArrayLike = 1.0
) -> Array:
    """Lambertian BRDF ``albedo / pi`` (1/sr) where both directions are above the surface, else 0.

    Parameters
    ----------
    normals, light, view : array_like, shape (..., 3)
    albedo : float or array_like
        Diffuse albedo in [0, 1] (the fraction of incident flux reflected), broadcast.
    """
    n, s, v = _geometry(normals, light, view)
    up = (_dot(n, s) > 0) & (_dot(n, v) > 0)
    return np.where(up, _check_fraction("albedo", albedo) / np.pi, 0.0)


def mirror_brdf(
    normals: ArrayLike,
    light: ArrayLike,
    view: ArrayLike = VIEW,
    rho_s: ArrayLike = 1.0,
    width: float = np.deg2rad(1.0),
) -> Array:
    """Ideal mirror BRDF, the delta ``delta(theta_i - theta_r) delta(phi_i + pi - phi_r)``
    spread over a cone of half-angle ``width`` (radians) around the mirror direction.

    Inside the cone ``f = rho_s / (Omega sqrt(cos i cos e))`` with ``Omega = 2 pi (1 - cos width)``:
    the symmetric form keeps Helmholtz reciprocity exactly and integrates to ``rho_s`` as the cone
    shrinks (the lecture's ``1 / (cos theta_i cos theta_r)`` factor for the limit).
    """
    n, s, v = _geometry(normals, light, view)
    ci, ce = _dot(n, s), _dot(n, v)
    r = 2.0 * ci[..., None] * n - s
    inside = (_dot(r, v) >= np.cos(width)) & (ci > 0) & (ce > 0)
    omega = 2.0 * np.pi * (1.0 - np.cos(width))
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.asarray(rho_s, dtype=np.float64) / (omega * np.sqrt(np.clip(ci * ce, 1e-300, None)))
    return np.where(inside, f, 0.0)


@functools.lru_cache(maxsize=64)
def _gaussian_facet_norm(sigma: float) -> float:
    """``C`` so that ``C exp(-(alpha/sigma)^2)`` integrates to 1 over the projected hemisphere."""
    # Gauss-Legendre on [0, pi/2]: int D(alpha) cos(alpha) dOmega = 2 pi int D cos sin d alpha = 1.
    x, w = np.polynomial.legendre.leggauss(400)
    a = (x + 1.0) * np.pi / 4.0
    integral = np.sum(w * np.exp(-((a / sigma) ** 2)) * np.cos(a) * np.sin(a)) * np.pi / 4.0
    return float(1.0 / (2.0 * np.pi * integral))


def torrance_sparrow_brdf(
    normals: ArrayLike,
    light: ArrayLike,
    view: ArrayLike = VIEW,
    rho_s: ArrayLike = 1.0,
    sigma: float = 0.2,
) -> Array:
    """Torrance-Sparrow BRDF: mirror facets with a Gaussian slope distribution (1/sr).

    ``f = rho_s D(alpha) G(s, n, v) / (4 (n.s)(n.v))``, the lecture's
    ``rho_s p(alpha, sigma) G / ((n.s)(n.v))`` with ``p = D / 4``, where

    - ``alpha`` is the angle between ``n`` and the half vector ``h = (s + v) / |s + v|``;
    - ``D(alpha) = C exp(-(alpha / sigma)^2)`` is the Gaussian facet distribution (``sigma`` in
      radians), normalised so that ``int D cos(alpha) d omega = 1`` (the facets tile the surface);
    - ``G = min(1, 2 (n.h)(n.v) / (v.h), 2 (n.h)(n.s) / (v.h))`` is Torrance and Sparrow's
      V-groove masking-shadowing term;
    - ``rho_s`` is the facet reflectivity (a constant Fresnel factor).

    As ``sigma -> 0`` it tends to the mirror BRDF.
    """
    if not sigma > 0:
        raise ValueError(f"sigma: expected a positive facet slope spread in radians, got {sigma}")
    n, s, v = _geometry(normals, light, view)
    h = normalize(s + v)
    ci, ce, nh, vh = _dot(n, s), _dot(n, v), _dot(n, h), _dot(v, h)
    alpha = np.arccos(np.clip(nh, -1.0, 1.0))
    d = _gaussian_facet_norm(float(sigma)) * np.exp(-((alpha / sigma) ** 2))
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.minimum(1.0, np.minimum(2.0 * nh * ce / vh, 2.0 * nh * ci / vh))
        f = np.asarray(rho_s, dtype=np.float64) * d * g / (4.0 * ci * ce)
    return np.where((ci > 0) & (ce > 0) & (nh > 0), f, 0.0)


def _oren_nayar_angles(n: Array, s: Array, v: Array) -> tuple[Array, Array, Array, Array, Array]:
    ci, ce = _dot(n, s), _dot(n, v)
    ti = np.arccos(np.clip(ci, -1.0, 1.0))
    tr = np.arccos(np.clip(ce, -1.0, 1.0))
    # cos(phi_r - phi_i): angle between the projections of s and v onto the tangent plane.
    sp = s - ci[..., None] * n
    vp = v - ce[..., None] * n
    norm = np.linalg.norm(sp, axis=-1) * np.linalg.norm(vp, axis=-1)
    cdphi = np.divide(_dot(sp, vp), norm, out=np.zeros_like(norm), where=norm > 1e-12)
    return ci, ce, np.maximum(ti, tr), np.minimum(ti, tr), np.clip(cdphi, -1.0, 1.0)


def oren_nayar_brdf(
    normals: ArrayLike,
    light: ArrayLike,
    view: ArrayLike = VIEW,
    albedo: ArrayLike = 1.0,
    sigma: float = 0.3,
    model: str = "full",
) -> Array:
    """Oren-Nayar BRDF of a rough surface of Lambertian V-groove facets (1/sr).

    Parameters
    ----------
    albedo : float or array_like
        Facet albedo ``rho`` in [0, 1].
    sigma : float
        Standard deviation of the facet slope angle, radians (0 gives Lambert).
    model : {"full", "qualitative"}
        ``"qualitative"``: ``rho/pi (A + B max(0, cos(phi_r - phi_i)) sin(alpha) tan(beta))``
        with ``A = 1 - 0.5 s^2 / (s^2 + 0.33)``, ``B = 0.45 s^2 / (s^2 + 0.09)``,
        ``alpha = max(theta_i, theta_r)``, ``beta = min(theta_i, theta_r)`` (the lecture's form).
        ``"full"``: Oren and Nayar's model with the ``C1, C2, C3`` direct terms and the
        two-bounce interreflection term ``0.17 rho^2 / pi s^2 / (s^2 + 0.13)
        (1 - cos(phi_r - phi_i) (2 beta / pi)^2)``.

    Notes
    -----
    Measured with :func:`directional_albedo` at albedo 1: the full model conserves energy up to
    about 80 degrees incidence (0.999 at sigma = 0.4) but exceeds 1 at grazing incidence
    (1.035 at 89 degrees, sigma = 0.4) because of the interreflection term; the qualitative model
    stays below (0.83 at 89 degrees, sigma = 1).
    """
    if sigma < 0:
        raise ValueError(f"sigma: expected a non-negative roughness in radians, got {sigma}")
    n, s, v = _geometry(normals, light, view)
    ci, ce, alpha, beta, cdphi = _oren_nayar_angles(n, s, v)
    rho = _check_fraction("albedo", albedo)
    s2 = sigma * sigma
    if model == "qualitative":
        a = 1.0 - 0.5 * s2 / (s2 + 0.33)
        b = 0.45 * s2 / (s2 + 0.09)
        f = rho / np.pi * (a + b * np.maximum(0.0, cdphi) * np.sin(alpha) * np.tan(beta))
    elif model == "full":
        c1 = 1.0 - 0.5 * s2 / (s2 + 0.33)
        k = 0.45 * s2 / (s2 + 0.09)
        c2 = np.where(
            cdphi >= 0, k * np.sin(alpha), k * (np.sin(alpha) - (2.0 * beta / np.pi) ** 3)
        )
        c3 = 0.125 * s2 / (s2 + 0.09) * (4.0 * alpha * beta / np.pi**2) ** 2
        direct = (
            c1
            + cdphi * c2 * np.tan(beta)
            + (1.0 - np.abs(cdphi)) * c3 * np.tan((alpha + beta) / 2.0)
        )
        inter = 0.17 * rho * s2 / (s2 + 0.13) * (1.0 - cdphi * (2.0 * beta / np.pi) ** 2)
        f = rho / np.pi * (direct + inter)
    else:
        raise ValueError(f'model: "{model}" is invalid, it must be one of ["full", "qualitative"]')
    return np.where((ci > 0) & (ce > 0), f, 0.0)


def lommel_seeliger_brdf(
    normals: ArrayLike, light: ArrayLike, view: ArrayLike = VIEW, albedo: ArrayLike = 1.0
) -> Array:
    """Lommel-Seeliger BRDF ``w / (4 pi (cos i + cos e))`` (1/sr), single-scattering albedo ``w``.

    Single scattering in a half-space of isotropic scatterers (Hapke 1993); not the same function
    as Woodham's maria model :func:`phi3_maria` (``cos i / cos e``).
    """
    n, s, v = _geometry(normals, light, view)
    ci, ce = _dot(n, s), _dot(n, v)
    w = _check_fraction("albedo", albedo)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = w / (4.0 * np.pi * (ci + ce))
    return np.where((ci > 0) & (ce > 0), f, 0.0)


# -------------------------------------------------------- reflectance functions (dimensionless)


def _phi_from_brdf(brdf: Callable[..., Array]) -> ReflectanceFunction:
    def phi(normals: ArrayLike, light: ArrayLike, view: ArrayLike = VIEW, **params: Any) -> Array:
        n, s, _ = _geometry(normals, light, view)
        return np.pi * brdf(normals, light, view, **params) * np.maximum(_dot(n, s), 0.0)

    phi.__name__ = brdf.__name__.removesuffix("_brdf")
    phi.__wrapped_brdf__ = brdf  # type: ignore[attr-defined]
    phi.__doc__ = (
        f"Reflectance function ``pi f cos(i)`` (dimensionless) of :func:`{brdf.__name__}`; "
        "same parameters."
    )
    return phi


lambertian = _phi_from_brdf(lambertian_brdf)
mirror = _phi_from_brdf(mirror_brdf)
torrance_sparrow = _phi_from_brdf(torrance_sparrow_brdf)
oren_nayar = _phi_from_brdf(oren_nayar_brdf)
lommel_seeliger = _phi_from_brdf(lommel_seeliger_brdf)


def phi1_specular(
    normals: ArrayLike, light: ArrayLike, view: ArrayLike = VIEW, tolerance: float = np.deg2rad(1.0)
) -> Array:
    """Woodham eq. 1: 1 where ``i = e`` and ``i + e = g`` (the normal bisects light and view),
    else 0; "equal" means within ``tolerance`` radians of the bisector."""
    n, s, v = _geometry(normals, light, view)
    h = normalize(s + v)
    return np.where((_dot(n, h) >= np.cos(tolerance)) & (_dot(n, s) > 0), 1.0, 0.0)


def phi2_diffuse(
    normals: ArrayLike, light: ArrayLike, view: ArrayLike = VIEW, rho: ArrayLike = 1.0
) -> Array:
    """Woodham eq. 2: ``rho cos(i)`` for ``i < pi/2``, else 0 (a diffuse, Lambertian surface)."""
    n, s, _ = _geometry(normals, light, view)
    return _check_fraction("rho", rho) * np.maximum(_dot(n, s), 0.0)


def phi3_maria(
    normals: ArrayLike, light: ArrayLike, view: ArrayLike = VIEW, rho: ArrayLike = 1.0
) -> Array:
    """Woodham eq. 3: ``rho cos(i) / cos(e)`` for ``i < pi/2`` (material of the lunar maria).

    It reflects equal radiance per unit projected area in all directions; its BRDF is
    ``rho / (pi cos e)`` and its directional albedo ``2 rho``, so ``rho`` is a brightness scale
    rather than an albedo. Zero where ``e >= pi/2`` (not visible).

    Examples
    --------
    >>> n = [0.0, 0.0, 1.0]
    >>> round(float(phi3_maria(n, [0.6, 0.0, 0.8], rho=0.5)), 6)   # 0.5 * 0.8 / 1
    0.4
    """
    n, s, v = _geometry(normals, light, view)
    ci, ce = _dot(n, s), _dot(n, v)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = _check_fraction("rho", rho) * ci / ce
    return np.where((ci > 0) & (ce > 0), out, 0.0)


def phi4_sem(
    normals: ArrayLike, light: ArrayLike, view: ArrayLike = VIEW, rho: ArrayLike = 1.0
) -> Array:
    """Woodham eq. 4: ``rho / cos(e)`` (scanning electron microscope); independent of the light.

    Zero where ``e >= pi/2``.
    """
    n, _, v = _geometry(normals, light, view)
    ce = _dot(n, v)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = _check_fraction("rho", rho) / ce
    return np.where(ce > 0, out, 0.0)


#: Reflectance functions ``phi(normals, light, view, **params)`` by name.
REFLECTANCE_FUNCTIONS: dict[str, ReflectanceFunction] = {
    "lambertian": lambertian,
    "mirror": mirror,
    "phi1": phi1_specular,
    "phi2": phi2_diffuse,
    "phi3": phi3_maria,
    "phi4": phi4_sem,
    "lommel-seeliger": lommel_seeliger,
    "torrance-sparrow": torrance_sparrow,
    "oren-nayar": oren_nayar,
}


def reflectance_function(name: str, **params: Any) -> ReflectanceFunction:
    """The reflectance function ``name`` with ``params`` bound (``albedo=``, ``sigma=``, ...).

    ``name`` may join several with ``+`` to add them (e.g. ``"lambertian+torrance-sparrow"``);
    a parameter then goes to every term that accepts it.
    """
    import inspect

    terms = [t.strip() for t in name.split("+")]
    funcs = []
    for term in terms:
        if term not in REFLECTANCE_FUNCTIONS:
            raise ValueError(
                f'"{term}" reflectance is invalid, '
                f"it must be one of {sorted(REFLECTANCE_FUNCTIONS)}"
            )
        func = REFLECTANCE_FUNCTIONS[term]
        target = getattr(func, "__wrapped_brdf__", None) or func
        accepted = set(inspect.signature(target).parameters)
        funcs.append(functools.partial(func, **{k: v for k, v in params.items() if k in accepted}))
    used = set().union(*(set(f.keywords) for f in funcs))
    unknown = set(params) - used
    if unknown:
        raise ValueError(f"parameters {sorted(unknown)} are not accepted by reflectance {name!r}")
    if len(funcs) == 1:
        return funcs[0]

    def combined(normals: ArrayLike, light: ArrayLike, view: ArrayLike = VIEW) -> Array:
        return sum(f(normals, light, view) for f in funcs)  # type: ignore[return-value]

    return combined


def directional_albedo(
    brdf: Callable[..., Array], theta_i: float, n_theta: int = 256, n_phi: int = 256, **params: Any
) -> float:
    """Directional-hemispherical reflectance ``int f cos(theta_r) d omega_r`` by quadrature.

    Gauss-Legendre in ``theta_r`` on ``[0, pi/2]``, uniform in ``phi_r``; the normal is +z and the
    light lies in the x-z plane at polar angle ``theta_i`` (radians). Energy conservation means the
    result is at most 1 for albedo <= 1. (Narrow lobes such as the mirror need many nodes.)
    """
    x, w = np.polynomial.legendre.leggauss(n_theta)
    th = (x + 1.0) * np.pi / 4.0
    wt = w * np.pi / 4.0
    ph = (np.arange(n_phi) + 0.5) * 2.0 * np.pi / n_phi
    T, P = np.meshgrid(th, ph, indexing="ij")
    view = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], axis=-1)
    light = np.array([np.sin(theta_i), 0.0, np.cos(theta_i)])
    f = brdf(np.array([0.0, 0.0, 1.0]), light, view, **params)
    integrand = f * np.cos(T) * np.sin(T)
    return float(np.sum(integrand * wt[:, None]) * 2.0 * np.pi / n_phi)


# --------------------------------------------------------------------------------- dichromatic


def dichromatic(
    body_rgb: ArrayLike, illuminant_rgb: ArrayLike, m_body: ArrayLike, m_surface: ArrayLike
) -> Array:
    """Pixel colours of the dichromatic model: ``m_b (body x illuminant) + m_s illuminant``.

    Parameters
    ----------
    body_rgb : array_like, shape (..., C)
        Body (diffuse) reflectance per channel, in [0, 1].
    illuminant_rgb : array_like, shape (C,) or (..., C)
        Illuminant colour; the surface (specular) reflection has this colour.
    m_body, m_surface : array_like, shape (...)
        Geometric scale factors of the two reflections (e.g. ``cos i`` and a specular lobe).

    Returns
    -------
    ndarray, shape (..., C)
    """
    body = np.asarray(body_rgb, dtype=np.float64)
    illum = np.asarray(illuminant_rgb, dtype=np.float64)
    mb = np.asarray(m_body, dtype=np.float64)[..., None]
    ms = np.asarray(m_surface, dtype=np.float64)[..., None]
    return mb * body * illum + ms * illum


@dataclass(frozen=True)
class DichromaticSeparation:
    """Body and surface parts of pixel colours (:func:`separate_dichromatic`).

    Attributes
    ----------
    body, surface : ndarray, shape (..., C)
        The two reflection components; ``body + surface`` reproduces the input (up to the
        least-squares residual off the dichromatic plane).
    m_body, m_surface : ndarray, shape (...)
        Their scale factors along ``body_color`` and the illuminant colour.
    body_color : ndarray, shape (C,)
        Colour of the body reflection (body reflectance x illuminant), unit length.
    """

    body: Array
    surface: Array
    m_body: Array
    m_surface: Array
    body_color: Array

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain JSON-able dict."""
        return {
            "body": self.body.tolist(),
            "surface": self.surface.tolist(),
            "m_body": self.m_body.tolist(),
            "m_surface": self.m_surface.tolist(),
            "body_color": self.body_color.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DichromaticSeparation:
        """Inverse of :meth:`to_dict`."""
        return cls(
            **{
                k: np.asarray(d[k], dtype=np.float64)
                for k in ("body", "surface", "m_body", "m_surface", "body_color")
            }
        )


def separate_dichromatic(
    pixels: ArrayLike,
    illuminant_rgb: ArrayLike,
    body_rgb: ArrayLike | None = None,
    *,
    body_percentile: float = 1.0,
) -> DichromaticSeparation:
    """Split pixel colours into body and surface reflection, given the illuminant colour.

    Parameters
    ----------
    pixels : array_like, shape (..., C)
        Linear colours of one uniform material (C >= 2).
    illuminant_rgb : array_like, shape (C,)
        Illuminant colour (any scale).
    body_rgb : array_like, shape (C,), optional
        Body reflectance. When omitted, the body colour is estimated: the pixels lie in the
        dichromatic plane spanned by the body colour and the illuminant; within it they fill the
        wedge between the body direction and the illuminant direction, and the body-only pixels
        (no highlight) lie on the edge farthest from the illuminant (Klinker et al. 1988). The
        edge is taken at ``body_percentile`` % of the angle from the illuminant, for robustness
        to noise.
    body_percentile : float
        Percentile (0-100) used for that edge.

    Returns
    -------
    DichromaticSeparation
        Per pixel, least squares of the colour on ``[body_color, illuminant]``.

    Raises
    ------
    ValueError
        When the shapes disagree or the pixels hold no body reflection to estimate it from.
    """
    px = np.asarray(pixels, dtype=np.float64)
    e = np.asarray(illuminant_rgb, dtype=np.float64).ravel()
    if px.ndim < 1 or px.shape[-1] != e.size or e.size < 2:
        raise ValueError(
            f"expected pixels (..., C) and an illuminant of C >= 2 channels, "
            f"got {px.shape} and {e.shape}"
        )
    e_hat = e / np.linalg.norm(e)
    flat = px.reshape(-1, e.size)
    if body_rgb is not None:
        cb = np.asarray(body_rgb, dtype=np.float64).ravel() * e
        if cb.shape != e.shape:
            raise ValueError(f"body_rgb: expected {e.size} channels, got {np.shape(body_rgb)}")
    else:
        # Coordinates in the dichromatic plane: b along the illuminant, a orthogonal to it.
        perp = flat - np.outer(flat @ e_hat, e_hat)
        _, _, vt = np.linalg.svd(perp, full_matrices=False)
        d = vt[0]
        if np.sum(perp @ d) < 0:
            d = -d
        a = flat @ d
        b = flat @ e_hat
        ok = a > 1e-9 * max(1.0, float(np.abs(flat).max()))
        if not np.any(ok):
            raise ValueError(
                "expected pixels with some body reflection, got only illuminant-coloured ones"
            )
        ratio = np.percentile(b[ok] / a[ok], body_percentile)
        cb = d + ratio * e_hat
    cb = cb / np.linalg.norm(cb)
    basis = np.stack([cb, e], axis=1)  # (C, 2)
    coef, *_ = np.linalg.lstsq(basis, flat.T, rcond=None)
    mb, ms = coef[0], coef[1]
    shape = px.shape[:-1]
    body = (mb[:, None] * cb).reshape(px.shape)
    surface = (ms[:, None] * e).reshape(px.shape)
    return DichromaticSeparation(body, surface, mb.reshape(shape), ms.reshape(shape), cb)
