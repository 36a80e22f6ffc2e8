"""Rendered captures for the planning tests: views rendered through a known camera at known
poses (camoptics.calibration.synthetic), detected and calibrated by our own pipeline, scored
against the truth at the image corners."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from camoptics.calibration import detect, intrinsics, synthetic
from camoptics.calibration import uncertainty as unc
from camoptics.calibration.models import CameraModel
from tests.calibration.uncertainty_synth import true_poses_in_detection_frames

#: Render settings with real-camera pathologies: optical blur, sensor noise, vignetting.
RENDER = {"supersample": 2, "blur_sigma_px": 0.7, "noise_sigma": 1.0, "vignetting": 0.25}

#: A 640x480 fisheye (Kannala-Brandt) whose image corners are 65 deg off axis.
FISHEYE = CameraModel((640, 480), [[340.0, 0.0, 322.0], [0.0, 339.0, 238.0], [0.0, 0.0, 1.0]],
                      [0.03, -0.012, 0.004, -0.001], "fisheye")


@dataclass
class Capture:
    """Rendered, detected views with their truth (the dict true_poses_in_detection_frames reads)."""

    detections: list
    truth: dict

    def __add__(self, other: Capture) -> Capture:
        t = {k: self.truth[k] + other.truth[k] for k in ("images", "T_cam_board", "corners_px")}
        return Capture(self.detections + other.detections, t)


def render_capture(model: CameraModel, board, poses, prefix: str, seed: int = 0) -> Capture:
    """Render each pose through ``model``, detect the board; views without a board are dropped."""
    rng = np.random.default_rng(seed)
    field = synthetic._RayField(model, 8.0)
    dets, truth = [], {"images": [], "T_cam_board": [], "corners_px": []}
    for i, T in enumerate(poses):
        v = synthetic.render_view(model, board, np.asarray(T), rng=rng, _field=field, **RENDER)
        name = f"{prefix}{i:02d}.png"
        d = detect.detect(v.image, board, source=name)
        truth["images"].append(name)
        truth["T_cam_board"].append(v.T_cam_board.tolist())
        truth["corners_px"].append(v.corners_px.tolist())
        if d is not None:
            dets.append(d)
    return Capture(dets, truth)


def centre_poses(model: CameraModel, board, n: int, seed: int = 0, box: float = 0.6, max_tilt_deg: float = 30.0):
    """Poses whose boards (with their border) stay inside the central ``box`` of the image: the
    capture of someone who holds the board in front of the camera only."""
    from camoptics.calibration.plan import Reach, board_outline, random_reachable_poses

    w, h = model.image_size
    rng = np.random.default_rng(seed)
    near = np.ptp(board_outline(board, 1.0, 2)[:, 0]) * model.fx / (box * w)
    reach = Reach((near, 2.0 * near), max_tilt_deg, 0.0)
    out = []
    ring = board_outline(board, 0.5)
    lo, hi = 0.5 - box / 2, 0.5 + box / 2
    while len(out) < n:
        T = random_reachable_poses(model, board, 1, reach, rng=rng)[0]
        q = model.project(ring @ T[:3, :3].T + T[:3, 3])
        if np.all((q[:, 0] > lo * w) & (q[:, 0] < hi * w) & (q[:, 1] > lo * h) & (q[:, 1] < hi * h)):
            out.append(T)
    return out


def score(true_model: CameraModel, board, capture: Capture, lens_model: str) -> dict:
    """Calibrate the capture; worst-corner true projection error and 1-sigma (px, at infinity)."""
    obs = capture.detections
    cal = intrinsics.calibrate(obs, board, model=lens_model)
    cov = unc.calibration_covariance(cal, obs)
    # what camoptics calibrate reports: the default prior's shrinkage counted as error (issue 19)
    s = unc.uncertainty_summary(unc.covariance_with_model_error(cal, obs)[0])
    rv_t, tv_t = true_poses_in_detection_frames(obs, cal.view_names, board, capture.truth)
    _, rv_e, tv_e, *_ = unc.calibration_primitives(cal, obs)
    corners = np.stack([v for k, v in unc.named_pixels(true_model.image_size).items() if k != "center"])
    err = np.linalg.norm(unc.true_projection_error(true_model, rv_t, tv_t, cal.model, rv_e, tv_e, corners), axis=1)
    sig = [s[k] if s[k] is not None else np.inf for k in ("top_left", "top_right", "bottom_left", "bottom_right")]
    return {"cal": cal, "cov": cov, "summary": s, "worst_true_px": float(np.max(err)),
            "worst_sigma_px": float(np.max(sig)), "views": cal.views_used}


def lenses() -> dict[str, CameraModel]:
    """``strong5``: OpenCV's left*.jpg-like lens (k1 -0.265, k3 0.25; centre-only fits fold);
    ``mild5``: a milder barrel lens; ``fisheye``: :data:`FISHEYE`; all scaled to 480x360."""
    from tests.calibration.uncertainty_synth import TRUE_MODEL

    mild = CameraModel((640, 480), [[600.0, 0, 318.0], [0, 600.0, 243.0], [0, 0, 1]],
                       [-0.12, 0.03, 0.001, -0.0005, 0.0], "opencv5")
    return {"strong5": TRUE_MODEL.scaled(0.75), "mild5": mild.scaled(0.75), "fisheye": FISHEYE.scaled(0.75)}


def scenario(lens: str, seed: int, n_random: int, *, board_spec: str = "chessboard:9x6:25mm",
             n_centre: int = 6, n_plan: int = 5) -> dict:
    """Centre-only capture -> plan ``n_plan`` views -> render them through the true camera, detect,
    calibrate; and ``n_random`` captures of ``n_plan`` random reachable poses the same way.
    Worst-corner figures (px, 1-sigma and true error at infinity) before and after."""
    from camoptics.calibration import plan as planning
    from camoptics.calibration.targets import parse_board

    board = parse_board(board_spec)
    true = lenses()[lens]
    c0 = render_capture(true, board, centre_poses(true, board, n_centre, seed=seed), "c", seed=seed)
    s0 = score(true, board, c0, true.lens_model)
    model, views, fixed = planning.views_from_calibration(s0["cal"], c0.detections)
    plan = planning.plan_views(model, board, n_plan, views=views, noise_px=s0["cov"].sigma_px, fixed_now=fixed)
    c1 = render_capture(true, board, [p.T_cam_board for p in plan.poses], "p", seed=seed + 100)
    s1 = score(true, board, c0 + c1, true.lens_model)
    rand = []
    for k in range(n_random):
        rng = np.random.default_rng(1000 * seed + k)
        T = planning.random_reachable_poses(model, board, n_plan, plan.reach, rng=rng)
        cr = render_capture(true, board, T, f"r{k}_", seed=77 * seed + k)
        try:
            sr = score(true, board, c0 + cr, true.lens_model)
        except ValueError:  # the capture does not calibrate (e.g. a fisheye solve that degenerates)
            rand.append((np.inf, np.inf))
            continue
        rand.append((sr["worst_true_px"], sr["worst_sigma_px"]))
    return {
        "before_true": s0["worst_true_px"], "before_sigma": s0["worst_sigma_px"], "noise": s0["cov"].sigma_px,
        "predicted": planning.worst_corner(plan.after), "after_true": s1["worst_true_px"],
        "after_sigma": s1["worst_sigma_px"], "planned_detected": len(c1.detections), "notes": plan.notes,
        "random_true": [r[0] for r in rand], "random_sigma": [r[1] for r in rand], "plan": plan,
    }
