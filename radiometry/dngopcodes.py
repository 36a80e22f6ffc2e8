"""DNG opcodes: the OpcodeList1/2/3 processing of the DNG specification 1.6, chapter 7.

The specification [1]_ gives the lists and their parameters. A DNG can carry three lists of
processing steps its writer could not apply (lens shading of phones, lens distortion and vignetting,
bad pixels), each for one stage of the raw pipeline:

- **OpcodeList1** (tag 51008): on the raw image as stored, before linearisation (the whole
  stored IFD, ActiveArea included, integer values);
- **OpcodeList2** (tag 51009): on the raw image just after it has been mapped to linear
  reference values (black 0, white 1; the active area; the CFA mosaic before demosaicing);
- **OpcodeList3** (tag 51022): on the image just after it has been demosaiced (linear
  camera RGB, the active area).

A list is big-endian whatever the TIFF's byte order: a uint32 count, then for each opcode a
uint32 ID, a uint32 DNG version, a uint32 flags word (bit 0: optional; bit 1: may be skipped
for previews) and a uint32 byte count of its parameters. Implemented here, with the parameter
layouts of the specification:

==== ====================== ==================================================================
ID   opcode                 what it does here
==== ====================== ==================================================================
1    WarpRectilinear        radial and tangential warp per plane (bicubic resampling)
3    FixVignetteRadial      gain 1 + k0 r^2 + k1 r^4 + k2 r^6 + k3 r^8 + k4 r^10
4    FixBadPixelsConstant   pixels equal to the constant replaced from same-colour neighbours
5    FixBadPixelsList       listed points and rectangles replaced likewise
7    MapTable               a 16-bit table lookup on an area
8    MapPolynomial          a polynomial of the value on an area
9    GainMap                a bilinearly interpolated gain map on an area, plane and pitch
10   DeltaPerRow            an offset per row of an area (11: per column)
12   ScalePerRow            a scale per row of an area (13: per column)
==== ====================== ==================================================================

Anything else (WarpFisheye, TrimBounds, WarpRectilinear2, ...) is skipped and listed when
flagged optional, and refused (with ``--no-opcodes`` as the way out) when not.

Coordinates follow the DNG SDK 1.6 [2]_ where the specification leaves room: a GainMap's map
coordinates are relative to the whole stage image with pixel centres at ``(row + 0.5) / H``
and the map clamped at its edges; FixVignetteRadial's r is the distance of a pixel centre from
``(cx W, cy H)`` over the largest distance from that centre to an image corner;
WarpRectilinear measures from ``(cx W, cy H)`` in pixel coordinates (the top-left pixel at 0),
normalised by the same corner distance, with ``r^2`` clamped to 1. Unlike the SDK, results are
not clipped at 1 (linear data here are never clipped). A bad pixel becomes the mean of its
nearest same-colour neighbours that are not bad (the four diagonal ones for green, the eight at
distance 2 for red and blue), pass after pass until a bad rectangle is filled.

References
----------
.. [1] Adobe, Digital Negative (DNG) Specification 1.6.0.0 (2020), chapter 7 "Opcode List
   Processing" and the tags OpcodeList1, OpcodeList2, OpcodeList3.
.. [2] Adobe DNG SDK 1.6: ``dng_gain_map.cpp``, ``dng_lens_correction.cpp``,
   ``dng_bad_pixels.cpp``, ``dng_misc_opcodes.cpp`` (read for the coordinate conventions).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "OPCODE_LIST_TAGS",
    "OPCODE_NAMES",
    "Opcode",
    "apply_opcodes",
    "fix_vignette_radial_gain",
    "gain_map_values",
    "parse_opcode_list",
    "warp_rectilinear_source",
]

#: Tag of each opcode list, by list number.
OPCODE_LIST_TAGS = {1: 51008, 2: 51009, 3: 51022}
#: Opcode names by ID (DNG 1.6).
OPCODE_NAMES = {
    1: "WarpRectilinear",
    2: "WarpFisheye",
    3: "FixVignetteRadial",
    4: "FixBadPixelsConstant",
    5: "FixBadPixelsList",
    6: "TrimBounds",
    7: "MapTable",
    8: "MapPolynomial",
    9: "GainMap",
    10: "DeltaPerRow",
    11: "DeltaPerColumn",
    12: "ScalePerRow",
    13: "ScalePerColumn",
    14: "WarpRectilinear2",
}
_OPTIONAL = 1
_SKIP_FOR_PREVIEW = 2


@dataclass(frozen=True)
class Opcode:
    """One opcode of a list, its parameters parsed.

    Attributes
    ----------
    id : int
    name : str
    version : tuple of int
        The DNG version the opcode needs.
    flags : int
        Bit 0 optional, bit 1 may be skipped for previews.
    params : dict
        The parsed parameters (empty for an opcode not implemented here).
    raw : bytes
        The parameter bytes.
    """

    id: int
    name: str
    version: tuple[int, int, int, int]
    flags: int
    params: dict[str, Any] = field(default_factory=dict)
    raw: bytes = b""

    @property
    def optional(self) -> bool:
        """Whether a reader may skip it."""
        return bool(self.flags & _OPTIONAL)

    def summary(self) -> dict[str, Any]:
        """A short JSON-able description (for the sidecar)."""
        p = {k: v for k, v in self.params.items() if k not in ("map", "table", "values")}
        if "map" in self.params:
            p["map_shape"] = list(np.shape(self.params["map"]))
            p["map_min"] = float(np.min(self.params["map"]))
            p["map_max"] = float(np.max(self.params["map"]))
        for k in ("table", "values"):
            if k in self.params:
                p[f"{k}_count"] = len(self.params[k])
        return {"opcode": self.name, "id": self.id, "optional": self.optional, "params": p}


class _Reader:
    def __init__(self, data: bytes, what: str) -> None:
        self.data, self.pos, self.what = data, 0, what

    def take(self, fmt: str) -> tuple[Any, ...]:
        n = struct.calcsize(fmt)
        if self.pos + n > len(self.data):
            left = len(self.data) - self.pos
            raise ValueError(f"{self.what}: expected {n} more bytes at offset {self.pos}, got {left}")
        out = struct.unpack_from(fmt, self.data, self.pos)
        self.pos += n
        return out


def _area(r: _Reader) -> dict[str, Any]:
    t, left, b, right, plane, planes, row_pitch, col_pitch = r.take(">4i4I")
    if planes < 1 or row_pitch < 1 or col_pitch < 1:
        raise ValueError(f"{r.what}: expected planes and pitches >= 1, got {planes}, {row_pitch}, {col_pitch}")
    return {"top": t, "left": left, "bottom": b, "right": right, "plane": plane, "planes": planes,
            "row_pitch": row_pitch, "col_pitch": col_pitch}


def _parse_params(op_id: int, data: bytes, what: str) -> dict[str, Any]:
    r = _Reader(data, what)
    if op_id == 1:  # WarpRectilinear
        (n,) = r.take(">I")
        if n not in (1, 3):
            raise ValueError(f"{what}: expected 1 or 3 planes, got {n}")
        planes = [r.take(">6d") for _ in range(n)]
        cx, cy = r.take(">2d")
        p: dict[str, Any] = {"planes": n, "radial": [list(q[:4]) for q in planes],
                             "tangential": [list(q[4:]) for q in planes], "centre": [cx, cy]}
    elif op_id == 3:  # FixVignetteRadial
        k = r.take(">5d")
        cx, cy = r.take(">2d")
        p = {"k": list(k), "centre": [cx, cy]}
    elif op_id == 4:  # FixBadPixelsConstant
        constant, phase = r.take(">2I")
        p = {"constant": constant, "bayer_phase": phase}
    elif op_id == 5:  # FixBadPixelsList
        phase, n_points, n_rects = r.take(">3I")
        points = [list(r.take(">2I")) for _ in range(n_points)]
        rects = [list(r.take(">4I")) for _ in range(n_rects)]
        p = {"bayer_phase": phase, "points": points, "rects": rects}
    elif op_id == 7:  # MapTable
        p = _area(r)
        (n,) = r.take(">I")
        if not 1 <= n <= 65536:
            raise ValueError(f"{what}: expected 1..65536 table entries, got {n}")
        p["table"] = list(r.take(f">{n}H"))
    elif op_id == 8:  # MapPolynomial
        p = _area(r)
        (deg,) = r.take(">I")
        if deg > 8:
            raise ValueError(f"{what}: expected a degree of at most 8, got {deg}")
        p["coefficients"] = list(r.take(f">{deg + 1}d"))
    elif op_id == 9:  # GainMap
        p = _area(r)
        nv, nh = r.take(">2I")
        sv, sh, ov, oh = r.take(">4d")
        (mp,) = r.take(">I")
        if nv < 1 or nh < 1 or mp < 1:
            raise ValueError(f"{what}: expected a gain map of at least 1x1x1 points, got {nv}x{nh}x{mp}")
        if nv == 1:
            sv, ov = 1.0, 0.0
        if nh == 1:
            sh, oh = 1.0, 0.0
        if sv <= 0 or sh <= 0:
            raise ValueError(f"{what}: expected positive map spacings, got {sv}, {sh}")
        vals = r.take(f">{nv * nh * mp}f")
        p.update({"points": [nv, nh], "spacing": [sv, sh], "origin": [ov, oh], "map_planes": mp,
                  "map": np.asarray(vals, dtype=np.float64).reshape(nv, nh, mp)})
    elif op_id in (10, 11, 12, 13):  # DeltaPerRow/Column, ScalePerRow/Column
        p = _area(r)
        (n,) = r.take(">I")
        p["values"] = list(r.take(f">{n}f"))
    else:
        return {}
    if r.pos != len(data):
        raise ValueError(f"{what}: expected {len(data)} parameter bytes, the layout used {r.pos}")
    return p


def parse_opcode_list(data: bytes, *, list_number: int = 0) -> list[Opcode]:
    """Parse an OpcodeList tag's bytes (big-endian, as the specification defines them).

    Raises
    ------
    ValueError
        Truncated or inconsistent data, naming the list and the opcode.
    """
    data = bytes(data)
    r = _Reader(data, f"OpcodeList{list_number}")
    (count,) = r.take(">I")
    out = []
    for i in range(count):
        op_id, version, flags, nbytes = r.take(">4I")
        name = OPCODE_NAMES.get(op_id, f"opcode {op_id}")
        what = f"OpcodeList{list_number} #{i + 1} {name}"
        if r.pos + nbytes > len(data):
            raise ValueError(f"{what}: expected {nbytes} parameter bytes, got {len(data) - r.pos}")
        raw = data[r.pos : r.pos + nbytes]
        r.pos += nbytes
        params = _parse_params(op_id, raw, what)
        v = tuple(int(b) for b in version.to_bytes(4, "big"))
        out.append(Opcode(op_id, name, v, flags, params, raw))  # type: ignore[arg-type]
    return out


# ------------------------------------------------------------------------------------------------
# the opcodes


def _planes_view(img: NDArray[np.float32]) -> NDArray[np.float32]:
    return img[..., None] if img.ndim == 2 else img


def _area_rows_cols(p: dict[str, Any], h: int, w: int, scale: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Rows and columns an area opcode touches (pitch-aligned from its top-left; empty = all)."""
    t, left, b, right = p["top"], p["left"], p["bottom"], p["right"]
    rp, cp = p["row_pitch"], p["col_pitch"]
    if scale != 1:
        t, left, b, right = (round(v * scale) for v in (t, left, b, right))
        rp, cp = max(1, round(rp * scale)), max(1, round(cp * scale))
    if b <= t or right <= left:  # an empty area covers the whole image
        t, left, b, right = 0, 0, h, w
    rows = np.arange(t, min(b, h), rp)
    cols = np.arange(left, min(right, w), cp)
    return rows[rows >= 0], cols[cols >= 0]


def _plane_range(p: dict[str, Any], n: int) -> range:
    return range(p["plane"], min(p["plane"] + p["planes"], n))


def gain_map_values(p: dict[str, Any], rows: NDArray[np.int64], cols: NDArray[np.int64], h: int, w: int,
                    map_plane: int) -> NDArray[np.float64]:
    """The gain of a GainMap at pixel rows x columns of an ``h x w`` image (bilinear, clamped)."""
    m = p["map"][..., map_plane]
    nv, nh = m.shape
    sv, sh = p["spacing"]
    ov, oh = p["origin"]
    fv = np.clip(((rows + 0.5) / h - ov) / sv, 0.0, nv - 1.0)
    fh = np.clip(((cols + 0.5) / w - oh) / sh, 0.0, nh - 1.0)
    iv = np.minimum(np.floor(fv).astype(np.int64), max(nv - 2, 0))
    ih = np.minimum(np.floor(fh).astype(np.int64), max(nh - 2, 0))
    tv, th = fv - iv, fh - ih
    iv2, ih2 = np.minimum(iv + 1, nv - 1), np.minimum(ih + 1, nh - 1)
    top = m[iv][:, ih] * (1 - th) + m[iv][:, ih2] * th
    bottom = m[iv2][:, ih] * (1 - th) + m[iv2][:, ih2] * th
    return top * (1 - tv)[:, None] + bottom * tv[:, None]


def _gain_map(img: NDArray[np.float32], p: dict[str, Any], scale: float) -> None:
    v = _planes_view(img)
    h, w, n = v.shape
    rows, cols = _area_rows_cols(p, h, w, scale)
    if rows.size == 0 or cols.size == 0:
        return
    for plane in _plane_range(p, n):
        g = gain_map_values(p, rows, cols, h, w, min(plane, p["map_planes"] - 1))
        v[np.ix_(rows, cols, np.array([plane]))] *= g[..., None].astype(np.float32)


def _map_polynomial(img: NDArray[np.float32], p: dict[str, Any], scale: float, stage: int) -> None:
    v = _planes_view(img)
    h, w, n = v.shape
    rows, cols = _area_rows_cols(p, h, w, scale)
    norm = 65535.0 if stage == 1 else 1.0  # stage 1 holds integers; the polynomial works on 0..1
    c = p["coefficients"]
    for plane in _plane_range(p, n):
        x = v[np.ix_(rows, cols, np.array([plane]))].astype(np.float64) / norm
        y = np.zeros_like(x)
        for coef in reversed(c):
            y = y * x + coef
        v[np.ix_(rows, cols, np.array([plane]))] = (y * norm).astype(np.float32)


def _map_table(img: NDArray[np.float32], p: dict[str, Any], scale: float, stage: int) -> None:
    v = _planes_view(img)
    h, w, n = v.shape
    rows, cols = _area_rows_cols(p, h, w, scale)
    table = np.asarray(p["table"], dtype=np.float64)
    full = np.full(65536, table[-1])
    full[: table.size] = table
    for plane in _plane_range(p, n):
        x = v[np.ix_(rows, cols, np.array([plane]))].astype(np.float64)
        idx = np.clip(np.rint(x if stage == 1 else x * 65535.0), 0, 65535).astype(np.int64)
        out = full[idx] if stage == 1 else full[idx] / 65535.0
        v[np.ix_(rows, cols, np.array([plane]))] = out.astype(np.float32)


def _per_line(img: NDArray[np.float32], p: dict[str, Any], scale: float, op_id: int) -> None:
    v = _planes_view(img)
    h, w, n = v.shape
    rows, cols = _area_rows_cols(p, h, w, scale)
    vals = np.asarray(p["values"], dtype=np.float64)
    along = rows if op_id in (10, 12) else cols
    if vals.size < along.size:
        raise ValueError(f"{OPCODE_NAMES[op_id]}: expected {along.size} values for the area, got {vals.size}")
    per = vals[: along.size]
    shape = (-1, 1, 1) if op_id in (10, 12) else (1, -1, 1)
    for plane in _plane_range(p, n):
        blk = v[np.ix_(rows, cols, np.array([plane]))].astype(np.float64)
        blk = blk + per.reshape(shape) if op_id in (10, 11) else blk * per.reshape(shape)
        v[np.ix_(rows, cols, np.array([plane]))] = blk.astype(np.float32)


def _corner_radius(cx: float, cy: float, w: float, h: float) -> float:
    return max(math.hypot(x - cx, y - cy) for x in (0.0, w) for y in (0.0, h))


def fix_vignette_radial_gain(p: dict[str, Any], h: int, w: int) -> NDArray[np.float64]:
    """The ``(h, w)`` gain of a FixVignetteRadial: ``1 + sum_i k_i r^(2 i + 2)`` at pixel centres."""
    cx, cy = p["centre"][0] * w, p["centre"][1] * h
    rmax = math.hypot(max(abs(cy), abs(cy - h)), max(abs(cx), abs(cx - w)))
    y = (np.arange(h) + 0.5 - cy) / rmax
    x = (np.arange(w) + 0.5 - cx) / rmax
    r2 = y[:, None] ** 2 + x[None, :] ** 2
    g = np.zeros_like(r2)
    for k in reversed(p["k"]):
        g = r2 * (k + g)
    return 1.0 + g


def _fix_vignette_radial(img: NDArray[np.float32], p: dict[str, Any]) -> None:
    v = _planes_view(img)
    v *= fix_vignette_radial_gain(p, v.shape[0], v.shape[1])[..., None].astype(np.float32)


def warp_rectilinear_source(p: dict[str, Any], h: int, w: int, plane: int) -> tuple[NDArray[np.float64], ...]:
    """Source (x, y) pixel positions of every output pixel of a WarpRectilinear, one plane.

    ``src = c + R (d ratio + t)`` with ``d = (dst - c) / R``, ``r^2 = min(|d|^2, 1)``,
    ``ratio = kr0 + kr1 r^2 + kr2 r^4 + kr3 r^6`` and the tangential
    ``t_x = kt1 (r^2 + 2 dx^2) + 2 kt0 dx dy``, ``t_y = kt0 (r^2 + 2 dy^2) + 2 kt1 dx dy``;
    c = (cx W, cy H), R the distance from c to the farthest image corner.
    """
    k = p["radial"][min(plane, p["planes"] - 1)]
    kt0, kt1 = p["tangential"][min(plane, p["planes"] - 1)]
    cx, cy = p["centre"][0] * w, p["centre"][1] * h
    rn = _corner_radius(cx, cy, w, h)
    dy = ((np.arange(h, dtype=np.float64) - cy) / rn)[:, None]
    dx = ((np.arange(w, dtype=np.float64) - cx) / rn)[None, :]
    r2 = np.minimum(dx**2 + dy**2, 1.0)
    ratio = k[0] + r2 * (k[1] + r2 * (k[2] + r2 * k[3]))
    tx = kt1 * (r2 + 2 * dx**2) + 2 * kt0 * dx * dy
    ty = kt0 * (r2 + 2 * dy**2) + 2 * kt1 * dx * dy
    return cx + rn * (dx * ratio + tx), cy + rn * (dy * ratio + ty)


def _warp_rectilinear(img: NDArray[np.float32], p: dict[str, Any]) -> NDArray[np.float32]:
    import cv2

    v = _planes_view(img)
    h, w, n = v.shape
    out = np.empty_like(v)
    for plane in range(n):
        sx, sy = warp_rectilinear_source(p, h, w, plane)
        sx = np.clip(sx, 0, w - 1).astype(np.float32)  # the source is clamped to the image
        sy = np.clip(sy, 0, h - 1).astype(np.float32)
        out[..., plane] = cv2.remap(np.ascontiguousarray(v[..., plane]), sx, sy, cv2.INTER_CUBIC,
                                    borderMode=cv2.BORDER_REPLICATE)
    return out if img.ndim == 3 else out[..., 0]


def _is_green(rows: NDArray[np.int64], cols: NDArray[np.int64], phase: int) -> NDArray[np.bool_]:
    # BayerPhase: 0 red at the top-left, 1 green in a red row, 2 green in a blue row, 3 blue
    return ((rows + cols + (1 if phase in (0, 3) else 0)) % 2) == 0


def _fill_bad(img: NDArray[np.float32], bad: NDArray[np.bool_], phase: int, stage: int) -> int:
    """Replace ``bad`` pixels of a CFA mosaic from same-colour neighbours; returns how many."""
    if img.ndim != 2:
        raise ValueError(f"FixBadPixels needs a CFA mosaic (one plane), got an image of shape {img.shape}")
    h, w = img.shape
    bad = bad.copy()
    total = int(bad.sum())
    green_offsets = [(-1, -1), (-1, 1), (1, -1), (1, 1)]
    rb_offsets = [(-2, 0), (2, 0), (0, -2), (0, 2), (-2, -2), (-2, 2), (2, -2), (2, 2)]
    for _ in range(max(h, w)):
        ys, xs = np.nonzero(bad)
        if ys.size == 0:
            break
        green = _is_green(ys, xs, phase)
        acc = np.zeros(ys.size)
        cnt = np.zeros(ys.size)
        for offs, sel in ((green_offsets, green), (rb_offsets, ~green)):
            for dy, dx in offs:
                yy, xx = ys + dy, xs + dx
                ok = sel & (yy >= 0) & (yy < h) & (xx >= 0) & (xx < w)
                ok[ok] &= ~bad[yy[ok], xx[ok]]
                acc[ok] += img[yy[ok], xx[ok]]
                cnt[ok] += 1
        done = cnt > 0
        if not done.any():
            break  # nothing left to take from
        val = acc[done] / cnt[done]
        img[ys[done], xs[done]] = np.rint(val) if stage == 1 else val
        bad[ys[done], xs[done]] = False
    return total


def _fix_bad_constant(img: NDArray[np.float32], p: dict[str, Any], stage: int) -> int:
    # stage 1 holds the stored integers; at stage 2 the SDK holds 16 bits over black..white,
    # so the constant is compared with the value in 1/65535 steps
    bad = img == p["constant"] if stage == 1 else np.rint(img * 65535.0) == p["constant"]
    return _fill_bad(img, bad, p["bayer_phase"], stage)


def _fix_bad_list(img: NDArray[np.float32], p: dict[str, Any], stage: int) -> int:
    h, w = img.shape[:2]
    bad = np.zeros((h, w), dtype=bool)
    for row, col in p["points"]:
        if 0 <= row < h and 0 <= col < w:
            bad[row, col] = True
    for t, left, b, right in p["rects"]:
        bad[max(t, 0) : min(b, h), max(left, 0) : min(right, w)] = True
    return _fill_bad(img, bad, p["bayer_phase"], stage)


def apply_opcodes(
    image: NDArray[np.floating[Any]],
    opcodes: list[Opcode],
    *,
    stage: int,
    list_number: int | None = None,
    scale: float = 1.0,
) -> tuple[NDArray[np.float32], list[dict[str, Any]]]:
    """Apply an opcode list to a stage image; return it and a record per opcode.

    Parameters
    ----------
    image : ndarray
        Stage 1: the stored raw image (integer values as float); stage 2: the CFA mosaic in
        linear reference values ``(H, W)`` (or ``(H, W, C)`` for a linear raw); stage 3: the
        demosaiced ``(H, W, 3)`` image.
    opcodes : list of Opcode
    stage : int
        1, 2 or 3 (the list number, as the specification pairs them).
    list_number : int, optional
        For the records (default: ``stage``).
    scale : float
        Output pixels per stage pixel of the specification (0.5 for a half-size decode):
        pixel areas of area opcodes are scaled by it; relative coordinates need nothing.

    Returns
    -------
    image : ndarray
        float32, same shape.
    records : list of dict
        :meth:`Opcode.summary` plus ``list``, ``applied`` and, when skipped, ``reason``.

    Raises
    ------
    ValueError
        A non-optional opcode this module does not implement, or one that does not fit the
        stage (FixBadPixels on a demosaiced image).
    """
    img = np.array(image, dtype=np.float32, copy=True)
    n = stage if list_number is None else list_number
    records = []
    for op in opcodes:
        rec = {"list": n, **op.summary()}
        if not op.params:
            if op.optional:
                records.append({**rec, "applied": False, "reason": "not implemented here (optional)"})
                continue
            raise ValueError(
                f"OpcodeList{n}: {op.name} (ID {op.id}) is not optional and not implemented here; "
                "expected one of GainMap, WarpRectilinear, FixVignetteRadial, FixBadPixelsConstant/List, "
                "MapTable, MapPolynomial, Delta/ScalePerRow/Column (or use --no-opcodes)"
            )
        p = op.params
        if op.id == 9:
            _gain_map(img, p, scale)
        elif op.id == 1:
            img = _warp_rectilinear(img, p)
        elif op.id == 3:
            _fix_vignette_radial(img, p)
        elif op.id in (4, 5):
            if img.ndim != 2:
                raise ValueError(f"OpcodeList{n}: {op.name} needs the CFA mosaic, got an image of shape {img.shape}")
            rec["pixels_fixed"] = _fix_bad_constant(img, p, stage) if op.id == 4 else _fix_bad_list(img, p, stage)
        elif op.id == 7:
            _map_table(img, p, scale, stage)
        elif op.id == 8:
            _map_polynomial(img, p, scale, stage)
        else:
            _per_line(img, p, scale, op.id)
        records.append({**rec, "applied": True})
    return img, records
