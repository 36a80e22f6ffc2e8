"""Resource limits, substitutions and the error boundary (issue 14): each acceptance line, measured.

- a DNG whose ImageWidth says 593653 instead of its real width is refused from its header, both
  a DNG written here and a 3-byte patch of ../shared/data's Blackmagic.dng: ``camoptics raw
  info`` and ``camoptics correct`` run as a user runs them (a fresh process) peak under 200 MB of
  resident memory (the process's high-water mark, children included) and use under 1 s of CPU,
  interpreter start and imports included (CPU time, not a wall clock: it does not grow with the
  machine's load; the issue measured 23 s and 5.1 GB);
- the pixel limit holds for every reader, ``--max-pixels`` raises it for one run only, and
  batch workers (processes) run under the caller's limit;
- a 439-byte YAML alias bomb is refused by every YAML reader, and a fresh ``camoptics`` process
  meeting it in a camera, board or rig file stays under the same 1 s of CPU and 200 MB;
- workers are chosen from free memory as well as CPUs;
- no import changes the process environment;
- a raw file given to an image command is refused with the reason, never read as its preview;
- the error boundary: bad input one line, exit 2; a bug a traceback with "this is a bug", exit
  70; results on stdout; a bare ``camoptics`` prints its help.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from camoptics.core.limits import DEFAULT_MAX_PIXELS, PixelLimitError, max_pixels, pixel_limit
from tests.badinput import corpus as C  # noqa: N812
from tests.conftest import shared_path

#: Peak memory while refusing the corrupt DNG or the alias bomb (issue 14: 200 MB): tracemalloc's
#: peak in-process, the peak resident set of a fresh ``camoptics`` process (:func:`_measured_cli`).
MEMORY_BOUND = 200 * 2**20
#: CPU seconds (user + system) of a whole ``camoptics`` process that refuses one of them (issue
#: 14: "under 1 s"); the interpreter's start and the imports are inside it.
CPU_BOUND = 1.0


def _peak(fn):
    tracemalloc.start()
    try:
        fn()
    finally:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    return peak


#: Run in the measured process: the CLI, then its own peak resident set and CPU time, children
#: included, written to the file named by $CAMOPTICS_MEASURE.
_MEASURE = """
import atexit, json, os, resource, sys
def _report():
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    with open("/proc/self/status") as fh:
        hwm = next(int(line.split()[1]) for line in fh if line.startswith("VmHWM:"))
    cpu = me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime
    with open(os.environ["CAMOPTICS_MEASURE"], "w") as fh:
        json.dump({"kib": max(hwm, kids.ru_maxrss), "cpu": cpu}, fh)
atexit.register(_report)
from camoptics.cli import main
main(sys.argv[1:])
"""


def _measured_cli(tmp_path: Path, *args: object) -> tuple[int, str, float, int]:
    """Run the ``camoptics`` CLI with ARGS in a fresh interpreter, as a user does; (exit status,
    stderr, CPU seconds, peak resident bytes) of that process and its children.

    The peak is the process's own high-water mark (``VmHWM``, from its exec on) and its children's
    ``ru_maxrss``, both read inside it: the ``ru_maxrss`` that ``wait4`` gives the test would
    include the pytest process it was forked from (Linux keeps the high-water mark across exec).
    """
    if not Path("/proc/self/status").exists():
        pytest.skip("needs Linux /proc/self/status (VmHWM) to measure the peak memory")
    report = tmp_path / "measure.json"
    res = subprocess.run([sys.executable, "-c", _MEASURE, *map(str, args)], capture_output=True, text=True,
                         timeout=120, env={**os.environ, "CAMOPTICS_MEASURE": str(report)})  # fmt: skip
    m = json.loads(report.read_text())
    return res.returncode, res.stderr, m["cpu"], m["kib"] * 1024


def _readers_refuse_wide_dng(path: Path) -> None:
    from camoptics.radiometry.raw import decode_raw, read_raw_info

    for fn in (read_raw_info, decode_raw):
        with pytest.raises(PixelLimitError, match="593653 x"):
            fn(path)


def _refused_lightly(tmp_path: Path, *args: object) -> str:
    code, err, cpu, rss = _measured_cli(tmp_path, *args)
    assert code == 2 and "593653 x" in err and "--max-pixels" in err, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert rss < MEMORY_BOUND, f"{args[0]}: peak RSS {rss / 2**20:.0f} MB"
    assert cpu < CPU_BOUND, f"{args[0]}: {cpu:.2f} s of CPU"
    return err


def test_a_dng_claiming_593653_px_width_is_refused_from_its_header(tmp_path):
    # a real DNG (44 x 2200, RGGB) whose IFD-0 ImageWidth is patched: 3 bytes, as in the issue;
    # 593653 x 2200 px = 1306 Mpx, over the default limit
    src = C.write_dng(tmp_path / "ok.dng", np.random.default_rng(0).integers(300, 4000, (2200, 44)))
    wide = C.patch_image_width(src, tmp_path / "wide.dng", 593653)
    assert sum(a != b for a, b in zip(src.read_bytes(), wide.read_bytes(), strict=True)) == 3
    _readers_refuse_wide_dng(wide)
    assert _peak(lambda: _readers_refuse_wide_dng(wide)) < MEMORY_BOUND
    _refused_lightly(tmp_path, "raw", "info", wide)
    _refused_lightly(tmp_path, "correct", wide, "--out", tmp_path / "out", "--workers", "1")
    assert not list((tmp_path / "out").glob("*.tif"))  # no image written (the records folder may be)


@pytest.mark.shared_data
def test_blackmagic_dng_with_width_593653_is_refused_with_little_memory(tmp_path):
    # the file: 23 s and 5.1 GB in raw info, 48 s, 8.3 GB and a 3.9 GB TIFF in correct
    src = shared_path("raw", "blackmagic_pocket4k_dng", "Blackmagic.dng")
    wide = C.patch_image_width(src, tmp_path / "Blackmagic.dng", 593653)
    assert sum(a != b for a, b in zip(src.read_bytes(), wide.read_bytes(), strict=True)) == 3
    _readers_refuse_wide_dng(wide)
    _refused_lightly(tmp_path, "raw", "info", wide)
    err = _refused_lightly(tmp_path, "correct", wide, "--out", tmp_path / "out", "--workers", "1")
    assert "exceeds the limit" in err and not list((tmp_path / "out").glob("*.tif"))


def test_every_image_reader_checks_the_header_before_decoding(tmp_path):
    from camoptics.calibration.detect import read_grey
    from camoptics.core.io import read_image, read_npy

    big_png = C._png(tmp_path / "blank.png", 30000, 30000, rows=2)  # 900 Mpx said, 2 rows stored
    big_tif = C.patch_image_width(C.write_dng(tmp_path / "t.tif", np.zeros((8, 8))), tmp_path / "big.tif", 10**7)
    import cv2

    big_jpg = tmp_path / "big.jpg"  # a 16 x 16 JPEG whose SOF0 says 60000 x 60000
    _, enc = cv2.imencode(".jpg", np.zeros((16, 16), np.uint8))
    data = bytearray(enc.tobytes())
    sof = data.index(b"\xff\xc0")
    data[sof + 5 : sof + 9] = (60000).to_bytes(2, "big") * 2
    big_jpg.write_bytes(bytes(data))
    npy = tmp_path / "big.npy"
    with open(npy, "wb") as fh:
        np.lib.format.write_array_header_1_0(fh, {"descr": "<f4", "fortran_order": False, "shape": (10**5, 10**5)})

    def refuse_all():
        for fn, p in ((read_image, big_png), (read_grey, big_png), (read_image, big_jpg), (read_grey, big_jpg),
                      (read_npy, npy)):  # fmt: skip
            with pytest.raises(PixelLimitError):
                fn(p)
        with pytest.raises(ValueError, match=r"raw file|exceeds"):  # a DNG named .tif: raw, refused either way
            read_image(big_tif)

    assert _peak(refuse_all) < MEMORY_BOUND


def test_camera_rig_board_and_render_sizes_are_capped(tmp_path, run_cli):
    cam = tmp_path / "camera.yaml"
    cam.write_text(C._camera_yaml(100_000, 100_000))
    for args in (("export", cam, "--to", "json", "--out", tmp_path / "c.json"),
                 ("board", "chessboard:9x6:25mm", "--out", tmp_path / "b.png", "--dpi", "1e6"),
                 ("photometric", "render", "--light", "0,0,1", "--size", "20000", "--out", tmp_path / "r"),
                 ("endtoend", tmp_path / "e", "--render", "100000x100000", "--out", tmp_path / "eo")):  # fmt: skip
        code, _, err = run_cli(*args)
        assert code == 2 and "exceeds the limit" in err and "--max-pixels" in err, (args, err)
    code, _, err = run_cli("board", "chessboard:100000x100000:1mm", "--out", tmp_path / "b.png")
    assert code == 2 and "at most 1000" in err


def test_max_pixels_raises_the_limit_for_one_run_only(tmp_path, run_cli):
    import cv2

    img = tmp_path / "img.png"
    cv2.imwrite(str(img), np.zeros((40, 50), np.uint8))
    cam = tmp_path / "camera.yaml"
    cam.write_text(C._camera_yaml(50, 40))
    args = ("undistort", img, "--camera", cam, "--workers", "1")
    code, _, err = run_cli("--max-pixels", "1000", *args, "--out", tmp_path / "a")
    assert code == 2 and "2,000 px exceeds the limit of 1,000 px" in err  # the camera file's size
    code, _, err = run_cli(*args, "--max-pixels", "1k", "--out", tmp_path / "b")  # after the command too
    assert code == 2 and "exceeds the limit" in err
    assert max_pixels() == DEFAULT_MAX_PIXELS  # the run's limit ended with it
    code, _, err = run_cli(*args, "--max-pixels", "2000", "--out", tmp_path / "c")
    assert code == 0, err
    code, _, err = run_cli(*args, "--max-pixels", "nan", "--out", tmp_path / "d")
    assert code == 2 and "--max-pixels" in err


def _limit_in_worker(_item):
    return max_pixels()


def test_batch_workers_run_under_the_callers_limit():
    from camoptics.core.batch import run_batch

    with pixel_limit(12345):
        results = run_batch(_limit_in_worker, [1, 2, 3], workers=2, progress=False)
    assert [r.value for r in results] == [12345] * 3


ALIAS_BOMB_439 = C.ALIAS_BOMB + "j: &j [*i,*i,*i,*i,*i,*i,*i,*i,*i]\ncamera_name: cam\nimage_width: 640\n"


def test_a_439_byte_alias_bomb_is_refused_by_every_yaml_reader(tmp_path):
    from camoptics.calibration.formats import load_camera, read_camera_file
    from camoptics.calibration.formats.rig import load_rig
    from camoptics.calibration.targets import parse_board
    from camoptics.core.io import load_yaml

    text = ALIAS_BOMB_439 + "#" * (439 - len(ALIAS_BOMB_439))  # the size, padded by a comment
    assert len(text.encode()) == 439
    ros = tmp_path / "ros.yaml"
    ros.write_text(text + "\ndistortion_model: plumb_bob\n")
    kalibr = tmp_path / "camchain.yaml"
    kalibr.write_text(text + "\ncam0:\n  bomb: *j\n")
    board = tmp_path / "board.yaml"
    board.write_text(text)
    opencv = tmp_path / "camera.yaml"  # %YAML: cv2.FileStorage reads it, and expands no alias
    opencv.write_text("%YAML:1.0\n---\n" + text)

    def refuse_all():
        with pytest.raises(ValueError, match="alias"):
            load_yaml(text, source="bomb")
        for reader, p in ((load_camera, ros), (read_camera_file, kalibr), (parse_board, board), (load_rig, kalibr)):
            with pytest.raises(ValueError, match="alias bomb"):
                reader(p)
        with pytest.raises(ValueError):  # FileStorage parses it without expanding: no camera in it
            load_camera(opencv)

    assert _peak(refuse_all) < MEMORY_BOUND
    # and as a user meets it: a fresh process, under 1 s of CPU and 200 MB (the issue: 47 s, 3 GB)
    for args in (("export", ros, "--to", "json", "--out", tmp_path / "c.json"),
                 ("board", board, "--out", tmp_path / "b.png"),
                 ("rectify", "--rig", kalibr, "--out", tmp_path / "r", board)):  # fmt: skip
        code, err, cpu, rss = _measured_cli(tmp_path, *args)
        assert code == 2 and "alias" in err and err.count("\n") == 1, (args[0], err)
        assert rss < MEMORY_BOUND and cpu < CPU_BOUND, (args[0], rss / 2**20, cpu)


def test_workers_are_chosen_from_free_memory_as_well_as_cpus(tmp_path, monkeypatch):
    from camoptics.core import batch, limits
    from camoptics.radiometry.pipeline import BYTES_PER_PIXEL, memory_per_item

    big = C._png(tmp_path / "100mp.png", 12247, 8165, rows=1)  # a 100-MP image's header
    per_item = memory_per_item([big])
    assert per_item == BYTES_PER_PIXEL * 12247 * 8165  # ~8 GB, the 7.6 GB measured
    monkeypatch.setattr(batch, "default_workers", lambda: 8)
    monkeypatch.setattr(limits, "available_memory", lambda: 16 * 2**30)
    assert batch.choose_workers(None, per_item) == 1  # not 8 workers of 8 GB in 16 GB
    assert batch.choose_workers(None, per_item / 100) == 8  # small images: every CPU
    assert batch.choose_workers(None, None) == 8
    assert limits.workers_for_memory(8, per_item, available=64 * 2**30) == 6
    assert batch.choose_workers(3, per_item) == 3  # an explicit --workers is kept (with a warning)
    with pytest.raises(ValueError, match="--workers"):
        batch.choose_workers(0)


def test_no_import_changes_the_process_environment():
    code = (
        "import os, pkgutil, importlib; before = dict(os.environ); import camoptics\n"
        "for m in pkgutil.walk_packages(camoptics.__path__, 'camoptics.'):\n"
        "    if not m.name.endswith('__main__'): importlib.import_module(m.name)\n"
        "import rawpy\n"
        "changed = {k for k in set(before) | set(os.environ) if before.get(k) != os.environ.get(k)}\n"
        "assert not changed, changed\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=300)


def test_a_raw_file_given_to_an_image_command_is_refused_not_read_as_its_preview(tmp_path, run_cli):
    from camoptics.core.io import read_image

    dng = C.write_dng(tmp_path / "raw.dng", np.random.default_rng(1).integers(300, 4000, (32, 44)))
    for name in ("raw.dng", "raw.tif", "raw.jpg"):  # by suffix, and by content when renamed
        p = tmp_path / name
        if not p.exists():
            p.write_bytes(dng.read_bytes())
        with pytest.raises(ValueError, match=r"raw file .* embedded preview"):
            read_image(p)
    code, _, err = run_cli("calibrate", tmp_path / "raw.tif", "--board", "chessboard:9x6:25mm", "--no-cache",
                           "--workers", "1")  # fmt: skip
    assert code == 2 and "raw file" in err and "camoptics correct" in err
    code, _, err = run_cli("photometric", "sfs", tmp_path / "raw.dng", "--light", "0,0,1", "--out", tmp_path / "s")
    assert code == 2 and "raw file" in err


def test_the_error_boundary_tells_bad_input_from_bugs(tmp_path, run_cli, monkeypatch):
    code, out, err = run_cli()
    assert code == 0 and "Usage: camoptics" in out and err == ""
    code, out, err = run_cli("export", tmp_path / "none.yaml", "--to", "json", "--out", tmp_path / "x.json")
    assert code == 2 and out == "" and err.startswith("camoptics: error:") and err.count("\n") == 1
    empty = tmp_path / "empty.npy"
    empty.write_bytes(b"")
    code, _, err = run_cli("photometric", "integrate", empty, "--out", tmp_path / "z.npy")
    assert code == 2 and "empty.npy" in err and "aborted" not in err

    import camoptics.optics.focus as focus

    def broken(*a, **k):
        raise TypeError("a slip in our own code")

    monkeypatch.setattr(focus, "depth_of_field", broken)
    code, _, err = run_cli("lens", "dof", "-f", "50mm", "-N", "8", "-s", "3m")
    assert code == 70 and "Traceback" in err and "This is a bug in camoptics" in err


def test_results_go_to_stdout_and_titles_never_wrap_mid_word(run_cli, monkeypatch):
    code, out, err = run_cli("lens", "dof", "-f", "50mm", "-N", "8", "-s", "3m")
    assert code == 0 and "hyperfocal" in out and err == ""
    monkeypatch.setenv("COLUMNS", "30")
    code, out, _ = run_cli("lens", "vanishing", "-f", "50mm", "--direction", "1,0,1")
    words = {w for line in out.splitlines() for w in line.split()}
    assert code == 0 and "vanishing" in words and "point" in words  # not "vanishin" / "g"


def test_batch_exit_status_is_the_same_for_every_batch_command(tmp_path, run_cli):
    import cv2

    good = tmp_path / "good.png"
    cv2.imwrite(str(good), np.zeros((40, 50), np.uint8))
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png")
    cam = tmp_path / "camera.yaml"
    cam.write_text(C._camera_yaml(50, 40))
    tif = tmp_path / "lin.tif"
    import tifffile

    tifffile.imwrite(tif, np.full((40, 50), 1000, np.uint16))
    for cmd, ok, extra in (("undistort", good, ("--camera", cam)), ("correct", tif, ())):
        code, _, err = run_cli(cmd, ok, "--out", tmp_path / f"{cmd}1", "--workers", "1", *extra)
        assert code == 0, err
        code, _, err = run_cli(cmd, ok, bad, "--out", tmp_path / f"{cmd}2", "--workers", "1", *extra)
        assert code == 1 and "bad.png" in err, (cmd, err)  # some failed, named
        code, _, err = run_cli(cmd, bad, "--out", tmp_path / f"{cmd}3", "--workers", "1", *extra)
        assert code == 2 and "bad.png" in err, (cmd, err)  # every item failed


def test_a_black_chrome_sphere_is_one_line(tmp_path, run_cli):
    import cv2

    from camoptics import data as camoptics_data

    sphere = tmp_path / "chrome"
    sphere.mkdir()
    for i in range(12):
        cv2.imwrite(str(sphere / f"chrome.{i}.png"), np.zeros((64, 64), np.uint8))
    cv2.imwrite(str(sphere / "mask.png"), cv2.circle(np.zeros((64, 64), np.uint8), (32, 32), 20, 255, -1))
    folder = Path(camoptics_data.path("photometric_sample"))
    images = sorted(folder.glob("0*.png"))
    code, _, err = run_cli("photometric", "stereo", *images, "--chrome-sphere", sphere, "--out", tmp_path / "ps")
    assert code == 2 and err.count("\n") == 1 and "black" in err, err
