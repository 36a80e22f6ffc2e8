"""Run every benchmark and print one table: ``python -m benchmarks [--quick]``.

``python -m benchmarks --scaling [--quick] [--only NAME ...] [--plots DIR | --no-plots]`` runs
:mod:`benchmarks.bench_scaling` instead (how time and memory grow with the work; not part of the
plain run).
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
from pathlib import Path

from benchmarks.common import print_rows

#: Modules named bench_* that the plain run leaves out (they have their own flag).
_SEPARATE = {"bench_scaling"}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--scaling" in argv:
        from benchmarks.bench_scaling import main as scaling

        return scaling([a for a in argv if a != "--scaling"])
    quick = "--quick" in argv
    rows = []
    here = Path(__file__).parent
    for info in sorted(pkgutil.iter_modules([str(here)]), key=lambda m: m.name):
        if not info.name.startswith("bench_") or info.name in _SEPARATE:
            continue
        mod = importlib.import_module(f"benchmarks.{info.name}")
        print(f"running {info.name} ...", file=sys.stderr)
        rows.extend(mod.run(quick=quick))
    print_rows(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
