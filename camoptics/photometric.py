"""``camoptics photometric stereo | integrate``: normals from images under known lights, depth.

CLI only: every command is a call of :func:`camoptics.radiometry.photometric.stereo.photometric_stereo`,
:func:`camoptics.radiometry.photometric.lights.chrome_sphere_lights` and
:func:`camoptics.radiometry.photometric.integrate.integrate_normals`; the libraries are imported inside
the commands so ``camoptics --help`` stays fast.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import click

from camoptics.cli import JSON_OPTION, POSITIVE, DemoStep, emit, guard_outputs, print_table

__all__ = ["DEMO_STEPS", "GROUP_HELP", "SUBCOMMANDS", "integrate", "stereo"]

_STEREO_METHODS = ("robust", "ls", "trimmed", "shadow", "irls", "lookup", "hayakawa")
_INTEGRATE_METHODS = ("lsq", "bini", "dct", "fft")
_FILE = click.Path(exists=True, dir_okay=False, path_type=Path)


def _image_files(folder: Path) -> list[Path]:
    from camoptics.radiometry.photometric.io import input_image_files

    return input_image_files(folder)


def _chrome_lights(paths: tuple[Path, ...], circle: str | None, threshold: float | None) -> Any:
    import numpy as np

    from camoptics.core.io import read_image
    from camoptics.optics.units import parse_vector
    from camoptics.radiometry.photometric.io import read_mask
    from camoptics.radiometry.photometric.lights import chrome_sphere_lights

    mask_file = None
    if len(paths) == 1 and paths[0].is_dir():
        folder = paths[0]
        files = _image_files(folder)
        masks = sorted(p for p in folder.iterdir() if "mask" in p.stem.lower())
        mask_file = masks[0] if masks else None
    else:
        files = list(paths)
    if not files:
        raise ValueError(f"expected chrome-sphere images, got none in {paths[0]}")
    images = [read_image(p) for p in files]
    circ = tuple(parse_vector(circle, 3)) if circle else None
    if circ is not None and not (all(math.isfinite(v) for v in circ) and circ[2] > 0):
        raise ValueError(f"--chrome-circle: expected finite X,Y,R pixels with R > 0, got {circle!r}")
    if all(float(np.max(im)) <= 0 for im in images):
        raise ValueError(f"{files[0]}: expected chrome-sphere images with a highlight, got black images")
    mask = None
    if circ is None:
        if mask_file is None:
            raise ValueError(
                "expected --chrome-circle X,Y,R (pixels) or a *mask* image beside the "
                "chrome-sphere images, got neither"
            )
        mask = read_mask(mask_file)
    return np.asarray(chrome_sphere_lights(images, circ, mask=mask, threshold=threshold))


def _lookup_table(folder: Path, intensities: Any) -> Any:
    """Woodham's table from a calibration sphere's folder (circle fitted to its mask)."""
    from camoptics.radiometry.photometric.io import (
        is_diligent_folder,
        read_diligent,
        read_image_stack,
        read_mask,
    )
    from camoptics.radiometry.photometric.lights import circle_from_mask
    from camoptics.radiometry.photometric.lookup import calibrate_lookup_table, sphere_normals

    if is_diligent_folder(folder):
        ds = read_diligent(folder)
        images, mask = ds.images, ds.mask
        if ds.intensities is not None:
            intensities = ds.intensities
    else:
        images = read_image_stack(_image_files(folder))
        masks = sorted(p for p in folder.iterdir() if "mask" in p.stem.lower())
        mask = read_mask(masks[0], images.shape[1:3]) if masks else None
    if mask is None:
        raise ValueError(f"expected a mask image in the calibration-sphere folder {folder}, "
                         "got none")
    xc, yc, r = circle_from_mask(mask)
    normals, disc = sphere_normals(images.shape[1:3], (xc, yc), r)
    return calibrate_lookup_table(images, normals, disc & mask, intensities=intensities)


@click.command("stereo")
@click.argument("inputs", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path),
                metavar="FOLDER_OR_IMAGES")
@click.option("--lights", "lights_file", type=_FILE,
              help="Light directions (K x 3 DiLiGenT, 3 x K PSBox or UW lights.txt), viewer frame "
                   "(x right, y up, z towards the viewer). Default: the folder's "
                   "light_directions.txt.")
@click.option("--chrome-sphere", "chrome", multiple=True,
              type=click.Path(exists=True, path_type=Path),
              help="Calibrate the lights from mirror-sphere images (repeat, in light order, or one "
                   "folder holding them and a *mask* image).")
@click.option("--chrome-circle", default=None, metavar="X,Y,R",
              help="The chrome sphere's circle in pixels (column, row, radius); else fitted "
                   "to its mask.")
@click.option("--chrome-threshold", type=POSITIVE, default=None,
              help="Highlight threshold in image units (default 0.98 x the brightest sphere "
                   "pixel).")
@click.option("--intensities", "intensities_file",
              type=_FILE,
              help="Light intensities (K x 3 or K); default the folder's light_intensities.txt.")
@click.option("--estimate-intensities", "estimate", is_flag=True,
              help="Estimate one relative strength per lamp with the normals (when the "
                   "intensities are unknown; written to light_intensities.txt). Without "
                   "intensities a warning says when the lamps look unequal.")
@click.option("--mask", "mask_file", type=_FILE,
              help="Object mask image (non-zero = object); default the folder's mask.png.")
@click.option("--method", type=click.Choice(_STEREO_METHODS), default="robust",
              show_default=True,
              help="robust: shadow- and highlight-aware (the best on every data set tried); ls: "
                   "least squares (exact for Lambertian data, fastest); trimmed/shadow/irls: "
                   "simpler robust variants; lookup: Woodham's table from --calibration-sphere; "
                   "hayakawa: uncalibrated, up to a rotation.")
@click.option("--calibration-sphere", "cal_sphere", type=click.Path(exists=True, file_okay=False,
              path_type=Path),
              help="For --method lookup: a folder of a sphere of the same material under the same "
                   "lights (DiLiGenT layout or images + a *mask* image); its circle is fitted to "
                   "the mask (Woodham's table lookup).")
@click.option("--truth", type=_FILE,
              help="Ground-truth normal map (.npy, .mat, 16/8-bit .png) for the mean angular "
                   "error; "
                   "default the folder's Normal_gt / normal_gt.npy.")
@click.option("--depth", is_flag=True, help="Also integrate the normals into depth.npy.")
@click.option("--integrate-method", type=click.Choice(_INTEGRATE_METHODS), default="lsq",
              show_default=True,
              help="Integrator for --depth: lsq (smooth, masked), bini (bilateral: keeps depth "
                   "discontinuities), dct, fft.")
@click.option("--intrinsics", type=_FILE,
              help="3x3 K.txt (pixels): perspective depth for --depth (else orthographic height).")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder: normals.npy, normals.png, albedo.tiff, flags.png "
                   "[, depth.npy].")
@JSON_OPTION
@guard_outputs({"out_dir": "--out"}, ["inputs", "lights_file", "chrome", "intensities_file", "mask_file",
                                     "cal_sphere", "truth", "intrinsics"])
def stereo(inputs: tuple[Path, ...], lights_file: Path | None, chrome: tuple[Path, ...],
           chrome_circle: str | None, chrome_threshold: float | None,
           intensities_file: Path | None, estimate: bool, mask_file: Path | None, method: str,
           cal_sphere: Path | None, truth: Path | None, depth: bool, integrate_method: str,
           intrinsics: Path | None,
           out_dir: Path, as_json: bool) -> None:
    """Photometric stereo: normals and albedo from K >= 3 images under distant lights.

    FOLDER_OR_IMAGES is a DiLiGenT folder (filenames.txt, light_directions.txt,
    light_intensities.txt, mask.png, 16-bit PNGs read as they are), a UW psmImages folder
    (obj.0.png ..., obj.mask.png, lights.txt beside it or in its parent; obj.albedo.png is not an
    input), a folder of images, or K image files with --lights or --chrome-sphere. Ground truth
    (Normal_gt.mat, normal_gt.npy, normals_gt.npy) is found in the folder. Normals are in the
    viewer frame (x right, y up, z towards the viewer).
    """
    import warnings

    import numpy as np

    from camoptics.core.io import atomic_write, read_table, write_image, write_json, write_npy
    from camoptics.radiometry.photometric.io import read_image_stack, read_mask, read_normal_map
    from camoptics.radiometry.photometric.io import read_photometric_folder as read_folder
    from camoptics.radiometry.photometric.lights import read_lights, write_lights
    from camoptics.radiometry.photometric.stereo import angular_error_deg, photometric_stereo

    t0 = time.perf_counter()
    lights = intensities = mask = gt = None
    if len(inputs) == 1 and inputs[0].is_dir():
        ds = read_folder(inputs[0])
        images, lights, intensities, mask, gt = (
            ds.images, ds.lights, ds.intensities, ds.mask, ds.normals_gt)
        source = f"{ds.folder} ({ds.layout} layout)"
    else:
        from camoptics.core.inputs import find_duplicates

        dups = find_duplicates(list(inputs))
        if dups:  # the same image under two lights contradicts itself
            raise ValueError(f"{dups[0].path} has the same content as {dups[0].same_as}; expected one image per light")
        images = read_image_stack(list(inputs))
        source = f"{len(inputs)} images"
        black = [p for p, im in zip(inputs, images, strict=True) if not im.any()]
        if black:  # a light that did not fire: its zeros would pull every normal away from it
            raise ValueError(f"{black[0]}: expected an image lit by its light, got a black image")
    if lights_file is not None and chrome:
        raise ValueError("expected one of --lights or --chrome-sphere, got both")
    if (chrome_circle is not None or chrome_threshold is not None) and not chrome:
        raise ValueError("--chrome-circle and --chrome-threshold apply to --chrome-sphere, which was not given")
    if lights_file is not None:
        lights = read_lights(lights_file)
    elif chrome:
        lights = _chrome_lights(chrome, chrome_circle, chrome_threshold)
    if intensities_file is not None:
        intensities = read_table(intensities_file, what="light intensities (K or K x 3)")
        if intensities.shape[1] == 1:
            intensities = intensities[:, 0]
        elif images.ndim == 3:
            intensities = intensities.mean(axis=1)
        if np.any(intensities <= 0):
            raise ValueError(f"{intensities_file}: expected positive light intensities, got {intensities.min():g}")
        if len(intensities) != images.shape[0]:
            raise ValueError(f"{intensities_file}: expected {images.shape[0]} light intensities (one per image), "
                             f"got {len(intensities)}")
    if mask_file is not None:
        mask = read_mask(mask_file, images.shape[1:3])
        if not mask.any():
            raise ValueError(f"{mask_file}: expected a mask with object pixels (non-zero), got none")
    if truth is not None:
        gt = read_normal_map(truth)
    if lights is None and method != "hayakawa":
        raise ValueError("expected light directions (--lights, --chrome-sphere or a DiLiGenT "
                         "folder), got none")
    if lights is not None and len(lights) != images.shape[0]:
        where = f"{lights_file}: " if lights_file is not None else ""
        raise ValueError(f"{where}expected {images.shape[0]} light directions (one per image), "
                         f"got {len(lights)}")
    table = None
    if cal_sphere is not None and method != "lookup":
        raise ValueError(f"--calibration-sphere goes with --method lookup, got --method {method}")
    if method == "lookup":
        if cal_sphere is None:
            raise ValueError("--method lookup needs --calibration-sphere FOLDER, got none")
        table = _lookup_table(cal_sphere, intensities)
    if estimate and intensities_file is not None:
        raise ValueError("expected --intensities FILE or --estimate-intensities, got both")
    if estimate:
        intensities = None  # the folder's file is replaced by the estimate
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", UserWarning)
        res = photometric_stereo(images, lights, mask, method=method, intensities=intensities,
                                 estimate_intensities=estimate, table=table)
    notes = [str(w.message) for w in caught if issubclass(w.category, UserWarning)]
    for note in notes:
        click.echo(f"camoptics: warning: {note}", err=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    normals = res.normals.astype(np.float32)
    write_npy(out_dir / "normals.npy", normals)
    vis = np.where(res.solved[..., None], np.round((normals + 1) * 127.5), 0).astype(np.uint8)
    write_image(out_dir / "normals.png", vis)
    write_image(out_dir / "albedo.tiff", res.albedo.astype(np.float32))
    write_image(out_dir / "flags.png", res.flags)
    if method == "hayakawa" or chrome:
        write_lights(out_dir / "light_directions.txt", res.lights)
    if res.intensities is not None:
        atomic_write(out_dir / "light_intensities.txt",
                     "".join(f"{e:.8f}\n" for e in res.intensities))
    summary: dict[str, Any] = {"input": source, "n_images": int(images.shape[0]),
                               "width_px": int(images.shape[2]), "height_px": int(images.shape[1])}
    summary.update(res.summary())
    if notes:
        summary["warnings"] = notes
    if gt is not None:
        if gt.shape != normals.shape:
            raise ValueError(f"ground-truth normals are {gt.shape}, expected {normals.shape}")
        eval_mask = res.solved & (np.linalg.norm(gt, axis=2) > 0)
        err = angular_error_deg(normals, gt, eval_mask)
        summary["mean_angular_error_deg"] = float(err.mean())
        summary["median_angular_error_deg"] = float(np.median(err))
    if depth:
        from camoptics.radiometry.photometric.integrate import integrate_normals

        K = _intrinsics(intrinsics, normals.shape)
        z = integrate_normals(normals, res.solved, method=integrate_method, K=K)
        write_npy(out_dir / "depth.npy", _finite_depth(z, res.solved, intrinsics))
        summary["depth"] = "perspective camera depth, median 1" if K is not None else \
            "orthographic height towards the viewer, pixels, zero mean"
    summary["out"] = str(out_dir)
    summary["seconds"] = round(time.perf_counter() - t0, 3)
    write_json(out_dir / "photometric_stereo.json", summary)

    def human() -> None:
        rows = [("method", method), ("images", f"{summary['n_images']} x "
                f"{summary['width_px']}x{summary['height_px']} px"),
                ("pixels solved", str(summary["pixels_solved"])),
                ("pixels flagged", str(summary["pixels_flagged"])),
                ("mean residual", f"{summary['mean_residual']:.4g} (image units)")]
        if "mean_angular_error_deg" in summary:
            rows.append(("mean angular error", f"{summary['mean_angular_error_deg']:.3f} deg "
                         f"(median {summary['median_angular_error_deg']:.3f})"))
        if res.ambiguity:
            rows.append(("ambiguity", res.ambiguity.split(":")[0]))
        rows.append(("outputs", str(out_dir)))
        print_table(rows, title="photometric stereo")

    emit(summary, as_json=as_json, human=human)


def _intrinsics(path: Path | None, shape: tuple[int, ...] | None = None) -> Any:
    """A 3x3 K.txt (pixels) with fx, fy > 0 and the principal point inside an image of ``shape``
    (H, W), or ``None``."""
    if path is None:
        return None
    import numpy as np

    from camoptics.core.io import read_table

    K = read_table(path, what="a 3x3 camera matrix K (pixels)")
    if K.shape != (3, 3) or not (K[0, 0] > 0 and K[1, 1] > 0) or not np.allclose(K[2], [0, 0, 1]):
        raise ValueError(f"{path}: expected a 3x3 camera matrix K with fx, fy > 0 and last row 0 0 1, got {K.tolist()}")
    if shape is not None and not (0 <= K[0, 2] <= shape[1] - 1 and 0 <= K[1, 2] <= shape[0] - 1):
        raise ValueError(f"{path}: expected the principal point inside the {shape[1]}x{shape[0]} px normal map, "
                         f"got ({K[0, 2]:g}, {K[1, 2]:g})")
    return K


def _finite_depth(z: Any, solved: Any, intrinsics: Path | None) -> Any:
    """The depth as float32, refused when it is not finite there (a K that is not the normals')."""
    import numpy as np

    with np.errstate(over="ignore"):
        z32 = z.astype(np.float32)
    if not np.all(np.isfinite(z32[solved])):
        span = float(np.nanmax(np.abs(z[solved]))) if np.isfinite(z[solved]).any() else float("inf")
        why = "" if intrinsics is None else (
            f" --intrinsics {intrinsics} (its focal length and principal point must be the camera's of these normals)")
        raise ValueError(f"the integrated depth is not finite (|z| up to {span:.3g}); expected normals that fit{why}")
    return z32


@click.command("integrate")
@click.argument("normals_file", type=_FILE,
                metavar="NORMALS")
@click.option("--mask", "mask_file", type=_FILE,
              help="Integration domain (non-zero = inside); default the non-zero normals.")
@click.option("--method", type=click.Choice(_INTEGRATE_METHODS), default="lsq", show_default=True,
              help="lsq: masked least squares, free boundary; bini: bilateral normal "
                   "integration (keeps depth discontinuities, Cao et al. 2022); dct: Neumann "
                   "Poisson on the rectangle; fft: Frankot-Chellappa (periodic).")
@click.option("--intrinsics", type=_FILE,
              help="3x3 K.txt in pixels: perspective (log-depth) integration.")
@click.option("--spacing", default="1", show_default=True,
              help="Orthographic: lateral size of one pixel, with a unit (0.1mm) or a bare number "
                   "(pixel units); the height is written in metres when a unit is given.")
@click.option("--truth", type=_FILE,
              help="Ground-truth depth/height .npy (or .npz with depth_gt) to report the error.")
@click.option("--out", "out_file", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Output depth.npy (float32, NaN outside the mask).")
@JSON_OPTION
@guard_outputs({"out_file": "--out"}, ["normals_file", "mask_file", "intrinsics", "truth"])
def integrate(normals_file: Path, mask_file: Path | None, method: str, intrinsics: Path | None,
              spacing: str, truth: Path | None, out_file: Path, as_json: bool) -> None:
    """Integrate a normal map (viewer frame) into a height or depth map."""
    import numpy as np

    from camoptics.core.io import read_npy, write_npy
    from camoptics.optics.units import parse_length
    from camoptics.radiometry.photometric.integrate import integrate_normals
    from camoptics.radiometry.photometric.io import read_mask, read_normal_map

    t0 = time.perf_counter()
    n = read_normal_map(normals_file)
    mask = read_mask(mask_file, n.shape[:2]) if mask_file is not None else None
    if mask is not None and not (mask & (np.linalg.norm(n, axis=2) > 0)).any():
        raise ValueError(f"{mask_file}: expected a mask holding some of the normals of {normals_file.name}, got none")
    try:
        step = float(spacing)
        unit = "px"
    except ValueError:
        step = parse_length(spacing)
        unit = "m"
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"--spacing: expected a positive pixel size (0.1mm, or 1 in pixel units), got {spacing!r}")
    K = _intrinsics(intrinsics, n.shape)
    z = integrate_normals(n, mask, method=method, K=K, spacing=step)
    inside = np.isfinite(z)
    write_npy(out_file, _finite_depth(z, inside, intrinsics))
    summary: dict[str, Any] = {
        "method": method, "projection": "perspective" if K is not None else "orthographic",
        "pixels": int(inside.sum()), "out": str(out_file),
    }
    if K is None:
        summary[f"height_range_{unit}"] = float(np.nanmax(z) - np.nanmin(z))
    else:
        summary["depth_range_relative"] = float(np.nanmax(z) / np.nanmin(z))
    if truth is not None:
        data = read_npy(truth, what="a depth map (.npy, or .npz with depth_gt)")
        if isinstance(data, dict) and "depth_gt" not in data:
            raise ValueError(f"{truth}: expected an array depth_gt in the archive, got {sorted(data)}")
        gt = np.asarray(data["depth_gt"] if isinstance(data, dict) else data, np.float64)
        if gt.shape != z.shape:
            raise ValueError(f"{truth}: expected a depth map of shape {z.shape}, got {gt.shape}")
        if np.isinf(gt).any() or not (inside & np.isfinite(gt)).any():
            raise ValueError(f"{truth}: expected finite depths (NaN outside the object) where the normals are, "
                             "got none or infinite values")
        ok = inside & np.isfinite(gt)
        if K is None:
            e = (z - gt)[ok]
            e = e - e.mean()
            summary[f"rmse_{unit}"] = float(np.sqrt(np.mean(e * e)))
        else:
            scale = np.median(gt[ok] / z[ok])
            made = float(np.mean(np.abs(scale * z[ok] - gt[ok])))
            summary["mean_abs_depth_error_gt_units"] = made
    summary["seconds"] = round(time.perf_counter() - t0, 3)
    emit(summary, as_json=as_json)


# --------------------------------------------------------------------------------------------
# Demo
# --------------------------------------------------------------------------------------------


def _sample_folder() -> Path:
    try:
        from camoptics import data as camoptics_data

        return camoptics_data.path("photometric_sample")
    except ImportError:  # running from a source checkout without installing
        return Path(__file__).resolve().parents[1] / "data" / "photometric_sample"


def _demo(workdir: Path, echo: Any) -> dict[str, Any]:
    import numpy as np

    from camoptics.core.io import write_npy
    from camoptics.radiometry.photometric.integrate import integrate_normals
    from camoptics.radiometry.photometric.io import read_diligent
    from camoptics.radiometry.photometric.stereo import angular_error_deg, photometric_stereo

    folder = _sample_folder()
    ds = read_diligent(folder)
    echo(f"sample: {folder.name}, {ds.images.shape[0]} 16-bit images "
         f"{ds.shape[1]}x{ds.shape[0]} px (vase, highlights, cast shadows)")
    out: dict[str, Any] = {}
    assert ds.normals_gt is not None  # the sample holds its true normals
    for method in ("ls", "robust"):
        res = photometric_stereo(ds.images, ds.lights, ds.mask, method=method,
                                 intensities=ds.intensities)
        err = float(angular_error_deg(res.normals, ds.normals_gt, ds.mask).mean())
        out[f"{method}_mean_angular_error_deg"] = err
        echo(f"  {method:7s} mean angular error {err:6.2f} deg vs the true normals")
    alb = np.median(res.albedo[res.solved], axis=0)
    echo(f"  albedo (median RGB) {[round(float(a), 3) for a in alb]}, true [0.8, 0.62, 0.45]")
    z = integrate_normals(res.normals, ds.mask, method="lsq")
    gt = np.load(folder / "height_gt.npy")
    e = (z - gt)[ds.mask]
    e = e - e.mean()
    rmse = float(np.sqrt(np.mean(e * e)))
    echo(f"  height (masked least squares) RMSE {rmse:.3f} px of a {np.ptp(gt[ds.mask]):.1f} px "
         "relief")
    write_npy(workdir / "normals.npy", res.normals)
    write_npy(workdir / "depth.npy", z.astype(np.float32))
    out.update({"albedo_rgb": alb.tolist(), "height_rmse_px": rmse, "workdir": str(workdir)})
    return out


SUBCOMMANDS = {"photometric": [stereo, integrate]}
GROUP_HELP = {
    "photometric": "Photometric shape recovery: photometric stereo, normal integration, "
                   "shape from shading, test-scene rendering (viewer frame: x right, y up, "
                   "z towards the viewer)."
}
DEMO_STEPS = [DemoStep(60, "photometric", "reconstruct the sample surface", _demo)]
