"""Rig inputs: what each camera saw, and how image files of several cameras are paired.

:class:`CameraObservations` holds one camera's board corners per frame; :func:`frame_key` and
:func:`match_frames` pair the files of several cameras into frames; :func:`observations_from_images`
detects the board in every camera's images and builds the observations.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from camoptics.calibration import distortion as _dist
from camoptics.calibration.models import CameraModel

# --------------------------------------------------------------------------------------------
# Inputs


@dataclass(frozen=True)
class CameraObservations:
    """What one camera of the rig saw: board corners per frame.

    Attributes
    ----------
    name : str
        Camera name (``cam0``, ``left``, ...).
    image_size : tuple of int
        ``(width, height)`` in pixels.
    views : dict
        Frame key -> ``(ids, pixels)``: ``ids`` (n,) int indices into the board's object points,
        ``pixels`` (n, 2) float64 corner positions (top-left pixel centre at (0, 0)). Frames the
        camera did not see are simply absent.
    lens_model : str
        Lens model to calibrate (``opencv5``, ``fisheye``, ...).
    initial : CameraModel, optional
        Known intrinsics to start from (skips the single-camera initialisation).
    files : dict
        Frame key -> image file name (for messages); optional.
    """

    name: str
    image_size: tuple[int, int]
    views: Mapping[str, tuple[NDArray[np.int64], NDArray[np.float64]]]
    lens_model: str = "opencv5"
    initial: CameraModel | None = None
    files: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _dist.check_lens_model(self.lens_model)
        clean = {}
        for key, (ids, px) in self.views.items():
            ids = np.asarray(ids, dtype=np.int64).ravel()
            px = np.asarray(px, dtype=np.float64).reshape(-1, 2)
            if ids.size != px.shape[0]:
                raise ValueError(
                    f"camera {self.name} frame {key}: expected as many ids as pixels, "
                    f"got {ids.size} ids and {px.shape[0]} pixels"
                )
            clean[str(key)] = (ids, px)
        object.__setattr__(self, "views", clean)
        object.__setattr__(self, "image_size", tuple(int(v) for v in self.image_size))


_DIGITS = re.compile(r"(\d+)")


def frame_key(path: str) -> str:
    """The frame key of an image file: its last group of digits as an integer string
    (``left07.jpg -> '7'``, ``cam1/000123.png -> '123'``), or the stem when it has none."""
    import os

    stem = os.path.splitext(os.path.basename(path))[0]
    groups = _DIGITS.findall(stem)
    return str(int(groups[-1])) if groups else stem


def match_frames(
    files_per_camera: Sequence[Sequence[str]], match: str = "name"
) -> list[dict[str, str]]:
    """Frame key -> file for each camera.

    Parameters
    ----------
    files_per_camera : sequence of sequence of str
        Image files of each camera.
    match : str
        ``"name"``: frames are matched by :func:`frame_key` (so ``left07.jpg`` pairs with
        ``right07.jpg``, and a camera with fewer files simply misses those frames); ``"index"``:
        the i-th file of each camera (sorted by name) is frame i, which needs equal counts.
    """
    if match not in ("name", "index"):
        raise ValueError(f'match "{match}" is invalid, it must be one of [\'index\', \'name\']')
    out = []
    if match == "index":
        counts = [len(f) for f in files_per_camera]
        if len(set(counts)) > 1:
            raise ValueError(
                f"matching frames by index needs the same number of images per camera, got "
                f"{counts} (use match='name' to pair files by the number in their names)"
            )
        for files in files_per_camera:
            out.append({str(i): f for i, f in enumerate(sorted(files, key=natural_key))})
        return out
    for files in files_per_camera:
        keyed: dict[str, str] = {}
        for f in sorted(files, key=natural_key):
            k = frame_key(f)
            if k in keyed:
                raise ValueError(
                    f"two images of one camera have the same frame number {k}: {keyed[k]} and "
                    f"{f} (use match='index')"
                )
            keyed[k] = f
        out.append(keyed)
    return out


def natural_key(s: str) -> list[Any]:
    """Sort key that orders digit runs by value: ``frame2`` before ``frame10``."""
    return [int(t) if t.isdigit() else t for t in _DIGITS.split(s)]


# --------------------------------------------------------------------------------------------
# From image files


def expand_camera_inputs(pattern: str) -> list[str]:
    """Image files of one camera: a folder (every image in it), a glob, or one file."""
    import glob
    import os

    exts = {".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm", ".ppm"}
    if os.path.isdir(pattern):
        files = [os.path.join(pattern, f) for f in os.listdir(pattern)
                 if os.path.splitext(f)[1].lower() in exts]  # fmt: skip
    else:
        files = glob.glob(pattern)
    files = sorted((f for f in files if os.path.isfile(f)), key=natural_key)
    if not files:
        raise ValueError(f"expected image files for a camera, got none matching {pattern!r}")
    return files


def observations_from_images(
    camera_inputs: Sequence[str | Sequence[str]],
    board: Any,
    *,
    names: Sequence[str] | None = None,
    lens_models: Sequence[str] | str = "opencv5",
    match: str = "name",
    progress: bool = False,
    workers: int | None = None,
    settings: Any = None,
    cache: bool = True,
) -> tuple[list[CameraObservations], Any]:
    """Detect the board in every camera's images and pair the frames.

    Parameters
    ----------
    camera_inputs : sequence
        Per camera, a folder, a glob (``'left*.jpg'``) or a list of files.
    board : Board or str
        The target (``chessboard:9x6:25mm``).
    names : sequence of str, optional
        Camera names; default ``cam0``, ``cam1``, ...
    lens_models : str or sequence of str
        Lens model of every camera, or one per camera (``["fisheye", "opencv5"]``).
    match : str
        ``"name"`` (the number in the file name, see :func:`match_frames`) or ``"index"``.
    progress, workers, settings, cache
        Passed to :func:`camoptics.calibration.detect.detect_sources` (``cache=False``: neither read nor
        write the corner cache beside the images).

    Returns
    -------
    (list of CameraObservations, Board)
    """
    import os

    from camoptics.calibration.detect import detect_sources
    from camoptics.calibration.targets import parse_board

    b = parse_board(board) if isinstance(board, str) else board
    files = [expand_camera_inputs(c) if isinstance(c, str) else list(c) for c in camera_inputs]
    n = len(files)
    names = [f"cam{i}" for i in range(n)] if names is None else list(names)
    if len(names) != n:
        raise ValueError(f"expected {n} camera names, got {len(names)}: {names}")
    lm = [lens_models] * n if isinstance(lens_models, str) else list(lens_models)
    if len(lm) != n:
        raise ValueError(f"expected {n} lens models (one per camera), got {len(lm)}: {lm}")
    keyed = match_frames(files, match)
    out = []
    for name, model, kf in zip(names, lm, keyed, strict=True):
        key_of = {os.path.realpath(f): k for k, f in kf.items()}
        rep = detect_sources(list(kf.values()), b, settings, progress=progress, workers=workers, cache=cache)
        if rep.failed:
            bad = ", ".join(f"{s} ({e})" for s, e in rep.failed[:3])
            raise ValueError(f"camera {name}: cannot read {len(rep.failed)} images: {bad}")
        sizes = {s.image_size for s in rep.sources}
        if len(sizes) != 1:
            raise ValueError(f"camera {name}: expected one image size, got {sorted(sizes)}")
        views, fnames = {}, {}
        for s in rep.sources:
            for d in s.detections:
                if d.mirrored:
                    raise ValueError(
                        f"camera {name}: {d.name} is a mirrored image; flip it before a rig "
                        "calibration (mirrored views have no physical rig pose)"
                    )
                k = key_of[os.path.realpath(s.source)]
                views[k] = (d.ids.astype(np.int64), d.image_points.astype(np.float64))
                fnames[k] = s.source
        if not views:
            raise ValueError(
                f"camera {name}: board {b.spec} found in none of its {len(kf)} images "
                f"(first: {next(iter(kf.values()))})"
            )
        out.append(CameraObservations(name, sizes.pop(), views, model, files=fnames))
    return out, b
