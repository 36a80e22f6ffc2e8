"""The public API of every package (docs/conventions.md, "The Python API"), checked.

- every package lists its public names in ``__all__``, and each is importable from it;
- the lazily imported packages declare each name once, under ``if TYPE_CHECKING:``, and
  importing them loads no heavy dependency (OpenCV, rawpy, SciPy, matplotlib);
- scalars in, Python floats out: every public function of numbers, called with scalars,
  returns Python floats (never numpy scalars or 0-d arrays), also inside tuples and results.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import pkgutil
import subprocess
import sys
import warnings
from typing import Any

import numpy as np
import pytest

from camoptics.core.lazy import type_checking_imports

LIBRARIES = ("camoptics.optics", "camoptics.core", "camoptics.calibration", "camoptics.radiometry")


def _packages() -> list[str]:
    names = []
    for top in LIBRARIES:
        mod = importlib.import_module(top)
        names.append(top)
        names += [m.name for m in pkgutil.walk_packages(mod.__path__, top + ".") if m.ispkg]
    return names


def _modules() -> list[str]:
    names = []
    for top in LIBRARIES:
        mod = importlib.import_module(top)
        names.append(top)
        names += [m.name for m in pkgutil.walk_packages(mod.__path__, top + ".")
                  if not m.name.rsplit(".", 1)[-1].startswith("_")]  # fmt: skip
    return names


PACKAGES = _packages()
LAZY = ("camoptics.core", "camoptics.calibration", "camoptics.radiometry", "camoptics.radiometry.photometric")


@pytest.mark.parametrize("name", PACKAGES)
def test_every_package_lists_its_public_names(name):
    pkg = importlib.import_module(name)
    assert isinstance(getattr(pkg, "__all__", None), list) and pkg.__all__, f"{name} has no __all__"
    assert len(set(pkg.__all__)) == len(pkg.__all__), f"{name}.__all__ repeats a name"
    missing = [n for n in pkg.__all__ if not hasattr(pkg, n)]
    assert not missing, f"{name}.__all__ names what it does not have: {missing}"
    # a public name equal to a submodule's would be replaced by the module when it is imported
    subs = {m.name for m in pkgutil.iter_modules(pkg.__path__)}
    assert not set(pkg.__all__) & subs, f"{name}.__all__ shadows submodules {sorted(set(pkg.__all__) & subs)}"


def test_the_documented_names_import():
    """The names the README, the issue and docs/conventions.md show."""
    from camoptics.calibration import (  # noqa: F401
        CameraModel,
        Undistorter,
        calibrate_camera,
        load_camera,
        parse_board,
        save_camera,
    )
    from camoptics.optics import depth_of_field, sensor_format  # noqa: F401
    from camoptics.radiometry import (  # noqa: F401
        calibrate_response,
        correct_files,
        decode_raw,
        fit_vignetting,
        merge_hdr,
    )
    from camoptics.radiometry.photometric import integrate_normals, photometric_stereo  # noqa: F401

    assert CameraModel.__module__ == "camoptics.calibration.models"


@pytest.mark.parametrize("name", LAZY)
def test_lazy_packages_declare_each_public_name_once(name):
    pkg = importlib.import_module(name)
    with open(pkg.__file__, encoding="utf-8") as f:
        declared = type_checking_imports(f.read())
    eager = {n for n in pkg.__all__ if n in vars(pkg) and n not in declared}
    assert set(pkg.__all__) == set(declared) | eager, (
        f"{name}: in __all__ but not imported under TYPE_CHECKING: {sorted(set(pkg.__all__) - set(declared) - eager)}; "
        f"imported but not in __all__: {sorted(set(declared) - set(pkg.__all__))}"
    )
    for n, module in declared.items():
        assert getattr(importlib.import_module(module), n) is getattr(pkg, n)
    assert set(pkg.__all__) <= set(dir(pkg))
    with pytest.raises(AttributeError, match="has no attribute 'no_such_name'"):
        pkg.no_such_name  # noqa: B018


_HEAVY = ("cv2", "rawpy", "scipy", "matplotlib", "colour", "tifffile")


def test_importing_a_package_loads_no_heavy_dependency():
    code = (
        "import sys\n"
        f"import {', '.join(LAZY)}\n"
        f"print(sorted(m for m in {_HEAVY!r} if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


# -- scalars in, Python floats out ---------------------------------------------------------------

#: Scalar argument lists tried in turn on each public function; the first that it accepts is
#: checked (the optics calculators need a focal length below the distances, a near below a far).
_SCALAR_ARGS = ((0.5,), (2.0,), (0.05, 8.0, 3.0, 3e-5), (0.05, 4.0, 2.0, 1.0), (2.0, 5.0, 0.05, 3e-5))


def _numpy_scalars(value: Any, where: str = "result") -> list[str]:
    """Where a result holds a numpy scalar or a 0-d array (in tuples and dataclass fields too)."""
    if isinstance(value, np.generic) and not isinstance(value, np.bool_):
        return [f"{where} is {type(value).__name__}"]
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return [f"{where} is a 0-d array"]
    if isinstance(value, tuple):
        return [s for i, v in enumerate(value) for s in _numpy_scalars(v, f"{where}[{i}]")]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        fields = dataclasses.fields(value)
        return [s for f in fields for s in _numpy_scalars(getattr(value, f.name), f"{where}.{f.name}")]
    return []


def _number_functions() -> list[tuple[str, Any]]:
    """Public functions whose required positional parameters all take numbers or arrays."""
    seen, out = set(), []
    for name in _modules():
        mod = importlib.import_module(name)
        for n in getattr(mod, "__all__", ()):
            f = getattr(mod, n)
            if not inspect.isfunction(f) or f in seen:
                continue
            seen.add(f)
            req = [p for p in inspect.signature(f).parameters.values()
                   if p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]  # fmt: skip
            if req and all(str(p.annotation) in ("float", "ArrayLike") for p in req):
                out.append((f"{f.__module__}.{f.__name__}", f))
    return out


def test_scalars_in_python_floats_out():
    checked, bad = [], []
    for name, f in _number_functions():
        n = sum(1 for p in inspect.signature(f).parameters.values() if p.default is p.empty)
        for args in _SCALAR_ARGS:
            args = (args * n)[:n] if len(args) == 1 else args[:n]
            if len(args) < n:
                continue
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    result = f(*args)
                except (ValueError, TypeError, IndexError, ZeroDivisionError, np.linalg.LinAlgError):
                    continue
            checked.append(name)
            bad += [f"{name}{args}: {s}" for s in _numpy_scalars(result)]
            break
    # the optics calculators, the falloff, the gradient-space maps and the reflectance maps at least
    assert len(checked) >= 40, f"only {len(checked)} functions could be called with scalars: {checked}"
    assert not bad, "; ".join(bad)


@pytest.mark.parametrize("name", PACKAGES)
def test_no_package_attribute_hides_a_submodule(name):
    """``pkg.sub`` is the submodule (its notes and references are what the API reference shows),
    not a function of the same name imported into the package."""
    pkg = importlib.import_module(name)
    hidden = []
    for m in pkgutil.iter_modules(pkg.__path__):
        sub = importlib.import_module(f"{name}.{m.name}")
        if getattr(pkg, m.name) is not sub:
            hidden.append(m.name)
    assert not hidden, f"{name}: {hidden} name something else than the submodule"
