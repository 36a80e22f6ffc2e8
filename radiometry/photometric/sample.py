"""The bundled photometric-stereo sample (``data/photometric_sample``) and the lights it uses.

Regenerated, byte for byte, by::

    python -m camoptics.radiometry.photometric.sample --write-sample data/photometric_sample

Zhang et al.'s vase (128 px) under 12 lights on two rings, Lambertian + Torrance-Sparrow
highlights, cast shadows, 0.2 % Gaussian noise, random lamp intensities given in
``light_intensities.txt``; ground truth ``normal_gt.npy`` and ``height_gt.npy``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["SAMPLE", "sample_lights", "write_sample"]

#: Parameters of the bundled sample: Zhang et al.'s vase, 128 px, 12 lights on two rings,
#: Lambertian + Torrance-Sparrow highlights, cast shadows, 0.2 % Gaussian noise, seed 8.
SAMPLE: dict[str, Any] = {
    "scene": "vase", "size": 128, "n_lights": 12, "elevations_deg": (35.0, 60.0),
    "reflectance": "lambertian+torrance-sparrow", "rho_s": 0.25, "sigma": 0.12,
    "albedo_rgb": (0.80, 0.62, 0.45), "noise": 0.002, "seed": 8,
}


def sample_lights(
    n: int = 12, elevations_deg: Sequence[float] = (35.0, 60.0)
) -> NDArray[np.float64]:
    """``n`` light directions on rings of the given elevations (degrees above the image plane)."""
    rings = len(elevations_deg)
    az = np.linspace(0, 2 * np.pi, n, endpoint=False)
    el = np.radians(np.asarray(elevations_deg, np.float64))[np.arange(n) % rings]
    return np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def write_sample(folder: str) -> dict[str, Any]:
    """Render and write the bundled DiLiGenT-style sample (:data:`SAMPLE`) to ``folder``."""
    import dataclasses

    from camoptics.radiometry.photometric.render import render, vase_scene, write_diligent

    p = SAMPLE
    rng = np.random.default_rng(p["seed"])
    lights = sample_lights(p["n_lights"], p["elevations_deg"])
    intensities = rng.uniform(0.7, 1.0, (p["n_lights"], 3))
    scene = vase_scene(p["size"])
    ren = render(
        scene, lights, intensities, p["reflectance"], albedo=np.asarray(p["albedo_rgb"]),
        cast_shadows=True, rho_s=p["rho_s"], sigma=p["sigma"],
    )
    noisy = ren.images + p["noise"] * rng.standard_normal(ren.images.shape).astype(np.float32)
    noisy = np.where(ren.mask[None, ..., None], np.clip(noisy, 0, None), 0).astype(np.float32)
    peak = float(np.percentile(noisy[:, ren.mask], 99.9))
    summary = write_diligent(folder, dataclasses.replace(ren, images=noisy), peak=peak)
    return {**summary, "sample": dict(p)}


if __name__ == "__main__":  # pragma: no cover - the documented regeneration command
    import argparse
    import json

    ap = argparse.ArgumentParser(description="Write the bundled photometric-stereo sample scene.")
    ap.add_argument("--write-sample", required=True, metavar="DIR")
    args = ap.parse_args()
    print(json.dumps(write_sample(args.write_sample), indent=2, default=str))
