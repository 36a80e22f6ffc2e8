"""Rig files: our ``rig.yaml``, Kalibr ``camchain.yaml``, a ROS stereo ``camera_info`` pair and
COLMAP ``rigs.txt`` + ``cameras.txt``, written and read back.

* **rig.yaml** (native): one OpenCV FileStorage YAML holding every camera (the keys of the
  single-camera ``camera.yaml``: ``image_width``, ``image_height``, ``lens_model``,
  ``camera_matrix``, ``distortion_coefficients``, plus ``name``, ``T_cam_ref`` and the 1-sigma
  uncertainties) in a ``cameras`` sequence, and a ``rig`` section (reference camera, board,
  RMS, per-pair baselines, residuals and baseline uncertainty). ``cv2.FileStorage`` reads it.
* **Kalibr camchain** [1]_: ``cam0``, ``cam1``, ... with ``T_cn_cnm1`` = ``T_cam_ref[n] @
  inv(T_cam_ref[n-1])`` (camera n-1 coordinates to camera n), written through
  :mod:`camoptics.calibration.formats.kalibr`.
* **ROS stereo pair**: two ``camera_info`` files whose ``rectification_matrix`` and
  ``projection_matrix`` are the stereo rectification's ``R1/P1`` and ``R2/P2``; the right
  camera's ``P[0, 3] = Tx = -fx' B`` (``sensor_msgs/CameraInfo.msg`` [2]_).
* **COLMAP rigs** [3]_: ``cameras.txt`` (:mod:`camoptics.calibration.formats.colmap`, half-pixel
  shift there) and ``rigs.txt`` with one rig whose reference sensor is the reference camera and
  whose other sensors carry ``sensor_from_rig`` = ``T_cam_ref`` as a Hamilton quaternion ``QW QX QY
  QZ`` and ``TX TY TZ`` (COLMAP >= 3.12, ``src/colmap/scene/reconstruction_io_text.cc``
  ``WriteRigsText``).

References
----------
.. [1] ethz-asl/kalibr ``kalibr_common/ConfigReader.py`` (``T_cn_cnm1``).
.. [2] ``sensor_msgs/CameraInfo.msg`` (projection matrix of a stereo pair).
.. [3] COLMAP documentation, "Rig Support" and "Output Format: rigs.txt".
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from camoptics.calibration.models import CameraModel
from camoptics.calibration.rig import RigCalibration, RigCamera
from camoptics.core.io import atomic_path, atomic_write

__all__ = [
    "load_rig",
    "read_colmap_rig",
    "read_kalibr_rig",
    "read_ros_stereo",
    "save_rig",
    "write_colmap_rig",
    "write_kalibr_rig",
    "write_ros_stereo",
]

RIG_FORMAT = "camoptics-rig-1"


def _inv(T: NDArray[np.float64]) -> NDArray[np.float64]:
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


def _bare_rig(
    names: Sequence[str], models: Sequence[CameraModel], T_cam_ref: Sequence[NDArray[np.float64]]
) -> RigCalibration:
    """A rig from cameras and extrinsics alone (imports carry no uncertainty: NaN)."""
    nan3 = np.full(3, np.nan)
    cams = tuple(
        RigCamera(n, m, np.asarray(T, np.float64), nan3, nan3, np.full(len(m.param_names), np.nan),
                  np.nan, 0, 0, 0)
        for n, m, T in zip(names, models, T_cam_ref, strict=True)
    )  # fmt: skip
    return RigCalibration(cams, 0, np.nan, np.nan, {}, {})


# --------------------------------------------------------------------------------------------
# Native rig.yaml


def save_rig(path: str | os.PathLike[str], rig: RigCalibration) -> Path:
    """Write the native ``rig.yaml`` (OpenCV FileStorage YAML), atomically.

    Parameters
    ----------
    path : path-like
        ``.yaml`` / ``.yml`` (or ``.json``: FileStorage JSON).
    rig : RigCalibration
    """
    import cv2

    from camoptics.calibration.formats.opencv import write_node

    p = Path(path)
    if p.suffix.lower() not in (".yaml", ".yml", ".json"):
        raise ValueError(f"expected a .yaml, .yml or .json rig file name, got {p.name}")
    base = rig.baselines_m()
    pairs = [
        {"cameras": k, "baseline_m": v, "baseline_std_m": rig.baseline_std_m.get(k, np.nan),
         "rms_px": rig.pair_rms_px.get(k, np.nan)}
        for k, v in base.items()
    ]  # fmt: skip
    with atomic_path(p) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        try:
            fs.write("rig_format", RIG_FORMAT)
            fs.write("n_cameras", len(rig.cameras))
            fs.startWriteStruct("cameras", cv2.FileNode_SEQ)
            for c in rig.cameras:
                fs.startWriteStruct("", cv2.FileNode_MAP)
                fs.write("name", c.name)
                fs.write("image_width", int(c.model.width))
                fs.write("image_height", int(c.model.height))
                fs.write("lens_model", c.model.lens_model)
                fs.write("camera_matrix", np.ascontiguousarray(c.model.K))
                fs.write("distortion_coefficients", c.model.dist.reshape(-1, 1).copy())
                fs.write("T_cam_ref", np.ascontiguousarray(c.T_cam_ref, dtype=np.float64))
                for key, val in (("rotation_std_deg", c.rotation_std_deg),
                                 ("translation_std_m", c.translation_std_m),
                                 ("intrinsics_std", c.intrinsics_std)):  # fmt: skip
                    fs.write(key, np.asarray(val, np.float64).reshape(-1, 1).copy())
                fs.write("rms_px", float(c.rms_px))
                fs.write("n_views", int(c.n_views))
                fs.write("n_points", int(c.n_points))
                fs.write("n_outliers", int(c.n_outliers))
                fs.endWriteStruct()
            fs.endWriteStruct()
            fs.startWriteStruct("rig", cv2.FileNode_MAP)
            fs.write("reference", rig.cameras[rig.reference].name)
            fs.write("board", rig.board)
            fs.write("rms_px", float(rig.rms_px))
            fs.write("rms_convention", "RMS per point (2-D norm)")
            fs.write("sigma_px", float(rig.sigma_px))
            fs.write("n_iterations", int(rig.n_iterations))
            if rig.board_warp_m is not None:  # mm, as the summary and mrcal print it
                sd = rig.board_warp_std_m or (np.nan, np.nan)
                fs.write("board_warp_mm", 1e3 * np.asarray(rig.board_warp_m, np.float64).reshape(-1, 1))
                fs.write("board_warp_std_mm", 1e3 * np.asarray(sd, np.float64).reshape(-1, 1))
            write_node(fs, "pairs", pairs)
            fs.endWriteStruct()
        finally:
            fs.release()
    return p


def load_rig(path: str | os.PathLike[str]) -> RigCalibration:
    """Read a rig file: our ``rig.yaml``, or a Kalibr camchain (detected from its ``cam0:``).

    Whatever a malformed file makes the parser raise is one error naming it
    (:func:`camoptics.core.errors.reading`); every camera's image size is checked against the
    pixel limit (:func:`camoptics.core.limits.check_pixels`).
    """
    from camoptics.core.errors import reading
    from camoptics.core.limits import check_pixels

    with reading(path, "a rig file (rig.yaml or a Kalibr camchain)"):
        rig = _load_rig(path)
        for cam in rig.cameras:
            check_pixels(*cam.model.image_size, f"{path}: image size of {cam.name}")
    return rig


def _load_rig(path: str | os.PathLike[str]) -> RigCalibration:
    import cv2

    from camoptics.calibration.formats.opencv import read_node

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"rig file not found: {p}")
    head = p.read_text(encoding="utf-8", errors="replace")[:4096]
    if "rig_format" not in head and any(ln.startswith("cam0:") for ln in head.splitlines()):
        return read_kalibr_rig(p)
    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    except cv2.error as exc:
        raise ValueError(f"{p}: expected a rig.yaml, got a parse error: {str(exc).strip()}") from None
    try:
        root = fs.root()
        data = {k: read_node(root.getNode(k)) for k in root.keys()}
    finally:
        fs.release()
    if data.get("rig_format") != RIG_FORMAT or "cameras" not in data:
        raise ValueError(
            f"{p}: expected a camoptics rig file (rig_format: {RIG_FORMAT}) or a Kalibr camchain, "
            f"got keys {sorted(data)[:10]}"
        )
    cams = []
    for c in data["cameras"]:
        model = CameraModel(
            (int(c["image_width"]), int(c["image_height"])),
            np.asarray(c["camera_matrix"]).reshape(3, 3),
            np.asarray(c["distortion_coefficients"]).ravel(),
            str(c["lens_model"]),
        )
        cams.append(
            RigCamera(
                name=str(c["name"]),
                model=model,
                T_cam_ref=np.asarray(c["T_cam_ref"], np.float64).reshape(4, 4),
                rotation_std_deg=np.asarray(c["rotation_std_deg"], np.float64).ravel(),
                translation_std_m=np.asarray(c["translation_std_m"], np.float64).ravel(),
                intrinsics_std=np.asarray(c["intrinsics_std"], np.float64).ravel(),
                rms_px=float(c.get("rms_px", np.nan)),
                n_views=int(c.get("n_views", 0)),
                n_points=int(c.get("n_points", 0)),
                n_outliers=int(c.get("n_outliers", 0)),
            )
        )
    r = data.get("rig", {})
    names = [c.name for c in cams]
    pairs = r.get("pairs", []) or []
    return RigCalibration(
        cameras=tuple(cams),
        reference=names.index(r["reference"]) if r.get("reference") in names else 0,
        rms_px=float(r.get("rms_px", np.nan)),
        sigma_px=float(r.get("sigma_px", np.nan)),
        pair_rms_px={str(q["cameras"]): float(q["rms_px"]) for q in pairs},
        baseline_std_m={str(q["cameras"]): float(q["baseline_std_m"]) for q in pairs},
        board=str(r.get("board", "")),
        n_iterations=int(r.get("n_iterations", 1)),
        board_warp_m=_mm_pair(r.get("board_warp_mm")),
        board_warp_std_m=_mm_pair(r.get("board_warp_std_mm")),
    )


def _mm_pair(v: Any) -> tuple[float, float] | None:
    if v is None:
        return None
    a = 1e-3 * np.asarray(v, np.float64).ravel()
    return (float(a[0]), float(a[1]))


# --------------------------------------------------------------------------------------------
# Kalibr


def write_kalibr_rig(path: str | os.PathLike[str], rig: RigCalibration) -> Path:
    """Write a Kalibr camchain with ``T_cn_cnm1`` between consecutive cameras (metres).

    Kalibr's pinhole-radtan has only k1, k2, p1, p2: a camera with non-zero k3 or rational
    terms is refused by :func:`camoptics.calibration.formats.kalibr.write_kalibr` (calibrate with
    ``opencv4`` for Kalibr); fisheye cameras are written as ``equidistant``.
    """
    from camoptics.calibration.formats.kalibr import write_kalibr

    T = [c.T_cam_ref for c in rig.cameras]
    rel = [T[n] @ _inv(T[n - 1]) for n in range(1, len(T))]
    models = []
    for c in rig.cameras:
        m = c.model
        if m.lens_model == "opencv5" and m.dist[4] == 0.0:
            m = m.with_dist(m.dist[:4], "opencv4")
        models.append(m)
    return write_kalibr(path, models, T_cn_cnm1=rel, rostopics=[f"/{c.name}/image_raw" for c in rig.cameras])


def read_kalibr_rig(path: str | os.PathLike[str]) -> RigCalibration:
    """A rig from a Kalibr camchain; ``T_cam_ref`` chained from ``T_cn_cnm1`` with cam0 the
    reference. Uncertainties are NaN (Kalibr's file carries none)."""
    from camoptics.calibration.formats.kalibr import read_kalibr_camchain

    cams = read_kalibr_camchain(path)
    T = [np.eye(4)]
    for n, cf in enumerate(cams[1:], 1):
        rel = cf.extras.get("T_cn_cnm1")
        if rel is None:
            raise ValueError(f"{path}: cam{n} has no T_cn_cnm1; expected one for every camera after cam0")
        T.append(np.asarray(rel) @ T[-1])
    names = [str(cf.extras.get("kalibr_camera", f"cam{i}")) for i, cf in enumerate(cams)]
    return _bare_rig(names, [cf.model for cf in cams], T)


# --------------------------------------------------------------------------------------------
# ROS stereo camera_info pair


def _ros_text(name: str, m: CameraModel, R: NDArray[np.float64], P: NDArray[np.float64]) -> str:
    def flow(a: Any) -> str:
        return "[" + ", ".join(repr(float(v)) for v in np.asarray(a, np.float64).ravel()) + "]"

    def mat(key: str, a: NDArray[np.float64]) -> str:
        a = np.atleast_2d(a)
        return f"{key}:\n  rows: {a.shape[0]}\n  cols: {a.shape[1]}\n  data: {flow(a)}\n"

    dm = {"fisheye": "equidistant", "opencv4": "plumb_bob", "opencv5": "plumb_bob"}.get(
        m.lens_model, "rational_polynomial"
    )
    d = np.append(m.dist, 0.0) if m.lens_model == "opencv4" else m.dist
    return (
        f"image_width: {m.width}\nimage_height: {m.height}\ncamera_name: {name}\n"
        + mat("camera_matrix", m.K)
        + f"distortion_model: {dm}\n"
        + mat("distortion_coefficients", d.reshape(1, -1))
        + mat("rectification_matrix", R)
        + mat("projection_matrix", P)
    )


def write_ros_stereo(
    folder: str | os.PathLike[str],
    rig: RigCalibration,
    left: str | int = 0,
    right: str | int = 1,
    *,
    alpha: float = 0.0,
) -> tuple[Path, Path]:
    """Write ``left.yaml`` and ``right.yaml`` camera_info files for a stereo pair of the rig.

    ``rectification_matrix`` and ``projection_matrix`` come from
    :class:`camoptics.calibration.stereo.StereoRectifier` (``cv2.stereoRectify`` /
    ``cv2.fisheye.stereoRectify``); the right ``projection_matrix`` has ``Tx = -fx' B``.

    Returns
    -------
    (Path, Path)
        The left and right files (named after the cameras: ``<name>.yaml``).
    """
    from camoptics.calibration.stereo import StereoRectifier

    st = StereoRectifier.from_rig(rig, left, right, alpha=alpha)
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    a, b = rig.camera(left), rig.camera(right)
    pl = atomic_write(out / f"{a.name}.yaml", _ros_text(a.name, a.model, st.R1, st.P1))
    pr = atomic_write(out / f"{b.name}.yaml", _ros_text(b.name, b.model, st.R2, st.P2))
    return pl, pr


def read_ros_stereo(
    left_path: str | os.PathLike[str], right_path: str | os.PathLike[str]
) -> RigCalibration:
    """A two-camera rig from a ROS stereo camera_info pair.

    The rectified frames differ by the baseline along x: ``B = -Tx / fx'`` with ``Tx =
    P_right[0, 3]``, so ``T_right_left = [R2^T R1, -R2^T (B, 0, 0)]`` (R1, R2 the files'
    ``rectification_matrix``).
    """
    from camoptics.calibration.formats.ros import read_ros

    fl, fr = read_ros(left_path), read_ros(right_path)
    for f, p in ((fl, left_path), (fr, right_path)):
        if "projection_matrix" not in f.extras or "rectification_matrix" not in f.extras:
            raise ValueError(f"{p}: expected rectification_matrix and projection_matrix for a stereo pair")
    R1 = np.asarray(fl.extras["rectification_matrix"])
    R2 = np.asarray(fr.extras["rectification_matrix"])
    P2 = np.asarray(fr.extras["projection_matrix"])
    P1 = np.asarray(fl.extras["projection_matrix"])
    shift = np.array([-P2[0, 3] / P2[0, 0], -P2[1, 3] / P2[1, 1], 0.0])
    shift -= np.array([-P1[0, 3] / P1[0, 0], -P1[1, 3] / P1[1, 1], 0.0])
    T = np.eye(4)
    T[:3, :3] = R2.T @ R1
    T[:3, 3] = -R2.T @ shift
    names = [str(fl.extras.get("camera_name", "left")), str(fr.extras.get("camera_name", "right"))]
    if names[0] == names[1]:
        names = [names[0] + "_left", names[1] + "_right"]
    return _bare_rig(names, [fl.model, fr.model], [np.eye(4), T])


# --------------------------------------------------------------------------------------------
# COLMAP rigs


def write_colmap_rig(
    folder: str | os.PathLike[str], rig: RigCalibration, *, rig_id: int = 1, first_camera_id: int = 1
) -> tuple[Path, Path]:
    """Write ``cameras.txt`` and ``rigs.txt`` (COLMAP >= 3.12) into ``folder``.

    The reference camera is the rig's reference sensor; each other camera is a sensor with
    ``sensor_from_rig`` = ``T_cam_ref`` (quaternion ``QW QX QY QZ``, translation in metres).
    """
    from scipy.spatial.transform import Rotation

    from camoptics.calibration.formats.colmap import write_colmap

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    cams = write_colmap(out / "cameras.txt", [c.model for c in rig.cameras], first_id=first_camera_id)
    ids = [first_camera_id + i for i in range(len(rig.cameras))]
    parts = [f"{rig_id} {len(rig.cameras)} CAMERA {ids[rig.reference]}"]
    for i, c in enumerate(rig.cameras):
        if i == rig.reference:
            continue
        x, y, z, w = Rotation.from_matrix(c.T_cam_ref[:3, :3]).as_quat()
        t = c.T_cam_ref[:3, 3]
        parts.append(f"CAMERA {ids[i]} 1 " + " ".join(repr(float(v)) for v in (w, x, y, z, *t)))
    text = (
        "# Rig calib list with one line of data per calib:\n"
        "#   RIG_ID, NUM_SENSORS, REF_SENSOR_TYPE, REF_SENSOR_ID, SENSORS[] as (SENSOR_TYPE, "
        "SENSOR_ID, HAS_POSE, [QW, QX, QY, QZ, TX, TY, TZ])\n"
        "# Number of rigs: 1\n" + " ".join(parts) + "\n"
    )
    return cams, atomic_write(out / "rigs.txt", text)


def read_colmap_rig(folder: str | os.PathLike[str], rig_id: int | None = None) -> RigCalibration:
    """A rig from COLMAP's ``cameras.txt`` and ``rigs.txt`` (the first rig, or ``rig_id``);
    camera names are ``cam<CAMERA_ID>``, the reference sensor first."""
    from scipy.spatial.transform import Rotation

    from camoptics.calibration.formats.colmap import read_colmap_cameras

    d = Path(folder)
    models = {cf.extras["colmap_camera_id"]: cf.model for cf in read_colmap_cameras(d / "cameras.txt")}
    rp = d / "rigs.txt"
    if not rp.is_file():
        raise FileNotFoundError(f"rig file not found: {rp}")
    for n, line in enumerate(rp.read_text(encoding="utf-8").splitlines(), 1):
        s = line.split()
        if not s or s[0].startswith("#"):
            continue
        where = f"{rp}:{n}"
        try:
            rid, ns, ref_type, ref_id = int(s[0]), int(s[1]), s[2], int(s[3])
        except (ValueError, IndexError):
            raise ValueError(f"{where}: expected RIG_ID NUM_SENSORS REF_TYPE REF_ID ..., got {line!r:.80}") from None
        if rig_id is not None and rid != rig_id:
            continue
        ids, Ts = [ref_id], [np.eye(4)]
        k = 4
        while k < len(s):
            stype, sid, has = s[k], int(s[k + 1]), int(s[k + 2])
            k += 3
            T = np.eye(4)
            if has:
                w, x, y, z, *t = (float(v) for v in s[k : k + 7])
                k += 7
                T[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
                T[:3, 3] = t
            if stype == "CAMERA":
                ids.append(sid)
                Ts.append(T)
        if ref_type != "CAMERA" or len(ids) != ns:
            raise ValueError(f"{where}: expected {ns} CAMERA sensors with a CAMERA reference, got {len(ids)}")
        missing = [i for i in ids if i not in models]
        if missing:
            raise ValueError(f"{where}: cameras {missing} are not in cameras.txt")
        return _bare_rig([f"cam{i}" for i in ids], [models[i] for i in ids], Ts)
    raise ValueError(f"{rp}: expected a rig line{'' if rig_id is None else f' with RIG_ID {rig_id}'}, got none")
