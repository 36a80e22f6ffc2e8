"""The documentation is tested: the Sphinx site builds without a warning, every docstring example
runs, and every name the README and docs/*.md show exists where they say.

- The site (docs/, README.md as its tour) is built with ``-W -n --keep-going`` (warnings are
  errors, and every cross-reference must resolve) from a copy in ``tmp_path``, so the build writes
  nothing into the checkout. It is skipped, with the reason, when Sphinx is not installed
  (``pip install -e '.[docs]'``; the README's test command installs that extra).
- Every module of the four library packages has its docstring examples run by :mod:`doctest`
  in-process (the same as ``pytest --doctest-modules`` over the installed package, but on the
  import names ``camoptics.*``, which the editable install maps onto the folders).
- Every ``camoptics.x.y`` name in backquotes and every ``from camoptics... import ...`` in the
  README and docs/*.md must import.
"""

from __future__ import annotations

import doctest
import importlib
import importlib.util
import pkgutil
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT

LIBRARIES = ("camoptics.optics", "camoptics.core", "camoptics.calibration", "camoptics.radiometry")
#: ``...`` stands for any text in an expected output; line breaks inside a long output are free.
DOCTEST_FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def _modules() -> list[str]:
    names = []
    for top in LIBRARIES:
        mod = importlib.import_module(top)
        names.append(top)
        names += [m.name for m in pkgutil.walk_packages(mod.__path__, top + ".")]
    return names


MODULES = _modules()


@pytest.mark.slow
def test_the_docs_build_without_warnings(tmp_path: Path) -> None:
    """About 40 s of CPU (~100 pages); a warning (a bad RST line, an unresolved reference, a
    citation its docstring does not cite, a page outside every toctree) fails the build; no
    warning category is suppressed."""
    if importlib.util.find_spec("sphinx") is None or importlib.util.find_spec("numpydoc") is None:
        pytest.skip("Sphinx/numpydoc are not installed (pip install -e '.[docs]')")
    shutil.copytree(ROOT / "docs", tmp_path / "docs", ignore=shutil.ignore_patterns("_build", "api", "references.md"))
    shutil.copy2(ROOT / "README.md", tmp_path / "README.md")  # docs/tour.md includes ../README.md
    out = tmp_path / "html"
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "-n", "--keep-going", "-q", "-b", "html", "docs", str(out)],
        capture_output=True, text=True, check=False, cwd=tmp_path,
    )  # fmt: skip
    warnings = [s for s in (proc.stdout + proc.stderr).splitlines() if s.strip()]
    assert proc.returncode == 0 and not warnings, f"{len(warnings)} warning(s):\n" + "\n".join(warnings[:60])
    # the pages a reader comes for are there
    for page in ("index.html", "tour.html", "conventions.html", "references.html", "api/index.html"):
        assert (out / page).is_file(), f"{page} was not built"
    assert (out / "api" / "generated" / "camoptics.calibration.pipeline.html").is_file()
    refs = (out / "references.html").read_text(encoding="utf-8")
    assert "Debevec" in refs and "Zhang" in refs, "the list of papers is empty or incomplete"


def test_every_module_is_searched_for_examples() -> None:
    assert len(MODULES) > 60
    found = sum(len(t.examples) for n in MODULES for t in doctest.DocTestFinder().find(importlib.import_module(n), n))
    assert found >= 90, f"only {found} docstring examples found"  # 95 when this test was written


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    mod = importlib.import_module(name)
    tests = [t for t in doctest.DocTestFinder().find(mod, name) if t.examples]
    if not tests:
        return
    runner = doctest.DocTestRunner(optionflags=DOCTEST_FLAGS)
    report: list[str] = []
    # numpy's own print format: importing colour-science (which some functions do when called,
    # e.g. in other tests) switches numpy to its 1.13 format for the whole process
    with np.printoptions(legacy=False):
        for t in tests:
            runner.run(t, out=report.append)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, "".join(report)


# --- the names the README and the docs show -----------------------------------------------------

DOC_FILES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
_DOTTED = re.compile(r"`(camoptics(?:\.\w+)+)")
_FROM = re.compile(r"from (camoptics(?:\.\w+)*) import ([\w, ]+)")


def _resolve(dotted: str) -> object:
    """The module or attribute a dotted name names (longest importable module prefix first)."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError:
            continue
        for attr in parts[i:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(dotted)


def _shown_names() -> list[tuple[str, str]]:
    found: dict[str, str] = {}
    for path in DOC_FILES:
        for no, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            where = f"{path.name}:{no}"
            for m in _DOTTED.finditer(line):
                found.setdefault(m.group(1).rstrip("."), where)
            for m in _FROM.finditer(line):
                for name in m.group(2).split(","):
                    if name.strip():
                        found.setdefault(f"{m.group(1)}.{name.strip()}", where)
    return sorted(found.items())


SHOWN = _shown_names()


def test_the_docs_show_names() -> None:
    names = dict(SHOWN)
    assert "camoptics.calibration.CameraModel" in names and "camoptics.optics.depth_of_field" in names
    assert len(names) >= 20


@pytest.mark.parametrize(("dotted", "where"), SHOWN, ids=[n for n, _ in SHOWN])
def test_a_shown_name_exists(dotted: str, where: str) -> None:
    try:
        _resolve(dotted)
    except (ImportError, AttributeError) as exc:
        pytest.fail(f"{where} shows `{dotted}`, which does not import: {exc}")


def test_the_issue_names_import() -> None:
    """Exactly as the README and the issue write it."""
    from camoptics.calibration import CameraModel, calibrate_camera

    assert callable(calibrate_camera) and CameraModel.__module__ == "camoptics.calibration.models"
