"""Reading photometric-stereo data sets as they are published: DiLiGenT, UW, plain image folders.

A DiLiGenT object folder (Shi et al. 2016/2019 [1]_) holds

- ``filenames.txt``: one image file name per line, in light order;
- ``light_directions.txt``: ``K x 3`` unit vectors, already in our viewer frame (x right, y up,
  z towards the viewer; ``docs/conventions.md``);
- ``light_intensities.txt``: ``K x 3`` RGB intensities (relative; divide each channel by them);
- ``mask.png``: the object mask (8-bit, grey or RGB, 0 / 255);
- ``Normal_gt.mat`` (variable ``Normal_gt``, ``H x W x 3``, rows top-down), or ``Normal_gt.npy`` /
  ``normal_gt.npy`` / ``normals_gt.npy``, or only the 8-bit visualisation ``Normal_gt.png``
  (``n = png / 255 * 2 - 1``).

A UW CSEP576 folder (S. Seitz's ``psmImages``) holds ``<obj>.0.png ... <obj>.11.png`` (or
``.tga``) and ``<obj>.mask.png``; the lights are ``lights.txt`` (a count, then K rows) beside the
images or in the parent folder, and the parent's ``<obj>.txt`` lists the images in light order.
Other files there are *outputs* of an earlier solution (``<obj>.albedo.png``,
``<obj>.normals.dat``): they are not read as images. :func:`read_photometric_folder` reads any of
the layouts, and a folder of plain image files (skipping masks and such outputs).

Images are read with their bit depth (the DiLiGenT PNGs are 16-bit: readers that go through
Pillow or ``cv2.imread`` without ``IMREAD_UNCHANGED`` silently keep the high byte only). The stack
is kept in its integer type; :func:`camoptics.radiometry.photometric.stereo.photometric_stereo` converts
only the masked pixels to float32, which keeps a 96-image set at 180 MB instead of 360 MB.
Writing a folder: :func:`camoptics.radiometry.photometric.render.write_diligent`.

References
----------
.. [1] B. Shi, Z. Mo, Z. Wu, D. Duan, S.-K. Yeung, P. Tan, "A Benchmark Dataset and Evaluation
   for Non-Lambertian and Uncalibrated Photometric Stereo", IEEE TPAMI 41(2), 2019 (CVPR 2016).
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from camoptics.core.io import read_image

__all__ = [
    "TRUTH_NAMES",
    "PhotometricDataset",
    "input_image_files",
    "is_diligent_folder",
    "is_uw_folder",
    "read_diligent",
    "read_image_stack",
    "read_mask",
    "read_normal_map",
    "read_photometric_folder",
    "read_uw",
]


@dataclass(frozen=True)
class PhotometricDataset:
    """One photometric-stereo capture: images, lights and what else the folder gives.

    Attributes
    ----------
    images : ndarray, shape (K, H, W) or (K, H, W, C)
        The images in light order, in their file's type (``uint8``, ``uint16`` or float32),
        RGB channel order.
    lights : ndarray, shape (K, 3), or None
        Unit light directions in the viewer frame (from the surface towards the light); None when
        the folder has no light file (plain image folders).
    intensities : ndarray, shape (K, C) or (K,), or None
        Relative light intensities per channel (DiLiGenT ``light_intensities.txt``).
    mask : ndarray of bool, shape (H, W), or None
        Object pixels.
    normals_gt : ndarray, shape (H, W, 3), float32, or None
        Ground-truth normals in the viewer frame, zero outside the object.
    names : tuple of str
        Image file names, in light order.
    folder : str
        Where it was read from.
    layout : str
        ``"diligent"``, ``"uw"`` or ``"images"``.
    """

    images: NDArray[Any]
    lights: NDArray[np.float64] | None
    intensities: NDArray[np.float64] | None = None
    mask: NDArray[np.bool_] | None = None
    normals_gt: NDArray[np.float32] | None = None
    names: tuple[str, ...] = field(default_factory=tuple)
    folder: str = ""
    layout: str = "diligent"

    @property
    def shape(self) -> tuple[int, int]:
        """Image size as ``(H, W)``."""
        return int(self.images.shape[1]), int(self.images.shape[2])

    def to_dict(self) -> dict[str, Any]:
        """Metadata (not the pixels): counts, size, names, folder, what is present."""
        return {
            "folder": self.folder,
            "n_images": len(self.names) or int(self.images.shape[0]),
            "height_px": self.shape[0],
            "width_px": self.shape[1],
            "dtype": str(self.images.dtype),
            "has_intensities": self.intensities is not None,
            "has_mask": self.mask is not None,
            "has_normals_gt": self.normals_gt is not None,
            "names": list(self.names),
            "layout": self.layout,
        }


def is_diligent_folder(path: str | os.PathLike[str]) -> bool:
    """True when ``path`` is a folder with ``filenames.txt`` and ``light_directions.txt``."""
    p = Path(path)
    return p.is_dir() and (p / "filenames.txt").is_file() and (p / "light_directions.txt").is_file()


def read_image_stack(paths: Sequence[str | os.PathLike[str]], *, workers: int = 2) -> NDArray[Any]:
    """Read images of one size into a ``(K, H, W[, C])`` stack, keeping their bit depth.

    Decoding runs in a few threads (OpenCV releases the GIL while decoding).

    Raises
    ------
    ValueError
        When the images differ in size or channel count (one line naming the first offender).
    """
    paths = [Path(p) for p in paths]
    if not paths:
        raise ValueError("expected at least one image file, got none")
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        imgs = list(pool.map(read_image, paths))
    first = imgs[0]
    for p, im in zip(paths, imgs, strict=True):
        if im.shape != first.shape or im.dtype != first.dtype:
            raise ValueError(
                f"images of different sizes: {p} is {_describe(im)}, "
                f"expected {_describe(first)} like {paths[0]}"
            )
    return np.stack(imgs)


def _describe(im: NDArray[Any]) -> str:
    ch = 1 if im.ndim == 2 else im.shape[2]
    return f"{im.shape[1]}x{im.shape[0]} px x {ch} channel(s) {im.dtype}"


def read_mask(
    path: str | os.PathLike[str], shape: tuple[int, int] | None = None
) -> NDArray[np.bool_]:
    """Read a mask image (grey or colour, any bit depth): non-zero pixels are the object.

    Parameters
    ----------
    path : path-like
        The mask image (DiLiGenT ``mask.png`` is 8-bit RGB with 0 / 255).
    shape : (H, W), optional
        Expected size; a mismatch raises ``ValueError``.
    """
    m = read_image(path)
    if m.dtype.kind == "f" and not np.all(np.isfinite(m)):
        raise ValueError(f"{path}: expected a mask image of finite values, got NaN or infinite pixels")
    if m.ndim == 3:
        m = m[..., :3].max(axis=2)
    mask = np.asarray(m) > 0
    if shape is not None and mask.shape != tuple(shape):
        raise ValueError(
            f"mask {Path(path).name} is {mask.shape[1]}x{mask.shape[0]} px, expected "
            f"{shape[1]}x{shape[0]} px like the images"
        )
    return mask


def read_normal_map(path: str | os.PathLike[str]) -> NDArray[np.float32]:
    """Read a normal map in the viewer frame as ``(H, W, 3)`` float32.

    ``.mat`` (first 3-D array variable, DiLiGenT ``Normal_gt``), ``.npy`` (our ``normals.npy``),
    or an image (8- or 16-bit PNG: ``n = v / vmax * 2 - 1``, as DiLiGenT's ``Normal_gt.png`` and
    BiNI's ``normal_map.png``). Pixels whose vector is (near) zero stay zero.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"normal map not found: {p}")
    suf = p.suffix.lower()
    if suf == ".mat":
        import scipy.io

        data = scipy.io.loadmat(p)
        arrays = [v for k, v in data.items() if not k.startswith("__") and np.ndim(v) == 3]
        if not arrays:
            raise ValueError(f"{p}: expected a variable of shape (H, W, 3), got {sorted(data)}")
        n = np.asarray(arrays[0], dtype=np.float32)
    elif suf == ".npy":
        from camoptics.core.io import read_npy

        n = np.asarray(read_npy(p, what="a normal map (H, W, 3)"), dtype=np.float32)
    else:
        img = read_image(p)
        if img.ndim != 3 or img.shape[2] < 3:
            raise ValueError(f"{p}: expected an RGB normal-map image, got shape {img.shape}")
        vmax = 65535.0 if img.dtype == np.uint16 else 255.0
        n = img[..., :3].astype(np.float32) / vmax * 2 - 1
        length = np.linalg.norm(n, axis=2, keepdims=True)
        n = np.where(length > 0.5, n / np.maximum(length, 1e-12), 0).astype(np.float32)
    if n.ndim != 3 or n.shape[2] != 3:
        raise ValueError(f"{p}: expected a normal map of shape (H, W, 3), got {n.shape}")
    n = np.nan_to_num(n, nan=0.0, posinf=np.inf, neginf=np.inf)  # NaN: no normal there (DiLiGenT)
    length = np.linalg.norm(n, axis=2)
    unit = np.abs(length - 1) < 0.05
    if not np.all(unit | (length == 0)) or not unit.any():
        raise ValueError(
            f"{p}: expected unit normals (or 0 / NaN where there is none), got "
            + ("none" if not unit.any() else f"{int((~unit & (length != 0)).sum())} vectors of other lengths")
        )
    return n


def _read_matrix(path: Path, cols: int) -> NDArray[np.float64]:
    from camoptics.core.io import read_table

    a = read_table(path, what=f"rows of {cols} numbers")
    if a.shape[1] != cols and a.shape[0] == cols:
        a = a.T  # PSBox stores 3 x K
    if a.shape[1] != cols:
        raise ValueError(f"{path}: expected {cols} numbers per row, got an array of {a.shape}")
    return a


def read_diligent(folder: str | os.PathLike[str], *, workers: int = 2) -> PhotometricDataset:
    """Read a DiLiGenT-style folder as it is.

    Parameters
    ----------
    folder : path-like
        The object folder (``filenames.txt``, ``light_directions.txt`` and the images; optional
        ``light_intensities.txt``, ``mask.png``, ``Normal_gt.mat``/``.npy``/``.png``).
    workers : int
        Threads decoding images.

    Returns
    -------
    PhotometricDataset
        Images in their bit depth, unit lights (K, 3), intensities (K, 3) or None, mask or None,
        ground-truth normals or None.

    Raises
    ------
    ValueError
        When the counts of lights, intensities and file names disagree, or images differ in size.
    """
    root = Path(folder)
    if not is_diligent_folder(root):
        raise ValueError(
            f"expected a DiLiGenT folder with filenames.txt and light_directions.txt, got {root}"
        )
    names = tuple(
        line.strip() for line in (root / "filenames.txt").read_text().splitlines() if line.strip()
    )
    lights = _read_matrix(root / "light_directions.txt", 3)
    if lights.shape[0] != len(names):
        raise ValueError(
            f"{root}: light_directions.txt has {lights.shape[0]} lights, expected {len(names)} "
            "like filenames.txt"
        )
    intensities = None
    if (root / "light_intensities.txt").is_file():
        from camoptics.core.io import read_table

        intensities = read_table(root / "light_intensities.txt", what="light intensities (K or K x 3)")
        if intensities.shape[0] != len(names):
            raise ValueError(
                f"{root}: light_intensities.txt has {intensities.shape[0]} rows, "
                f"expected {len(names)}"
            )
    images = read_image_stack([root / n for n in names], workers=workers)
    h, w = images.shape[1:3]
    mask = read_mask(root / "mask.png", (h, w)) if (root / "mask.png").is_file() else None
    normals_gt = _find_truth(root)
    if intensities is not None and images.ndim == 3 and intensities.shape[1] > 1:
        intensities = intensities.mean(axis=1)
    return PhotometricDataset(
        images=images,
        lights=lights,
        intensities=intensities,
        mask=mask,
        normals_gt=normals_gt,
        names=names,
        folder=str(root),
    )


#: File names taken as ground-truth normals in a data folder, in this order.
TRUTH_NAMES = ("Normal_gt.mat", "Normal_gt.npy", "normal_gt.npy", "normals_gt.npy",
               "Normals_gt.npy", "Normal_gt.png")

#: Image suffixes of photometric inputs.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".tga", ".pgm", ".ppm")

# Name parts that mark a file as something other than an input image (a mask, or an output of an
# earlier solution such as UW's buddha.albedo.png or a normal map).
_NOT_INPUT = ("mask", "albedo", "normal", "normals", "depth", "depths", "height", "flags", "ref",
              "truth", "gt")


def _find_truth(root: Path) -> NDArray[np.float32] | None:
    for cand in TRUTH_NAMES:
        if (root / cand).is_file():
            return read_normal_map(root / cand)
    return None


def _natural_key(p: Path) -> list[Any]:
    """Sort ``img.2`` before ``img.10`` (UW chrome.0 ... chrome.11)."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", p.name)]


def input_image_files(folder: str | os.PathLike[str]) -> list[Path]:
    """Image files of a folder that are photometric inputs, in natural order.

    Skipped: hidden files, and files whose name has a part (split at ``.``, ``_``, ``-``) naming a
    mask or an output (``mask``, ``albedo``, ``normal(s)``, ``depth(s)``, ``height``, ``flags``,
    ``ref``, ``truth``, ``gt``): e.g. UW's ``buddha.albedo.png`` or DiLiGenT's ``Normal_gt.png``.
    """
    root = Path(folder)
    files = []
    for p in sorted(root.iterdir(), key=_natural_key):
        if p.name.startswith(".") or p.suffix.lower() not in IMAGE_SUFFIXES or not p.is_file():
            continue
        parts = {t.lower() for t in re.split(r"[._\-]", p.stem) if t}
        if parts & set(_NOT_INPUT):
            continue
        files.append(p)
    return files


def _uw_numbered(root: Path) -> dict[int, Path]:
    """``<folder name>.<i>.<ext>`` image files of a folder, by index."""
    pat = re.compile(rf"^{re.escape(root.name)}\.(\d+)\.([A-Za-z]+)$")
    out: dict[int, Path] = {}
    for p in root.iterdir():
        m = pat.match(p.name)
        if m and p.suffix.lower() in IMAGE_SUFFIXES:
            out.setdefault(int(m.group(1)), p)
    return out


def is_uw_folder(path: str | os.PathLike[str]) -> bool:
    """True for a UW ``psmImages`` object folder: at least 3 images ``<folder>.<i>.<ext>``."""
    p = Path(path)
    return p.is_dir() and not is_diligent_folder(p) and len(_uw_numbered(p)) >= 3


def _uw_list(root: Path) -> list[Path] | None:
    """The images named by the parent's ``<obj>.txt`` (count, K paths, then the mask), mapped to
    the files present (the published list names ``.tga``; converted copies may be ``.png``)."""
    lst = root.parent / f"{root.name}.txt"
    if not lst.is_file():
        return None
    lines = [ln.strip() for ln in lst.read_text().splitlines() if ln.strip()]
    try:
        count = int(lines[0])
    except (ValueError, IndexError):
        return None
    files = []
    for ln in lines[1:1 + count]:
        name = Path(ln.replace("\\", "/")).name
        cand = root / name
        if not cand.is_file():
            alts = [root / (Path(name).stem + s) for s in IMAGE_SUFFIXES]
            alts = [a for a in alts if a.is_file()]
            if not alts:
                raise ValueError(f"{lst}: lists {ln}, expected it (or a converted copy) in {root}")
            cand = alts[0]
        files.append(cand)
    return files


def read_uw(
    folder: str | os.PathLike[str], *, lights: str | os.PathLike[str] | None = None,
    workers: int = 2,
) -> PhotometricDataset:
    """Read a UW CSEP576 ``psmImages`` object folder as it is published (module docstring).

    Parameters
    ----------
    folder : path-like
        The object folder (``buddha/``: ``buddha.0.png ...``, ``buddha.mask.png``).
    lights : path-like, optional
        The light file; default ``lights.txt`` beside the images, else in the parent folder.

    Returns
    -------
    PhotometricDataset
        ``layout="uw"``; no intensities; no ground truth (``<obj>.normals.dat`` is an earlier
        solution's output, not truth), unless a truth file of :data:`TRUTH_NAMES` is present.
    """
    from camoptics.radiometry.photometric.lights import read_lights

    root = Path(folder)
    numbered = _uw_numbered(root)
    if len(numbered) < 3:
        raise ValueError(f"expected a UW folder with images {root.name}.0.png ..., got {root}")
    files = _uw_list(root) or [numbered[i] for i in sorted(numbered)]
    images = read_image_stack(files, workers=workers)
    h, w = images.shape[1:3]
    masks = [p for p in root.iterdir() if p.stem.lower() == f"{root.name}.mask".lower()]
    mask = read_mask(masks[0], (h, w)) if masks else None
    light_file = Path(lights) if lights is not None else next(
        (c for c in (root / "lights.txt", root.parent / "lights.txt") if c.is_file()), None)
    S = None
    if light_file is not None:
        S = read_lights(light_file)
        if S.shape[0] != len(files):
            raise ValueError(
                f"{light_file}: has {S.shape[0]} lights, expected {len(files)} like the images "
                f"of {root}"
            )
    return PhotometricDataset(
        images=images, lights=S, intensities=None, mask=mask, normals_gt=_find_truth(root),
        names=tuple(p.name for p in files), folder=str(root), layout="uw",
    )


def read_photometric_folder(
    folder: str | os.PathLike[str], *, workers: int = 2
) -> PhotometricDataset:
    """Read a DiLiGenT folder, a UW folder, or a folder of plain images, each as it is.

    A plain folder: the images of :func:`input_image_files`, a ``*mask*`` image as the mask,
    ``light_directions.txt`` or ``lights.txt`` when present (else ``lights`` is None), a truth
    file of :data:`TRUTH_NAMES` when present.
    """
    from camoptics.radiometry.photometric.lights import read_lights

    root = Path(folder)
    if not root.is_dir():
        raise ValueError(f"expected a folder of photometric images, got {root}")
    if is_diligent_folder(root):
        return read_diligent(root, workers=workers)
    if is_uw_folder(root):
        return read_uw(root, workers=workers)
    files = input_image_files(root)
    if not files:
        raise ValueError(f"expected a DiLiGenT folder, a UW folder or image files, got none in {root}")
    images = read_image_stack(files, workers=workers)
    h, w = images.shape[1:3]
    masks = sorted((p for p in root.iterdir() if "mask" in p.stem.lower()
                    and p.suffix.lower() in IMAGE_SUFFIXES), key=_natural_key)
    mask = read_mask(masks[0], (h, w)) if masks else None
    S = None
    for cand in ("light_directions.txt", "lights.txt"):
        if (root / cand).is_file():
            S = read_lights(root / cand)
            break
    if S is not None and S.shape[0] != len(files):
        raise ValueError(
            f"{root}: the light file has {S.shape[0]} lights, expected {len(files)} like the "
            "input images"
        )
    return PhotometricDataset(
        images=images, lights=S, intensities=None, mask=mask, normals_gt=_find_truth(root),
        names=tuple(p.name for p in files), folder=str(root), layout="images",
    )
