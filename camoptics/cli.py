"""The ``camoptics`` entry point: command discovery, errors, and output.

Conventions every command follows (docs/conventions.md):

- ``--json`` prints exactly one JSON object on stdout (SI units, the unit in the key); human text
  and tables go to stderr.
- Expected errors (:class:`ValueError`, missing files, OS errors) become one line
  ``camoptics: error: ...`` on stderr and exit status 2; a traceback is a bug.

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
    "DASK_OPTION",
    "JSON_OPTION",
    "LENGTH",
    "TIME",
    "WORKERS_OPTION",
    "DemoStep",
    "Quantity",
    "command_modules",
    "emit",
    "guard_outputs",
    "main",
    "print_table",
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


class _Group(click.Group):
    """The top-level group: turns expected exceptions into one-line errors with exit status 2."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except (click.ClickException, click.exceptions.Exit, click.Abort, SystemExit):
            raise
        except (ValueError, OSError, KeyError) as exc:
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            if isinstance(exc, KeyError):
                msg = f"missing entry {msg}"
            click.echo(f"camoptics: error: {msg}", err=True)
            ctx.exit(2)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(camoptics.__version__, prog_name="camoptics")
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


def print_table(rows: Sequence[tuple[str, str]], *, title: str | None = None) -> None:
    """Print a two-column table (quantity, value) on stderr."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    table = Table(title=escape(title) if title else None, show_header=False, box=None, pad_edge=False)
    table.add_column(style="bold")
    table.add_column()
    for k, v in rows:  # values are text, never markup: "[IF]" in a lens name must print as is
        table.add_row(escape(k), escape(v))
    Console(stderr=True).print(table)


class Quantity(click.ParamType):
    """A click parameter type for lengths, times and angles with units (``camoptics.optics.units``).

    A value it cannot parse raises :class:`ValueError` naming the option, which the top-level
    group prints as one line with exit status 2.
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.name = kind

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> float:
        from camoptics.optics.units import parse_quantity

        if isinstance(value, float):
            return value
        try:
            return parse_quantity(value, self.kind, default_unit="s" if self.kind == "time" else None)  # type: ignore[arg-type]
        except ValueError as exc:
            name = param.opts[0] if param is not None and param.opts else self.kind
            raise ValueError(f"{name}: {exc}") from None


#: ``--json``: every command prints one JSON object on stdout in SI units with it.
JSON_OPTION = click.option("--json", "as_json", is_flag=True, help="Print one JSON object (SI units) on stdout.")
#: ``--workers N``: processes of a batch (``camoptics.core.batch.run_batch``).
WORKERS_OPTION = click.option("--workers", type=int, default=None, help="Processes (default: all CPUs).")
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
TIME = Quantity("time")
ANGLE = Quantity("angle")


def main(argv: Sequence[str] | None = None) -> None:
    """Run the command line (the ``camoptics`` console script).

    Usage errors (a missing option, an unknown command) are printed as one line, like every
    other error, with click's exit status (2).
    """
    _register()
    try:
        rv = cli.main(
            args=list(argv) if argv is not None else None, prog_name="camoptics", standalone_mode=False
        )
    except click.ClickException as exc:
        click.echo(f"camoptics: error: {exc.format_message()}", err=True)
        sys.exit(exc.exit_code)
    except click.Abort:
        click.echo("camoptics: aborted", err=True)
        sys.exit(1)
    sys.exit(rv if isinstance(rv, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main(sys.argv[1:])
