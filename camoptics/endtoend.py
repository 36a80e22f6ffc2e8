"""``camoptics endtoend``: characterise a camera from its captures and measure a surface with it."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from camoptics.cli import JSON_OPTION, DemoStep, emit, guard_outputs


@click.command("endtoend")
@click.argument("folder", required=False, type=click.Path(file_okay=False, path_type=Path))
@click.option("--out", "out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Folder for camera.yaml, response.json, vignetting.json, the corrected images and report.html.")
@click.option("--render", "render_size", default=None, metavar="WxH",
              help="First render a new capture set of this size into FOLDER (e.g. 320x240).")
@click.option("--no-report", is_flag=True, help="Skip the HTML report.")
@JSON_OPTION
@guard_outputs({"out": "--out"}, ["folder"])
def endtoend(folder: Path | None, out: Path, render_size: str | None, no_report: bool, as_json: bool) -> None:
    """Calibrate, fit the response and vignetting, correct, and run photometric stereo.

    FOLDER is a capture set (boards/, flats/, bracket/, photometric/ and truth.json, as written by
    ``python -m camoptics.radiometry.endtoend --write-sample``); default: the bundled sample. Every step is
    printed beside the truth.
    """
    from camoptics import data as camoptics_data
    from camoptics.radiometry.endtoend import CaptureSetConfig, render_capture_set, run_capture_set

    if render_size is not None:
        if folder is None:
            raise ValueError("--render needs a FOLDER to render into")
        try:
            w, h = (int(v) for v in render_size.lower().split("x"))
        except ValueError:
            raise ValueError(f"--render: expected a size like 320x240, got {render_size!r}") from None
        from camoptics.core.limits import check_pixels

        check_pixels(w, h, "--render", hint="a smaller size, or raise the limit with --max-pixels")
        render_capture_set(folder, CaptureSetConfig(image_size=(w, h)))
    src = folder if folder is not None else camoptics_data.path("endtoend_sample")
    if not (Path(src) / "truth.json").is_file():
        raise ValueError(f"expected a capture set with truth.json in {src}, found none")
    summary = run_capture_set(src, out, echo=lambda t: click.echo(t, err=True), report=not no_report)
    emit(summary, as_json=as_json, human=lambda: None)


COMMANDS = [endtoend]


def _demo(workdir: Path, echo: Callable[[str], None]) -> dict[str, Any]:
    from camoptics import data as camoptics_data
    from camoptics.radiometry.endtoend import run_capture_set

    return run_capture_set(camoptics_data.path("endtoend_sample"), workdir, echo=echo)


DEMO_STEPS = [DemoStep(90, "endtoend", "End to end: one camera's captures to a measured surface", _demo)]
