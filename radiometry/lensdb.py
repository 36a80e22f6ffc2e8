"""Camera bodies and lenses from the Lensfun database (through lensfunpy): crop factor and limits.

Lensfun records for every camera body its maker and model "exactly as in the camera's EXIF",
its mount and its crop factor, "the ratio between the standard film frame diagonal (36x24mm)
and camera sensor diagonal" [1]_; for every lens its focal range and "the minimal and maximal
possible f-stop number for this lens (over the whole zoom range for a zoom lens)" [1]_. Mount
names of fixed-lens cameras, and only they, start with a lower-case letter [1]_.

Two lookups:

- :func:`camera_from_exif` takes a photo's Make and Model. Lensfun's own exact search comes
  first; then names compared without case, spaces and punctuation, with or without the maker
  (the frobisher JPEGs of colour-hdri-tests-datasets say Make "Canon", Model "EOS 5D Mark II", which
  Lensfun's exact search misses: it lists "Canon EOS 5D Mark II").
- :func:`resolve_camera` takes what a person types ("Nikon D850", "Canon EOS 5D Mark II",
  "ILCE-7M3", "D850") the same way, then accepts a name whose words appear, in order, in
  exactly one body's name; anything else is refused with the closest names of Lensfun's loose
  search.

A crop factor fixes the sensor diagonal only; the sensor's sides follow from an aspect ratio
(:func:`camoptics.optics.sensors.sensor_size_from_crop_factor`).

Needs the optional extra ``lensfun`` (``pip install 'camoptics[lensfun]'``).

References
----------
.. [1] Lensfun manual, "Declaring cameras", "Declaring lenses", "Describing camera mounts"
   (https://lensfun.github.io/manual/latest/), Lensfun 0.3.4 as bundled with lensfunpy 1.18.
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass
from typing import Any

__all__ = [
    "CameraBody",
    "LensLimits",
    "LensProfile",
    "camera_from_exif",
    "have_lensfun",
    "lens_profile",
    "lens_warnings",
    "lenses_for",
    "resolve_camera",
    "resolve_lens",
]

#: How many of the closest names an error message lists.
_CLOSEST = 5
#: Relative slack of the lens-limit checks: EXIF focal lengths are whole millimetres and
#: f-numbers nominal third stops (f/3.5 is 2^(11/6) = 3.56), so 2 % is rounding, not a mismatch.
_SLACK = 0.02


@dataclass(frozen=True)
class CameraBody:
    """A camera body as Lensfun records it.

    Attributes
    ----------
    maker, model : str
        Lensfun's maker and model (as the body's EXIF writes them).
    mount : str
        Lensfun's mount name (lower-case first letter: a fixed-lens camera).
    crop_factor : float
        36 x 24 mm diagonal / sensor diagonal.
    """

    maker: str
    model: str
    mount: str
    crop_factor: float

    @property
    def name(self) -> str:
        """The name as a person writes it: "Nikon D850", "Canon EOS 5D Mark II"."""
        return _display(self.maker, self.model)

    @property
    def fixed_lens(self) -> bool:
        """True for a fixed-lens camera (Lensfun: its mount name starts in lower case)."""
        return bool(self.mount) and self.mount[0].islower()

    def to_dict(self) -> dict[str, Any]:
        """Plain dict."""
        return {"maker": self.maker, "model": self.model, "mount": self.mount, "crop_factor": self.crop_factor,
                "fixed_lens": self.fixed_lens}


@dataclass(frozen=True)
class LensLimits:
    """A lens's focal range and f-number range from Lensfun (metres; ``None`` where not recorded).

    Attributes
    ----------
    maker, model : str
        Lensfun's names.
    min_focal_m, max_focal_m : float or None
        Focal range (equal for a prime).
    min_f_number, max_f_number : float or None
        The widest and the narrowest aperture "over the whole zoom range": for a zoom whose
        widest aperture changes with focal length (f/3.5-5.6) the minimum is the one at the
        short end, so a check against it cannot see f/4 at the long end.
    """

    maker: str
    model: str
    min_focal_m: float | None
    max_focal_m: float | None
    min_f_number: float | None
    max_f_number: float | None

    def to_dict(self) -> dict[str, Any]:
        """Plain dict with the unit in the key."""
        return {"maker": self.maker, "model": self.model, "min_focal_m": self.min_focal_m,
                "max_focal_m": self.max_focal_m, "min_f_number": self.min_f_number,
                "max_f_number": self.max_f_number}


def have_lensfun() -> bool:
    """Whether lensfunpy (the optional extra ``lensfun``) is importable."""
    try:
        import lensfunpy  # noqa: F401
    except ImportError:
        return False
    return True


@functools.lru_cache(maxsize=1)
def _db() -> Any:
    try:
        import lensfunpy
    except ImportError:
        raise ValueError(
            "looking up cameras and lenses needs lensfunpy; install the extra: pip install 'camoptics[lensfun]'"
        ) from None
    return lensfunpy.Database()


def _key(text: str) -> str:
    """Lower case, letters and digits only: "EOS 5D Mark II" -> "eos5dmarkii"."""
    return re.sub(r"[^0-9a-z]+", "", text.lower())


def _short_maker(maker: str) -> str:
    """"Nikon Corporation" -> "Nikon", "Eastman Kodak Company" -> "Kodak" (the word people use)."""
    words = maker.replace(",", " ").split()
    if len(words) > 1 and words[0].lower() == "eastman":
        return words[1]
    return words[0] if words else maker


def _display(maker: str, model: str) -> str:
    short = _short_maker(maker)
    return model if _key(model).startswith(_key(short)) else f"{short} {model}".strip()


def _body(cam: Any) -> CameraBody:
    return CameraBody(maker=str(cam.maker), model=str(cam.model), mount=str(cam.mount or ""),
                      crop_factor=float(cam.crop_factor))


@functools.lru_cache(maxsize=1)
def _index() -> dict[str, list[Any]]:
    """Every name form of every body (model, maker + model, short maker + model, model without
    the maker) -> bodies."""
    out: dict[str, list[Any]] = {}
    for cam in _db().cameras:
        model, short = _key(cam.model), _key(_short_maker(cam.maker))
        forms = {model, _key(f"{cam.maker} {cam.model}"), short + model, model.removeprefix(short)}
        for form in forms:
            out.setdefault(form, []).append(cam)
    return out


def _unique(cams: list[Any]) -> Any | None:
    """The one body of a list (variants of one model share a crop factor: the first is taken)."""
    if not cams:
        return None
    models = {(c.maker, c.model) for c in cams}
    return cams[0] if len(models) == 1 else None


def camera_from_exif(make: str | None, model: str | None) -> CameraBody | None:
    """The Lensfun body of a photo's EXIF Make and Model, or ``None`` when Lensfun has none.

    Raises
    ------
    ValueError
        When lensfunpy is not installed.
    """
    if not model:
        return None
    db = _db()
    found = db.find_cameras(make, model) if make else []
    if found:
        return _body(found[0])
    for text in ((f"{make} {model}" if make else model), model):
        cam = _unique(_index().get(_key(text), []))
        if cam is not None:
            return _body(cam)
    return None


def _closest(query: str) -> list[str]:
    """The closest body names: by spelling first (difflib), then Lensfun's loose word search."""
    import difflib

    every = sorted({_display(c.maker, c.model) for c in _db().cameras})
    names = difflib.get_close_matches(query, every, n=_CLOSEST, cutoff=0.6)
    for cam in _db().find_cameras(None, query, loose_search=True):
        if len(names) >= _CLOSEST:
            break
        name = _display(cam.maker, cam.model)
        if name not in names:
            names.append(name)
    return names or difflib.get_close_matches(query, every, n=_CLOSEST, cutoff=0.0)


def _words(text: str) -> list[str]:
    """Lensfun's words: runs of digits or of letters, lower case, punctuation dropped [1]."""
    return re.findall(r"[0-9]+|[a-z]+", text.lower())


def _in_order(query: list[str], name: list[str]) -> bool:
    """Whether the query's words appear in ``name`` in the same order (words may be left out)."""
    it = iter(name)
    return all(any(w == n for n in it) for w in query)


def resolve_camera(name: str) -> CameraBody:
    """The Lensfun body a person names ("Nikon D850"), or a one-line refusal with the closest names.

    A name matches a body when it equals the body's model, maker and model, or the model without
    its maker, ignoring case, spaces and punctuation; failing that, when its words appear in that
    order in exactly one body's name ("Kodak DC50" is the "Kodak Digital Science DC50 Zoom
    Camera", "D850" the "Nikon D850"; "5D" is refused: several Canon bodies and the Nikon D5
    have those words).

    Parameters
    ----------
    name : str
        Maker and model, or the model alone.

    Returns
    -------
    CameraBody

    Raises
    ------
    ValueError
        When no body, or more than one, matches; the message lists the closest names Lensfun
        has. Also when lensfunpy is not installed.
    """
    text = " ".join(str(name).split())
    if not text:
        raise ValueError("expected a camera name such as 'Nikon D850', got an empty string")
    cam = _unique(_index().get(_key(text), []))
    if cam is None:
        words = _words(text)
        hits = [c for c in _db().cameras
                if words and (_in_order(words, _words(f"{c.maker} {c.model}")) or _in_order(words, _words(c.model)))]
        cam = _unique(hits)
        names = list(dict.fromkeys(_display(c.maker, c.model) for c in hits))
        if cam is None and len(names) > 1:
            listed = ", ".join(f"'{n}'" for n in names[:_CLOSEST]) + (", ..." if len(names) > _CLOSEST else "")
            raise ValueError(f"camera {text!r} matches {len(names)} bodies in Lensfun's database: {listed}")
    if cam is None:
        closest = ", ".join(f"'{n}'" for n in _closest(text))
        raise ValueError(f"camera {text!r} is not in Lensfun's database; the closest names it has: {closest}")
    return _body(cam)


def _lens(lens: Any) -> LensLimits:
    def mm(v: Any) -> float | None:
        return float(v) * 1e-3 if v else None

    def num(v: Any) -> float | None:
        return float(v) if v else None

    return LensLimits(maker=str(lens.maker), model=str(lens.model), min_focal_m=mm(lens.min_focal),
                      max_focal_m=mm(lens.max_focal), min_f_number=num(lens.min_aperture),
                      max_f_number=num(lens.max_aperture))


def _camera_object(body: CameraBody) -> Any:
    found = _db().find_cameras(body.maker, body.model)
    if not found:  # pragma: no cover - a body always comes from the database
        raise ValueError(f"camera {body.name!r} is not in Lensfun's database")
    return found[0]


def lenses_for(body: CameraBody, name: str | None = None) -> list[LensLimits]:
    """Lenses Lensfun lists for a body (its mount and compatible ones), best match first.

    ``name`` uses Lensfun's exact search, which ignores case and word order [1]; without a
    name, every lens of the mount (for a fixed-lens camera, its own lens).
    """
    cam = _camera_object(body)
    return [_lens(x) for x in _db().find_lenses(cam, None, name, loose_search=False)]


def resolve_lens(name: str, body: CameraBody) -> LensLimits:
    """The Lensfun lens a name means on a body ("EF 24-105mm f/4L IS USM"), or a one-line refusal.

    Lensfun's exact search (every word of the name matches, in any order, without case) picks
    the lens, as darktable's lens module does; the first of several matches is taken, as there.

    Raises
    ------
    ValueError
        When Lensfun finds no such lens for the body's mount; the message lists the closest.
    """
    text = " ".join(str(name).split())
    found = lenses_for(body, text)
    if found:
        return found[0]
    cam = _camera_object(body)
    closest = [str(x.model) for x in _db().find_lenses(cam, None, text, loose_search=True)[:_CLOSEST]]
    listed = ", ".join(f"'{n}'" for n in closest) if closest else "none"
    raise ValueError(
        f"lens {text!r} is not in Lensfun's database for the {body.name} ({body.mount}); the closest names: {listed}"
    )


def lens_warnings(lens: LensLimits, focal_length_m: float | None = None, f_number: float | None = None) -> list[str]:
    """One line for each setting outside the lens's limits (empty when inside or unknown).

    Parameters
    ----------
    lens : LensLimits
    focal_length_m : float, optional
        Focal length, metres.
    f_number : float, optional
        f-number.
    """
    out = []
    lo, hi = lens.min_focal_m, lens.max_focal_m
    if focal_length_m is not None and lo is not None and hi is not None:
        if not lo * (1 - _SLACK) <= focal_length_m <= hi * (1 + _SLACK):
            span = f"{lo * 1e3:g} mm" if lo == hi else f"{lo * 1e3:g}-{hi * 1e3:g} mm"
            out.append(f"focal length {focal_length_m * 1e3:g} mm is outside the {lens.model}'s {span} (Lensfun)")
    if f_number is not None and lens.min_f_number is not None and f_number < lens.min_f_number * (1 - _SLACK):
        out.append(f"f/{f_number:g} is wider than the {lens.model}'s widest aperture f/{lens.min_f_number:g} (Lensfun)")
    if f_number is not None and lens.max_f_number is not None and f_number > lens.max_f_number * (1 + _SLACK):
        out.append(
            f"f/{f_number:g} is narrower than the {lens.model}'s smallest aperture f/{lens.max_f_number:g} (Lensfun)"
        )
    return out


# ------------------------------------------------------------------------------------------------
# distortion and TCA profiles: a CameraModel and per-channel radial scales from Lensfun

#: Lensfun's distortion and TCA models by lensfunpy's enum names.
_DIST_MODELS = {"PTLENS": "ptlens", "POLY3": "poly3", "POLY5": "poly5", "NONE": "none"}
_TCA_MODELS = {"LINEAR": "linear", "POLY3": "poly3", "NONE": "none"}
_FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)


@functools.lru_cache(maxsize=1)
def _aspect_ratios() -> dict[tuple[str, str], float]:
    """``(maker, model)`` -> the aspect ratio of the sensor a lens was calibrated on, from the
    XML files lensfunpy bundles (lensfunpy does not expose it; Lensfun's default is 3:2)."""
    import xml.etree.ElementTree as ET
    from pathlib import Path

    import lensfunpy

    out: dict[tuple[str, str], float] = {}
    for f in sorted((Path(lensfunpy.__file__).parent / "db_files").glob("*.xml")):
        try:
            root = ET.parse(f).getroot()
        except ET.ParseError:  # pragma: no cover - a broken bundled file
            continue
        for lens in root.iter("lens"):
            ar = lens.findtext("aspect-ratio")
            if not ar:
                continue
            a, _, b = ar.partition(":")
            value = float(a) / float(b) if b else float(a)
            maker = next((m.text or "" for m in lens.findall("maker") if "lang" not in m.attrib), "")
            for m in lens.findall("model"):
                if "lang" not in m.attrib and m.text:
                    out[(maker.strip(), m.text.strip())] = value
    return out


@dataclass(frozen=True)
class LensProfile:
    """A lens's Lensfun distortion and TCA at one focal length, for one camera and image size.

    Lensfun's models map an ideal (rectilinear) radius ``r_u`` to the distorted one ``r_d``
    in its normalised coordinates [2]_ (r = 1 at half the short side of the calibration
    sensor, mapped to this image through the crop factors and aspect ratios as Lensfun's
    ``lfModifier`` does):

    - ptlens: ``r_d = r_u (a r_u^3 + b r_u^2 + c r_u + 1 - a - b - c)``;
    - poly3: ``r_d = r_u (1 - k1 + k1 r_u^2)``;
    - poly5: ``r_d = r_u (1 + k1 r_u^2 + k2 r_u^4)``;

    and TCA, in the distorted coordinates, red and blue against green: linear ``r' = k r``,
    poly3 ``r' = r (b r^2 + c r + v)``.

    Attributes
    ----------
    camera : CameraBody
    lens_maker, lens_model : str
    focal_length_m : float
    image_size : tuple of int
        ``(width, height)`` pixels of the images to correct (the whole sensor).
    distortion_model : str
        ``"ptlens"``, ``"poly3"``, ``"poly5"`` or ``"none"``.
    distortion_terms : tuple of float
        Lensfun's terms, interpolated at the focal length.
    tca_model : str
        ``"linear"``, ``"poly3"`` or ``"none"``.
    tca_terms : tuple of float
        Lensfun's terms (linear: kr, kb; poly3: vr, vb, cr, cb, br, bb).
    norm_radius_px : float
        Pixels per Lensfun normalised unit.
    centre_px : tuple of float
        The distortion centre (the image centre plus the lens's centre offsets), pixels.
    calibration_crop_factor, calibration_aspect_ratio : float
        The sensor the lens was calibrated on.

    References
    ----------
    .. [2] Lensfun, ``libs/lensfun/modifier.cpp`` (its three coordinate systems and the
       ``coordinate_correction`` between sensors), ``mod-coord.cpp`` and ``mod-subpix.cpp``.
    """

    camera: CameraBody
    lens_maker: str
    lens_model: str
    focal_length_m: float
    image_size: tuple[int, int]
    distortion_model: str
    distortion_terms: tuple[float, ...]
    tca_model: str
    tca_terms: tuple[float, ...]
    norm_radius_px: float
    centre_px: tuple[float, float]
    calibration_crop_factor: float
    calibration_aspect_ratio: float

    # --- the Lensfun mappings -----------------------------------------------------------------

    def distortion_factor(self, r_u: Any) -> Any:
        """``r_d / r_u`` at ideal normalised radii ``r_u`` (Lensfun's polynomials)."""
        import numpy as np

        r = np.asarray(r_u, dtype=np.float64)
        t = self.distortion_terms
        if self.distortion_model == "ptlens":
            a, b, c = t[:3]
            return a * r**3 + b * r**2 + c * r + 1 - a - b - c
        if self.distortion_model == "poly3":
            return 1 - t[0] + t[0] * r**2
        if self.distortion_model == "poly5":
            return 1 + t[0] * r**2 + t[1] * r**4
        return np.ones_like(r)

    def tca_factor(self, r_d: Any, channel: int) -> Any:
        """``r' / r`` of red (0) or blue (2) at distorted normalised radii (green: 1)."""
        import numpy as np

        r = np.asarray(r_d, dtype=np.float64)
        if channel == 1 or self.tca_model == "none":
            return np.ones_like(r)
        i = 0 if channel == 0 else 1
        t = self.tca_terms
        if self.tca_model == "linear":
            return np.full_like(r, t[i])
        return t[4 + i] * r**2 + t[2 + i] * r + t[i]

    def source_pixels(self, channel: int = 1) -> tuple[Any, Any]:
        """Where every pixel of the corrected image comes from in the original, per channel.

        Returns ``(x, y)`` arrays ``(H, W)``: distortion, then TCA for red and blue, as
        Lensfun's ``ApplySubpixelGeometryDistortion`` composes them.
        """
        import numpy as np

        w, h = self.image_size
        cx, cy = self.centre_px
        rn = self.norm_radius_px
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
        x, y = (xx - cx) / rn, (yy - cy) / rn
        p = self.distortion_factor(np.hypot(x, y))
        xd, yd = x * p, y * p
        t = self.tca_factor(np.hypot(xd, yd), channel)
        return cx + rn * xd * t, cy + rn * yd * t

    # --- into our models ------------------------------------------------------------------------

    @property
    def focal_px(self) -> float:
        """The nominal focal length in pixels: focal / sensor width x image width, the sensor
        from the body's crop factor with the image's aspect ratio."""
        w, h = self.image_size
        diag_mm = _FULL_FRAME_DIAGONAL_MM / self.camera.crop_factor
        width_mm = diag_mm * w / math.hypot(w, h)
        return self.focal_length_m * 1e3 / width_mm * w

    def camera_model(self) -> tuple[Any, float]:
        """The distortion as an OpenCV :class:`camoptics.calibration.models.CameraModel`.

        A ray of normalised coordinate s (= tan of its angle) lands in Lensfun's model at
        ``rho_d = rho_u P(rho_u / R)`` with ``rho_u = f s``; OpenCV's at ``f_K s D(s)``. With
        ``d = P(0)`` (``1 - a - b - c`` for ptlens, ``1 - k1`` for poly3, 1 for poly5) the
        model takes ``f_K = d f`` and ``D(s) = P(s f / R) / d``: exact for poly3 and poly5
        (k1 = k1' (f/R)^2 / d ..., no k3), a least-squares fit of k1, k2, k3 in pixels over the
        image for ptlens (whose odd terms OpenCV lacks), or of the rational ``opencv8`` model
        when that halves the residual (strong phone ptlens). Undistorting to the distortion-free
        camera of focal f (:meth:`nominal_camera`) gives Lensfun's corrected image.

        Returns
        -------
        model : CameraModel
        max_residual_px : float
            The largest distance between this model's and Lensfun's distorted position of a
            pixel (0 to float precision for poly3/poly5).
        """
        import numpy as np

        from camoptics.calibration.models import CameraModel

        w, h = self.image_size
        f, rn = self.focal_px, self.norm_radius_px
        cx, cy = self.centre_px
        d = float(self.distortion_factor(0.0))
        ys, xs = np.meshgrid(np.linspace(0, h - 1, 48), np.linspace(0, w - 1, 64), indexing="ij")
        rho_u = np.hypot(xs - cx, ys - cy).ravel()
        s = rho_u / f
        want = rho_u * self.distortion_factor(rho_u / rn)  # Lensfun's distorted radius, px
        if self.distortion_model == "poly3":
            k = np.array([self.distortion_terms[0] * (f / rn) ** 2 / d, 0.0, 0.0])
        elif self.distortion_model == "poly5":
            k = np.array([self.distortion_terms[0] * (f / rn) ** 2, self.distortion_terms[1] * (f / rn) ** 4, 0.0])
        elif self.distortion_model == "none":
            k = np.zeros(3)
        else:  # ptlens: D(s) - 1 = k1 s^2 + k2 s^4 + k3 s^6, residual in pixels
            A = (d * f * s)[:, None] * np.stack([s**2, s**4, s**6], axis=-1)
            k, *_ = np.linalg.lstsq(A, want - d * f * s, rcond=None)
        got = d * f * s * (1 + k[0] * s**2 + k[1] * s**4 + k[2] * s**6)
        K = [[d * f, 0.0, cx], [0.0, d * f, cy], [0.0, 0.0, 1.0]]
        model = CameraModel((w, h), K, [k[0], k[1], 0.0, 0.0, k[2]], "opencv5")
        resid = float(np.abs(got - want).max())
        if self.distortion_model == "ptlens" and resid > 0.05:
            # the odd terms of a strong ptlens (phones) need more than three even ones: OpenCV's
            # rational model, D = (1 + k1 s^2 + k2 s^4 + k3 s^6) / (1 + k4 s^2 + k5 s^4 + k6 s^6),
            # fitted linearly as D_target (1 + k4 ...) - (1 + k1 ...) = 0 (in pixels)
            dt = want / (d * f * np.maximum(s, 1e-12))
            pw = np.stack([s**2, s**4, s**6], axis=-1)
            A8 = np.concatenate([pw, -dt[:, None] * pw], axis=-1) * (d * f * s)[:, None]
            k8, *_ = np.linalg.lstsq(A8, (dt - 1) * d * f * s, rcond=None)
            den = 1 + pw @ k8[3:]
            if np.all(den > 0.2):
                got8 = d * f * s * (1 + pw @ k8[:3]) / den
                r8 = float(np.abs(got8 - want).max())
                if r8 < resid / 2:
                    dist8 = [k8[0], k8[1], 0.0, 0.0, k8[2], k8[3], k8[4], k8[5]]
                    return CameraModel((w, h), K, dist8, "opencv8"), r8
        return model, resid

    def nominal_camera(self) -> Any:
        """The distortion-free camera of focal f Lensfun's corrected image corresponds to."""
        from camoptics.calibration.models import CameraModel

        w, h = self.image_size
        f = self.focal_px
        cx, cy = self.centre_px
        return CameraModel((w, h), [[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]], [0.0] * 5, "opencv5")

    def tca_scales(self) -> tuple[tuple[float, float, float], float]:
        """Per-channel scales (R, G = 1, B) that best match the TCA over the image, and the
        largest pixel error of a scale against the full model (0 for the linear model)."""
        import numpy as np

        if self.tca_model == "none":
            return (1.0, 1.0, 1.0), 0.0
        w, h = self.image_size
        cx, cy = self.centre_px
        corner = max(math.hypot(x - cx, y - cy) for x in (0, w - 1) for y in (0, h - 1)) / self.norm_radius_px
        r = np.linspace(0.0, corner, 200)[1:]
        out, err = [], 0.0
        for ch in (0, 2):
            t = self.tca_factor(r, ch)
            k = float(np.sum(t * r * r) / np.sum(r * r))  # least squares of r' = k r
            out.append(k)
            err = max(err, float(np.abs((t - k) * r).max() * self.norm_radius_px))
        return (out[0], 1.0, out[1]), err

    def correct_tca(self, image: Any) -> Any:
        """Resample red and blue of an ``(H, W, 3)`` image onto green (the TCA alone)."""
        import cv2
        import numpy as np

        img = np.asarray(image, dtype=np.float32)
        if self.tca_model == "none":
            return img
        w, h = self.image_size
        if img.shape[:2] != (h, w) or img.ndim != 3 or img.shape[2] < 3:
            raise ValueError(f"expected an ({h}, {w}, 3) image for this profile, got {img.shape}")
        cx, cy = self.centre_px
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
        r = np.hypot(xx - cx, yy - cy) / self.norm_radius_px
        out = img.copy()
        for ch in (0, 2):
            t = self.tca_factor(r, ch)
            mx = (cx + (xx - cx) * t).astype(np.float32)
            my = (cy + (yy - cy) * t).astype(np.float32)
            out[..., ch] = cv2.remap(np.ascontiguousarray(img[..., ch]), mx, my, cv2.INTER_CUBIC,
                                     borderMode=cv2.BORDER_REPLICATE)
        return out

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (SI units, pixels in the keys)."""
        cam, resid = self.camera_model()
        scales, tca_err = self.tca_scales()
        return {
            "source": "Lensfun (lensfunpy)",
            "camera": self.camera.to_dict(),
            "lens": {"maker": self.lens_maker, "model": self.lens_model},
            "focal_length_m": self.focal_length_m,
            "image_size_px": list(self.image_size),
            "distortion": {"model": self.distortion_model, "terms": list(self.distortion_terms)},
            "tca": {"model": self.tca_model, "terms": list(self.tca_terms)},
            "norm_radius_px": self.norm_radius_px,
            "centre_px": list(self.centre_px),
            "calibration_crop_factor": self.calibration_crop_factor,
            "calibration_aspect_ratio": self.calibration_aspect_ratio,
            "camera_model": cam.to_dict(),
            "camera_model_max_residual_px": resid,
            "tca_scales_rgb": list(scales),
            "tca_scale_max_error_px": tca_err,
        }


def lens_profile(
    camera: str | CameraBody,
    lens: str,
    focal_length_m: float,
    image_size: tuple[int, int],
) -> LensProfile:
    """A lens's distortion and TCA from Lensfun at a focal length, for images of a camera body.

    Parameters
    ----------
    camera : str or CameraBody
        The body (:func:`resolve_camera`), for its crop factor and mount.
    lens : str
        The lens (:func:`resolve_lens`).
    focal_length_m : float
        Focal length, metres (the calibrations are interpolated as Lensfun does).
    image_size : tuple of int
        ``(width, height)`` in pixels of the images (covering the whole sensor; a half-size
        decode is fine).

    Returns
    -------
    LensProfile

    Raises
    ------
    ValueError
        Unknown body or lens, a focal length that is not positive, or a lens without
        distortion data in Lensfun.

    References
    ----------
    .. [1] Lensfun, ``libs/lensfun/modifier.cpp``, ``mod-coord.cpp``, ``mod-subpix.cpp``.
    """
    body = camera if isinstance(camera, CameraBody) else resolve_camera(camera)
    if not (focal_length_m > 0 and math.isfinite(focal_length_m)):
        raise ValueError(f"focal length must be positive in metres, got {focal_length_m}")
    w, h = int(image_size[0]), int(image_size[1])
    if w < 2 or h < 2:
        raise ValueError(f"image size must be at least 2 x 2 pixels, got {image_size}")
    found = resolve_lens(lens, body)
    cam = _camera_object(body)
    lf_lens = next(x for x in _db().find_lenses(cam, None, " ".join(str(lens).split()), loose_search=False)
                   if str(x.model) == found.model)
    focal_mm = focal_length_m * 1e3
    dist = lf_lens.interpolate_distortion(focal_mm)
    if dist is None:
        raise ValueError(f"Lensfun has no distortion calibration for the {found.model}")
    tca = lf_lens.interpolate_tca(focal_mm)
    ar = _aspect_ratios().get((str(lf_lens.maker), str(lf_lens.model)), 1.5)
    # Lensfun's lfModifier: sizes measured between pixel centres, r = 1 at half the short side
    # of the calibration sensor, mapped through the sensor diagonals (crop factors)
    wm, hm = float(w - 1), float(h - 1)
    size = min(wm, hm)
    image_ar = max(wm, hm) / size
    correction = (math.sqrt(ar * ar + 1) / math.sqrt(image_ar * image_ar + 1)
                  * float(lf_lens.crop_factor) / body.crop_factor)
    rn = size / 2.0 / correction
    cx = wm / 2.0 + float(lf_lens.center_x) * rn
    cy = hm / 2.0 + float(lf_lens.center_y) * rn
    return LensProfile(
        camera=body,
        lens_maker=str(lf_lens.maker),
        lens_model=str(lf_lens.model),
        focal_length_m=float(focal_length_m),
        image_size=(w, h),
        distortion_model=_DIST_MODELS.get(dist.model.name, "none"),
        distortion_terms=tuple(float(t) for t in dist.terms),
        tca_model="none" if tca is None else _TCA_MODELS.get(tca.model.name, "none"),
        tca_terms=() if tca is None else tuple(float(t) for t in tca.terms),
        norm_radius_px=rn,
        centre_px=(cx, cy),
        calibration_crop_factor=float(lf_lens.crop_factor),
        calibration_aspect_ratio=ar,
    )
