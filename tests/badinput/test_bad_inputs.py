"""Every command with missing, empty, truncated, corrupted, oversized, NaN / infinite / zero /
negative and duplicate inputs, run in-process (issue 14, "Done when").

For each command a valid invocation is written once (:data:`SPECS`); each case replaces one input
of it with a bad variant (tests/badinput/corpus.py) or one option with a bad value, and checks:

- no traceback: the run ends in ``SystemExit`` with status 0, 1 or 2, never 70 (a bug) and never
  an exception out of the CLI;
- no invalid result with exit 0: a bad input is refused (status 2, or 1 when a batch still did
  its good items) with a ``camoptics: error:`` line that names the bad input or option; the
  few variants that are valid input (a black frame is a real image) are listed in
  :data:`ACCEPTED` with the reason, and then the run must succeed;
- no input modified: the content hash of every input file is the same after the run, and the
  only files that appear among the inputs are corner caches.

The valid invocations themselves are run too (:func:`test_valid_invocation_succeeds`), so a case
cannot pass because the command never worked.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from tests.badinput import corpus as C  # noqa: N812


@dataclass(frozen=True)
class Spec:
    """A valid invocation: ``argv`` with ``{kind}`` tokens, ``{out}`` for a fresh output folder.

    ``slots`` are the tokens replaced by bad variants; ``batch`` the slots of a batch command
    whose bad item sits beside a good one (exit 1 expected); ``multi`` the slots that take several
    files (the "duplicate" variant adds a copy there).
    """

    argv: tuple[str, ...]
    slots: tuple[str, ...] = ()
    batch: tuple[str, ...] = ()
    multi: tuple[str, ...] = ()
    options: dict[str, tuple[str, ...]] = field(default_factory=dict)
    run_valid: bool = True


BRACKET = ("{bracket0}", *(f"{{bracket}}/bracket_{i}.png" for i in range(1, 5)))

SPECS: dict[str, Spec] = {
    "board": Spec(
        ("board", "{board}", "--out", "{out}/b.png", "--dpi", "60"),
        ("board",),
        options={"--dpi": ("nan", "inf", "0", "-1", "1e9"), "--margin": ("-5mm", "nanmm", "1e400mm")},
    ),
    "calibrate": Spec(
        ("calibrate", "{views}", "--board", "{board}", "--no-cache", "--workers", "1", "--json"),
        ("views", "board"),
        multi=("views",),
        options={
            "--spline-knots": ("0x0", "-1x9", "nanx9", "abc", "100000x100000"),
            "--model": ("bogus",),
            "--dask": ("bogus",),
            "--max-frames": ("0", "-1", "nan"),
            "--workers": ("0", "-1", "nan", "1.5"),
        },
    ),
    "calibrate-video": Spec(
        ("calibrate", "{video}", "--board", "chessboard:9x6:25mm", "--no-cache", "--workers", "1", "--json"),
        ("video",),
        multi=("video",),
    ),
    "compare": Spec(
        ("compare", "{camera}", "{camera_json}", "--json"),
        ("camera", "camera_json"),
        options={"--grid": ("0", "-1", "nan"), "--radius": ("nan", "inf"), "--distance": ("nanm", "0m", "-1m")},
    ),
    "correct": Spec(
        ("correct", "{tiff16b}", "{tiff16}", "--camera", "{camera}", "--out", "{out}/c", "--workers", "1", "--json"),
        ("tiff16", "camera"),
        batch=("tiff16",),
        multi=("tiff16",),
        options={
            "--dtype": ("bogus",),
            "--flat": ("{out}/none.tif", "{camera}"),
            "--dark": ("{out}/none.tif", "{camera}"),
            "--response": ("{out}/none.json", "{camera}"),
            "--lensfun-focal": ("0mm", "nan"),
            "--lensfun-f-number": ("0", "nan", "-1"),
            "--dask": ("bogus",),
            "--alpha": ("nan", "inf", "-1", "2"),
            "--wb": ("nan,1,1", "0,0,0", "-1,1,1", "grey:0,0,0,0", "grey:1000,1000,5,5"),
            "--workers": ("0", "nan"),
        },
    ),
    "correct-flat": Spec(
        (
            "correct",
            "{flat}",
            "--vignetting",
            "{vignetting}",
            "--camera",
            "{flat_camera}",
            "--out",
            "{out}/c",
            "--workers",
            "1",
            "--json",
        ),
        ("vignetting", "flat_camera"),
    ),
    "export": Spec(
        ("export", "{camera}", "--to", "ros", "--out", "{out}/ros.yaml"),
        ("camera",),
        options={"--to": ("bogus",), "--alpha": ("nan", "2")},
    ),
    "import": Spec(
        ("import", "{camera}", "--out", "{out}/c.yaml"),
        ("camera",),
        options={
            "--from": ("bogus",),
            "--image-size": ("0x0", "-1x5", "nanxnan", "100000000x100000000"),
            "--camera-index": ("-1", "nan"),
        },
    ),
    "hdr": Spec(
        ("hdr", *BRACKET, "--times", "{times}", "--response", "{response}", "--out", "{out}/s.hdr", "--json"),
        ("bracket0", "times", "response"),
        multi=("bracket0",),
        options={
            "--weighting": ("bogus",),
            "--saturation": ("nan", "-1", "0", "inf"),
            "--black": ("nan", "-1", "inf"),
            "--ghost": ("nan", "inf", "0", "-1"),
        },
    ),
    "response": Spec(
        ("response", *BRACKET, "--times", "{times}", "--method", "mitsunaga", "--out", "{out}/r.json", "--json"),
        ("bracket0", "times"),
        multi=("bracket0",),
        options={
            "--method": ("bogus",),
            "--saturation": ("nan", "-1", "inf"),
            "--black": ("nan", "-1", "300"),
            "--exclude-colour": ("bogus", "nan,0,0", "1,2", "1,2,300"),
            "--samples": ("0", "-1", "nan", "1e12"),
            "--smoothness": ("nan", "-1", "inf", "abc"),
            "--bit-depth": ("0", "64", "nan"),
        },
    ),
    "lens-dof": Spec(
        ("lens", "dof", "--from", "{photo}", "--json"),
        ("photo",),
        options={
            "-f": ("0mm", "nanmm"),
            "--sensor": ("nosuch", "0x24mm", "nanx24mm"),
            "--camera": ("No Such Body 9",),
            "-N": ("0", "-1", "nan", "inf"),
            "--coc": ("0mm", "-1mm", "1e400mm"),
            "-s": ("0m", "-3m", "inf"),
        },
    ),
    "lens-info": Spec(
        ("lens", "info", "{photo2}", "{photo}", "--json"),
        ("photo",),
        batch=("photo",),
        multi=("photo",),
        options={
            "--camera": ("No Such Body 9",),
            "--sensor": ("nosuch", "-36x24mm"),
            "--wavelength": ("0nm", "-1nm"),
            "--focus": ("0m", "-1m"),
            "--pixel-pitch": ("0um", "-1um"),
            "--coc": ("0mm",),
        },
    ),
    "lens-airy": Spec(
        ("lens", "airy", "-N", "8", "--json"),
        (),
        options={
            "--from": ("{out}/none.jpg", "{camera}", "{out}"),
            "--pixel-pitch": ("0um", "-1um", "1e400um"),
            "--wavelength": ("0nm", "-550nm"),
            "-N": ("0", "nan"),
        },
    ),
    "lens-blur": Spec(
        ("lens", "blur", "-f", "50mm", "-N", "8", "--focus", "3m", "--object", "2m", "--json"),
        (),
        options={
            "-f": ("0mm", "nanmm"),
            "-N": ("0", "nan"),
            "--from": ("{out}/none.jpg", "{camera}", "{out}"),
            "--pixel-pitch": ("0um",),
            "--object": ("0m", "-2m"),
            "--focus": ("0m", "nanm"),
        },
    ),
    "lens-ev": Spec(
        ("lens", "ev", "-N", "8", "-t", "1/250", "--json"),
        (),
        options={
            "-N": ("0", "nan"),
            "--from": ("{out}/none.jpg", "{camera}", "{out}"),
            "--iso": ("0", "-100", "nan", "inf"),
            "-t": ("0", "-1", "1/0", "1e400"),
        },
    ),
    "lens-sharpest": Spec(
        ("lens", "sharpest", "-f", "50mm", "--near", "1m", "--far", "inf", "--json"),
        (),
        options={
            "-f": ("0mm",),
            "--wavelength": ("0nm", "nannm"),
            "--coc": ("0mm", "-1mm"),
            "--from": ("{out}/none.jpg", "{camera}", "{out}"),
            "--near": ("0m", "-1m"),
            "--far": ("0m", "-1m", "0.5m"),
        },
    ),
    "lens-vanishing": Spec(
        ("lens", "vanishing", "-f", "50mm", "--direction", "1,0,1", "--json"),
        (),
        options={
            "-f": ("0mm", "nanmm"),
            "--from": ("{out}/none.jpg", "{camera}", "{out}"),
            "--direction": ("nan,0,1", "0,0,0", "1,0,0", "inf,0,1"),
        },
    ),
    "lens-scheimpflug": Spec(
        ("lens", "scheimpflug", "-f", "50mm", "--tilt", "3deg", "--focus", "3m", "--json"),
        (),
        options={
            "-f": ("0mm",),
            "--focus": ("0m", "nanm"),
            "--from": ("{out}/none.jpg", "{camera}", "{out}"),
            "--tilt": ("0deg", "90deg", "nandeg", "-3deg"),
        },
    ),
    "lens-two-lens": Spec(
        ("lens", "two-lens", "--f1", "50mm", "--f2", "50mm", "-d", "10mm", "--object", "1m", "--json"),
        (),
        options={
            "--f2": ("0mm", "nanmm"),
            "-d": ("nanmm",),
            "--from": ("{out}/none.jpg", "{camera}", "{out}"),
            "--f1": ("0mm",),
            "--object": ("0m",),
        },
    ),
    "integrate": Spec(
        (
            "photometric",
            "integrate",
            "{normals}",
            "--mask",
            "{mask}",
            "--truth",
            "{height}",
            "--out",
            "{out}/z.npy",
            "--json",
        ),
        ("normals", "mask", "height"),
        options={"--method": ("bogus",), "--spacing": ("0", "nan", "inf", "-1", "0mm", "nanmm")},
    ),
    "integrate-K": Spec(
        ("photometric", "integrate", "{normals}", "--intrinsics", "{K}", "--out", "{out}/z.npy", "--json"), ("K",)
    ),
    "render": Spec(
        (
            "photometric",
            "render",
            "--light",
            "0,0,1",
            "--lights",
            "{lights}",
            "--size",
            "16",
            "--out",
            "{out}/r",
            "--json",
        ),
        ("lights",),
        options={
            "--scene": ("bogus", "heightmap:{out}/none.npy", "heightmap:{camera}", "heightmap:{normals}"),
            "--reflectance": ("bogus",),
            "--intensity": ("nan", "-1", "inf"),
            "--size": ("0", "-1", "nan", "100000"),
            "--light": ("nan,0,1", "0,0,0", "inf,0,1"),
            "--peak": ("0", "nan"),
            "--albedo": ("nan", "-1", "0,0"),
            "--param": ("sigma=nandeg",),
        },
    ),
    "sfs": Spec(
        ("photometric", "sfs", "{grey}", "--light", "0,0.2,1", "--iterations", "10", "--out", "{out}/s", "--json"),
        ("grey",),
        options={
            "--method": ("bogus",),
            "--reflectance": ("bogus",),
            "--param": ("bogus=1", "sigma=nandeg"),
            "--mask": ("{out}/none.png", "{camera}", "{mask}"),
            "--light": ("0,0,-1", "nan,0,1", "0,0,0"),
            "--lambda": ("0", "nan", "-1"),
            "--iterations": ("0", "-5"),
            "--albedo": ("0", "nan", "-1"),
        },
    ),
    "stereo": Spec(
        (
            "photometric",
            "stereo",
            "{diligent}",
            "--lights",
            "{lights}",
            "--intensities",
            "{intensities}",
            "--mask",
            "{mask}",
            "--truth",
            "{normals}",
            "--out",
            "{out}/ps",
            "--json",
        ),
        ("lights", "intensities", "mask", "normals"),
        options={
            "--chrome-sphere": ("{out}/none", "{views}"),
            "--calibration-sphere": ("{out}/none", "{views}"),
            "--method": ("bogus",),
            "--chrome-threshold": ("0", "nan", "-1"),
            "--chrome-circle": ("nan,1,1", "1,1,0"),
        },
    ),
    "stereo-files": Spec(
        (
            "photometric",
            "stereo",
            "{stereo0}",
            *(f"{{diligent}}/{i:03d}.png" for i in range(2, 13)),
            "--lights",
            "{lights}",
            "--out",
            "{out}/ps",
            "--json",
        ),
        ("stereo0",),
        multi=("stereo0",),
    ),
    "stereo-K": Spec(
        ("photometric", "stereo", "{diligent}", "--depth", "--intrinsics", "{K}", "--out", "{out}/ps", "--json"), ("K",)
    ),
    "raw-info": Spec(("raw", "info", "{dng}", "--json"), ("dng",)),
    "rectify": Spec(
        ("rectify", "--rig", "{rig}", "--out", "{out}/r", "{left}", "{right}", "--json"),
        ("rig", "left"),
        options={"--alpha": ("nan", "-1", "2"), "--pair": ("left,left", "left", "a,b")},
    ),
    "rig": Spec(
        ("rig", "--camera", "{left}", "--camera", "{right}", "--board", "{board}", "--out", "{out}/rig.yaml"),
        ("board",),
        run_valid=False,
    ),
    "undistort": Spec(
        ("undistort", "{image2}", "{image}", "--camera", "{camera}", "--out", "{out}/u", "--workers", "1", "--json"),
        ("image", "camera"),
        batch=("image",),
        multi=("image",),
        options={
            "--dask": ("bogus",),
            "--interpolation": ("bogus",),
            "--alpha": ("nan", "2", "-1"),
            "--ext": ("/../../x.png", ".exe"),
            "--workers": ("0",),
        },
    ),
    "vignetting": Spec(
        ("vignetting", "{flat}", "--camera", "{flat_camera}", "--out", "{out}/v.json", "--json"),
        ("flat", "flat_camera"),
        multi=("flat",),
        options={
            "--demosaic": ("bogus",),
            "--dark": ("{out}/none.tif", "{camera}"),
            "--merge": ("{out}/none.json", "{camera}"),
            "--max-residual": ("nan",),
            "--f-number": ("0", "-1", "nan"),
            "--centre": ("nan,1", "1e9,1e9", "a,b"),
            "--focal": ("0mm", "-1mm"),
            "--distance": ("0m", "nanm"),
        },
    ),
    "plan": Spec(
        ("plan", "--board", "{board}", "--camera", "{camera}", "--views", "1", "--json"),
        ("board", "camera"),
        options={
            "--corners": ("{out}/none.json", "{camera}"),
            "--poses": ("{out}/none.json", "{camera}"),
            "--video": ("{out}/none.mp4", "{image}"),
            "--recipe": ("bogus", "0@0.5m", "4@-1m", "4@nanm:30deg"),
            "--max-distance": ("0m", "-1m", "nanm"),
            "--model": ("bogus",),
            "--views": ("0", "-1", "nan"),
            "--margin": ("-1", "nan"),
            "--noise": ("0", "nan"),
            "--max-tilt": ("nandeg",),
            "--min-distance": ("0m", "-1m"),
            "--fx": ("0", "nan"),
        },
    ),
    "plan-from": Spec(
        ("plan", "--board", "chessboard:9x6:25mm", "--from", "{views}", "--no-cache", "--views", "1", "--json"),
        ("views",),
        multi=("views",),
    ),
    "endtoend": Spec(
        ("endtoend", "{out}/missing", "--out", "{out}/e"),
        (),
        run_valid=False,
        options={"--render": ("0x0", "-1x5", "100000x100000", "axb")},
    ),
    "demo": Spec(
        ("demo", "--only", "lens", "--workdir", "{out}/demo", "--json"), (), options={"--only": ("nonexistent",)}
    ),
    "lens-hyperfocal": Spec(
        ("lens", "hyperfocal", "-f", "50mm", "-N", "8", "--json"),
        (),
        options={
            "-f": ("0mm", "-50mm", "nanmm"),
            "-N": ("0", "nan", "-1"),
            "--coc": ("0mm", "-1mm"),
            "--sensor": ("nosuch", "0x0mm"),
            "--camera": ("No Such Body 9",),
            "--from": ("{out}/none.jpg", "{camera}", "{out}"),
        },
    ),
    "lens-thin": Spec(
        ("lens", "thin", "-f", "50mm", "--object", "1m", "--json"),
        (),
        options={
            "-f": ("0mm", "nanmm", "infmm"),
            "--object": ("0m", "nanm"),
            "--from": ("{out}/none.jpg", "{camera}", "{out}"),
        },
    ),
    "lens-thin-image": Spec(
        ("lens", "thin", "-f", "50mm", "--image", "60mm", "--json"), (), options={"--image": ("0mm", "nanmm")}
    ),
    "lens-fov": Spec(
        ("lens", "fov", "-f", "50mm", "--sensor", "full-frame", "--json"),
        (),
        options={
            "-f": ("0mm", "nanmm"),
            "--sensor": ("nosuch", "0x24mm", "-36x24mm", "nanx24mm"),
            "--focus": ("0m", "-1m", "nanm"),
            "--camera": ("No Such Body 9",),
            "--from": ("{out}/none.jpg", "{camera}", "{out}"),
        },
    ),
    "lens-pinhole": Spec(
        ("lens", "pinhole", "-f", "50mm", "--json"),
        (),
        options={
            "-f": ("0mm", "nanmm"),
            "--wavelength": ("0nm", "-550nm", "nannm"),
            "--rule": ("bogus",),
            "--from": ("{out}/none.jpg", "{camera}", "{out}"),
        },
    ),
    "lens-sensors": Spec(("lens", "sensors", "--json"), ()),
    "sfs-truth": Spec(
        ("photometric", "sfs", "{grey}", "--light", "0,0.2,1", "--iterations", "10", "--mask", "{grey_mask}",
         "--truth", "{grey_normals}", "--truth-height", "{grey_height}", "--out", "{out}/s", "--json"),
        ("grey_mask", "grey_normals", "grey_height"),
    ),
    "plan-sensor": Spec(
        (
            "plan",
            "--board",
            "chessboard:9x6:25mm",
            "--sensor",
            "full-frame",
            "--focal",
            "50mm",
            "--image-size",
            "640x480",
            "--views",
            "1",
            "--json",
        ),
        (),
        options={
            "--sensor": ("nosuch", "0x24mm", "nanx24mm"),
            "--focal": ("0mm", "-1mm", "nanmm"),
            "--image-size": ("0x0", "-1x5", "nanxnan", "100000x100000", "axb"),
            "--f-number": ("0", "-1", "nan"),
            "--focus": ("0m", "-1m", "nanm"),
            "--coc": ("0mm", "-1mm"),
        },
    ),
    "rig-sample": Spec(
        (
            "rig",
            "--camera",
            "{rig_cam0}",
            "--camera",
            "{rig_cam1}",
            "--board",
            "chessboard:9x6:25mm",
            "--workers",
            "1",
            "--out",
            "{out}/rig.yaml",
        ),
        (),
        run_valid=True,
        options={
            "--workers": ("0", "nan", "-1"),
            "--model": ("bogus",),
            "--reference": ("nosuch", "9"),
            "--match": ("bogus",),
            "--uncertainty": ("bogus",),
        },
    ),
}

#: (spec, slot, variant) that are valid input, with why: the run must then succeed.
ACCEPTED: dict[tuple[str, str, str], str] = {
    ("undistort", "image", "zero"): "a black frame is a real image: undistorted to a black frame",
    ("rectify", "left", "zero"): "a black frame is a real image: rectified to a black frame",
    ("correct", "tiff16", "zero"): "a linear frame of zeros is a dark capture: corrected to zeros",
    ("correct", "tiff16", "negative"): "linear values below black are values (noise after a dark subtraction)",
    ("integrate", "height", "zero"): "a flat surface is a valid ground truth",
    ("integrate", "height", "negative"): "heights below zero are heights",
    ("sfs-truth", "grey_height", "zero"): "a flat surface is a valid ground truth",
    ("sfs-truth", "grey_height", "negative"): "heights below zero are heights",
    ("stereo", "lights", "negative"): "a light from the other side is a direction",
    ("render", "lights", "negative"): "a light from the other side is a direction (attached shadows)",
    ("render", "lights", "wrong-count"): "render takes any number of lights",
    ("lens-dof", "photo", "truncated"): "the calculators read only the EXIF block, whole in the first half",
    ("lens-info", "photo", "truncated"): "lens info reads only the EXIF block, whole in the first half",
    ("lens-info", "photo", "zero"): "a black photo has EXIF like any other",
}


def _subst(argv: tuple[str, ...], files: dict[str, Path], out: Path) -> list[str]:
    args = []
    for a in argv:
        a = a.replace("{out}", str(out))
        for k, p in files.items():
            a = a.replace("{" + k + "}", str(p))
        args.append(a)
    return args


def _run(run_cli, args: list[str], roots: list[Path]) -> tuple[int, str, str]:
    before = C.digest_tree(*roots)
    code, out, err = run_cli(*args)
    after = C.digest_tree(*roots)
    changed = [k for k, v in before.items() if after.get(k) != v]
    appeared = [k for k in after if k not in before and ".camoptics-corners" not in k]
    assert not changed, f"inputs modified by {' '.join(args)}: {changed}"
    assert not appeared, f"files written among the inputs by {' '.join(args)}: {appeared}"
    assert code != 70 and "Traceback" not in err and "internal error" not in err, err
    return code, out, err


def _roots(good: dict[str, Path], *more: Path) -> list[Path]:
    return [good["image"].parent, *more]


def _cases() -> list[tuple[str, str, str]]:
    out = []
    for name, spec in SPECS.items():
        for slot in spec.slots:
            whats = [w for w in (*C.VARIANTS, *C.EXTRA.get(slot, ())) if C.has_variant(slot, w)]
            for what in (*whats, *(("duplicate",) if slot in spec.multi else ())):
                out.append((name, slot, what))
    return out


@pytest.mark.parametrize("name", [n for n, s in SPECS.items() if s.run_valid])
def test_valid_invocation_succeeds(name, good, tmp_path, run_cli):
    code, _, err = _run(run_cli, _subst(SPECS[name].argv, good, tmp_path), _roots(good))
    assert code == 0, err


@pytest.mark.parametrize(("name", "slot", "what"), _cases())
def test_bad_input_is_refused_by_name(name, slot, what, good, tmp_path, run_cli):
    spec = SPECS[name]
    files = dict(good)
    src = good[slot]
    bad_dir = tmp_path / "bad"
    if what == "duplicate":
        bad = bad_dir / f"copy_{src.name}"
        bad_dir.mkdir()
        (shutil.copytree if src.is_dir() else shutil.copy)(src, bad)
    else:
        bad = C.variant(slot, what, src, bad_dir)
        assert bad is not None
    files[slot] = bad
    argv = list(spec.argv)
    if what == "duplicate":  # the same content twice: a copy beside the original
        i = next(i for i, a in enumerate(argv) if a == "{" + slot + "}")
        files[slot] = src
        # after the original: as another positional, or the option repeated (--from A --from B)
        argv[i + 1 : i + 1] = [argv[i - 1], str(bad)] if argv[i - 1].startswith("--") else [str(bad)]
    code, _, err = _run(run_cli, _subst(tuple(argv), files, tmp_path / "out"), _roots(good, bad_dir))
    if what == "duplicate":
        # done once, the copy named as dropped (exit 0), or refused with the reason (exit 2)
        assert code in (0, 2), err
        if code == 0:
            assert "duplicate" in err and (bad.name in err or str(bad) in err), err
        else:
            assert err.startswith("camoptics: error:") and "same" in err, err
        return
    if (name, slot, what) in ACCEPTED:
        assert code == 0, f"{ACCEPTED[name, slot, what]}: {err}"
        return
    want = 1 if slot in spec.batch else 2
    assert code == want, f"{' '.join(_subst(tuple(argv), files, tmp_path / 'out'))}\n{err}"
    lines = [ln for ln in err.splitlines() if ln.startswith("camoptics: error:")]
    assert lines, err
    assert any(bad.name in ln or str(bad) in ln for ln in lines), f"the error does not name {bad.name}: {err}"


def _option_cases() -> list[tuple[str, str, str]]:
    return [(n, opt, v) for n, s in SPECS.items() for opt, vals in s.options.items() for v in vals]


@pytest.mark.parametrize(("name", "option", "value"), _option_cases())
def test_bad_option_value_is_refused_by_name(name, option, value, good, tmp_path, run_cli):
    spec = SPECS[name]
    argv = list(_subst(spec.argv, good, tmp_path / "out"))
    (value,) = _subst((value,), good, tmp_path / "out")  # "{camera}": a corpus file as the value
    if option in argv:  # replace the valid value
        argv[argv.index(option) + 1] = value
    else:
        argv += [option, value]
    code, out, err = _run(run_cli, argv, _roots(good))
    assert code == 2, f"{' '.join(argv)}\n{out}\n{err}"
    lines = [ln for ln in err.splitlines() if ln.startswith("camoptics: error:")]
    assert len(lines) == 1, err


#: Options that take a value but get no bad value here, with why (outputs: tests/test_outputs_policy.py).
UNCHECKED: dict[str, str] = {
    "--out": "an output path: the output-path policy (tests/test_outputs_policy.py)",
    "--plot": "an output path: the output-path policy",
    "--report": "an output path: the output-path policy",
    "--preview": "an output path: the output-path policy",
    "--workdir": "an output folder: the output-path policy",
    "--kalibr": "an output path: the output-path policy",
    "--ros": "an output path: the output-path policy",
    "--colmap": "an output path: the output-path policy",
    "--camera-name": "free text written into the file (any name is a name)",
    "--name": "free text: the camera names written into the rig file",
    "--lens": "a Lensfun lens name: an unknown one is a warning, the calculation does not use it",
    "--lensfun-camera": "a Lensfun name: an unknown one is refused with the closest names (tests/radiometry)",
    "--lensfun-lens": "a Lensfun name: an unknown one is refused with the closest names (tests/radiometry)",
    "--camera-index": "checked in import's spec",
}


def _leaf_commands():
    import click

    from camoptics import cli

    cli._register()

    def walk(cmd, path):
        if isinstance(cmd, click.Group):
            for n, c in cmd.commands.items():
                yield from walk(c, (*path, n))
        else:
            yield path, cmd

    return list(walk(cli.cli, ()))


def _spec_command(spec: Spec) -> tuple[str, ...]:
    groups = {"lens", "photometric", "raw"}
    return tuple(spec.argv[:2]) if spec.argv[0] in groups else spec.argv[:1]


def test_every_command_and_option_is_in_the_suite():
    """Every command of the CLI has a spec, and every option that takes a value is given a bad one
    (or a file slot), unless :data:`UNCHECKED` says why not; click's choices refuse any other word
    themselves, and one bad choice per command that has some shows how (one line, exit 2)."""
    import click

    seen: dict[tuple[str, ...], set[str]] = {}
    for spec in SPECS.values():
        names = seen.setdefault(_spec_command(spec), set())
        names.update(spec.options)
        names.update(a for a, b in zip(spec.argv, spec.argv[1:], strict=False) if a.startswith("-") and "{" in b)
    missing = []
    for path, cmd in _leaf_commands():
        if path not in seen:
            missing.append(" ".join(path))
            continue
        choices_seen = False
        for p in cmd.params:
            if not isinstance(p, click.Option) or p.is_flag or p.name in ("as_json", "json"):
                continue
            names = {*p.opts, *p.secondary_opts}
            if "--max-pixels" in names or names & set(UNCHECKED):
                continue
            if names & seen[path]:
                choices_seen |= isinstance(p.type, click.Choice)
                continue
            if isinstance(p.type, click.Choice):
                continue
            missing.append(f"{' '.join(path)} {p.opts[-1]}")
        has_choice = any(isinstance(p.type, click.Choice) for p in cmd.params if isinstance(p, click.Option))
        if has_choice and not choices_seen:
            missing.append(f"{' '.join(path)}: no bad choice")
    assert not missing, f"not in the bad-input suite: {missing}"
