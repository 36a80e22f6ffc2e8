"""Public names of a package imported on first use (PEP 562), so that importing the package is cheap.

The mechanism is a module ``__getattr__`` [1]_. A package's ``__init__.py`` lists its public names
in ``__all__`` and imports them under ``if TYPE_CHECKING:`` (which type checkers and readers see);
:func:`lazy_exports` reads that block and imports each name from its module the first time it is
asked for. ``import camoptics.calibration`` therefore costs nothing, while ``from
camoptics.calibration import CameraModel`` imports OpenCV (as :mod:`camoptics.calibration.models`
does).

References
----------
.. [1] PEP 562, "Module __getattr__ and __dir__", https://peps.python.org/pep-0562/
"""

from __future__ import annotations

import ast
import importlib
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["lazy_exports", "type_checking_imports"]


def type_checking_imports(source: str) -> dict[str, str]:
    """``{name: module}`` of the ``from module import name`` lines under ``if TYPE_CHECKING:``."""
    found: dict[str, str] = {}
    for node in ast.parse(source).body:
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            for imp in node.body:
                if isinstance(imp, ast.ImportFrom) and imp.module and imp.level == 0:
                    for a in imp.names:
                        found[a.asname or a.name] = imp.module
    return found


def lazy_exports(package: str, init_file: str) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The module ``__getattr__`` and ``__dir__`` of ``package`` whose ``__init__`` is ``init_file``.

    Every name of ``__all__`` must be imported under ``if TYPE_CHECKING:`` in that file
    (``tests/test_api.py`` checks it).
    """
    where = type_checking_imports(Path(init_file).read_text(encoding="utf-8"))

    def getattr_(name: str) -> Any:
        try:
            module = where[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(module), name)
        setattr(sys.modules[package], name, value)  # the next look-up is a plain attribute
        return value

    def dir_() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(where))

    return getattr_, dir_
