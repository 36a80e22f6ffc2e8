"""Package discovery for camoptics (metadata lives in pyproject.toml).

``data/`` is installed as the resource package ``camoptics_data`` so that the bundled tables and
sample sets are available after a plain ``pip install .``; every other package is discovered.

One optional C extension, ``_camoptics_radc`` (the Kodak DC50 stream decoder of
``radiometry/kdc.py``), is built when a C compiler is present; without one the install still
succeeds and LibRaw decodes those files. It is a top-level module so that an installed build is
also found by a source checkout on ``sys.path`` (the tests run from the checkout).
"""

from setuptools import Extension, find_namespace_packages, find_packages, setup

PACKAGES = find_packages(include=["optics*", "calibration*", "radiometry*", "camoptics", "camoptics.*"])
# every folder under data/ is a (namespace) package of data files, so setuptools ships it
# without warning that a data folder looks like a package it was not told about
DATA_PACKAGES = ["camoptics_data"] + [
    "camoptics_data." + p for p in find_namespace_packages(where="data")
]

setup(
    ext_modules=[Extension("_camoptics_radc", sources=["radiometry/_radc.c"], optional=True)],
    packages=PACKAGES + DATA_PACKAGES,
    package_dir={"camoptics_data": "data"},
    package_data={
        "": ["py.typed"],
        "camoptics_data": ["*.csv", "*.md", "*.json", "*.yaml"],
        **{p: ["*"] for p in DATA_PACKAGES[1:]},
    },
)
