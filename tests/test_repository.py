"""The house rules of DESIGN.md, checked: the direction of imports, lint, and the packaging."""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The installed subpackage each source folder is (pyproject.toml [tool.setuptools.package-dir]).
FOLDERS = {"core": "core", "optics": "optics", "calibration": "calibration", "radiometry": "radiometry",
           "data": "data", "camoptics": None}  # fmt: skip
LIBRARIES = ("core", "optics", "calibration", "radiometry", "data")
# What each package may import of ours (DESIGN.md: optics <- calibration <- radiometry <- CLI;
# core (I/O, outputs, batches) below calibration and radiometry; data below everything).
ALLOWED = {
    "data": {"data"},
    "optics": {"optics", "data"},
    "core": {"core"},
    "calibration": {"optics", "core", "calibration", "data"},
    "radiometry": {"optics", "core", "calibration", "radiometry", "data"},
    "camoptics": {"optics", "core", "calibration", "radiometry", "data", "cli"},
}
#: Top-level names the library used to install; none may be imported any more.
OLD_NAMES = {"optics", "calibration", "radiometry", "camoptics_data", "_camoptics_radc", "core"}


def _imports(path: Path) -> tuple[set[str], set[str]]:
    """(our subpackages imported, old top-level names imported) by one file."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    ours, old = set(), set()

    def note(name: str) -> None:
        parts = name.split(".")
        if parts[0] in OLD_NAMES:
            old.add(parts[0])
        elif parts[0] == "camoptics":
            sub = parts[1] if len(parts) > 1 else "camoptics"
            ours.add(sub if sub in LIBRARIES else "cli")

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                note(a.name)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module == "camoptics":
                for a in node.names:
                    note(f"camoptics.{a.name}")
            else:
                note(node.module)
    return ours, old


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_imports_point_one_way(package):
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        ours, old = _imports(path)
        extra = ours - ALLOWED[package]
        if extra:
            bad.append(f"{path.relative_to(ROOT)} imports {sorted(extra)}")
        if old:
            bad.append(f"{path.relative_to(ROOT)} imports the old top-level {sorted(old)}")
    assert not bad, "; ".join(bad)


def test_tests_and_benchmarks_import_the_namespace_only():
    bad = [f"{p.relative_to(ROOT)}: {sorted(old)}" for folder in ("tests", "benchmarks")
           for p in sorted((ROOT / folder).rglob("*.py")) if (old := _imports(p)[1])]  # fmt: skip
    assert not bad, "old top-level imports: " + "; ".join(bad)


def test_pyproject_lists_every_package_folder():
    """A new subpackage must be named in pyproject.toml, or the wheel silently lacks it."""
    import tomllib

    conf = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    assert conf["package-dir"] == {f"camoptics.{k}": v for k, v in FOLDERS.items() if v}
    found = set()
    for name, folder in FOLDERS.items():
        base = ROOT / (folder or name)
        for init in base.rglob("__init__.py"):
            rel = init.parent.relative_to(base).parts
            found.add(".".join(["camoptics", *([] if name == "camoptics" else [name]), *rel]))
    assert sorted(conf["packages"]) == sorted(found)


def test_optics_imports_no_opencv():
    # optics is numpy only (DESIGN.md): no OpenCV, no colour-science, no rawpy.
    for path in (ROOT / "optics").rglob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        mods = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        mods |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        assert not {m for m in mods if m.split(".")[0] in {"cv2", "colour", "rawpy", "scipy"}}, path


def test_ruff_is_clean():
    ruff = shutil.which("ruff") or str(Path(sys.executable).with_name("ruff"))
    if not Path(ruff).exists():
        pytest.skip("ruff is not installed (it comes with the 'test' extra)")
    proc = subprocess.run([ruff, "check", "--no-cache", str(ROOT)], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stdout[-3000:]


def test_bundled_data_is_reachable():
    from camoptics import data as camoptics_data

    assert camoptics_data.path("sensor_formats.csv").is_file()
    with pytest.raises(FileNotFoundError, match=r"bundled data 'nothing\.here' not found"):
        camoptics_data.path("nothing.here")


_PROBE = """
import importlib, pkgutil, sys
import camoptics
from camoptics.cli import command_modules
names = ["camoptics.optics", "camoptics.calibration", "camoptics.radiometry", "camoptics.core",
         "camoptics.data", "camoptics.calibration.formats", "camoptics.radiometry.photometric"]
for n in names:
    importlib.import_module(n)
command_modules()
import optics, radiometry, calibration
assert optics.__file__.startswith(sys.argv[1]), optics.__file__
print("ok", camoptics.optics.__file__)
"""


def test_other_projects_named_optics_or_radiometry_change_nothing(tmp_path):
    """PyPI's `optics` and `radiometry` projects install those top-level names; ours are inside
    `camoptics`, so a foreign package of the same name (first on sys.path here) is never ours."""
    for name in ("optics", "radiometry", "calibration"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text(f"FOREIGN = {name!r}\n")
    env = {**__import__("os").environ, "PYTHONPATH": str(tmp_path)}
    proc = subprocess.run([sys.executable, "-c", _PROBE, str(tmp_path)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, check=False)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "ok" in proc.stdout and str(tmp_path) not in proc.stdout.split("ok", 1)[1]


@pytest.mark.slow
def test_the_wheel_installs_one_top_level_package(tmp_path):
    """`pip wheel .` holds `camoptics` (code, data, the C extension) and its dist-info only."""
    import zipfile

    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=False)
    if tracked.returncode != 0 or not tracked.stdout:
        pytest.skip("not a git checkout: the wheel is built from the tracked files")
    src = tmp_path / "src"  # build a copy: pip writes build/ and *.egg-info beside the sources
    files = tracked.stdout.split()
    for f in files:
        if (ROOT / f).is_file():
            (src / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / f, src / f)
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path)]
    proc = subprocess.run([*cmd, str(src)], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (wheel,) = tmp_path.glob("camoptics-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    dist_info = "-".join(wheel.name.split("-")[:2]) + ".dist-info"
    assert {n.split("/")[0] for n in names} == {"camoptics", dist_info}
    for sub in ("optics", "core", "calibration", "radiometry", "data"):
        assert f"camoptics/{sub}/__init__.py" in names
    expected = {"camoptics/" + f for f in files if f.startswith("data/") and not f.endswith(".gitignore")}
    assert "camoptics/data/sensor_formats.csv" in names and expected <= set(names), sorted(expected - set(names))[:5]



def _module_name(path: Path) -> tuple[str, bool]:
    """(dotted installed name of a source file, whether it is a package's ``__init__``)."""
    rel = path.relative_to(ROOT)
    top = rel.parts[0]
    parts = ["camoptics"] + ([] if top == "camoptics" else [FOLDERS[top]]) + list(rel.parts[1:])
    parts[-1] = parts[-1].removesuffix(".py")
    is_init = parts[-1] == "__init__"
    return ".".join(parts[:-1] if is_init else parts), is_init


def _source(module: str) -> Path:
    """Where the source of an installed name of ours would be (without a suffix)."""
    parts = module.split(".")[1:]
    if not parts or parts[0] not in FOLDERS or FOLDERS[parts[0]] is None:
        return ROOT.joinpath("camoptics", *parts)
    return ROOT.joinpath(FOLDERS[parts[0]], *parts[1:])


def _is_private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def _private_uses(path: Path, text: str | None = None) -> list[str]:
    """Underscore names this file takes from another module (STYLE.md 12: a private name is
    private to its module). A private *module* (``_stack.py``, ``_radc.c``) belongs to its
    package: the modules of that package (and its subpackages) may import it, nobody else."""
    me, is_init = _module_name(path)
    package = me if is_init else me.rpartition(".")[0]
    tree = ast.parse(path.read_text(encoding="utf-8") if text is None else text)
    where = path.relative_to(ROOT)
    bad: list[str] = []

    def check_module(mod: str, line: int) -> None:
        parts = mod.split(".")
        for i, part in enumerate(parts):
            owner = ".".join(parts[:i])
            if _is_private(part) and not (package == owner or package.startswith(owner + ".")):
                bad.append(f"{where}:{line} imports the private module {mod}")
                return

    modules: set[str] = set()  # local names bound to one of our modules (or to any name of ours)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "camoptics":
                    check_module(a.name, node.lineno)
                    modules.add(a.asname or "camoptics")
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level:  # relative: resolve against this file's package
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                mod = ".".join(up + ([mod] if mod else []))
            if mod.split(".")[0] != "camoptics":
                continue
            check_module(mod, node.lineno)
            for a in node.names:
                if not _is_private(a.name):
                    modules.add(a.asname or a.name)
                    continue
                sub = _source(f"{mod}.{a.name}")
                if sub.with_suffix(".py").exists() or sub.with_suffix(".c").exists() or sub.is_dir():
                    check_module(f"{mod}.{a.name}", node.lineno)  # a private submodule
                else:
                    bad.append(f"{where}:{node.lineno} imports {a.name} from {mod}")
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and _is_private(node.attr)
                and isinstance(node.value, ast.Name) and node.value.id in modules):  # fmt: skip
            bad.append(f"{where}:{node.lineno} uses {node.value.id}.{node.attr}")
    return bad


def test_no_private_name_is_imported_from_another_module():
    bad = [b for folder in FOLDERS for p in sorted((ROOT / folder).rglob("*.py")) for b in _private_uses(p)]
    assert not bad, "; ".join(bad)


@pytest.mark.parametrize(
    ("text", "caught"),
    [
        ("from camoptics.radiometry.pipeline import _load_camera\n", True),
        ("from .pipeline import _load_camera\n", True),
        ("from camoptics.radiometry.response._stack import ClipLevels\n", True),  # outside response/
        ("import camoptics.calibration.distortion as d\nd._check_dist\n", True),
        ("from camoptics.calibration import distortion as d\nd._x()\n", True),
        ("from camoptics.radiometry import _radc\n", False),  # the package's own private module
        ("from camoptics.radiometry.response import ClipLevels\n", False),
        ("import os\nos._exit(0)\n", False),
    ],
)
def test_the_private_name_check_finds_what_it_should(text, caught):
    """The check above is not vacuous: each form of the mistake is caught, the allowed forms not."""
    assert bool(_private_uses(ROOT / "radiometry" / "probe.py", text)) is caught


#: What points outside the repository: the project's working notes and source texts. A docstring
#: cites the paper, the public document or the measurement itself instead (STYLE.md 16).
_OUTSIDE = re.compile(
    r"\.\./shared|\bseeds/|\bresearch[ -]notes?\b|\becosystem R\d|\bseed text\b"
    r"|\b(?:calibration|radiometry|photometric|ecosystem|DESIGN|STYLE|HELPERS)\.md\b",
    re.IGNORECASE,
)


def test_no_docstring_or_comment_points_outside_the_repository():
    bad = [f"{p.relative_to(ROOT)}:{i}: {line.strip()[:80]}"
           for folder in FOLDERS for p in sorted((ROOT / folder).rglob("*.py"))
           for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
           if _OUTSIDE.search(line)]  # fmt: skip
    assert not bad, "; ".join(bad)


def _conflict_lines(text: str) -> list[int]:
    """Line numbers of merge-conflict markers; a 7-character RST/Markdown title's underline is not one."""
    lines = text.splitlines()
    found = []
    for i, line in enumerate(lines):
        if line.startswith(("<<<<<<< ", ">>>>>>> ")) or line in ("<<<<<<<", ">>>>>>>"):
            found.append(i + 1)
        elif line == "=======" and not (i > 0 and len(lines[i - 1].rstrip()) == 7):
            found.append(i + 1)
    return found


@pytest.mark.parametrize(
    ("text", "caught"),
    [("a\n<<<<<<< HEAD\nb\n=======\nc\n>>>>>>> branch\n", [2, 4, 6]),
     ("table\n=======\n", [2]),  # a stray separator left in a docstring
     ("Example\n=======\n\ntext\n", [])],  # a title's underline
)
def test_the_conflict_marker_check_finds_what_it_should(text, caught):
    assert _conflict_lines(text) == caught


def test_no_merge_conflict_marker_is_left_in_a_tracked_file():
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if files.returncode != 0:
        pytest.skip("not a git checkout: no list of tracked files")
    bad = []
    for name in files.stdout.splitlines():
        path = ROOT / name
        if path.suffix.lower() not in {".py", ".md", ".toml", ".txt", ".c", ".pyi", ".yaml", ".cfg", ".sh", ""}:
            continue
        if not path.is_file():
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        bad += [f"{name}:{n}" for n in _conflict_lines(text)]
    assert not bad, f"merge-conflict markers left: {bad}"
