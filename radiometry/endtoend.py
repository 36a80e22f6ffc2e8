"""End to end: from one camera's captures to a measured surface, with the truth beside every step.

:func:`render_capture_set` renders, through **one known camera** (radial-tangential distortion,
cos^4 x polynomial vignetting, a non-linear response, shot and read noise, 8-bit quantisation),
everything a user captures to characterise a camera and then measure a surface:

================  ==========================================================================
``boards/``       chessboard views for the intrinsics (:mod:`camoptics.calibration.synthetic`)
``flats/``        flat-field frames for the vignetting
                  (:func:`camoptics.radiometry.vignetting.render_flat_field`)
``bracket/``      an exposure bracket for the response (:mod:`camoptics.radiometry.synthetic`)
``photometric/``  a DiLiGenT-style folder: a Lambertian surface under distant lights
                  (:mod:`camoptics.radiometry.photometric.render`), imaged through the same camera
``truth.json``    the true camera, vignetting, response, lights; ``truth_surface.npz`` holds
                  the true normals and height on the undistorted pixel grid of the true camera
================  ==========================================================================

The vignetting is the image irradiance's ``cos^4`` [3]_ times a polynomial, the response is
recovered as Debevec and Malik do [2]_ and the surface by Woodham's photometric stereo [1]_.
:func:`run_capture_set` then does what a user does with those files: calibrate the camera,
fit the response, fit the vignetting, correct the photometric captures with the correction
pipeline (:mod:`camoptics.radiometry.pipeline`: linearise, flat-field, undistort), run photometric stereo
on the corrected and on the uncorrected captures, and integrate the normals to depth. Each step
is reported beside the truth.

The photometric scene is orthographic (photometric stereo's model) and is placed on the
*undistorted* pixel grid of the camera; the capture warps it through the lens distortion. So
after undistortion onto the calibrated, distortion-free camera the corrected images line up with
the true normal map, while the uncorrected captures are both non-linear and displaced.

Regenerate the bundled sample with ``python -m camoptics.radiometry.endtoend --write-sample data/endtoend_sample``.

References
----------
.. [1] R. J. Woodham, "Photometric method for determining shape from shading", eqs. 23-24.
.. [2] P. E. Debevec and J. Malik, "Recovering high dynamic range radiance maps from
   photographs", SIGGRAPH 1997.
.. [3] K. M. Captain, lecture notes "Cameras, lenses, radiometry and reflectance", EC-364 Computer
   Vision, SVNIT Surat, slides 103-114 ("Scene Radiance and Image Irradiance"): image irradiance
   ``E = L (pi/4)(d/f)^2 cos^4(alpha)``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from camoptics.calibration.models import CameraModel
from camoptics.core.io import atomic_path, atomic_write, read_image, read_json, write_image, write_json, write_npy

__all__ = [
    "BOARD_SPEC",
    "CaptureSetConfig",
    "render_capture_set",
    "run_capture_set",
    "true_camera",
]

#: The chessboard of the capture set.
BOARD_SPEC = "chessboard:9x6:20mm"
#: Exposure times of the bracket, seconds.
BRACKET_TIMES = (1 / 500, 1 / 125, 1 / 30, 1 / 8, 1 / 2)


@dataclass(frozen=True)
class CaptureSetConfig:
    """How a capture set is rendered.

    Attributes
    ----------
    image_size : tuple of int
        ``(width, height)`` of every capture, pixels.
    n_board_views : int
        Chessboard views.
    n_flats : int
        Flat-field frames (averaged by the fit).
    n_lights : int
        Photometric-stereo images (one light each).
    vignetting_k : tuple of float
        True pa coefficients ``k1, k2, k3`` (r normalised to the half-diagonal), on top of the
        camera's natural cos^4 falloff.
    response : str
        Name of the true response in :mod:`camoptics.radiometry.synthetic` (``filmic``, ``gamma``, ...).
    seed : int
        Seed of every random choice (poses, noise).
    """

    image_size: tuple[int, int] = (320, 240)
    n_board_views: int = 12
    n_flats: int = 3
    n_lights: int = 8
    vignetting_k: tuple[float, float, float] = (-0.35, 0.08, -0.02)
    response: str = "filmic"
    seed: int = 3

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-able)."""
        return {
            "image_size": list(self.image_size),
            "n_board_views": self.n_board_views,
            "n_flats": self.n_flats,
            "n_lights": self.n_lights,
            "vignetting_k": list(self.vignetting_k),
            "response": self.response,
            "seed": self.seed,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CaptureSetConfig:
        """Inverse of :meth:`to_dict`."""
        return cls(
            image_size=(int(d["image_size"][0]), int(d["image_size"][1])),
            n_board_views=int(d["n_board_views"]),
            n_flats=int(d["n_flats"]),
            n_lights=int(d["n_lights"]),
            vignetting_k=tuple(float(v) for v in d["vignetting_k"]),  # type: ignore[arg-type]
            response=str(d["response"]),
            seed=int(d["seed"]),
        )


def true_camera(image_size: tuple[int, int] = (320, 240)) -> CameraModel:
    """The known camera of the capture set: a 60-degree lens with barrel distortion.

    Parameters
    ----------
    image_size : tuple of int
        ``(width, height)``; the intrinsics scale with the width.
    """
    w, h = image_size
    f = 0.87 * w  # about 60 degrees horizontal field of view
    K = np.array([[f, 0.0, (w - 1) / 2 + 0.013 * w], [0.0, f * 0.998, (h - 1) / 2 - 0.011 * h], [0.0, 0.0, 1.0]])
    return CameraModel((w, h), K, np.array([-0.21, 0.08, 0.0007, -0.0004, -0.01]), "opencv5")


def _response(name: str) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:
    from camoptics.radiometry import synthetic

    makers: dict[str, Callable[[], synthetic.Response]] = {
        "filmic": synthetic.filmic_response,
        "gamma": synthetic.gamma_response,
        "srgb": synthetic.srgb_response,
        "log": synthetic.log_response,
    }
    if name not in makers:
        raise ValueError(f"response must be one of {', '.join(makers)}, got {name!r}")
    return makers[name]()


def _vignetting_gain(camera: CameraModel, k: Sequence[float]) -> NDArray[np.float64]:
    """cos^4 of each pixel's real ray angle x the pa polynomial: the true relative illumination."""
    from camoptics.radiometry.vignetting import render_flat_field

    g = render_flat_field(camera.image_size, np.asarray(k, float), camera=camera, level=1.0).astype(np.float64)
    return g[..., 0] if g.ndim == 3 else g


def _lights(n: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """``n`` light directions on a cone 25-40 degrees from the viewer, evenly spread in azimuth."""
    az = np.linspace(0.0, 2 * np.pi, n, endpoint=False) + rng.uniform(0, 2 * np.pi / n)
    zen = np.radians(rng.uniform(25.0, 40.0, n))
    return np.stack([np.sin(zen) * np.cos(az), np.sin(zen) * np.sin(az), np.cos(zen)], axis=1)


def _ideal_to_captured(ideal: NDArray[np.float64], camera: CameraModel) -> NDArray[np.float32]:
    """Warp an image on the camera's undistorted grid (same K) to what the distorted lens records."""
    import cv2

    w, h = camera.image_size
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    # where each recorded pixel's ray lands on the distortion-free camera with the same K
    src = camera.without_distortion().project(camera.unproject(np.stack([xs, ys], axis=-1)))
    src = np.nan_to_num(src, nan=-1.0).astype(np.float32)
    u, v = src[..., 0], src[..., 1]
    # cast: OpenCV's stubs type arrays as MatLike, without the dtype
    return cast("NDArray[np.float32]", cv2.remap(ideal.astype(np.float32), u, v, cv2.INTER_LINEAR,
                                                borderMode=cv2.BORDER_CONSTANT))


def _photometric_scene(camera: CameraModel) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """A hemisphere on the undistorted grid: normals (H, W, 3), height (H, W), mask (H, W)."""
    from camoptics.radiometry.photometric.render import sphere_scene

    w, h = camera.image_size
    size = int(0.8 * h) // 2 * 2
    scene = sphere_scene(size)
    normals = np.zeros((h, w, 3))
    height = np.zeros((h, w))
    mask = np.zeros((h, w), bool)
    # place it right of centre, where the distortion displaces pixels by a few pixels
    x0 = int(0.58 * w) - size // 2
    y0 = (h - size) // 2
    normals[y0 : y0 + size, x0 : x0 + size] = scene.normals
    height[y0 : y0 + size, x0 : x0 + size] = np.where(scene.mask, scene.height, 0.0)
    mask[y0 : y0 + size, x0 : x0 + size] = scene.mask
    return normals, height, mask


def render_capture_set(folder: str | os.PathLike[str], config: CaptureSetConfig | None = None) -> Path:
    """Render the whole capture set of one known camera into ``folder`` (see the module docstring).

    Parameters
    ----------
    folder : path-like
        Output folder (created; existing files of the set are replaced atomically).
    config : CaptureSetConfig, optional
        Sizes, counts, the true vignetting and response, the seed.

    Returns
    -------
    pathlib.Path
        The folder.
    """
    from camoptics.calibration.synthetic import random_poses, render_view
    from camoptics.calibration.targets import parse_board
    from camoptics.radiometry.photometric.lights import write_lights
    from camoptics.radiometry.photometric.render import render as render_ps
    from camoptics.radiometry.synthetic import SensorNoise, render_bracket, sensor_capture, synthetic_scene

    cfg = config or CaptureSetConfig()
    out = Path(folder)
    rng = np.random.default_rng(cfg.seed)
    camera = true_camera(cfg.image_size)
    response = _response(cfg.response)
    noise = SensorNoise(full_well_e=20000.0, read_noise_e=3.0)
    gain = _vignetting_gain(camera, cfg.vignetting_k)

    # 1. board views: geometry only (the renderer's own grey levels), for the intrinsics
    board = parse_board(BOARD_SPEC)
    for i, T in enumerate(random_poses(camera, board, cfg.n_board_views, rng=rng)):
        view = render_view(camera, board, T, supersample=3, blur_sigma_px=0.6, noise_sigma=1.0, rng=rng)
        write_image(out / "boards" / f"view_{i:02d}.png", view.image)

    # 2. flat fields: a uniform diffuse target, through vignetting, noise and the response
    for i in range(cfg.n_flats):
        flat = sensor_capture(0.55 * gain[..., None].repeat(3, axis=2), 1.0, response, 8, noise=noise, rng=rng)
        write_image(out / "flats" / f"flat_{i:02d}.png", flat)

    # 3. an exposure bracket of a high-dynamic-range scene
    radiance = synthetic_scene((cfg.image_size[1], cfg.image_size[0]), dynamic_range_stops=12.0, seed=cfg.seed)
    bracket = render_bracket(radiance, BRACKET_TIMES, response, bits=8, noise=noise, seed=cfg.seed)
    names = []
    for i, img in enumerate(bracket):
        names.append(f"bracket_{i}.png")
        write_image(out / "bracket" / names[-1], img)
    times_txt = "".join(f"{n} {t!r}\n" for n, t in zip(names, BRACKET_TIMES, strict=True))
    atomic_write(out / "bracket" / "times.txt", times_txt)

    # 4. photometric stereo: a Lambertian hemisphere under distant lights, through the camera
    normals, height, mask = _photometric_scene(camera)
    lights = _lights(cfg.n_lights, rng)
    albedo = np.array([0.75, 0.62, 0.50])
    # Woodham eq. 14 with the Lambertian reflectance, on the undistorted grid
    ideal = render_ps(normals, lights, reflectance="lambertian", albedo=albedo, mask=mask).images
    ps = out / "photometric"
    files = []
    for k in range(cfg.n_lights):
        irradiance = np.asarray(ideal[k], np.float64)
        captured = np.stack([_ideal_to_captured(irradiance[..., c], camera) for c in range(3)], axis=-1)
        codes = sensor_capture(0.9 * captured * gain[..., None], 1.0, response, 8, noise=noise, rng=rng)
        files.append(f"{k + 1:03d}.png")
        write_image(ps / files[-1], codes)
    atomic_write(ps / "filenames.txt", "".join(f + "\n" for f in files))
    write_lights(ps / "light_directions.txt", lights)
    atomic_write(ps / "light_intensities.txt", "".join("1 1 1\n" for _ in files))
    write_image(ps / "mask.png", (mask * 255).astype(np.uint8))
    with atomic_path(out / "truth_surface.npz") as tmp:
        np.savez_compressed(tmp, normals=normals.astype(np.float32), height=height.astype(np.float32))
    write_json(
        out / "truth.json",
        {
            "schema": 1,
            "config": cfg.to_dict(),
            "board": BOARD_SPEC,
            "camera": camera.to_dict(),
            "bracket_times_s": list(BRACKET_TIMES),
            "lights": lights,
            "albedo": albedo,
            "noise": {"full_well_e": noise.full_well_e, "read_noise_e": noise.read_noise_e},
        },
    )
    return out


def _true_inverse_response(name: str, levels: int = 256) -> NDArray[np.float64]:
    from camoptics.radiometry.synthetic import inverse_response_table

    return np.asarray(inverse_response_table(_response(name), bits=8), dtype=np.float64)[:levels]


def _angular_mae_deg(est: NDArray[Any], truth: NDArray[Any], mask: NDArray[np.bool_]) -> float:
    from camoptics.radiometry.photometric.stereo import angular_error_deg

    return float(np.mean(angular_error_deg(est, truth, mask)))


def _evaluation_mask(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """The object, eroded by 2 px (edge pixels mix object and background in any real capture)."""
    import cv2

    return cv2.erode(mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)


def run_capture_set(
    folder: str | os.PathLike[str],
    workdir: str | os.PathLike[str],
    *,
    echo: Callable[[str], None] = print,
    report: bool = True,
) -> dict[str, Any]:
    """Characterise the camera from the capture set, correct the captures, measure the surface.

    Steps, each printed with the recovered value beside the truth: (1) detect the board and
    calibrate the intrinsics; (2) fit the response from the bracket; (3) fit the vignetting from
    the flats, linearised with that response; (4) correct the photometric captures with the
    correction pipeline (linearise, flat-field, undistort onto the calibrated distortion-free
    camera); (5) photometric stereo on the corrected and on the raw captures; (6) integrate the
    normals to depth.

    Parameters
    ----------
    folder : path-like
        A capture set written by :func:`render_capture_set`.
    workdir : path-like
        Where the camera, response, vignetting, corrected images and the report are written.
    echo : callable
        Prints one line of progress.
    report : bool
        Write ``report.html`` with the plots of every step.

    Returns
    -------
    dict
        Per step, the recovered and true values (JSON-able).
    """
    from camoptics.calibration.detect import detect_sources
    from camoptics.calibration.formats import save_camera
    from camoptics.calibration.intrinsics import calibrate
    from camoptics.calibration.targets import parse_board
    from camoptics.radiometry.exposure import read_times_file
    from camoptics.radiometry.photometric.integrate import integrate_normals
    from camoptics.radiometry.photometric.io import read_diligent
    from camoptics.radiometry.photometric.stereo import photometric_stereo
    from camoptics.radiometry.pipeline import CorrectionSettings, correct_files
    from camoptics.radiometry.response import calibrate_response
    from camoptics.radiometry.vignetting import fit_vignetting

    src = Path(folder)
    work = Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    truth = read_json(src / "truth.json")
    cfg = CaptureSetConfig.from_dict(truth["config"])
    cam_true = CameraModel.from_dict(truth["camera"])
    summary: dict[str, Any] = {}

    # 1. intrinsics
    board = parse_board(truth["board"])
    views = sorted((src / "boards").glob("*.png"))
    found = detect_sources([str(v) for v in views], board, workers=1, progress=False, cache=False)
    cal = calibrate(found.detections, board, model=cam_true.lens_model)
    cam = cal.model
    save_camera(work / "camera.yaml", cam)
    s1 = {
        "rms_px": cal.rms_px,
        "views_used": len(cal.view_names),
        "views_total": len(views),
        "fx": [cam.fx, cam_true.fx],
        "fy": [cam.fy, cam_true.fy],
        "cx": [cam.cx, cam_true.cx],
        "cy": [cam.cy, cam_true.cy],
        "dist": [list(cam.dist), list(cam_true.dist)],
        "focal_error_pct": 100 * abs(cam.fx - cam_true.fx) / cam_true.fx,
    }
    summary["calibration"] = s1
    echo(f"  intrinsics   fx {cam.fx:8.2f} (true {cam_true.fx:8.2f})  fy {cam.fy:8.2f} (true {cam_true.fy:8.2f})")
    echo(f"               cx {cam.cx:8.2f} (true {cam_true.cx:8.2f})  cy {cam.cy:8.2f} (true {cam_true.cy:8.2f})"
         f"  RMS {cal.rms_px:.3f} px per point")
    echo(f"               k1 {cam.dist[0]:+.4f} (true {cam_true.dist[0]:+.4f})  k2 {cam.dist[1]:+.4f}"
         f" (true {cam_true.dist[1]:+.4f})")

    # 2. response
    times = read_times_file(src / "bracket" / "times.txt", [str(p) for p in sorted((src / "bracket").glob("*.png"))])
    bracket_files = sorted((src / "bracket").glob("*.png"))
    bracket = [read_image(p) for p in bracket_files]
    curve = calibrate_response(bracket, np.asarray(times, float))
    assert curve.quality is not None  # calibrate_response always measures it
    curve.save(work / "response.json")
    inv_true = _true_inverse_response(cfg.response)
    codes = np.arange(5, 251)
    ramp = np.repeat(codes.astype(np.uint8)[None, :, None], curve.n_channels, axis=2)  # a (1, N, C) "image"
    est = np.asarray(curve.linearize(ramp), np.float64)[0]
    ref = inv_true[codes][:, None]
    # the response is recovered up to scale: compare in log after the best scale (least squares in log)
    logr = np.log(np.clip(est, 1e-12, None)) - np.log(ref)
    logr -= logr.mean(axis=0)
    rms_log = float(np.sqrt(np.mean(logr**2)))
    summary["response"] = {"method": curve.method, "rms_log_error": rms_log, "monotone": bool(curve.quality.monotone)}
    echo(f"  response     {curve.method}: RMS log error vs the true {cfg.response} response {rms_log:.4f}"
         f" ({100 * (np.exp(rms_log) - 1):.2f} %), monotone {curve.quality.monotone}")

    # 3. vignetting, from the flats linearised with the fitted response
    flats = [curve.linearize(read_image(p)) for p in sorted((src / "flats").glob("*.png"))]
    vig = fit_vignetting(flats, camera=cam, cos4=True)
    vig.save(work / "vignetting.json")
    gain_true = _vignetting_gain(cam_true, cfg.vignetting_k)
    gain_est = np.asarray(vig.falloff(), np.float64).mean(axis=2)
    rel = gain_est / gain_est.max() / (gain_true / gain_true.max()) - 1
    vmax = float(np.max(np.abs(rel)))
    summary["vignetting"] = {"max_relative_error": vmax, "corner_gain": [float(gain_est[0, 0] / gain_est.max()),
                                                                         float(gain_true[0, 0] / gain_true.max())]}
    echo(f"  vignetting   corner illumination {gain_est[0, 0] / gain_est.max():.4f} (true "
         f"{gain_true[0, 0] / gain_true.max():.4f}), worst relative error {100 * vmax:.2f} %")

    # 4. correct the photometric captures with the pipeline, onto the calibrated pinhole camera
    ps_src = src / "photometric"
    names = [ln.strip() for ln in (ps_src / "filenames.txt").read_text().splitlines() if ln.strip()]
    corrected_dir = work / "corrected"
    settings = CorrectionSettings(
        out_dir=str(corrected_dir),
        camera=str(work / "camera.yaml"),
        vignetting=str(work / "vignetting.json"),
        response=str(work / "response.json"),
        undistort_alpha=None,  # keep the calibrated K: the output is that pinhole camera
    )
    results = correct_files([str(ps_src / n) for n in names], settings, workers=1, progress=False)
    bad = [r for r in results if not r.ok]
    if bad:
        raise ValueError(f"correcting the photometric captures failed: {bad[0].item}: {bad[0].error}")
    _copy_diligent_metadata(ps_src, corrected_dir, names)

    # 5. photometric stereo, corrected vs raw captures
    with np.load(src / "truth_surface.npz") as z:
        normals_true = z["normals"]
        height_true = z["height"].astype(np.float64)
    mask_true = read_image(ps_src / "mask.png") > 127
    ev_mask = _evaluation_mask(mask_true)
    raw_set = read_diligent(ps_src)
    cor_set = read_diligent(corrected_dir)
    # the "shadow" solver drops attached-shadow readings (cos i <= 0 clips to black near the limb)
    res_raw = photometric_stereo(raw_set.images, raw_set.lights, raw_set.mask, intensities=raw_set.intensities,
                                 method="shadow")
    res_cor = photometric_stereo(cor_set.images, cor_set.lights, cor_set.mask, intensities=cor_set.intensities,
                                 method="shadow")
    mae_raw = _angular_mae_deg(res_raw.normals, normals_true, ev_mask)
    mae_cor = _angular_mae_deg(res_cor.normals, normals_true, ev_mask)
    summary["photometric_stereo"] = {"mean_angular_error_deg_corrected": mae_cor,
                                     "mean_angular_error_deg_uncorrected": mae_raw,
                                     "improvement": mae_raw / mae_cor if mae_cor > 0 else float("inf"),
                                     "pixels": int(ev_mask.sum())}
    echo(f"  normals      mean angular error {mae_cor:.3f} deg corrected, {mae_raw:.3f} deg uncorrected"
         f" ({mae_raw / max(mae_cor, 1e-12):.1f}x better)")

    # 6. depth
    depth = integrate_normals(res_cor.normals, ev_mask)
    d = np.where(ev_mask, depth - height_true, 0.0)
    d[ev_mask] -= d[ev_mask].mean()
    rmse = float(np.sqrt(np.mean(d[ev_mask] ** 2)))
    span = float(np.ptp(height_true[ev_mask]))
    summary["depth"] = {"rmse_px": rmse, "height_range_px": span}
    echo(f"  depth        RMSE {rmse:.3f} px over a surface {span:.1f} px high ({100 * rmse / span:.2f} %)")
    write_npy(work / "normals.npy", res_cor.normals.astype(np.float32))
    write_npy(work / "depth.npy", depth.astype(np.float32))
    write_json(work / "endtoend.json", summary)
    if report:
        path = write_endtoend_report(
            work / "report.html", summary, curve=curve, inverse_true=inv_true, gain_est=gain_est,
            gain_true=gain_true, normals={"truth": normals_true, "corrected": res_cor.normals,
                                          "uncorrected": res_raw.normals},
            mask=ev_mask, depth=depth, height_true=height_true,
        )
        summary["report"] = str(path)
        echo(f"  report       {path}")
    return summary


def write_endtoend_report(
    path: str | os.PathLike[str],
    summary: dict[str, Any],
    *,
    curve: Any,
    inverse_true: NDArray[np.float64],
    gain_est: NDArray[np.float64],
    gain_true: NDArray[np.float64],
    normals: dict[str, NDArray[Any]],
    mask: NDArray[np.bool_],
    depth: NDArray[Any],
    height_true: NDArray[Any],
) -> Path:
    """One self-contained HTML page of the whole run: every step's plot and its numbers.

    Plots: the response curves against the truth (log scale), the vignetting profile against the
    truth, the normal maps (truth, corrected, uncorrected) and their angular-error maps, and the
    integrated depth against the true height.
    """
    from camoptics.calibration.report import html_page, new_figure, png_base64
    from camoptics.radiometry.photometric.stereo import angular_error_deg

    figures: list[tuple[str, str]] = []
    fig, ax = new_figure()
    lut = np.asarray(curve.lut(), np.float64)
    lut = lut / lut[-1]
    for c, col in enumerate(("tab:red", "tab:green", "tab:blue")[: lut.shape[1]]):
        ax.semilogy(np.arange(len(lut)), np.clip(lut[:, c], 1e-6, None), color=col, lw=1.2,
                    label=f"fitted, channel {c}")
    inv = inverse_true / inverse_true[-1]
    ax.semilogy(np.arange(len(inv)), np.clip(inv, 1e-6, None), "k--", lw=1.0, label="truth")
    ax.set_xlabel("code")
    ax.set_ylabel("relative exposure")
    ax.legend(fontsize=8)
    figures.append((png_base64(fig), "Inverse response: fitted per channel and the true curve (log scale)."))

    fig, ax = new_figure()
    row = gain_true.shape[0] // 2
    ax.plot(gain_est[row] / gain_est.max(), label="fitted (with cos^4)")
    ax.plot(gain_true[row] / gain_true.max(), "k--", label="truth")
    ax.set_xlabel("column (middle row)")
    ax.set_ylabel("relative illumination")
    ax.legend(fontsize=8)
    figures.append((png_base64(fig), "Vignetting profile along the middle row: fitted model against the truth."))

    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(9.6, 5.6))
    truth = normals["truth"]
    for j, name in enumerate(("truth", "corrected", "uncorrected")):
        n = np.asarray(normals[name], np.float64)
        axes[0, j].imshow(np.clip((n + 1) / 2, 0, 1) * mask[..., None])
        axes[0, j].set_title(f"normals: {name}", fontsize=9)
        if name != "truth":
            err = np.full(mask.shape, np.nan)
            err[mask] = angular_error_deg(n, truth, mask)
            im = axes[1, j].imshow(err, cmap="magma", vmin=0, vmax=max(5.0, float(np.nanpercentile(err, 99))))
            axes[1, j].set_title(f"angular error, mean {np.nanmean(err):.2f} deg", fontsize=9)
            fig.colorbar(im, ax=axes[1, j], fraction=0.046)
    d = np.where(mask, depth - height_true, np.nan)
    d -= np.nanmean(d)
    im = axes[1, 0].imshow(d, cmap="coolwarm")
    axes[1, 0].set_title("depth error (px), corrected", fontsize=9)
    fig.colorbar(im, ax=axes[1, 0], fraction=0.046)
    for a in axes.ravel():
        a.set_xticks([])
        a.set_yticks([])
    figures.append((png_base64(fig), "Normal maps (RGB = (n + 1) / 2) and angular-error maps; depth error after "
                    "integrating the corrected normals."))

    c = summary["calibration"]
    ps = summary["photometric_stereo"]
    rows = [
        ("Intrinsics fx, fy (true)", f"{c['fx'][0]:.2f}, {c['fy'][0]:.2f} ({c['fx'][1]:.2f}, {c['fy'][1]:.2f}) px"),
        ("Principal point (true)", f"{c['cx'][0]:.2f}, {c['cy'][0]:.2f} ({c['cx'][1]:.2f}, {c['cy'][1]:.2f}) px"),
        ("Calibration RMS per point", f"{c['rms_px']:.3f} px, {c['views_used']} of {c['views_total']} views"),
        ("Response RMS log error", f"{summary['response']['rms_log_error']:.4f}"),
        ("Vignetting worst relative error", f"{100 * summary['vignetting']['max_relative_error']:.2f} %"),
        ("Normals mean angular error", f"{ps['mean_angular_error_deg_corrected']:.3f} deg corrected, "
         f"{ps['mean_angular_error_deg_uncorrected']:.3f} deg uncorrected ({ps['improvement']:.1f}x)"),
        ("Depth RMSE", f"{summary['depth']['rmse_px']:.3f} px"),
    ]
    page = html_page("camoptics end to end: captures to a measured surface", rows, figures)
    return atomic_write(path, page)


def _copy_diligent_metadata(src: Path, dst: Path, names: Sequence[str]) -> None:
    """Give the corrected folder the DiLiGenT files photometric stereo reads (TIFF names)."""
    tifs = [Path(n).with_suffix(".tif").name for n in names]
    atomic_write(dst / "filenames.txt", "".join(t + "\n" for t in tifs))
    for f in ("light_directions.txt", "light_intensities.txt"):
        atomic_write(dst / f, (src / f).read_bytes())
    atomic_write(dst / "mask.png", (src / "mask.png").read_bytes())


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m camoptics.radiometry.endtoend --write-sample DIR [--size WxH]``: regenerate the sample."""
    import argparse

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--write-sample", required=True, metavar="DIR")
    ap.add_argument("--size", default="320x240", help="image size WxH")
    ap.add_argument("--seed", type=int, default=CaptureSetConfig.seed)
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.size.lower().split("x"))
    out = render_capture_set(args.write_sample, CaptureSetConfig(image_size=(w, h), seed=args.seed))
    print(json.dumps({"written": str(out)}))


if __name__ == "__main__":
    main()
