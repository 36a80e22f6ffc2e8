"""Radiometric response calibration: recover a camera's inverse response from an exposure bracket.

One entry point, :func:`calibrate_response`, with a ``method=`` registry; one module per paper:

========================  ==================================================================
``"debevec1997"``         Debevec & Malik 1997, our sparse least-squares solver with a
                          monotonicity constraint (:mod:`camoptics.radiometry.response.debevec1997`)
``"robertson2003"``       Robertson, Borman & Stevenson 2003, iterative ML estimator
                          (:mod:`camoptics.radiometry.response.robertson2003`)
``"mitsunaga1999"``       Mitsunaga & Nayar 1999, polynomial with refined exposure ratios
                          (:mod:`camoptics.radiometry.response.mitsunaga1999`)
========================  ==================================================================

The result is a :class:`ResponseCurve` (``response.json``), whose ``linearize`` maps codes to
relative linear exposure; :mod:`camoptics.radiometry.hdr` merges brackets with it.

Examples
--------
>>> from camoptics.radiometry.synthetic import render_bracket, synthetic_scene, gamma_response
>>> scene = synthetic_scene((64, 96), seed=1)
>>> times = [1/64, 1/16, 1/4, 1]
>>> imgs = render_bracket(scene, times, gamma_response(2.2), bits=8, seed=1)
>>> curve = calibrate_response(imgs, times, method="debevec1997")
>>> curve.quality.monotone
True
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from numpy.typing import ArrayLike

from camoptics.radiometry.response._stack import ClipLevels, detect_clip_levels
from camoptics.radiometry.response._stack import channel_names as channel_names  # for hdr
from camoptics.radiometry.response._stack import check_times as check_times  # for hdr
from camoptics.radiometry.response._stack import clip_histograms as clip_histograms  # for hdr
from camoptics.radiometry.response.curve import ResponseCurve, ResponseQuality
from camoptics.radiometry.response.debevec1997 import calibrate_debevec1997
from camoptics.radiometry.response.mitsunaga1999 import calibrate_mitsunaga1999
from camoptics.radiometry.response.robertson2003 import calibrate_robertson2003

__all__ = [
    "RESPONSE_METHODS",
    "ClipLevels",
    "ResponseCurve",
    "ResponseQuality",
    "calibrate_response",
    "detect_clip_levels",
    "resolve_method",
]

#: Registry of response-calibration methods: name -> ``function(images, times, **kwargs)``.
RESPONSE_METHODS: dict[str, Callable[..., ResponseCurve]] = {
    "debevec1997": calibrate_debevec1997,
    "robertson2003": calibrate_robertson2003,
    "mitsunaga1999": calibrate_mitsunaga1999,
}

_ALIASES = {"debevec": "debevec1997", "robertson": "robertson2003", "mitsunaga": "mitsunaga1999"}


def resolve_method(method: str) -> str:
    """Registry name of ``method`` (short names: ``debevec``, ``robertson``, ``mitsunaga``)."""
    name = _ALIASES.get(method.lower(), method.lower())
    if name not in RESPONSE_METHODS:
        raise ValueError(
            f'"{method}" method is invalid, it must be one of '
            f"{sorted(RESPONSE_METHODS) + sorted(_ALIASES)}"
        )
    return name


def calibrate_response(
    images: Sequence[ArrayLike],
    exposure_times: ArrayLike,
    method: str = "debevec1997",
    **kwargs: Any,
) -> ResponseCurve:
    """Recover the inverse radiometric response from an exposure bracket.

    Parameters
    ----------
    images : sequence of array_like, each (H, W) or (H, W, C)
        Integer-coded (8-bit, or 10-16-bit) exposures of one static, registered scene.
    exposure_times : array_like, shape (P,)
        Exposure times in seconds, strictly monotone in image order.
    method : str
        A key of :data:`RESPONSE_METHODS` (or its short name).
    **kwargs
        Passed to the method (``samples``, ``mask``, ``bit_depth``, ``smoothness``, ...).

    Returns
    -------
    ResponseCurve

    References
    ----------
    .. [1] P. E. Debevec, J. Malik, SIGGRAPH 1997.
    .. [2] M. A. Robertson, S. Borman, R. L. Stevenson, J. Electronic Imaging 12(2), 2003.
    .. [3] T. Mitsunaga, S. K. Nayar, CVPR 1999.
    """
    return RESPONSE_METHODS[resolve_method(method)](images, exposure_times, **kwargs)
