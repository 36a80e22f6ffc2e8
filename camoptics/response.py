"""``camoptics response`` and ``camoptics hdr``: fit a camera response curve, merge a bracket.

CLI only: the science is in :mod:`camoptics.radiometry.response` and :mod:`camoptics.radiometry.hdr`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from camoptics.cli import COUNT, JSON_OPTION, POSITIVE, DemoStep, Number, emit, guard_outputs, print_table

_METHODS = ["debevec", "robertson", "mitsunaga", "debevec1997", "robertson2003", "mitsunaga1999"]


def _read_bracket(
    images: tuple[Path, ...], times_file: Path | None
) -> tuple[list[Any], list[float], str]:
    from camoptics.core.io import read_image
    from camoptics.radiometry.exposure import exposure_times_for

    if len(images) < 2:
        raise ValueError(f"expected an exposure bracket of at least 2 images, got {len(images)}")
    from camoptics.core.inputs import find_duplicates

    dups = find_duplicates(images)
    if dups:  # one image under two exposure times contradicts itself; under one, it adds nothing
        raise ValueError(f"{dups[0].path} has the same content as {dups[0].same_as}; expected one image per "
                         "exposure of the bracket")
    times, source = exposure_times_for(images, times_file)
    imgs = [read_image(p) for p in images]
    return imgs, times, source


def _exclusion_mask(imgs: list[Any], colours: tuple[str, ...]) -> Any:
    import numpy as np

    from camoptics.optics.units import parse_vector

    if not colours:
        return None
    mask = np.ones(imgs[0].shape[:2], bool)
    top = np.iinfo(imgs[0].dtype).max if np.issubdtype(imgs[0].dtype, np.integer) else None
    for text in colours:
        rgb = np.asarray(parse_vector(text, 3))
        if not (np.all(np.isfinite(rgb)) and np.all(rgb >= 0) and np.all(rgb == np.round(rgb))
                and (top is None or np.all(rgb <= top))):
            limit = f" up to {top}" if top is not None else ""
            raise ValueError(f"--exclude-colour: expected R,G,B codes (whole numbers from 0{limit}), got {text!r}")
        for im in imgs:
            if im.ndim == 3:
                mask &= ~np.all(im[..., :3] == rgb[None, None, :], axis=2)
    return mask


def plot_response(curve: Any, path: Path) -> Path:
    """Write a PNG of the inverse response per channel, log scale (matplotlib Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from camoptics.core.io import atomic_path

    colours = {"R": "tab:red", "G": "tab:green", "B": "tab:blue"}
    top = 2**curve.bit_depth - 1
    codes = (np.arange(curve.levels) + 0.5) * (2**curve.bit_depth / curve.levels) - 0.5
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    for c, name in enumerate(curve.channels):
        ax.semilogy(
            codes if curve.levels != top + 1 else np.arange(curve.levels),
            curve.inverse_response[:, c],
            color=colours.get(name, "k"),
            label=name,
        )
    ax.set_xlabel(f"code ({curve.bit_depth}-bit)")
    ax.set_ylabel("relative linear exposure")
    ax.set_title(f"inverse response ({curve.method})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


def _curve_summary(curve: Any, out: Path, times: list[float], source: str) -> dict[str, Any]:
    q = curve.quality
    return {
        "response_file": str(out),
        "method": curve.method,
        "bit_depth": curve.bit_depth,
        "levels": curve.levels,
        "channels": list(curve.channels),
        "exposure_times_s": times,
        "exposure_source": source,
        "monotone": q.monotone,
        "decreasing_steps_codes_5_250": list(q.decreasing_steps),
        "reprojection_rms_codes": q.to_dict()["reprojection_rms_codes"],
        "noise_codes": q.to_dict()["noise_codes"],
        "reprojection_noise_ratio": q.to_dict()["reprojection_noise_ratio"],
        "explains_data": q.explains_data,
        "black_code": list(q.black_code),
        "saturation_code": list(q.saturation_code),
        "clip_sources": list(q.clip_sources),
        "roughness_rms_d2_ln": list(q.roughness),
        "n_pixels": list(q.n_pixels),
        "smoothness_lambda": None if q.smoothness_lambda is None else list(q.smoothness_lambda),
        "smoothness_kappa": None if q.smoothness_kappa is None else list(q.smoothness_kappa),
        "weighting": q.weighting,
        "warnings": list(q.warnings),
        **(
            {"refined_exposure_times_s": list(curve.exposure_times_s)}
            if curve.method == "mitsunaga1999"
            else {}
        ),
    }


@click.command("response")
@click.argument(
    "images", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False, path_type=Path)
)
@click.option(
    "--times",
    "times_file",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Exposure times file (one time per line, e.g. 1/250 or 0.5s or -2EV, or 'name time' "
    "pairs); default: EXIF ExposureTime.",
)
@click.option(
    "--method",
    type=click.Choice(_METHODS),
    default="debevec",
    show_default=True,
    help="Debevec & Malik 1997, Robertson et al. 2003, or Mitsunaga & Nayar 1999.",
)
@click.option(
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="Output response.json.",
)
@click.option(
    "--plot",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write a PNG plot of the curves (log scale).",
)
@click.option(
    "--samples", type=COUNT, default=None, help="Sample pixels per channel (default per method)."
)
@click.option(
    "--smoothness",
    default=None,
    help="Debevec's lambda (a number > 0), 'auto' (a fixed smoothness/data ratio, scaled to the data; the "
    "default), 'cv' (two-fold cross-validation over pixels) or 'lcurve' (L-curve corner).",
)
@click.option(
    "--saturation",
    "saturation_code",
    type=Number(int, minimum=0),
    default=None,
    metavar="CODE",
    help="Codes at or above CODE are clipped (default: found as the spike at the top of each "
    "frame's histogram).",
)
@click.option(
    "--black",
    "black_code",
    type=Number(int, minimum=0),
    default=None,
    metavar="CODE",
    help="Codes at or below CODE are clipped (default: the spike at the bottom, if any).",
)
@click.option(
    "--no-monotone", is_flag=True, help="Debevec: do not constrain the curve to be monotone."
)
@click.option(
    "--refine-times",
    is_flag=True,
    help="Mitsunaga: the times are nominal; refine the exposure ratios (self-calibration).",
)
@click.option(
    "--bit-depth", type=Number(int, minimum=1, maximum=16), default=None,
    help="Bits per sample (default: from the file's dtype).",
)
@click.option(
    "--exclude-colour",
    "exclude",
    multiple=True,
    metavar="R,G,B",
    help="Never sample pixels of exactly this colour in any image (e.g. registration borders "
    "0,0,255); repeatable.",
)
@JSON_OPTION
@guard_outputs({"out": "--out", "plot": "--plot"}, ["images", "times_file"])
def response(
    images: tuple[Path, ...],
    times_file: Path | None,
    method: str,
    out: Path,
    plot: Path | None,
    samples: int | None,
    smoothness: str | None,
    no_monotone: bool,
    refine_times: bool,
    bit_depth: int | None,
    exclude: tuple[str, ...],
    saturation_code: int | None,
    black_code: int | None,
    as_json: bool,
) -> None:
    """Fit the camera's inverse response curve from an exposure bracket (IMAGES of one scene)."""
    import math

    from camoptics.radiometry.response import calibrate_response, resolve_method

    name = resolve_method(method)
    if smoothness is not None and name != "debevec1997":
        raise ValueError(f"--smoothness applies to --method debevec, got --method {method}")
    lam: Any = smoothness or "auto"
    if lam not in ("auto", "lcurve", "cv"):
        try:
            lam = float(lam)
        except ValueError:
            lam = math.nan
        if not (math.isfinite(lam) and lam > 0):
            raise ValueError(f"--smoothness: expected auto, cv, lcurve or a number > 0, got {smoothness!r}")
    imgs, times, source = _read_bracket(images, times_file)
    kwargs: dict[str, Any] = {
        "mask": _exclusion_mask(imgs, exclude),
        "bit_depth": bit_depth,
        "saturation": saturation_code,
        "black": black_code,
    }
    if samples is not None:
        n_px = int(imgs[0].shape[0] * imgs[0].shape[1])
        if samples > n_px:
            raise ValueError(f"--samples: expected at most the {n_px} pixels of an image, got {samples}")
        kwargs["samples"] = samples
    if name == "debevec1997":
        kwargs["smoothness"] = lam
        kwargs["monotone"] = not no_monotone
    if refine_times:
        if name != "mitsunaga1999":
            raise ValueError(
                f"expected --refine-times with --method mitsunaga, got --method {method}"
            )
        kwargs["refine_ratios"] = True
    curve = calibrate_response(imgs, times, method=name, **kwargs)
    curve.save(out)
    summary = _curve_summary(curve, out, times, source)
    if plot is not None:
        plot_response(curve, plot)
        summary["plot_file"] = str(plot)

    def human() -> None:
        q = curve.quality
        assert q is not None  # calibrate_response always measures it
        rows = [
            ("method", f"{curve.method} ({curve.bit_depth}-bit, {curve.levels} levels)"),
            ("exposures", f"{len(times)} from {source}: " + ", ".join(f"{t:.4g}s" for t in times)),
            (
                "monotone (codes 5..250)",
                f"{q.monotone}: decreasing steps {list(q.decreasing_steps)}",
            ),
            (
                "re-projection RMS",
                ", ".join(
                    f"{c} {v:.2f}"
                    for c, v in zip(curve.channels, q.reprojection_rms_codes, strict=True)
                )
                + " codes",
            ),
            (
                "vs image noise",
                ", ".join(
                    f"{c} {r:.2f}x of {n:.2f}"
                    for c, r, n in zip(
                        curve.channels, q.reprojection_noise_ratio, q.noise_codes, strict=True
                    )
                )
                + (" codes: explains the data" if q.explains_data else " codes: DOES NOT explain the data"),
            ),
            (
                "clipped",
                f"codes <= {list(q.black_code)} and >= {list(q.saturation_code)} "
                f"({q.clip_sources[0]}, {q.clip_sources[1]})",
            ),
            (
                "samples",
                f"{list(q.n_pixels)} pixels"
                + (
                    ""
                    if q.smoothness_lambda is None
                    else "; lambda " + ", ".join(f"{v:.4g}" for v in q.smoothness_lambda)
                ),
            ),
            ("written", str(out) + (f", {plot}" if plot else "")),
        ]
        rows += [("warning", w) for w in q.warnings]
        print_table(rows, title="response curve")

    emit(summary, as_json=as_json, human=human)


@click.command("hdr")
@click.argument(
    "images", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False, path_type=Path)
)
@click.option(
    "--response",
    "response_file",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="response.json from `camoptics response` (omit with --linear).",
)
@click.option(
    "--linear",
    is_flag=True,
    help="The images are linear (float, or 16-bit linear TIFF): merge without a response. Raw "
    "files (.dng, .nef, ...) are always merged as linear raw values.",
)
@click.option(
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="Output radiance map: .exr (OpenEXR, see --exr-type), .hdr (Radiance RGBE: 8-bit "
    "mantissas sharing one exponent, up to 0.8 % of the pixel's largest channel) or .tif "
    "(float32).",
)
@click.option(
    "--exr-type",
    type=click.Choice(["half", "float"]),
    default="half",
    show_default=True,
    help="Pixel type of an .exr: 16-bit half (relative rounding <= 0.05 %) or 32-bit float.",
)
@click.option(
    "--saturation",
    "saturation_code",
    type=Number(minimum=0, open_min=True),
    default=None,
    metavar="CODE",
    help="Coded input: codes at or above CODE are clipped (default: the histogram spike, as in "
    "`camoptics response`). Raw/linear input: the fraction of the white level (default 0.98).",
)
@click.option(
    "--black",
    "black_code",
    type=Number(minimum=0),
    default=None,
    metavar="CODE",
    help="Coded input: codes at or below CODE are clipped (default: the histogram spike).",
)
@click.option(
    "--times",
    "times_file",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Exposure times file; default: EXIF ExposureTime.",
)
@click.option("--align", is_flag=True, help="Align hand-held exposures (median threshold bitmaps).")
@click.option(
    "--ghost",
    "ghost_stops",
    type=POSITIVE,
    default=None,
    metavar="STOPS",
    help="Repair moving content whose exposures disagree by more than STOPS stops.",
)
@click.option(
    "--weighting",
    type=click.Choice(["robertson", "debevec", "noise"]),
    default=None,
    help="Robertson's ML merge (default with --response), Debevec's log-domain hat average, or "
    "the noise-optimal weights of linear data (default for raw/linear input).",
)
@JSON_OPTION
@guard_outputs({"out": "--out"}, ["images", "response_file", "times_file"])
def hdr(
    images: tuple[Path, ...],
    response_file: Path | None,
    linear: bool,
    out: Path,
    times_file: Path | None,
    align: bool,
    ghost_stops: float | None,
    weighting: str | None,
    exr_type: str,
    saturation_code: float | None,
    black_code: float | None,
    as_json: bool,
) -> None:
    """Merge an exposure bracket into a high-dynamic-range radiance map.

    Raw files are decoded to linear values (camoptics.radiometry.raw) and merged with noise-optimal
    weights, saturated samples excluded: no response curve is needed for them.
    """
    import numpy as np

    from camoptics.radiometry.hdr import merge_hdr, merge_raw, write_hdr
    from camoptics.radiometry.pipeline import RAW_SUFFIXES
    from camoptics.radiometry.response import ResponseCurve

    raw = [p.suffix.lower() in RAW_SUFFIXES for p in images]
    if any(raw) and not all(raw):
        raise ValueError(
            "expected a bracket of raw files or of images, got both: "
            + ", ".join(p.name for p in images)
        )
    if all(raw):
        if response_file is not None:
            raise ValueError("expected no --response for raw files (they are linear), got one")
        if align or ghost_stops is not None:
            raise ValueError("expected no --align/--ghost for raw files (not supported), got one")
        if len(images) < 2:
            raise ValueError(f"expected an exposure bracket of at least 2 files, got {len(images)}")
        times_given = None
        source = "EXIF ExposureTime"
        if times_file is not None:
            from camoptics.radiometry.exposure import read_times_file

            times_given = read_times_file(times_file, [p.name for p in images])
            source = str(times_file)
        result = merge_raw(
            images, times_given, saturation=0.98 if saturation_code is None else saturation_code
        )
        times = result.info["raw"]["exposure_times_s"]
        if weighting not in (None, "noise"):
            raise ValueError(f"expected --weighting noise for raw files, got {weighting}")
    else:
        if response_file is None and not linear:
            raise ValueError(
                "expected --response response.json (or --linear for raw/linear images), got neither"
            )
        if response_file is not None and linear:
            raise ValueError("expected either --response or --linear, got both")
        imgs, times, source = _read_bracket(images, times_file)
        curve = ResponseCurve.load(response_file) if response_file is not None else None
        result = merge_hdr(
            imgs, times, curve, weighting=weighting, align=align, ghost_threshold_stops=ghost_stops,
            saturation=saturation_code, black=black_code,
        )
    write_hdr(out, result.radiance, exr_type=exr_type)
    E = result.radiance
    pos = E[E > 0]
    summary: dict[str, Any] = {
        "hdr_file": str(out),
        "width_px": int(E.shape[1]),
        "height_px": int(E.shape[0]),
        "exposure_times_s": times,
        "exposure_source": source,
        "dynamic_range_stops": float(np.log2(np.percentile(pos, 99.9) / np.percentile(pos, 0.1)))
        if pos.size
        else 0.0,
        **({"exr_type": exr_type} if out.suffix.lower() == ".exr" else {}),
        **result.info,
    }

    def human() -> None:
        rows = [
            (k, f"{v:.4g}" if isinstance(v, float) else str(v))
            for k, v in summary.items()
            if k != "exposure_times_s"
        ]
        print_table(rows, title="HDR merge")

    emit(summary, as_json=as_json, human=human)


def _demo(workdir: Path, echo: Any) -> dict[str, Any]:
    import numpy as np

    from camoptics import data as camoptics_data
    from camoptics.core.io import read_image, read_json
    from camoptics.radiometry.exposure import read_times_file
    from camoptics.radiometry.hdr import merge_hdr, write_hdr
    from camoptics.radiometry.response import calibrate_response

    folder = camoptics_data.path("response_sample")
    names = sorted(p for p in folder.glob("bracket_*.png"))
    times = read_times_file(folder / "times.txt", [p.name for p in names])
    imgs = [read_image(p) for p in names]
    truth = read_json(folder / "true_response.json")
    echo(
        f"bracket: {len(imgs)} rendered 8-bit exposures {imgs[0].shape[1]}x{imgs[0].shape[0]}, "
        f"times {', '.join(f'{t:.4g}s' for t in times)}; true response '{truth['response']}'"
    )
    inv_true = np.asarray(truth["inverse_response"], dtype=np.float64)
    out: dict[str, Any] = {}
    for method in ("debevec1997", "robertson2003", "mitsunaga1999"):
        curve = calibrate_response(imgs, times, method=method)
        assert curve.quality is not None  # calibrate_response always measures it
        d = np.log(curve.inverse_response[10:246]) - np.log(inv_true[10:246])[:, None]
        d -= d.mean(axis=0)
        rms = np.sqrt(np.mean(d**2, axis=0))
        curve.save(workdir / f"response_{method}.json")
        echo(
            f"  {method:14s} RMS ln error vs truth (codes 10..245) R,G,B = "
            + ", ".join(f"{v:.4f}" for v in rms)
            + f"; monotone {curve.quality.monotone}"
        )
        out[method] = {"rms_ln_error": rms.tolist(), "monotone": curve.quality.monotone}
    curve = calibrate_response(imgs, times, method="debevec1997")
    merged = merge_hdr(imgs, times, curve)
    write_hdr(workdir / "scene.hdr", merged.radiance)
    E = merged.radiance
    echo(
        f"  merged radiance: {E.shape[1]}x{E.shape[0]}, "
        f"{np.log2(np.percentile(E[E > 0], 99.9) / np.percentile(E[E > 0], 0.1)):.1f} stops "
        f"-> {workdir / 'scene.hdr'}"
    )
    out["hdr_file"] = str(workdir / "scene.hdr")
    return out


COMMANDS = [response, hdr]
DEMO_STEPS = [DemoStep(40, "response", "fit a response curve", _demo)]
