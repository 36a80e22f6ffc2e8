"""The ``camoptics`` entry point: command discovery, the error boundary, and output.

Conventions every command follows (docs/conventions.md):

- Results go to stdout: the table of a command, or with ``--json`` exactly one JSON object (SI
  units, the unit in the key). Progress bars, logs and warnings go to stderr, so
  ``camoptics lens dof ... > dof.txt`` keeps the result.
- One error boundary (:class:`_Group`): an error caused by bad input (a file, a value, too little
  memory; :func:`camoptics.core.errors.is_input_error` says which) becomes one line
  ``camoptics: error: ...`` on stderr and exit status 2. Anything else is a bug in camoptics: its
  traceback, a line saying so, and exit status 70. Readers mark what they parse
  (:func:`camoptics.core.errors.reading`), so a malformed file is an input error whatever its
  parser raised.
- Exit status of every command: 0 all done, 1 some items of a batch failed (named),
  2 bad usage, bad input, or every item failed (:func:`batch_exit`); 70 a bug.
- ``--max-pixels N`` (before or after the command) raises the pixel-count limit every reader
  checks before decoding (:mod:`camoptics.core.limits`).

Command modules import the libraries inside their command functions, so ``camoptics --help``
stays fast (OpenCV is not imported to print help).
"""

from __future__ import annotations

import functools
import glob
import importlib
import json
import os
import pkgutil
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import click

import camoptics
from camoptics.core.io import to_jsonable

__all__ = [
    "ANGLE",
    "COUNT",
    "DASK_OPTION",
    "DISTANCE",
    "JSON_OPTION",
    "LENGTH",
    "POSITIVE",
    "POSITIVE_LENGTH",
    "TIME",
    "UNIT_INTERVAL",
    "WORKERS_OPTION",
    "DemoStep",
    "Number",
    "Quantity",
    "batch_exit",
    "command_modules",
    "emit",
    "guard_outputs",
    "main",
    "print_table",
    "report_duplicate_inputs",
]

_SKIP = {"cli", "__main__"}


@dataclass(frozen=True)
class DemoStep:
    """One step of ``camoptics demo``.

    Attributes
    ----------
    order : int
        Steps run in increasing order (10 lens calculators, 20 calibration, 30 rigs,
        40 response, 50 raw correction, 60 photometric, 90 end to end).
    name : str
        Short name, used by ``camoptics demo --only``.
    title : str
        What the step shows, printed as its heading.
    run : callable
        ``run(workdir: pathlib.Path, echo: callable) -> dict``: does the work on bundled data,
        prints what it did through ``echo`` and returns a JSON-able summary.
    """

    order: int
    name: str
    title: str
    run: Callable[..., dict[str, Any]]


def command_modules() -> list[Any]:
    """Import and return every command module of the ``camoptics`` package."""
    mods = []
    for info in sorted(pkgutil.iter_modules(camoptics.__path__), key=lambda m: m.name):
        # the library packages (camoptics.optics, ...) live beside the command modules
        if info.ispkg or info.name in _SKIP or info.name.startswith("_"):
            continue
        mods.append(importlib.import_module(f"camoptics.{info.name}"))
    return mods


def demo_steps() -> list[DemoStep]:
    """All demo steps declared by the command modules, in running order."""
    steps: list[DemoStep] = []
    for mod in command_modules():
        steps.extend(getattr(mod, "DEMO_STEPS", ()))
    return sorted(steps, key=lambda s: (s.order, s.name))


def _report(exc: BaseException) -> int:
    """Print an exception at the boundary; returns the exit status (2 input, 70 bug)."""
    from camoptics.core.errors import BUG_EXIT_STATUS, is_input_error, one_line

    if isinstance(exc, MemoryError):
        click.echo(
            "camoptics: error: not enough memory for this input (MemoryError); "
            "use fewer --workers or a smaller input",
            err=True,
        )
        return 2
    if is_input_error(exc):
        click.echo(f"camoptics: error: {one_line(exc)}", err=True)
        return 2
    import traceback

    traceback.print_exception(exc, file=sys.stderr)
    click.echo(
        f"camoptics: internal error: {type(exc).__name__}: {one_line(exc)}\n"
        "This is a bug in camoptics, not a problem with your input: please report it with the "
        "command line and the traceback above.",
        err=True,
    )
    return BUG_EXIT_STATUS


class _Group(click.Group):
    """The top-level group and the one error boundary (see the module docstring)."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except (click.ClickException, click.exceptions.Exit, click.Abort, SystemExit, KeyboardInterrupt):
            raise
        except Exception as exc:  # the boundary: every exception is told as input error or bug
            ctx.exit(_report(exc))


def _set_max_pixels(ctx: click.Context, param: click.Parameter, value: str | None) -> None:
    if value is None:
        return
    from camoptics.core.limits import parse_pixel_count, set_max_pixels

    set_max_pixels(parse_pixel_count(value))


def _max_pixels_option() -> click.Option:
    from camoptics.core.limits import DEFAULT_MAX_PIXELS

    return click.Option(
        ["--max-pixels"],
        metavar="N",
        default=None,
        expose_value=False,
        is_eager=True,
        callback=_set_max_pixels,
        help=f"Largest image a reader decodes, pixels (150M, 2e8); default {DEFAULT_MAX_PIXELS:,} (Pillow's).",
    )


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(camoptics.__version__, prog_name="camoptics")
@click.option(
    "--max-pixels",
    metavar="N",
    default=None,
    expose_value=False,
    is_eager=True,
    callback=_set_max_pixels,
    help="Largest image any reader decodes, in pixels (150M, 2e8); default 89,478,485 (Pillow's).",
)
def cli() -> None:
    """camoptics: camera optics and calibration.

    Lens calculators, camera calibration with honest uncertainty, radiometric correction of raw
    and JPEG captures, and photometric shape recovery. Lengths take units (50mm, 3m, 4um,
    550nm); times take 1/250 or 0.5s. Every command accepts --json for one JSON object on
    stdout in SI units.
    """


def _register() -> None:
    """Add every module's commands: ``COMMANDS`` at the top level, ``SUBCOMMANDS`` under a group.

    ``SUBCOMMANDS = {"photometric": [stereo, integrate]}`` adds commands to the group of that name,
    which is created on first use (so several modules can contribute to one group);
    ``GROUP_HELP = {"photometric": "..."}`` gives a group its help text.
    """
    if cli.commands:
        return
    groups: dict[str, click.Group] = {}
    helps: dict[str, str] = {}
    for mod in command_modules():
        for cmd in getattr(mod, "COMMANDS", ()):
            cli.add_command(cmd)
        helps.update(getattr(mod, "GROUP_HELP", {}))
        for group_name, cmds in getattr(mod, "SUBCOMMANDS", {}).items():
            group = groups.setdefault(group_name, click.Group(group_name))
            for cmd in cmds:
                group.add_command(cmd)
    for name, group in groups.items():
        group.help = helps.get(name, f"{name} commands.")
        cli.add_command(group)
    for cmd in _leaves(cli):  # --max-pixels after any command, as before it
        if not any(p.name == "max_pixels" for p in cmd.params):
            cmd.params.append(_max_pixels_option())


def _leaves(group: click.Group) -> list[click.Command]:
    out: list[click.Command] = []
    for cmd in group.commands.values():
        out.extend(_leaves(cmd) if isinstance(cmd, click.Group) else [cmd])
    return out


def emit(summary: dict[str, Any], *, as_json: bool, human: Callable[[], None] | None = None) -> None:
    """Print a command's result: one JSON object on stdout, or the human rendering on stderr."""
    if as_json:
        click.echo(json.dumps(to_jsonable(summary), indent=2, allow_nan=False))
    elif human is not None:
        human()
    else:
        print_table([(k, _fmt(v)) for k, v in summary.items()])


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def report_duplicate_inputs(paths: Sequence[Any], what: str = "input") -> list[dict[str, str]]:
    """Name the inputs whose content repeats an earlier input's, on stderr; returns them for the summary.

    For commands that make one output per input (``correct``, ``undistort``, ``lens info``): each
    input still gets its output, named after it, and the copies are said. Where a copy would
    count twice (views, flats) it is dropped instead (:func:`camoptics.core.inputs.drop_duplicates`).
    """
    from camoptics.core.inputs import find_duplicates

    dups = find_duplicates(list(paths))
    if dups:
        click.echo(f"camoptics: warning: {len(dups)} duplicate {what}(s) (same content as an earlier {what}): "
                   + ", ".join(str(d) for d in dups[:6]) + (" ..." if len(dups) > 6 else ""), err=True)
    return [d.to_dict() for d in dups]


def batch_exit(n_items: int, n_failed: int) -> None:
    """End a batch command with its exit status: 0 all done, 1 some items failed, 2 all failed.

    Call it after the summary is printed (the failed items are named there).
    """
    if n_failed and n_failed >= n_items:
        raise SystemExit(2)
    if n_failed:
        raise SystemExit(1)


def print_table(rows: Sequence[tuple[str, str]], *, title: str | None = None) -> None:
    """Print a two-column table (quantity, value) on stdout: it is the command's result.

    The table is at least as wide as its title, so that a short table never wraps its title
    in the middle of a word.
    """
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    table = Table(
        title=escape(title) if title else None,
        show_header=False,
        box=None,
        pad_edge=False,
        min_width=len(title) if title else None,
    )
    table.add_column(style="bold")
    table.add_column()
    for k, v in rows:  # values are text, never markup: "[IF]" in a lens name must print as is
        table.add_row(escape(k), escape(v))
    Console().print(table)


def _option_name(param: click.Parameter | None, fallback: str) -> str:
    return param.opts[0] if param is not None and getattr(param, "opts", None) else fallback


class Quantity(click.ParamType):
    """A click parameter type for lengths, times and angles with units (``camoptics.optics.units``).

    The value must be finite (``1e400mm`` is refused, not taken as infinity); ``inf=True``
    accepts ``inf`` (an infinite distance). A value it cannot parse raises :class:`ValueError`
    naming the option, which the top-level group prints as one line with exit status 2.
    """

    def __init__(self, kind: str, *, inf: bool = False, positive: bool = False) -> None:
        self.kind = kind
        self.name = kind
        self.inf = inf
        self.positive = positive

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> float:
        import math

        from camoptics.optics.units import parse_quantity

        if isinstance(value, float):
            return value
        name = _option_name(param, self.kind)
        if self.inf and str(value).strip().lower() in ("inf", "infinity"):
            return math.inf
        try:
            v = parse_quantity(value, self.kind, default_unit="s" if self.kind == "time" else None)  # type: ignore[arg-type]
        except ValueError as exc:
            raise ValueError(f"{name}: {exc}") from None
        if not math.isfinite(v):
            raise ValueError(f"{name}: expected a finite {self.kind}" + (" (or 'inf')" if self.inf else "")
                             + f", got {value!r}")
        if self.positive and not v > 0:
            raise ValueError(f"{name}: expected a positive {self.kind}, got {value!r}")
        return v


class Number(click.ParamType):
    """A finite number in a range, checked where it is parsed: ``Number(minimum=0, open_min=True)``
    is a positive float, ``Number(int, minimum=1)`` a count.

    NaN and infinities are refused (``inf=True`` accepts ``inf``), as are values outside
    ``[minimum, maximum]`` (open at a bound with ``open_min`` / ``open_max``); the error names
    the option and the range.
    """

    name = "number"

    def __init__(
        self,
        kind: type = float,
        *,
        minimum: float | None = None,
        maximum: float | None = None,
        open_min: bool = False,
        open_max: bool = False,
        inf: bool = False,
    ) -> None:
        self.kind = kind
        self.minimum, self.maximum = minimum, maximum
        self.open_min, self.open_max = open_min, open_max
        self.inf = inf
        self.name = "integer" if kind is int else "number"

    def _range(self) -> str:
        lo = "" if self.minimum is None else f"{'>' if self.open_min else '>='} {self.minimum:g}"
        hi = "" if self.maximum is None else f"{'<' if self.open_max else '<='} {self.maximum:g}"
        return " and ".join(t for t in (lo, hi) if t)

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        import math

        name = _option_name(param, self.name)
        want = f"a finite {'whole ' if self.kind is int else ''}number" + (f" {self._range()}" if self._range() else "")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: expected {want}, got {value!r}") from None
        if math.isnan(v) or (math.isinf(v) and not self.inf):
            raise ValueError(f"{name}: expected {want}, got {value!r}")
        if self.kind is int:
            if math.isinf(v) or v != int(v):
                raise ValueError(f"{name}: expected {want}, got {value!r}")
            v = int(v)
        if self.minimum is not None and (v < self.minimum or (self.open_min and v == self.minimum)):
            raise ValueError(f"{name}: expected {want}, got {value!r}")
        if self.maximum is not None and (v > self.maximum or (self.open_max and v == self.maximum)):
            raise ValueError(f"{name}: expected {want}, got {value!r}")
        return v


#: A finite number > 0 (f-numbers, ISO, dpi, thresholds).
POSITIVE = Number(minimum=0, open_min=True)
#: A whole number >= 1 (counts, sizes, iterations).
COUNT = Number(int, minimum=1)
#: A finite number in [0, 1] (undistortion alpha).
UNIT_INTERVAL = Number(minimum=0, maximum=1)


#: ``--json``: every command prints one JSON object on stdout in SI units with it.
JSON_OPTION = click.option("--json", "as_json", is_flag=True, help="Print one JSON object (SI units) on stdout.")
#: ``--workers N``: processes of a batch (``camoptics.core.batch.run_batch``).
WORKERS_OPTION = click.option(
    "--workers", type=Number(int, minimum=1), default=None, help="Processes (default: all CPUs, as free memory allows)."
)
#: ``--dask ADDRESS``: run the batch on a Dask cluster instead.
DASK_OPTION = click.option(
    "--dask", "scheduler", default=None, help="Dask scheduler address (tcp://host:8786), or 'local' for a LocalCluster."
)

def _paths(value: Any, *, expand_globs: bool) -> Iterable[str | os.PathLike[str]]:
    """The paths an option's value names (``None``, one path, or a tuple; globs expanded)."""
    if value is None:
        return []
    values = value if isinstance(value, (tuple, list)) else [value]
    out: list[str | os.PathLike[str]] = []
    for v in values:
        hits = sorted(glob.glob(str(v))) if expand_globs and glob.has_magic(str(v)) else []
        out.extend(hits or [v])
    return out


def guard_outputs(
    outputs: Mapping[str, str], inputs: Sequence[str]
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorate a command so that its outputs are checked against its inputs before it runs.

    Apply it directly above the command function (below the click decorators). Before the
    command body, :func:`camoptics.core.outputs.check_outputs` refuses an output that is an input,
    holds one or lies inside an input folder, and two outputs that are one path.

    Parameters
    ----------
    outputs : mapping
        Parameter name -> the option shown in errors (``{"out_dir": "--out"}``).
    inputs : sequence of str
        Names of the parameters that hold input paths (globs are expanded).
    """

    def deco(func: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(func)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            from camoptics.core.outputs import check_outputs

            ins = [p for name in inputs for p in _paths(kwargs.get(name), expand_globs=True)]
            everything: list[str | os.PathLike[str]] = []
            for name, option in outputs.items():
                outs = list(_paths(kwargs.get(name), expand_globs=False))
                check_outputs(outs, ins, option=option)
                everything += outs
            check_outputs(everything, [], option="outputs")
            return func(*args, **kwargs)

        return wrapper

    return deco


LENGTH = Quantity("length")
#: A length or ``inf`` (a focus distance, the far limit of a range).
DISTANCE = Quantity("length", inf=True)
#: A length > 0 (a pixel pitch, a circle of confusion, a focus distance).
POSITIVE_LENGTH = Quantity("length", positive=True)
TIME = Quantity("time")
ANGLE = Quantity("angle")


def main(argv: Sequence[str] | None = None) -> None:
    """Run the command line (the ``camoptics`` console script).

    Usage errors (a missing option, an unknown command) are printed as one line, like every
    other error, with click's exit status (2). A bare ``camoptics`` prints the help, exit 0.
    The pixel limit a run sets with ``--max-pixels`` ends with the run.
    """
    from camoptics.core.limits import max_pixels, set_max_pixels

    _register()
    args = list(argv) if argv is not None else sys.argv[1:]
    if not args:
        click.echo(cli.get_help(click.Context(cli, info_name="camoptics", **cli.context_settings)))
        sys.exit(0)
    limit = max_pixels()
    try:
        rv = cli.main(args=args, prog_name="camoptics", standalone_mode=False)
    except click.ClickException as exc:
        click.echo(f"camoptics: error: {exc.format_message()}", err=True)
        sys.exit(exc.exit_code)
    except click.Abort:  # Ctrl-C
        click.echo("camoptics: aborted", err=True)
        sys.exit(130)
    finally:
        set_max_pixels(limit)
    sys.exit(rv if isinstance(rv, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main(sys.argv[1:])
