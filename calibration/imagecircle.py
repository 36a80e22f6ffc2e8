"""The image circle of a circular fisheye, and the region where a calibration can be trusted.

A circular fisheye images a disc: the sensor's corners stay black whatever the scene, so no
board view can ever reach them and no lens model is asked to describe them. Two things follow:

- :func:`estimate_image_circle` finds the disc in the calibration images themselves (their mean
  is bright inside and black outside: Otsu's threshold [3]_, then Kasa's circle fit [2]_ to the
  edge), so that the coverage advice does not ask for views in the
  corners and the uncertainty report says *why* a corner has no figure;
- :func:`valid_region` is mrcal's valid-intrinsics region: the part of the image where the
  projection uncertainty (1-sigma, worst direction, at infinity) stays below a threshold,
  1 px by default, as ``mrcal-calibrate-cameras``' [1]_ first
  ``--valid-intrinsics-region-parameters`` value; outside it the model is extrapolated or
  undetermined.

References
----------
.. [1] D. Kogan, mrcal documentation, "mrcal-calibrate-cameras" (``--valid-intrinsics-region-
   parameters``: the region where the uncertainty is below the threshold) and the valid-
   intrinsics region of ``.cameramodel`` files ("mrcal-show-valid-intrinsics-region").
.. [2] I. Kasa, "A circle fitting procedure and its error analysis", IEEE Trans. Instrumentation
   and Measurement 25(1), 1976 (the algebraic least-squares circle).
.. [3] N. Otsu, "A threshold selection method from gray-level histograms", IEEE Trans. SMC 9(1),
   1979.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "ImageCircle",
    "describe_valid_region",
    "estimate_image_circle",
    "image_circle_from_files",
    "point_status",
    "valid_region",
]


@dataclass(frozen=True)
class ImageCircle:
    """The imaged disc of a circular fisheye.

    Attributes
    ----------
    center_px : (float, float)
        Centre, pixels (x right, y down; top-left pixel centre at (0, 0)).
    radius_px : float
        Radius, pixels.
    image_size : (int, int)
        ``(width, height)`` of the images it was found in.
    """

    center_px: tuple[float, float]
    radius_px: float
    image_size: tuple[int, int]

    def contains(self, pixels: ArrayLike, margin_px: float = 0.0) -> NDArray[np.bool_]:
        """True for pixels (..., 2) inside the circle shrunk by ``margin_px``."""
        q = np.asarray(pixels, np.float64)
        d = np.hypot(q[..., 0] - self.center_px[0], q[..., 1] - self.center_px[1])
        return d <= self.radius_px - margin_px

    @property
    def image_fraction(self) -> float:
        """Fraction of the image area inside the circle."""
        w, h = self.image_size
        ys, xs = np.mgrid[0:h:4, 0:w:4]
        return float(np.mean(self.contains(np.stack([xs, ys], -1))))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {"center_px": list(self.center_px), "radius_px": self.radius_px,
                "image_fraction": self.image_fraction}  # fmt: skip


def estimate_image_circle(
    images: Iterable[ArrayLike], *, corner_fraction: float = 0.03, min_image_fraction: float = 0.2
) -> ImageCircle | None:
    """Find the image circle of a circular fisheye in its images, or None when there is none.

    Parameters
    ----------
    images : iterable of (H, W) or (H, W, 3) arrays
        Views from the camera (any scene; their mean is used, so a dark object in one view does
        not matter).
    corner_fraction : float
        Size of the four corner patches, as a fraction of the image diagonal, that must be dark
        for the image to be a circular fisheye's.
    min_image_fraction : float
        Smallest disc accepted, as a fraction of the image area.

    Returns
    -------
    ImageCircle or None

    Notes
    -----
    The mean image is thresholded (Otsu on its bright part); the largest bright connected
    region's outline, without the points on the image border (a disc may be cut by the sensor's
    edges), is fitted with Kasa's algebraic circle after taking its convex hull (the lens's dark
    rim and dark scene parts dent the outline). None when a corner patch is not dark, the disc is
    too small, or the outline is not a circle (RMS distance to the fit > 5 % of the radius).
    Measured on the dyfcalid fisheye set (1280 x 1024): centre (600, 525) px, radius 494 px, RMS
    2.1 % of the radius; the model's principal point is (604, 531).
    """
    import cv2

    acc: NDArray[np.float64] | None = None
    n = 0
    for im in images:
        g = np.asarray(im)
        if g.ndim == 3:
            g = cv2.cvtColor(g.astype(np.uint8), cv2.COLOR_RGB2GRAY)
        g = g.astype(np.float64)
        if acc is not None and g.shape != acc.shape:
            continue
        acc = g if acc is None else acc + g
        n += 1
    if acc is None:
        return None
    mean = acc / n
    h, w = mean.shape
    scale = min(1.0, 640.0 / max(w, h))
    small = cv2.resize(mean, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)
    u8 = np.clip(small / max(float(small.max()), 1e-9) * 255.0, 0, 255).astype(np.uint8)
    thr, _ = cv2.threshold(u8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    thr = min(float(thr), 0.25 * float(np.percentile(u8, 95)))  # the black is black, not grey
    mask = (u8 > thr).astype(np.uint8)
    sh, sw = mask.shape
    k = max(2, round(corner_fraction * math.hypot(sw, sh)))
    corners = [u8[:k, :k], u8[:k, -k:], u8[-k:, :k], u8[-k:, -k:]]
    if any(float(c.mean()) > thr for c in corners):
        return None
    n_lab, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n_lab < 2:
        return None
    big = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    blob = (labels == big).astype(np.uint8)
    if blob.sum() < min_image_fraction * blob.size:
        return None
    contours, _ = cv2.findContours(blob, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    # the convex hull: the lens's dark rim and dark scene parts near the edge dent the outline
    hull = cv2.convexHull(max(contours, key=len)).reshape(-1, 2).astype(np.float64)
    pts = np.concatenate([a + np.linspace(0.0, 1.0, max(1, int(np.hypot(*(b - a)))), endpoint=False)[:, None] * (b - a)
                          for a, b in zip(hull, np.roll(hull, -1, axis=0), strict=True)])  # fmt: skip
    inner = (pts[:, 0] > 1) & (pts[:, 0] < sw - 2) & (pts[:, 1] > 1) & (pts[:, 1] < sh - 2)
    pts = pts[inner]
    if pts.shape[0] < 20:
        return None
    # Kasa: x^2 + y^2 + D x + E y + F = 0, linear least squares
    A = np.column_stack([pts[:, 0], pts[:, 1], np.ones(len(pts))])
    b = -(pts[:, 0] ** 2 + pts[:, 1] ** 2)
    D, E, F = np.linalg.lstsq(A, b, rcond=None)[0]
    cx, cy = -D / 2.0, -E / 2.0
    r2 = cx * cx + cy * cy - F
    if r2 <= 0:
        return None
    r = math.sqrt(r2)
    if float(np.sqrt(np.mean((np.hypot(pts[:, 0] - cx, pts[:, 1] - cy) - r) ** 2))) > 0.05 * r:
        return None
    # back to full-resolution pixel-centre coordinates
    to_full = lambda v: (v + 0.5) / scale - 0.5  # noqa: E731
    return ImageCircle((float(to_full(cx)), float(to_full(cy))), float(r / scale), (int(w), int(h)))


def image_circle_from_files(paths: Sequence[str], *, max_files: int = 8) -> ImageCircle | None:
    """:func:`estimate_image_circle` on up to ``max_files`` images (spread over ``paths``) or on
    frames of the first video; unreadable files are skipped."""
    import cv2

    from camoptics.calibration.detect import VIDEO_SUFFIXES

    paths = list(paths)
    pick = [paths[int(i)] for i in np.unique(np.linspace(0, len(paths) - 1, min(max_files, len(paths))).astype(int))]
    images = []
    for p in pick:
        if str(p).lower().endswith(tuple(VIDEO_SUFFIXES)):
            cap = cv2.VideoCapture(str(p))
            total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) or max_files
            for i in np.linspace(0, max(0, total - 1), max_files).astype(int):
                cap.set(cv2.CAP_PROP_POS_FRAMES, int(i))
                ok, frame = cap.read()
                if ok:
                    images.append(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY))
            cap.release()
            break
        g = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if g is not None:
            images.append(g)
    return estimate_image_circle(images) if images else None


def point_status(
    model: Any, pixels: Mapping[str, ArrayLike], uncertainty_px: Mapping[str, float | None],
    *, threshold_px: float = 1.0, circle: ImageCircle | None = None,
) -> dict[str, str]:
    """Why each named point is or is not in the valid region, in words.

    ``"valid"``, ``"uncertain (X px > T px)"``, ``"outside the image circle (radius R px)"`` or
    ``"no ray: beyond the lens model's monotone range (field angle A deg)"``.
    """
    out = {}
    for k, q in pixels.items():
        u = uncertainty_px.get(k)
        if circle is not None and not bool(circle.contains(q)):
            out[k] = f"outside the image circle (radius {circle.radius_px:.0f} px), not imaged by this lens"
        elif u is None:
            out[k] = (f"no ray: beyond the lens model's monotone range (field angle "
                      f"{math.degrees(model.valid_angle):.0f} deg); the model is undefined there")  # fmt: skip
        elif u > threshold_px:
            out[k] = f"uncertain ({u:.3g} px > {threshold_px:g} px)"
        else:
            out[k] = "valid"
    return out


def valid_region(
    cov: Any, *, threshold_px: float = 1.0, grid: tuple[int, int] = (40, 30), circle: ImageCircle | None = None,
    distance: float = math.inf,
) -> dict[str, Any]:
    """mrcal's valid-intrinsics region: where the projection uncertainty is below a threshold.

    Parameters
    ----------
    cov : ParameterCovariance
        The calibration's state covariance (:mod:`camoptics.calibration.uncertainty`).
    threshold_px : float
        1-sigma worst-direction projection uncertainty below which a pixel is valid (mrcal's
        default 1 px).
    grid : (nx, ny)
        Evaluation grid over the image.
    circle : ImageCircle, optional
        A circular fisheye's image circle: pixels outside it are not valid (nothing is imaged
        there) and the region is also given as a fraction of the circle.
    distance : float
        Distance of the projected points, metres (inf: directions).

    Returns
    -------
    dict
        ``threshold_px``, ``fraction_of_image``, ``fraction_of_image_circle`` (or None),
        ``contour_px`` (the largest valid region's outline, ``[[x, y], ...]`` in pixels; empty
        when nothing is valid).
    """
    import cv2

    from camoptics.calibration.uncertainty import uncertainty_grid

    xs, ys, sig = uncertainty_grid(cov, grid, distance=distance)
    ok = np.isfinite(sig) & (sig < threshold_px)
    if circle is not None:
        X, Y = np.meshgrid(xs, ys)
        inside = circle.contains(np.stack([X, Y], -1))
        ok &= inside
    contour: list[list[float]] = []
    if ok.any():
        cs, _ = cv2.findContours(ok.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        c = max(cs, key=cv2.contourArea).reshape(-1, 2)
        contour = [[float(xs[i]), float(ys[j])] for i, j in c]
    return {
        "threshold_px": threshold_px,
        "definition": "projection uncertainty (1-sigma, worst direction, at infinity) below the threshold, "
                      "as mrcal's valid-intrinsics region",
        "fraction_of_image": float(ok.mean()),
        "fraction_of_image_circle": float(ok[inside].mean()) if circle is not None and inside.any() else None,
        "contour_px": contour,
    }  # fmt: skip


def describe_valid_region(region: Mapping[str, Any]) -> str:
    """One line for people about a :func:`valid_region` result."""
    txt = f"uncertainty < {region['threshold_px']:g} px over {100 * region['fraction_of_image']:.0f}% of the image"
    if region.get("fraction_of_image_circle") is not None:
        txt += f" ({100 * region['fraction_of_image_circle']:.0f}% of the image circle)"
    return txt
