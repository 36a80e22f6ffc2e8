"""Sphinx configuration of the camoptics documentation site.

Build: ``sphinx-build -W -b html docs docs/_build/html`` (warnings are errors; CI builds it in
tests/test_docs.py). The API reference is generated from the docstrings (numpydoc), the tour is
the README, and the list of papers is gathered from every docstring's References section when
the site is built (``references.md``), so it cannot drift from the code.
"""

from __future__ import annotations

import importlib
import pkgutil
import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

project = "camoptics"
author = "camoptics developers"
copyright = "2026, camoptics developers"
try:
    from camoptics import __version__ as release
except ImportError:  # pragma: no cover - the docs need the package installed
    sys.exit("docs: install camoptics first (pip install -e '.[docs]')")
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "myst_parser",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
myst_heading_anchors = 3
myst_enable_extensions = ["colon_fence"]
suppress_warnings = [
    "myst.xref_missing",  # the README links to repository files, not to pages
    # a module's References list the papers the whole module follows; numpydoc wants each one
    # cited in that docstring's own text, which a module overview need not do
    "ref.citation",
]

autosummary_generate = True
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_typehints = "none"  # the numpydoc Parameters sections carry the types
autodoc_member_order = "bysource"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

html_theme = "furo" if importlib.util.find_spec("furo") else "alabaster"
html_title = f"camoptics {release}"

#: The packages whose modules the API reference and the reference list cover.
PACKAGES = ("camoptics.optics", "camoptics.core", "camoptics.calibration", "camoptics.radiometry")


def _modules() -> list[str]:
    names = []
    for pkg in PACKAGES:
        mod = importlib.import_module(pkg)
        names.append(pkg)
        subs = pkgutil.walk_packages(mod.__path__, pkg + ".")
        names += [m.name for m in subs if not m.name.split(".")[-1].startswith("_")]
    return names


_REF = re.compile(r"^\s*\.\. \[(\w+)\]\s+(.*)$")


def _references() -> dict[str, set[str]]:
    """Reference text -> the modules whose docstrings cite it (from numpydoc References)."""
    import inspect

    found: dict[str, set[str]] = {}
    for name in _modules():
        mod = importlib.import_module(name)
        objs = [mod] + [v for _, v in inspect.getmembers(mod) if getattr(v, "__module__", None) == name]
        for obj in objs:
            doc = inspect.getdoc(obj) or ""
            lines = doc.splitlines()
            for i, line in enumerate(lines):
                m = _REF.match(line)
                if not m:
                    continue
                text = [m.group(2).strip()]
                for nxt in lines[i + 1 :]:  # continuation lines are indented
                    if nxt.startswith("   ") and not _REF.match(nxt):
                        text.append(nxt.strip())
                    else:
                        break
                found.setdefault(" ".join(text), set()).add(name)
    return found


def _write_generated() -> None:
    api = ["# API reference", "", "One page per module; every name listed in a package's `__all__` is",
           "importable from the package itself.", "", "```{eval-rst}", ".. autosummary::", "   :toctree: generated",
           "   :recursive:", ""]  # fmt: skip
    api += [f"   {p}" for p in PACKAGES]
    api += ["```", ""]
    (HERE / "api" / "index.md").write_text("\n".join(api), encoding="utf-8")
    refs = _references()
    out = ["# Papers and sources cited", "",
           "Every reference a docstring of camoptics cites, with the modules that cite it (gathered",
           "from the docstrings when this site is built).", ""]  # fmt: skip
    for text in sorted(refs, key=str.lower):
        mods = ", ".join(f"`{m}`" for m in sorted(refs[text]))
        out.append(f"- {text} — {mods}")
    (HERE / "references.md").write_text("\n".join(out) + "\n", encoding="utf-8")


# before autosummary reads api/index.md (it generates its stubs when the builder starts)
_write_generated()
