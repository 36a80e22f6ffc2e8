"""The mechanisms every package shares: file I/O, the output-path policy and batch running.

Below :mod:`camoptics.calibration` and :mod:`camoptics.radiometry` and beside
:mod:`camoptics.optics`, so that reading a TIFF or running a batch does not mean importing
calibration. Imports nothing of ours.

========  ========================================================================================
io        atomic writes, JSON, YAML with bounded aliases, images read and written in RGB order
          with their bit depth, raw files refused, sizes checked before decoding
          (:func:`read_image`, :func:`write_image`, :func:`atomic_write`, :func:`write_json`,
          :func:`read_json`)
outputs   the output-path policy: an output never is, holds or lies in an input
          (:func:`check_outputs`); per-item records for resume and ``--force``
          (:class:`OutputRecords`); stale temporaries
batch     one function over many inputs: processes (as many as CPUs and free memory allow), a
          progress bar, Dask, no lost work (:func:`run_batch`, :class:`BatchResult`)
limits    the pixel-count limit every reader checks from a header; free memory
errors    bad input versus bugs: ``reading()`` around parsers, ``InputError``, the CLI's rule
inputs    inputs given twice (same content): found, reported, dropped
bounded   a call with a time bound in a child process that is killed when late (fork when safe,
          a helper interpreter in threaded processes)
lazy      the packages' public names imported on first use (:func:`lazy_exports`)
========  ========================================================================================

The names above are importable from the package itself (``from camoptics.core import
read_image``), each imported from its module on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from camoptics.core.lazy import lazy_exports

if TYPE_CHECKING:
    from camoptics.core.batch import BatchResult, run_batch
    from camoptics.core.io import atomic_write, read_image, read_json, write_image, write_json, write_npy
    from camoptics.core.outputs import OutputRecords, check_outputs, safe_name

__all__ = [
    "BatchResult",
    "OutputRecords",
    "atomic_write",
    "check_outputs",
    "lazy_exports",
    "read_image",
    "read_json",
    "run_batch",
    "safe_name",
    "write_image",
    "write_json",
    "write_npy",
]

__getattr__, __dir__ = lazy_exports(__name__, __file__)
