"""Sphinx configuration of the camoptics documentation site.

Build: ``sphinx-build -W -n -b html docs docs/_build/html`` (warnings are errors, every
cross-reference must resolve; CI builds it in tests/test_docs.py, from a copy). About 40 s of CPU
for ~100 pages; ``sphinx.ext.viewcode`` (the highlighted source of every module) would add 13 s
and is left out: every page names its module, and the source is in the repository. The API
reference is generated from the docstrings (numpydoc), the tour is the README, and the list of
papers is gathered from every docstring's References section when the site is built
(``references.md``), so it cannot drift from the code.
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
    "numpydoc",
    "myst_parser",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
myst_heading_anchors = 3
myst_enable_extensions = ["colon_fence"]

# -n (nitpicky): every cross-reference must resolve, except these, which have no page here: the
# libraries we call (no intersphinx: the build needs no network), a private base class and a
# type variable shown in a class's bases
nitpick_ignore_regex = [(r"py:.*", r"(scipy|numpy|cv2|pyamg|threadpoolctl)(\..*)?")]
nitpick_ignore = [("py:class", "camoptics.calibration.targets._BoardBase"), ("py:obj", "camoptics.core.batch.R")]

autosummary_generate = True
# a package page shows its docstring (the table of its public names) and its modules; each name is
# documented once, on the page of the module that defines it (not again through __all__)
autodoc_default_options = {"members": True, "show-inheritance": True, "ignore-module-all": True}
autodoc_typehints = "none"  # the numpydoc Parameters sections carry the types
autodoc_member_order = "bysource"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

html_theme = "furo" if importlib.util.find_spec("furo") else "alabaster"
html_copy_source = False  # no _sources/ copies of the pages
html_title = f"camoptics {release}"


def _numpydoc_one_template_environment() -> None:
    """numpydoc (1.11) makes a new jinja environment for every docstring, so its one template is
    compiled ~4,000 times (9 of 43 s of CPU in a profile); a shared environment compiles it once.
    Nothing changes if numpydoc no longer looks the name up at call time."""
    import jinja2.sandbox
    import numpydoc.docscrape_sphinx as nds

    shared: dict[str, jinja2.sandbox.SandboxedEnvironment] = {}

    def one_environment(loader: object = None, **kwargs: object) -> jinja2.sandbox.SandboxedEnvironment:
        if "env" not in shared:
            shared["env"] = jinja2.sandbox.SandboxedEnvironment(loader=loader, **kwargs)  # type: ignore[arg-type]
        return shared["env"]

    if getattr(nds, "SandboxedEnvironment", None) is jinja2.sandbox.SandboxedEnvironment:
        nds.SandboxedEnvironment = one_environment  # type: ignore[assignment,misc]


_numpydoc_one_template_environment()

def _reexported(app: object, env: object, node: object, contnode: object) -> object:
    """Resolve a reference to a name a package re-exports (``:func:`calibrate_camera``` in the
    docstring of ``camoptics.calibration``) to the page of the module that defines it.

    Each name is documented once, where it is defined (``ignore-module-all``), so Sphinx finds
    no ``camoptics.calibration.calibrate_camera``; the object that name imports tells where it
    is. Only names under ``camoptics`` whose object is documented resolve; anything else stays
    a missing reference (an error with ``-n``).
    """
    if node.get("refdomain") != "py":  # type: ignore[attr-defined]
        return None
    target = node["reftarget"].lstrip("~.")  # type: ignore[index]
    where = node.get("py:module") or ""  # type: ignore[attr-defined]
    domain = env.get_domain("py")  # type: ignore[attr-defined]
    for dotted in (f"{where}.{target}" if where else target, target):
        if not dotted.startswith("camoptics."):
            continue
        parts = dotted.split(".")
        for i in range(len(parts) - 1, 0, -1):
            try:
                obj: object = importlib.import_module(".".join(parts[:i]))
                for attr in parts[i:]:
                    obj = getattr(obj, attr)
            except (ImportError, AttributeError):
                continue
            home = f"{getattr(obj, '__module__', '')}.{getattr(obj, '__qualname__', '')}"
            if home in domain.objects and home != dotted:
                node["reftarget"] = home  # type: ignore[index]
                builder = app.builder  # type: ignore[attr-defined]
                return domain.resolve_xref(env, node["refdoc"], builder, node["reftype"], home, node, contnode)  # type: ignore[index]
            break
    return None


def setup(app: object) -> None:
    app.connect("missing-reference", _reexported)  # type: ignore[attr-defined]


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
    (HERE / "api").mkdir(exist_ok=True)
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
