"""Camera models: exact unprojection vs cv2.undistortPoints, and reused remap tables vs
cv2.undistort per image.

``python -m benchmarks.bench_camera_models`` prints the table. The unprojection rows run ours and
OpenCV interleaved (:func:`benchmarks.common.paired`, 15 pairs) and print the median ratio with
its spread.

Where the time of ``CameraModel.unproject`` goes (every pixel of 640x480, OpenCV's left camera,
CPU time on this project's 2-core machine; ``cv2.undistortPoints`` takes 22 ms with its default
5 iterations, 140 ms with 100 iterations and eps 1e-12):

- the numpy iteration (the fallback without the C kernel): 156 ms in blocks of 128k points
  (0.8 s at load 14 in one block: 7 Newton passes of ~40 temporaries of 307k doubles, the
  2.5-MB ones fresh pages at every call; 9 of 17 ms of the rest went to pixels to normalised
  coordinates and the valid-region test);
- the C kernel point by point from the target: 26 ms (3-5 Newton steps a point, mean 3.2, each a
  dependency chain the CPU cannot overlap across points);
- the C kernel as it is (``calibration/_distc.c``): guesses bilinear from exact solutions on a
  coarse grid (one node per 32 points, within 4e-5), two Newton steps for 8 points in lock step
  (vectorised, AVX2 where the CPU has it), the camera matrix and the valid-region test in the
  same pass: 10.6 ms on one thread, and blocks on both cores when the machine is idle.

The round trip is unchanged (5.7e-13 px) and the flags are the plain iteration's.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmarks.common import paired, paired_row, print_rows, row, timed


def _left_camera(scale: float = 1.0) -> Any:
    from camoptics.calibration.models import CameraModel

    # OpenCV's 5-coefficient calibration of its left*.jpg samples (research note, section 4a).
    cam = CameraModel(
        (640, 480),
        [[536.07, 0, 342.37], [0, 536.02, 235.54], [0, 0, 1]],
        [-0.2651, -0.0467, 0.0018, -0.0003, 0.2523],
    )
    return cam if scale == 1.0 else cam.scaled(scale)


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Rows: unprojection of every pixel, and undistorting a batch of images."""
    import cv2

    from camoptics.calibration.distortion import have_extension

    rows = []
    cam = _left_camera()
    xs, ys = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
    px = np.stack([xs, ys], -1).reshape(-1, 2)

    def ours() -> Any:
        return cam.unproject(px)

    def cv_default() -> Any:
        return cv2.undistortPoints(px.reshape(-1, 1, 2), cam.K, cam.dist).reshape(-1, 2)

    def cv_iter() -> Any:
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        return cv2.undistortPoints(
            px.reshape(-1, 1, 2), cam.K, cam.dist, None, None, criteria=crit
        ).reshape(-1, 2)

    kernel = "C kernel" if have_extension() else "numpy fallback (no C kernel built)"
    for name, fn in (
        ("cv2.undistortPoints (default)", cv_default),
        ("cv2.undistortPoints (criteria 100 it, 1e-12)", cv_iter),
    ):
        p = paired(ours, fn, pairs=5 if quick else 15)
        err_ours = np.nanmax(np.abs(cam.project(p.ours_result) - px))
        xy = p.baseline_result
        back = cam.project(np.column_stack([xy, np.ones(len(xy))]))
        err_cv = np.abs(back - px).max()
        rows.append(
            paired_row(
                "unproject",
                f"640x480 every pixel, opencv5, {kernel}",
                p,
                name,
                f"round trip {err_ours:.1e} px",
                f"round trip {err_cv:.1e} px",
            )
        )

    # Undistorting a batch: tables once (Undistorter) vs cv2.undistort, which rebuilds them.
    from camoptics.calibration.undistort import Undistorter

    scale = 2.0 if quick else 5.0  # 1280x960 or 3200x2400 (7.7 Mpx)
    big = _left_camera(scale)
    n = 3 if quick else 8
    rng = np.random.default_rng(0)
    imgs = [rng.integers(0, 255, (big.height, big.width, 3), dtype=np.uint8) for _ in range(n)]

    def ours() -> Any:
        und = Undistorter(big, new_model=big.without_distortion())
        return [und.apply(im) for im in imgs]

    def theirs() -> Any:
        return [cv2.undistort(im, big.K, big.dist) for im in imgs]

    big.valid_field_angles  # noqa: B018 - the fold analysis is per model, cached; not per batch
    t_o, out_o = timed(ours, repeat=3)
    t_c, out_c = timed(theirs, repeat=3)
    diff = max(
        float(np.abs(a.astype(int) - b.astype(int)).mean())
        for a, b in zip(out_o, out_c, strict=True)
    )
    rows.append(
        row(
            "undistort",
            f"{n} images {big.width}x{big.height} RGB",
            t_o,
            "cv2.undistort per image",
            t_c,
            f"mean |ours - cv2| {diff:.2f} DN",
            "reference",
        )
    )
    return rows


if __name__ == "__main__":
    print_rows(run())
