"""``camoptics photometric sfs | render``: shape from shading, and rendering test scenes.

CLI only: the commands call :func:`camoptics.radiometry.photometric.shading.shape_from_shading`,
:func:`camoptics.radiometry.photometric.render.render` / :func:`~camoptics.radiometry.photometric.render.write_diligent`
and :func:`camoptics.radiometry.photometric.maps.plot_reflectance_map`; libraries are imported inside the
commands so ``camoptics --help`` stays fast. Directions are in the viewer frame (x right, y up,
z towards the viewer), light directions point from the surface to the light.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from camoptics.cli import COUNT, JSON_OPTION, POSITIVE, DemoStep, Number, emit, guard_outputs, print_table

__all__ = ["DEMO_STEPS", "GROUP_HELP", "SUBCOMMANDS", "render", "sfs"]

_FILE = click.Path(exists=True, dir_okay=False, path_type=Path)
_REFLECTANCES = (
    "lambertian, mirror, phi1, phi2, phi3, phi4, lommel-seeliger, torrance-sparrow, oren-nayar; "
    "join with + to add (lambertian+torrance-sparrow)"
)


def _params(items: tuple[str, ...]) -> dict[str, Any]:
    """``--param sigma=20deg --param model=full`` -> {"sigma": 0.349, "model": "full"}."""
    from camoptics.optics.units import parse_angle

    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--param: expected NAME=VALUE, got {item!r}")
        key, value = (s.strip() for s in item.split("=", 1))
        if value.endswith(("deg", "rad")):
            out[key] = parse_angle(value)
            continue
        try:
            out[key] = float(value)
        except ValueError:
            out[key] = value
    return out


def _light(text: str, option: str, *, viewer_side: bool = False) -> tuple[float, float, float]:
    """A light direction from ``LX,LY,LZ``: finite, not zero, and towards the viewer (z > 0) when
    ``viewer_side`` (shape from shading sees only surfaces that such a light can reach)."""
    import math

    from camoptics.optics.units import parse_vector

    v = parse_vector(text, 3)
    if not all(math.isfinite(c) for c in v) or math.hypot(*v) == 0:
        raise ValueError(f"{option}: expected a finite, non-zero direction LX,LY,LZ, got {text!r}")
    if viewer_side and v[2] <= 0:
        raise ValueError(
            f"{option}: expected a light on the viewer's side (LZ > 0, viewer frame: z towards the viewer), "
            f"got {text!r}: it lights no surface the camera sees"
        )
    return (float(v[0]), float(v[1]), float(v[2]))


def _image_to_float(img: Any) -> Any:
    import numpy as np

    if img.dtype == np.uint16:
        return img.astype(np.float32) / 65535.0
    if img.dtype == np.uint8:
        return img.astype(np.float32) / 255.0
    return img.astype(np.float32)


def _normals_png(path: Path, normals: Any) -> None:
    """Normal map as an 8-bit RGB image ``(n + 1) / 2`` (x red, y green, z blue); 0 = no normal."""
    import numpy as np

    from camoptics.core.io import write_image

    valid = np.linalg.norm(normals, axis=2) > 0
    rgb = np.where(valid[..., None], np.rint((normals + 1) * 127.5), 0).astype(np.uint8)
    write_image(path, rgb)


@click.command("render")
@click.option("--scene", default="sphere", show_default=True, metavar="sphere|vase|heightmap:FILE",
              help="Test scene: a hemisphere, Zhang et al.'s vase, or a height map in pixels "
                   "(.npy or TIFF, NaN = outside the object).")
@click.option("--reflectance", default="lambertian", show_default=True,
              help=f"Reflectance function: {_REFLECTANCES}.")
@click.option("--param", "params", multiple=True, metavar="NAME=VALUE",
              help="Reflectance parameter, repeatable: sigma=20deg (Oren-Nayar roughness, "
                   "Torrance-Sparrow facet slope spread), rho_s=0.5, model=qualitative, rho=0.8.")
@click.option("--albedo", default="1", show_default=True, metavar="A|R,G,B",
              help="Multiplies the whole reflectance (dimensionless); three values give a colour. "
                   "A model's own diffuse albedo is --param albedo=A.")
@click.option("--lights", "lights_file", type=_FILE,
              help="Light directions, one 'x y z' per line (DiLiGenT light_directions.txt).")
@click.option("--light", "light_list", multiple=True, metavar="LX,LY,LZ",
              help="A light direction towards the source (repeatable).")
@click.option("--intensity", "intensity_list", multiple=True, type=Number(minimum=0),
              help="Source intensity per light, in order (repeatable; default 1).")
@click.option("--cast-shadows", is_flag=True,
              help="Ray-march cast shadows through the height map (attached shadows always).")
@click.option("--size", default=128, show_default=True, type=COUNT,
              help="Image size in pixels (sphere and vase).")
@click.option("--peak", default=1.0, show_default=True, type=POSITIVE,
              help="Brightness written as 65535 in the 16-bit PNGs.")
@click.option("--figures", is_flag=True,
              help="Also write reflectance_map.png: iso-brightness contours of R(p, q) for the "
                   "first light (Woodham Figures 11-12 style).")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder (DiLiGenT layout).")
@JSON_OPTION
@guard_outputs({"out_dir": "--out"}, ["lights_file"])
def render(scene: str, reflectance: str, params: tuple[str, ...], albedo: str,
           lights_file: Path | None, light_list: tuple[str, ...], intensity_list: tuple[float, ...],
           cast_shadows: bool, size: int, peak: float, figures: bool, out_dir: Path,
           as_json: bool) -> None:
    """Render a test scene under distant lights into a DiLiGenT-style folder.

    Writes 001.png ... (16-bit RGB), filenames.txt, light_directions.txt,
    light_intensities.txt, mask.png, normal_gt.npy (H x W x 3 float32, viewer frame),
    height_gt.npy (pixels) and render.json, readable by `camoptics photometric stereo`.
    """
    import numpy as np

    from camoptics.optics.units import parse_vector
    from camoptics.radiometry.photometric import render as R  # noqa: N812

    if lights_file is None and not light_list:
        raise ValueError("expected --lights FILE or at least one --light LX,LY,LZ, got neither")
    lights = [] if lights_file is None else list(R.read_lights(lights_file))
    lights += [_light(s, "--light") for s in light_list]
    lights_arr = np.asarray(lights, np.float64)
    if intensity_list and len(intensity_list) != len(lights_arr):
        raise ValueError(
            f"expected one --intensity per light ({len(lights_arr)}), got {len(intensity_list)}"
        )
    alb = parse_vector(albedo)
    if len(alb) not in (1, 3):
        raise ValueError(f"--albedo: expected 1 or 3 numbers, got {len(alb)}")
    if not all(np.isfinite(a) and a >= 0 for a in alb):
        raise ValueError(f"--albedo: expected finite albedos >= 0, got {albedo!r}")
    from camoptics.core.limits import check_pixels

    check_pixels(size, size, "--size", hint="a smaller --size, or raise the limit with --max-pixels")
    sc = R.make_scene(scene, size)
    result = R.render(sc, lights_arr, list(intensity_list) or None, reflectance,
                      albedo=alb[0] if len(alb) == 1 else alb, cast_shadows=cast_shadows,
                      reflectance_params=_params(params))
    summary = R.write_diligent(out_dir, result, peak=peak)
    if figures:
        from camoptics.radiometry.photometric.gradient import light_to_gradient
        from camoptics.radiometry.photometric.maps import plot_reflectance_map, reflectance_map_pq

        u = np.linspace(-3, 3, 301)
        P, Q = np.meshgrid(u, u, indexing="ij")
        rmap = reflectance_map_pq(P, Q, result.lights[0], reflectance=reflectance,
                                  **_params(params))
        ps, qs = light_to_gradient(result.lights[0])
        plot_reflectance_map(out_dir / "reflectance_map.png", rmap, u, u,
                             sources=[(float(ps), float(qs))],
                             title=f"R(p,q) {reflectance}, light {np.round(result.lights[0], 3)}")
        summary["figure"] = str(out_dir / "reflectance_map.png")
    summary["max_brightness"] = float(result.images.max())
    emit(summary, as_json=as_json, human=lambda: print_table(
        [(k, str(v)) for k, v in summary.items()], title="rendered"))


@click.command("sfs")
@click.argument("image", type=_FILE)
@click.option("--light", required=True, metavar="LX,LY,LZ",
              help="Direction towards the distant source (viewer frame).")
@click.option("--mask", "mask_file", type=_FILE,
              help="Object mask (non-zero = object); its edge is the occluding contour. "
                   "Default: pixels brighter than 0.")
@click.option("--method", type=click.Choice(["ikeuchi-horn", "strips"]), default="ikeuchi-horn",
              show_default=True, help="Ikeuchi-Horn 1981 iteration, or Horn's strips.",
              )
@click.option("--lambda", "lam", type=POSITIVE, default=10.0, show_default=True,
              help="Ikeuchi-Horn weight of the brightness error against smoothness.")
@click.option("--iterations", type=COUNT, default=2000, show_default=True,
              help="Ikeuchi-Horn iterations per pyramid level (at most).")
@click.option("--reflectance", default="lambertian", show_default=True,
              help=f"Reflectance function of the material: {_REFLECTANCES}.")
@click.option("--param", "params", multiple=True, metavar="NAME=VALUE",
              help="Reflectance parameter (repeatable), as for render.")
@click.option("--albedo", type=POSITIVE, default=None,
              help="Albedo x light intensity in image units (0-1 of full scale). "
                   "Default: the brightest pixel in the mask.")
@click.option("--truth", "truth_file", type=_FILE,
              help="True normal map (.npy, .mat, PNG) to report the errors against.")
@click.option("--truth-height", "truth_height_file", type=_FILE,
              help="True height map (.npy, pixels) for the depth errors (Zhang et al. 1999).")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder: normals.npy, normals.png, depth.npy, sfs.json.")
@JSON_OPTION
@guard_outputs({"out_dir": "--out"}, ["image", "mask_file", "truth_file", "truth_height_file"])
def sfs(image: Path, light: str, mask_file: Path | None, method: str, lam: float, iterations: int,
        reflectance: str, params: tuple[str, ...], albedo: float | None, truth_file: Path | None,
        truth_height_file: Path | None, out_dir: Path, as_json: bool) -> None:
    """Shape from shading: surface normals (and depth) from ONE image and a known light.

    The image is read as linear brightness (16-bit and 8-bit scaled to 0-1). Depth is the
    masked least-squares integration of the normals (pixels), or the strips' own heights.
    """
    import time

    import numpy as np

    from camoptics.core.io import read_image, read_npy, write_json, write_npy
    from camoptics.radiometry.photometric.integrate import integrate_normals
    from camoptics.radiometry.photometric.io import read_mask, read_normal_map
    from camoptics.radiometry.photometric.shading import evaluate_sfs, shape_from_shading

    img = _image_to_float(read_image(image))
    if not np.all(np.isfinite(img)):
        raise ValueError(f"{image}: expected finite brightness, got NaN or infinite pixels")
    mask = None if mask_file is None else read_mask(mask_file, img.shape[:2])
    if (mask is None and not (img > 0).any()) or (mask is not None and not (img[mask] > 0).any()):
        raise ValueError(f"{image}: expected an image with lit object pixels, got a black image"
                         + ("" if mask is None else f" inside {mask_file}"))
    # the ground truth is read and checked before the solve: a bad file costs no solve, and
    # nothing is written for a run that is refused
    shape = img.shape[:2]
    nt = zt = None
    if truth_height_file is not None and truth_file is None:
        raise ValueError("--truth-height goes with --truth (the normal map the errors are measured against)")
    if truth_file is not None:
        nt = read_normal_map(truth_file)
        if nt.shape[:2] != shape:
            raise ValueError(f"--truth: expected a {shape} normal map, got {nt.shape[:2]}")
    if truth_height_file is not None:
        zt = read_npy(truth_height_file, what="a height map (H, W)")
        if zt.shape != shape:
            raise ValueError(f"--truth-height: expected a {shape} height map, got {zt.shape}")
        inside = np.ones(shape, bool) if mask is None else mask
        if np.isinf(zt).any() or not (inside & np.isfinite(zt)).any():
            raise ValueError(f"{truth_height_file}: expected finite heights (NaN outside the object) inside the "
                             "mask, got none or infinite values")
    kwargs: dict[str, Any] = {}
    if method == "ikeuchi-horn":
        kwargs = {"lam": lam, "iterations": iterations}
    t0 = time.perf_counter()
    res = shape_from_shading(img, _light(light, "--light", viewer_side=True), mask, method=method,
                             reflectance=reflectance, albedo=albedo,
                             reflectance_params=_params(params), **kwargs)
    seconds = time.perf_counter() - t0
    if res.height is not None:
        depth = res.height
    else:
        depth = integrate_normals(res.normals, res.mask & res.valid, method="lsq")
    out_dir.mkdir(parents=True, exist_ok=True)

    def _npy(name: str, arr: Any) -> None:
        write_npy(out_dir / name, arr)

    _npy("normals.npy", res.normals)
    _npy("depth.npy", depth.astype(np.float32))
    _normals_png(out_dir / "normals.png", res.normals)
    summary: dict[str, Any] = {
        "method": res.method,
        "pixels_in_mask": int(res.mask.sum()),
        "pixels_solved": int(res.valid.sum()),
        "iterations": res.iterations,
        "mean_brightness_residual": res.residual,
        "seconds": round(seconds, 3),
        "out": str(out_dir),
    }
    if method == "ikeuchi-horn":
        summary["lambda"] = lam
    if nt is not None:
        if zt is not None:
            summary.update(evaluate_sfs(res, nt, zt).to_dict())
        else:
            m = res.valid & (np.linalg.norm(nt, axis=2) > 0)
            ang = np.degrees(np.arccos(np.clip(np.sum(res.normals * nt, axis=2), -1, 1)))[m]
            summary["mean_angular_error_deg"] = float(ang.mean())
            summary["median_angular_error_deg"] = float(np.median(ang))
    write_json(out_dir / "sfs.json", summary)
    emit(summary, as_json=as_json, human=lambda: print_table(
        [(k, f"{v:.4g}" if isinstance(v, float) else str(v)) for k, v in summary.items()],
        title="shape from shading"))


def _demo(workdir: Path, echo: Any) -> dict[str, Any]:
    """Render a Lambertian sphere, recover it by both SfS methods, and compare with the truth."""
    import numpy as np

    from camoptics.core.io import write_npy
    from camoptics.radiometry.photometric import render as R  # noqa: N812
    from camoptics.radiometry.photometric.shading import evaluate_sfs, shape_from_shading

    light = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
    scene = R.sphere_scene(64)
    img = R.render(scene, light).images[0]
    echo(f"  rendered a {scene.mask.sum()}-pixel Lambertian sphere lit from {np.round(light, 3)}")
    out: dict[str, Any] = {}
    for method in ("ikeuchi-horn", "strips"):
        res = shape_from_shading(img, light, scene.mask, method=method, albedo=1.0)
        err = evaluate_sfs(res, scene.normals, scene.height)
        echo(f"  {method:13s} mean angle {err.mean_angular_error_deg:5.2f} deg, depth error "
             f"{err.mean_depth_error_px:.3f} +- {err.std_depth_error_px:.3f} px "
             f"(sphere radius 28.8 px), coverage {100 * err.coverage:.0f} %")
        write_npy(workdir / f"normals_{method}.npy", res.normals)
        out[method] = err.to_dict()
    return out


SUBCOMMANDS = {"photometric": [sfs, render]}
GROUP_HELP = {
    "photometric": "Photometric shape recovery: photometric stereo, normal integration, "
                   "shape from shading, test-scene rendering (viewer frame: x right, y up, "
                   "z towards the viewer)."
}
DEMO_STEPS = [DemoStep(61, "shading", "shape from shading of a rendered sphere", _demo)]
