"""Test scenes and a renderer: the image irradiance equation ``I = E phi(n, s, v)`` per light.

Scenes (:class:`Scene`) are orthographic height maps in **pixel units** (x right, y up, z towards
the viewer, one pixel = 1 unit, so ``p`` and ``q`` are dimensionless and an integrator with unit
spacing recovers ``height`` up to a constant), with their true unit normals and a mask:

- :func:`sphere_scene`: a hemisphere ``z = sqrt(R^2 - x^2 - y^2)``, analytic normals;
- :func:`vase_scene`: the surface of revolution of Zhang et al. 1999 [2]_,
  ``z = sqrt(f(y)^2 - x^2)``, ``f(y) = 0.15 - 0.1 y (6y + 1)^2 (y - 1)^2 (3y - 2)^2`` on
  ``x in [-0.5, 0.5], y in [0, 1]``, analytic normals;
- :func:`heightmap_scene`: any height map (``.npy``, TIFF; NaN = outside), normals by central
  differences (:func:`camoptics.radiometry.photometric.gradient.height_to_normals`).

:func:`render` lights a scene (the image irradiance equation of Woodham [1]_) with distant sources
of given directions and intensities through any reflectance function of
:mod:`camoptics.radiometry.reflectance`; attached shadows (``cos i <= 0``) are part of every
reflectance function, cast shadows are ray-marched through the height map on request.
:func:`write_diligent` writes the DiLiGenT folder layout [3]_ photometric stereo reads.

References
----------
.. [1] R. J. Woodham, "Photometric method for determining shape from shading", eq. 14 (image
   irradiance equation) and Figure 1 (a rendered Lambertian sphere).
.. [2] R. Zhang, P.-S. Tsai, J. E. Cryer and M. Shah, "Shape from shading: a survey", *IEEE
   TPAMI* 21(8), 690-706, 1999 (the synthetic sphere and vase; the vase formula is recalled from
   that paper and not checked against its text here).
.. [3] B. Shi et al., "A benchmark dataset and evaluation for non-Lambertian and uncalibrated
   photometric stereo", CVPR 2016 (the DiLiGenT folder layout).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.radiometry.photometric.gradient import (
    VIEW,
    gradients_to_normals,
    height_to_normals,
    normalize,
    pixel_grid,
)

__all__ = [
    "Rendering",
    "Scene",
    "cast_shadow_mask",
    "heightmap_scene",
    "load_heightmap",
    "make_scene",
    "read_lights",
    "render",
    "render_dichromatic",
    "sphere_scene",
    "vase_scene",
    "write_diligent",
]


@dataclass(frozen=True)
class Scene:
    """An orthographic test scene in pixel units.

    Attributes
    ----------
    name : str
    height : ndarray, shape (H, W), float64
        ``z`` towards the viewer in pixels; 0 outside the mask.
    normals : ndarray, shape (H, W, 3), float32
        True unit normals in the viewer frame; 0 outside the mask.
    mask : ndarray, shape (H, W), bool
    """

    name: str
    height: NDArray[np.float64]
    normals: NDArray[np.float32]
    mask: NDArray[np.bool_]

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the scene."""
        return self.mask.shape

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain JSON-able dict."""
        return {
            "name": self.name,
            "height": self.height.tolist(),
            "normals": self.normals.tolist(),
            "mask": self.mask.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Scene:
        """Inverse of :meth:`to_dict`."""
        return cls(
            d["name"],
            np.asarray(d["height"], np.float64),
            np.asarray(d["normals"], np.float32),
            np.asarray(d["mask"], bool),
        )


def _check_size(size: int) -> int:
    if int(size) != size or size < 8:
        raise ValueError(f"size: expected an integer image size >= 8 pixels, got {size}")
    return int(size)


def sphere_scene(size: int = 128, radius: float | None = None) -> Scene:
    """A hemisphere of ``radius`` pixels (default ``0.45 size``) centred in a ``size`` square."""
    size = _check_size(size)
    r = 0.45 * size if radius is None else float(radius)
    if not 0 < r:
        raise ValueError(f"radius: expected a positive radius in pixels, got {radius}")
    x, y = pixel_grid((size, size))
    rho2 = x * x + y * y
    mask = rho2 < r * r
    z = np.sqrt(np.clip(r * r - rho2, 0.0, None))
    n = np.stack([x, y, z], axis=-1) / r
    n[~mask] = 0.0
    z[~mask] = 0.0
    return Scene("sphere", z, n.astype(np.float32), mask)


# f(y) = 0.15 - 0.1 y (6y + 1)^2 (y - 1)^2 (3y - 2): the profile of Quéau's vase.mat (its mask's
# half-width per row follows it with correlation 0.9997, tests/radiometry/test_render_scenes.py)
_VASE = np.polynomial.Polynomial([0.0, 1.0]) * np.polynomial.Polynomial([1.0, 6.0]) ** 2
_VASE = _VASE * np.polynomial.Polynomial([-1.0, 1.0]) ** 2 * np.polynomial.Polynomial([-2.0, 3.0])
_VASE = 0.15 - 0.1 * _VASE
_VASE_D = _VASE.deriv()


def vase_scene(size: int = 128) -> Scene:
    """Zhang et al.'s vase ``z = sqrt(f(y)^2 - x^2)`` filling a ``size`` square image.

    The image spans the paper's domain ``x in [-0.5, 0.5]``, ``y in [0, 1]`` (row 0 is y = 1);
    heights are scaled to pixels. The radius ``f(y)`` lies between 0.107 and 0.283 of the width,
    ``f(y) = 0.15 - 0.1 y (6y + 1)^2 (y - 1)^2 (3y - 2)``, the profile of the vase in Quéau et
    al.'s normal-integration data (an earlier version had ``(3y - 2)^2``, a recalled formula that
    made a neck 0.01 wide).
    """
    size = _check_size(size)
    x, y = pixel_grid((size, size))
    xu = x / (size - 1)
    yu = y / (size - 1) + 0.5
    fy = _VASE(yu)
    d = fy * fy - xu * xu
    mask = (d > 0) & (yu >= -1e-12) & (yu <= 1 + 1e-12)  # touches the top and bottom rows
    zu = np.sqrt(np.clip(d, 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(mask, -xu / zu, 0.0)
        q = np.where(mask, fy * _VASE_D(yu) / zu, 0.0)
    n = gradients_to_normals(p, q)
    n[~mask] = 0.0
    z = np.where(mask, zu * (size - 1), 0.0)
    return Scene("vase", z, n.astype(np.float32), mask)


def load_heightmap(path: str | os.PathLike[str]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Read a height map (``.npy``, or an image/TIFF) in pixel units; NaN pixels are masked out."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"height map not found: {p}")
    if p.suffix.lower() == ".npy":
        from camoptics.core.io import read_npy

        z = read_npy(p, what="a height map (H, W)")
    else:
        from camoptics.core.io import read_image

        z = read_image(p, grey=True)
    z = np.asarray(z, dtype=np.float64)
    if z.ndim != 2:
        raise ValueError(f"{p}: expected a 2-D height map, got shape {z.shape}")
    mask = np.isfinite(z)
    return np.where(mask, z, 0.0), mask


def heightmap_scene(
    height: ArrayLike, mask: ArrayLike | None = None, name: str = "heightmap"
) -> Scene:
    """A scene from a height map in pixel units (normals by central differences inside the mask)."""
    z = np.asarray(height, dtype=np.float64)
    if z.ndim != 2:
        raise ValueError(f"height: expected a (H, W) array, got shape {z.shape}")
    m = np.isfinite(z) if mask is None else np.asarray(mask, bool) & np.isfinite(z)
    z = np.where(m, z, 0.0)
    return Scene(name, z, height_to_normals(z, 1.0, m), m)


def make_scene(spec: str, size: int = 128) -> Scene:
    """A scene from its CLI name: ``sphere``, ``vase`` or ``heightmap:FILE``."""
    if spec == "sphere":
        return sphere_scene(size)
    if spec == "vase":
        return vase_scene(size)
    if spec.startswith("heightmap:"):
        z, m = load_heightmap(spec.split(":", 1)[1])
        return heightmap_scene(z, m, name="heightmap")
    raise ValueError(f'scene: expected "sphere", "vase" or "heightmap:FILE", got {spec!r}')


def cast_shadow_mask(
    height: ArrayLike, light: ArrayLike, mask: ArrayLike | None = None, step: float = 0.5
) -> NDArray[np.bool_]:
    """Pixels in the cast shadow of a height map for a distant light (ray marching).

    A pixel is shadowed when the ray from its surface point towards the light passes below the
    height map somewhere; the ray is marched in ``step``-pixel increments over the whole image,
    one array operation per step (bilinear height lookups), so no pixel loop.

    Parameters
    ----------
    height : array_like, shape (H, W)
        Heights in pixels (viewer frame; row 0 is the top of the image).
    light : array_like, shape (3,)
        Direction towards the light.
    mask : array_like of bool, optional
        Pixels outside it do not occlude.
    step : float
        March step in pixels.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    from scipy.ndimage import map_coordinates

    z = np.asarray(height, dtype=np.float64)
    s = normalize(np.asarray(light, dtype=np.float64).reshape(3))
    h, w = z.shape
    m = np.ones(z.shape, bool) if mask is None else np.asarray(mask, bool)
    horiz = np.hypot(s[0], s[1])
    if horiz < 1e-9 or s[2] <= 0:
        return np.zeros(z.shape, bool) if s[2] > 0 else m.copy()
    occluder = np.where(m, z, -np.inf)
    ux, uy = s[0] / horiz, s[1] / horiz
    rise = s[2] / horiz  # height gained by the ray per pixel travelled
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    shadow = np.zeros(z.shape, bool)
    zmax = float(np.max(z[m])) if np.any(m) else 0.0
    t = step
    while t < np.hypot(h, w):
        ray = z + rise * t
        if np.all(ray[m] > zmax):
            break
        c = cols + t * ux
        r = rows - t * uy  # viewer y up = row index down
        inside = (c >= 0) & (c <= w - 1) & (r >= 0) & (r <= h - 1)
        sample = map_coordinates(occluder, [r.ravel(), c.ravel()], order=1, mode="nearest")
        sample = sample.reshape(z.shape)
        shadow |= inside & (sample > ray + 1e-9)
        t += step
    return shadow & m


@dataclass(frozen=True)
class Rendering:
    """Images of a scene under K distant lights.

    Attributes
    ----------
    images : ndarray, shape (K, H, W) or (K, H, W, C), float32
        Linear brightness ``E_k phi(n, s_k, v)`` (times the albedo); 0 outside the mask.
    normals : ndarray, shape (H, W, 3), float32
        The true normals used.
    mask : ndarray, shape (H, W), bool
    lights : ndarray, shape (K, 3)
        Unit directions towards the lights.
    intensities : ndarray, shape (K, C)
        Source intensities per channel.
    height : ndarray, shape (H, W) or None
    shadows : ndarray, shape (K, H, W), bool or None
        Cast-shadow masks when requested.
    meta : dict
        What was rendered (reflectance name and parameters, scene name).
    """

    images: NDArray[np.float32]
    normals: NDArray[np.float32]
    mask: NDArray[np.bool_]
    lights: NDArray[np.float64]
    intensities: NDArray[np.float64]
    height: NDArray[np.float64] | None = None
    shadows: NDArray[np.bool_] | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain JSON-able dict."""
        return {
            "images": self.images.tolist(),
            "normals": self.normals.tolist(),
            "mask": self.mask.tolist(),
            "lights": self.lights.tolist(),
            "intensities": self.intensities.tolist(),
            "height": None if self.height is None else self.height.tolist(),
            "shadows": None if self.shadows is None else self.shadows.tolist(),
            "meta": dict(self.meta),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Rendering:
        """Inverse of :meth:`to_dict`."""
        return cls(
            np.asarray(d["images"], np.float32),
            np.asarray(d["normals"], np.float32),
            np.asarray(d["mask"], bool),
            np.asarray(d["lights"], np.float64),
            np.asarray(d["intensities"], np.float64),
            None if d.get("height") is None else np.asarray(d["height"], np.float64),
            None if d.get("shadows") is None else np.asarray(d["shadows"], bool),
            dict(d.get("meta", {})),
        )


def _lights(lights: ArrayLike) -> NDArray[np.float64]:
    s = np.asarray(lights, dtype=np.float64)
    if s.ndim == 1:
        s = s[None]
    if s.ndim != 2 or s.shape[1] != 3 or s.shape[0] < 1:
        raise ValueError(f"lights: expected (K, 3) light directions, got shape {np.shape(lights)}")
    norm = np.linalg.norm(s, axis=1)
    if np.any(norm == 0):
        raise ValueError(
            f"lights: expected non-zero directions, got zero at {np.flatnonzero(norm == 0)}"
        )
    return s / norm[:, None]


def render(
    scene: Scene | ArrayLike,
    lights: ArrayLike,
    intensities: ArrayLike | None = None,
    reflectance: str | Callable[..., NDArray[np.float64]] = "lambertian",
    *,
    albedo: ArrayLike = 1.0,
    mask: ArrayLike | None = None,
    cast_shadows: bool = False,
    height: ArrayLike | None = None,
    view: ArrayLike = VIEW,
    reflectance_params: dict[str, Any] | None = None,
    **params: Any,
) -> Rendering:
    """Render one image per distant light: ``I_k = E_k * albedo * phi(n, s_k, v)`` (Woodham eq. 14).

    Parameters
    ----------
    scene : Scene or array_like (H, W, 3)
        A test scene, or a normal map in the viewer frame (then give ``mask``; cast shadows need
        ``height``).
    lights : array_like, shape (K, 3) or (3,)
        Directions from the surface towards each light (normalised here).
    intensities : array_like, shape (K,) or (K, C), optional
        Source intensity per light (and per colour channel); default 1.
    reflectance : str or callable
        A name of :data:`camoptics.radiometry.reflectance.REFLECTANCE_FUNCTIONS` (``+`` adds several), or a
        function ``phi(normals, light, view) -> brightness``.
    albedo : float, (C,), (H, W) or (H, W, C)
        Multiplies the whole reflectance (a texture or body colour); dimensionless. It is not
        the reflectance function's own ``albedo`` parameter: give that in ``reflectance_params``
        (e.g. the diffuse albedo of ``"lambertian+torrance-sparrow"`` without scaling the
        specular term).
    cast_shadows : bool
        Also ray-march cast shadows through the height map (attached shadows are always there).
    view : array_like, shape (3,)
        Direction towards the viewer, default ``(0, 0, 1)``.
    reflectance_params : dict, optional
        Parameters of the reflectance function, merged with ``**params``.
    **params
        Parameters of the reflectance function (``sigma=0.3``, ``rho_s=0.5``, ...).

    Returns
    -------
    Rendering
        Channels: ``C = max(channels of intensities, channels of albedo)``; with one channel the
        images are ``(K, H, W)``.
    """
    from camoptics.radiometry.reflectance import reflectance_function

    params = {**(reflectance_params or {}), **params}
    if isinstance(scene, Scene):
        normals = scene.normals
        m = scene.mask if mask is None else np.asarray(mask, bool) & scene.mask
        z: NDArray[np.float64] | None = scene.height if height is None else np.asarray(height, np.float64)
        name = scene.name
    else:
        normals = np.asarray(scene, np.float32)
        if normals.ndim != 3 or normals.shape[2] != 3:
            raise ValueError(
                f"normals: expected an (H, W, 3) normal map, got shape {normals.shape}"
            )
        m = (np.linalg.norm(normals, axis=2) > 0) if mask is None else np.asarray(mask, bool)
        z = None if height is None else np.asarray(height, np.float64)
        name = "normal map"
    if m.shape != normals.shape[:2]:
        raise ValueError(f"mask: expected shape {normals.shape[:2]}, got {m.shape}")
    s = _lights(lights)
    k = s.shape[0]
    e = np.ones((k, 1)) if intensities is None else np.asarray(intensities, np.float64)
    if e.ndim == 1:
        e = e[:, None]
    if e.shape[0] != k or e.ndim != 2:
        raise ValueError(
            f"intensities: expected ({k},) or ({k}, C) for {k} lights, got {np.asarray(intensities).shape}"
        )
    a = np.asarray(albedo, np.float64)
    if a.ndim in (0, 2):
        a = a[..., None]
    channels = max(e.shape[1], a.shape[-1])
    if e.shape[1] not in (1, channels) or a.shape[-1] not in (1, channels):
        raise ValueError(
            f"expected matching channels, got intensities {e.shape}, albedo {np.shape(albedo)}"
        )
    if cast_shadows and z is None:
        raise ValueError(
            "cast_shadows: expected a height map (a Scene or height=), got a normal map only"
        )
    phi = (
        reflectance_function(reflectance, **params) if isinstance(reflectance, str) else reflectance
    )
    if params and not isinstance(reflectance, str):
        raise ValueError("reflectance parameters are only accepted with a reflectance name")
    idx = np.flatnonzero(m)
    n_in = normals.reshape(-1, 3)[idx].astype(np.float64)
    a_in = a.reshape(-1, a.shape[-1])[idx] if a.ndim == 3 else a.reshape(1, -1)
    h, w = m.shape
    images = np.zeros((k, h * w, channels), np.float32)
    shadows = np.zeros((k, h, w), bool) if cast_shadows else None
    for j in range(k):  # loop over lights only; every pixel at once
        b = np.asarray(phi(n_in, s[j], np.asarray(view, np.float64)), np.float64)
        if b.shape != (idx.size,):
            raise ValueError(
                f"reflectance: expected one brightness per normal {(idx.size,)}, got {b.shape}"
            )
        if shadows is not None:
            shadows[j] = cast_shadow_mask(z, s[j], m)  # type: ignore[arg-type]
            b = np.where(shadows[j].ravel()[idx], 0.0, b)
        images[j, idx] = (b[:, None] * a_in * e[j][None, :]).astype(np.float32)
    images = images.reshape(k, h, w, channels)
    if channels == 1:
        images = images[..., 0]
    meta = {
        "scene": name,
        "reflectance": reflectance
        if isinstance(reflectance, str)
        else getattr(reflectance, "__name__", "custom"),
        "params": dict(params),
    }
    return Rendering(
        images,
        np.where(m[..., None], normals, 0).astype(np.float32),
        m,
        s,
        np.broadcast_to(e, (k, channels)).copy(),
        None if z is None else z,
        shadows,
        meta,
    )


def render_dichromatic(
    scene: Scene,
    lights: ArrayLike,
    illuminant_rgb: ArrayLike,
    body_rgb: ArrayLike,
    *,
    body: str = "lambertian",
    surface: str = "torrance-sparrow",
    body_params: dict[str, Any] | None = None,
    surface_params: dict[str, Any] | None = None,
) -> Rendering:
    """Render with the dichromatic model: body reflection coloured by ``body_rgb x illuminant``,
    surface (specular) reflection coloured by the illuminant alone (Shafer 1985).

    ``I_k = m_body(n, s_k) body_rgb * E + m_surface(n, s_k) E`` with ``E = illuminant_rgb``, where
    ``m_body`` and ``m_surface`` are the reflectance functions ``body`` and ``surface`` (names in
    :data:`camoptics.radiometry.reflectance.REFLECTANCE_FUNCTIONS`). ``meta`` keeps the two geometric
    factors as ``m_body`` / ``m_surface`` arrays ``(K, H, W)`` for checking a separation.
    """
    from camoptics.radiometry.reflectance import dichromatic

    e = np.asarray(illuminant_rgb, np.float64).reshape(-1)
    b = np.asarray(body_rgb, np.float64).reshape(-1)
    if e.shape != b.shape:
        raise ValueError(
            f"expected illuminant and body colours of one length, got {e.shape}, {b.shape}"
        )
    rb = render(scene, lights, reflectance=body, reflectance_params=body_params)
    rs = render(scene, lights, reflectance=surface, reflectance_params=surface_params)
    images = dichromatic(b, e, rb.images, rs.images).astype(np.float32)
    meta = {
        **rb.meta,
        "reflectance": f"dichromatic({body}, {surface})",
        "m_body": rb.images,
        "m_surface": rs.images,
    }
    k = rb.lights.shape[0]
    return Rendering(
        images, rb.normals, rb.mask, rb.lights, np.tile(e, (k, 1)), rb.height, None, meta
    )


def read_lights(path: str | os.PathLike[str]) -> NDArray[np.float64]:
    """Read light directions, one ``x y z`` (or ``x,y,z``) per line, as a ``(K, 3)`` array."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"light file not found: {p}")
    from camoptics.core.errors import reading

    with reading(p, "light directions (x y z per line)"):
        a = _read_lights(p)
    if not np.all(np.isfinite(a)) or np.any(np.linalg.norm(a, axis=1) == 0):
        raise ValueError(f"{p}: expected finite, non-zero light directions, got a zero or non-finite row")
    return a


def _read_lights(p: Path) -> NDArray[np.float64]:
    rows = []
    for lineno, line in enumerate(p.read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        try:
            vals = [float(v) for v in parts]
        except ValueError:
            raise ValueError(f"{p}:{lineno}: expected 3 numbers, got {line!r}") from None
        if len(vals) != 3:
            raise ValueError(f"{p}:{lineno}: expected 3 numbers, got {len(vals)}")
        rows.append(vals)
    if not rows:
        raise ValueError(f"{p}: expected at least one light direction, got none")
    return np.asarray(rows, np.float64)


def write_diligent(
    folder: str | os.PathLike[str], rendering: Rendering, *, peak: float = 1.0
) -> dict[str, Any]:
    """Write a rendering as a DiLiGenT-style folder.

    Files: ``001.png ...`` (16-bit RGB PNG, ``round(I / peak * 65535)``, clipped), filenames.txt,
    ``light_directions.txt`` (K x 3, viewer frame), ``light_intensities.txt`` (K x 3, RGB),
    ``mask.png`` (8-bit, 255 inside), ``normal_gt.npy`` (H x W x 3 float32), ``height_gt.npy``
    (H x W float64, pixels; when the scene has one), and ``render.json`` (what was rendered).

    Parameters
    ----------
    peak : float
        Brightness written as 65535 (intensities are scaled by ``1 / peak`` too, so dividing an
        image by its light intensity gives the reflectance again).

    Returns
    -------
    dict
        Summary: folder, number of images, size, clipped pixel count.
    """
    from camoptics.core.io import atomic_write, write_image, write_json, write_npy

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    imgs = rendering.images
    if imgs.ndim == 3:
        imgs = np.repeat(imgs[..., None], 3, axis=-1)
    elif imgs.shape[-1] == 1:
        imgs = np.repeat(imgs, 3, axis=-1)
    if imgs.shape[-1] != 3:
        raise ValueError(f"expected 1 or 3 channels to write RGB PNGs, got {imgs.shape[-1]}")
    k = imgs.shape[0]
    scaled = imgs / peak * 65535.0
    clipped = int(np.count_nonzero(np.any(scaled > 65535.0, axis=-1)))
    names = [f"{j + 1:03d}.png" for j in range(k)]
    for name, img in zip(names, scaled, strict=True):
        write_image(out / name, np.clip(np.rint(img), 0, 65535).astype(np.uint16))
    inten = rendering.intensities / peak
    if inten.shape[1] == 1:
        inten = np.repeat(inten, 3, axis=1)
    atomic_write(out / "filenames.txt", "".join(f"{n}\n" for n in names))
    atomic_write(
        out / "light_directions.txt",
        "".join(" ".join(f"{v:.9f}" for v in row) + "\n" for row in rendering.lights),
    )
    atomic_write(
        out / "light_intensities.txt",
        "".join(" ".join(f"{v:.9f}" for v in row) + "\n" for row in inten),
    )
    write_image(out / "mask.png", np.where(rendering.mask, 255, 0).astype(np.uint8))

    def _npy(name: str, arr: NDArray[Any]) -> None:
        write_npy(out / name, arr)

    _npy("normal_gt.npy", rendering.normals.astype(np.float32))
    if rendering.height is not None:
        _npy("height_gt.npy", rendering.height.astype(np.float64))
    summary = {
        "folder": str(out),
        "images": k,
        "width_px": int(rendering.mask.shape[1]),
        "height_px": int(rendering.mask.shape[0]),
        "pixels_in_mask": int(rendering.mask.sum()),
        "clipped_pixels": clipped,
        "peak": peak,
        **{k: v for k, v in rendering.meta.items() if not isinstance(v, np.ndarray)},
    }
    write_json(out / "render.json", summary)
    return summary
