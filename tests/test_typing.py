"""mypy on the installed layout: clean everywhere, ``--strict`` on ``camoptics.optics``.

The source folders (optics/, calibration/, radiometry/, core/, data/) are installed beneath
``camoptics`` through ``[tool.setuptools.package-dir]``, and the editable install maps them with
an import hook that mypy cannot follow. The tests therefore lay the installed tree out in
``tmp_path`` as symbolic links into the checkout, derived from pyproject.toml (a package added
there is checked without touching this file), and run ``mypy -p camoptics`` on it with the
project's ``[tool.mypy]`` configuration.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOP = "camoptics"
#: Not part of the installed tree (build and tool leftovers in the checkout).
SKIP = {"__pycache__", ".mypy_cache", ".pytest_cache", ".ruff_cache"}


def _package_dirs() -> dict[str, Path]:
    """``{installed package: source folder}`` of pyproject.toml: package-dir, else the dotted path."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    mapping = cfg.get("package-dir", {})
    out = {}
    for pkg in cfg["packages"]:
        # setuptools: the nearest mapped parent package decides the folder
        parts = pkg.split(".")
        for i in range(len(parts), 0, -1):
            head = ".".join(parts[:i])
            if head in mapping:
                out[pkg] = ROOT / mapping[head] / Path(*parts[i:])
                break
        else:
            out[pkg] = ROOT / Path(*parts)
    return out


def _link_tree(dest: Path) -> Path:
    """The installed ``camoptics`` tree under ``dest``, every file a link into the checkout."""
    dirs = _package_dirs()
    assert TOP in dirs, f"expected the package {TOP!r} in [tool.setuptools] packages, got {sorted(dirs)}"
    for pkg, src in sorted(dirs.items()):
        assert src.is_dir(), f"package {pkg}: expected the folder {src}, found none"
        target = dest / Path(*pkg.split("."))
        target.mkdir(parents=True, exist_ok=True)
        for entry in src.iterdir():
            # subpackages get their own folder (they may be mapped elsewhere); data folders and
            # modules are linked
            if entry.name in SKIP or entry.name.endswith(".egg-info"):
                continue
            if entry.is_dir() and f"{pkg}.{entry.name}" in dirs:
                continue
            (target / entry.name).symlink_to(entry, target_is_directory=entry.is_dir())
    return dest


def _mypy(cwd: Path, cache: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "MYPY_FORCE_COLOR": "0", "PYTHONPATH": ""}
    cmd = [sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"),
           "--cache-dir", str(cache), "--no-error-summary", "--hide-error-context", *args]  # fmt: skip
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, check=False, env=env)


@pytest.fixture(scope="module")
def mypy_available() -> None:
    pytest.importorskip("mypy", reason="mypy is not installed (it comes with the 'test' extra)")


def test_the_tree_mirrors_the_installed_packages(tmp_path):
    tree = _link_tree(tmp_path)
    for pkg in _package_dirs():
        assert (tree / Path(*pkg.split(".")) / "__init__.py").is_file(), pkg
    assert (tree / TOP / "optics" / "py.typed").is_file()


@pytest.mark.slow
def test_mypy_passes_on_every_package(tmp_path, mypy_available):
    tree = _link_tree(tmp_path / "tree")
    proc = _mypy(tree, tmp_path / "cache", "-p", TOP)
    errors = [line for line in proc.stdout.splitlines() if ": error:" in line]
    assert proc.returncode == 0, (
        f"mypy reports {len(errors)} error(s) (exit {proc.returncode}):\n" + "\n".join(errors or [proc.stdout])
        + proc.stderr
    )


PROBE = '''
def untyped(x):
    return x


def incomplete(x: int, y):
    return x
'''


def test_the_configuration_is_strict_on_optics_only(tmp_path, mypy_available):
    """The same untyped code is refused in ``camoptics.optics`` and accepted elsewhere.

    mypy applies a per-module ``strict = true`` to every module, which is why pyproject.toml
    lists the flags of ``--strict`` one by one; this checks that they reach optics and only it.
    """
    for pkg in (TOP, f"{TOP}.optics", f"{TOP}.calibration"):
        folder = tmp_path / "tree" / Path(*pkg.split("."))
        folder.mkdir(parents=True)
        (folder / "__init__.py").write_text("", encoding="utf-8")
    for pkg in ("optics", "calibration"):
        (tmp_path / "tree" / TOP / pkg / "probe.py").write_text(PROBE, encoding="utf-8")
    proc = _mypy(tmp_path / "tree", tmp_path / "cache", "-p", TOP)
    flagged = {(m.group(1), m.group(2)) for m in re.finditer(r"camoptics/(\w+)/probe\.py:\d+: error: .*\[([\w-]+)\]",
                                                             proc.stdout)}  # fmt: skip
    assert {("optics", "no-untyped-def")} <= flagged, proc.stdout + proc.stderr
    assert not {f for f in flagged if f[0] != "optics"}, proc.stdout
