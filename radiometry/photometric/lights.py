"""Light directions: calibration from a chrome (mirror) sphere, and light files.

The procedure is PSBox's [1]_; the lights are Woodham's calibrated distant sources [2]_. A
mirror sphere shows each distant light as a small highlight. At the highlight the sphere's
normal ``n`` bisects the viewing direction ``v = (0, 0, 1)`` and the light, so the light is the
**mirror reflection of the view direction about the normal**,

    s = 2 (n . v) n - v,

not the normal itself (a common slip, e.g. NewProggie/Photometric-Stereo issues #4 and #5). The
normal follows from the highlight's pixel position relative to the sphere's circle (orthographic
view): ``n_x = (x - x_c) / r``, ``n_y = -(y - y_c) / r`` (viewer y is up, image rows go down),
``n_z = sqrt(1 - n_x^2 - n_y^2)``.

Light files: DiLiGenT ``light_directions.txt`` (K rows of 3), PSBox (3 rows of K), and the UW
CSEP576 ``lights.txt`` (a count line, then K rows of 3) are all read by :func:`read_lights`;
:func:`write_lights` writes the DiLiGenT form.

References
----------
.. [1] Y. Xiong, "PSBox: a Matlab toolbox for photometric stereo", 2014 (chrome-sphere
   procedure: median of the pixels >= 250, normal from the fitted circle, s = 2 n_z n - v).
.. [2] R. J. Woodham, "Photometric method for determining surface orientation from multiple
   images", Optical Engineering 19(1), 1980 (calibrated distant sources).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.core.io import atomic_write

__all__ = [
    "chrome_sphere_lights",
    "circle_from_mask",
    "circle_from_psbox",
    "highlight_position",
    "read_lights",
    "reflect_view",
    "write_lights",
]

_RGB2GRAY = np.array([0.2989, 0.5870, 0.1140])


def circle_from_mask(mask: ArrayLike, *, method: str = "boundary") -> tuple[float, float, float]:
    """Fit the sphere's image circle to its mask.

    Parameters
    ----------
    mask : (H, W) bool array
        The sphere's pixels.
    method : {"boundary", "moments"}
        ``"boundary"``: algebraic least-squares circle (Kasa 1976) through the mask's boundary
        pixels that are not on the image border (works when the sphere is cut by the frame);
        ``"moments"``: centroid and ``r = sqrt(area / pi)`` (needs the whole disc).

    Returns
    -------
    (x_c, y_c, r) : floats, pixels (column, row of the centre; radius)

    References
    ----------
    .. [1] I. Kasa, "A circle fitting procedure and its error analysis", IEEE Trans. Instrum.
       Meas. 25(1), 8-14, 1976.
    """
    m = np.asarray(mask, bool)
    if m.ndim != 2 or m.sum() < 10:
        raise ValueError(
            f"expected a 2-D sphere mask with at least 10 pixels, got shape {m.shape}, "
            f"{int(m.sum())} px"
        )
    if method == "moments":
        rows, cols = np.nonzero(m)
        return float(cols.mean()), float(rows.mean()), float(np.sqrt(m.sum() / np.pi))
    if method != "boundary":
        raise ValueError(f'"{method}" method is invalid, it must be one of boundary, moments')
    pad = np.pad(m, 1)
    interior = pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:]
    edge = m & ~interior
    edge[0, :] = edge[-1, :] = False
    edge[:, 0] = edge[:, -1] = False
    rows, cols = np.nonzero(edge)
    if rows.size < 3:
        raise ValueError("expected a sphere mask with a boundary inside the image, got none")
    # Boundary pixels lie half a pixel inside the true edge: fit, then add 0.5 px to r.
    x, y = cols.astype(np.float64), rows.astype(np.float64)
    A = np.column_stack([x, y, np.ones_like(x)])
    sol = np.linalg.lstsq(A, x * x + y * y, rcond=None)[0]
    xc, yc = sol[0] / 2, sol[1] / 2
    r = float(np.sqrt(sol[2] + xc * xc + yc * yc)) + 0.5
    return float(xc), float(yc), r


def circle_from_psbox(circle: ArrayLike, height: int) -> tuple[float, float, float]:
    """Convert a PSBox ``circle_data.txt`` (1-based, rows flipped: y up) to our pixel frame.

    PSBox flips each image (``I(end:-1:1, :, :)``) and uses Matlab's 1-based indices, so its
    row ``y`` is our row ``height - y`` and its column ``x`` our column ``x - 1``.
    """
    xc, yc, r = (float(v) for v in np.asarray(circle, dtype=np.float64).ravel()[:3])
    return xc - 1.0, height - yc, r


def _gray(image: NDArray[Any]) -> NDArray[np.float64]:
    img = np.asarray(image)
    if img.ndim == 3:
        g = img[..., :3].astype(np.float64) @ _RGB2GRAY
        if np.issubdtype(img.dtype, np.integer):
            g = np.round(g)  # as Matlab's rgb2gray on integer images
        return g
    return img.astype(np.float64)


def highlight_position(
    image: ArrayLike, threshold: float | None = None, *, circle: Sequence[float] | None = None
) -> tuple[float, float]:
    """Pixel position (x, y) of a chrome sphere's highlight: the median of the bright pixels.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) array
        One chrome-sphere image (colour converted with ``rgb2gray`` weights).
    threshold : float, optional
        Inclusive brightness threshold in image units (PSBox uses 250 for 8-bit images); default
        0.98 x the brightest pixel inside the circle.
    circle : (x_c, y_c, r), optional
        When given, only pixels inside the circle count (reflections elsewhere are ignored).
    """
    g = _gray(np.asarray(image))
    valid = np.ones(g.shape, bool)
    if circle is not None:
        rows, cols = np.mgrid[0:g.shape[0], 0:g.shape[1]]
        valid = (cols - circle[0]) ** 2 + (rows - circle[1]) ** 2 < circle[2] ** 2
    if threshold is None:
        threshold = 0.98 * float(g[valid].max())
    rows, cols = np.nonzero((g >= threshold) & valid)
    if rows.size == 0:
        raise ValueError(f"no highlight: expected pixels >= {threshold:g} on the sphere, got none")
    return float(np.median(cols)), float(np.median(rows))


def reflect_view(normals: ArrayLike) -> NDArray[np.float64]:
    """Mirror the view direction v = (0, 0, 1) about unit normals: ``s = 2 (n.v) n - v``."""
    n = np.asarray(normals, dtype=np.float64)
    s = 2 * n[..., 2:3] * n
    s[..., 2] -= 1.0
    return s


def chrome_sphere_lights(
    images: ArrayLike | Sequence[ArrayLike],
    circle: Sequence[float] | None = None,
    *,
    mask: ArrayLike | None = None,
    threshold: float | None = None,
) -> NDArray[np.float64]:
    """Light directions from images of a mirror sphere (orthographic view).

    Parameters
    ----------
    images : sequence of K images, or (K, H, W[, 3]) array
        The sphere under each light.
    circle : (x_c, y_c, r), optional
        The sphere's circle in pixels (column, row, radius). Else fitted to ``mask``.
    mask : (H, W) bool array, optional
        The sphere's pixels, used when ``circle`` is not given.
    threshold : float, optional
        Highlight threshold in image units (see :func:`highlight_position`).

    Returns
    -------
    (K, 3) unit light directions in the viewer frame (from the surface towards the light).

    References
    ----------
    See the module docstring (PSBox ``FindLightDirectionFromChromeSphere``).
    """
    if circle is None:
        if mask is None:
            raise ValueError("expected the sphere's circle (x_c, y_c, r) or its mask, got neither")
        circle = circle_from_mask(mask)
    xc, yc, r = (float(v) for v in circle)
    lights = []
    for i, img in enumerate(cast("Sequence[ArrayLike]", images)):  # an array iterates over its first axis
        try:
            hx, hy = highlight_position(img, threshold, circle=(xc, yc, r))
        except ValueError as exc:
            raise ValueError(f"image {i}: {exc}") from None
        nx, ny = (hx - xc) / r, -(hy - yc) / r
        nz = np.sqrt(max(0.0, 1.0 - nx * nx - ny * ny))
        s = reflect_view(np.array([nx, ny, nz]))
        lights.append(s / np.linalg.norm(s))
    return np.array(lights)


def read_lights(path: str | os.PathLike[str]) -> NDArray[np.float64]:
    """Read light directions as (K, 3): DiLiGenT (K x 3), PSBox (3 x K) or UW (count line first).

    Rows are normalised to unit length.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"light file not found: {p}")
    from camoptics.core.errors import reading

    with reading(p, "light directions (K rows of x y z)"):
        return _read_lights(p)


def _read_lights(p: Path) -> NDArray[np.float64]:
    text = p.read_text().split("\n")
    rows = [
        line.replace(",", " ").split()
        for line in text
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if rows and len(rows[0]) == 1 and all(len(r) == 3 for r in rows[1:]):
        rows = rows[1:]  # UW lights.txt: a count, then the vectors
    try:
        a = np.array([[float(v) for v in r] for r in rows])
    except ValueError:
        raise ValueError(f"{p}: expected rows of numbers, got {rows[:1]}") from None
    if a.ndim != 2:
        raise ValueError(f"{p}: expected K rows of 3 numbers, got rows of different lengths")
    if a.shape[1] != 3 and a.shape[0] == 3:
        a = a.T
    if a.shape[1] != 3:
        raise ValueError(f"{p}: expected K x 3 light directions, got an array of shape {a.shape}")
    n = np.linalg.norm(a, axis=1, keepdims=True)
    if not np.all(np.isfinite(a)) or np.any(n == 0):
        raise ValueError(f"{p}: expected finite, non-zero light directions, got a zero or non-finite row")
    return a / n


def write_lights(path: str | os.PathLike[str], lights: ArrayLike) -> Path:
    """Write (K, 3) light directions in DiLiGenT's ``light_directions.txt`` form, atomically."""
    a = np.asarray(lights, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"expected light directions of shape (K, 3), got {a.shape}")
    return atomic_write(path, "".join(f"{x:.8f} {y:.8f} {z:.8f}\n" for x, y, z in a))
