"""Radiometric calibration and correction: raw decoding, response curves, HDR merging, vignetting
and cos^4 falloff, the correction pipeline, and the photometric module
(:mod:`camoptics.radiometry.photometric`).

May import :mod:`camoptics.calibration`, :mod:`camoptics.optics` and :mod:`camoptics.core`;
never imports the command line.

The public names below are importable from the package itself (``from camoptics.radiometry
import decode_raw, merge_hdr``); each is imported from its module the first time it is used
(:mod:`camoptics.core.lazy`), so ``import camoptics.radiometry`` does not load rawpy or OpenCV.

==========================  =======================================================================
raw files                   :func:`decode_raw` (linear camera RGB, dark, white balance, colour,
                            DNG opcodes), :func:`read_raw_info`, :func:`load_dark`,
                            :func:`read_photo_metadata`
response curves             :func:`calibrate_response` (``method="debevec1997"`` ...),
                            :class:`ResponseCurve`, :func:`exposure_times_for`
HDR                         :func:`merge_hdr`, :func:`merge_raw`, :func:`write_hdr`,
                            :func:`read_hdr`
vignetting and falloff      :func:`fit_vignetting`, :class:`VignettingModel`,
                            :func:`cos4_falloff`, :func:`natural_falloff`,
                            :func:`image_irradiance`, :func:`lens_solid_angle`
correcting files            :func:`correct_files`, :func:`correct_file`,
                            :class:`CorrectionSettings`, :func:`read_linear_image`
lenses                      :func:`lens_info`, :func:`lens_profile` (lensfun)
reflectance                 :func:`lambertian_brdf`, :func:`oren_nayar_brdf`,
                            :func:`torrance_sparrow_brdf`, :func:`separate_dichromatic`
synthetic data              :func:`synthetic_scene`, :func:`render_bracket`
==========================  =======================================================================

Photometric stereo, shape from shading and normal integration are in
:mod:`camoptics.radiometry.photometric`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from camoptics.core.lazy import lazy_exports

if TYPE_CHECKING:
    from camoptics.radiometry.exposure import exposure_times_for, parse_exposure, read_times_file
    from camoptics.radiometry.falloff import (
        cos4_falloff,
        image_irradiance,
        irradiance_from_point_source,
        lens_solid_angle,
        natural_falloff,
        radiance,
        radiant_intensity,
        solid_angle,
    )
    from camoptics.radiometry.hdr import HDRMerge, align_mtb, merge_hdr, merge_raw, read_hdr, write_hdr
    from camoptics.radiometry.lensdb import LensProfile, lens_profile
    from camoptics.radiometry.lensinfo import LensInfo, lens_info
    from camoptics.radiometry.metadata import PhotoMetadata, read_photo_metadata
    from camoptics.radiometry.pipeline import (
        CorrectionSettings,
        correct_file,
        correct_files,
        read_linear_image,
    )
    from camoptics.radiometry.raw import DecodedRaw, RawInfo, decode_raw, load_dark, read_raw_info
    from camoptics.radiometry.reflectance import (
        lambertian_brdf,
        mirror_brdf,
        oren_nayar_brdf,
        separate_dichromatic,
        torrance_sparrow_brdf,
    )
    from camoptics.radiometry.response import (
        RESPONSE_METHODS,
        ResponseCurve,
        calibrate_response,
    )
    from camoptics.radiometry.synthetic import render_bracket, synthetic_scene
    from camoptics.radiometry.vignetting import (
        VignettingModel,
        fit_vignetting,
        flat_field_residual,
        render_flat_field,
    )

__all__ = [
    "RESPONSE_METHODS",
    "CorrectionSettings",
    "DecodedRaw",
    "HDRMerge",
    "LensInfo",
    "LensProfile",
    "PhotoMetadata",
    "RawInfo",
    "ResponseCurve",
    "VignettingModel",
    "align_mtb",
    "calibrate_response",
    "correct_file",
    "correct_files",
    "cos4_falloff",
    "decode_raw",
    "exposure_times_for",
    "fit_vignetting",
    "flat_field_residual",
    "image_irradiance",
    "irradiance_from_point_source",
    "lambertian_brdf",
    "lens_info",
    "lens_profile",
    "lens_solid_angle",
    "load_dark",
    "merge_hdr",
    "merge_raw",
    "mirror_brdf",
    "natural_falloff",
    "oren_nayar_brdf",
    "parse_exposure",
    "radiance",
    "radiant_intensity",
    "read_hdr",
    "read_linear_image",
    "read_photo_metadata",
    "read_raw_info",
    "read_times_file",
    "render_bracket",
    "render_flat_field",
    "separate_dichromatic",
    "solid_angle",
    "synthetic_scene",
    "torrance_sparrow_brdf",
    "write_hdr",
]

__getattr__, __dir__ = lazy_exports(__name__, __file__)
