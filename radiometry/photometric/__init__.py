"""The photometric module: reflectance maps, photometric stereo, shape from shading and normal
integration, in the viewer frame of ``docs/conventions.md`` (x right, y up, z towards the viewer;
p = dz/dx, q = dz/dy; n ~ (-p, -q, 1)).

Photometric stereo: :mod:`.stereo` (the entry point ``photometric_stereo`` and its result), on
:mod:`.readings` (image stacks to reading matrices), :mod:`.solvers` (least squares, shadow
threshold, rank trimming, IRLS), :mod:`.robust` (the default estimator), :mod:`.lookup`
(Woodham's table), :mod:`.hayakawa1994` (uncalibrated), :mod:`.intensities` (lamp strengths),
:mod:`.two_light` (K = 2), :mod:`.colour_multiplexed` (one RGB shot), :mod:`.sample` (the bundled
sample). Surfaces: :mod:`.integrate` (and :mod:`.bini2022`), :mod:`.curvature`, :mod:`.gradient`;
:mod:`.shading` (shape from shading), :mod:`.maps`, :mod:`.render`, :mod:`.io`, :mod:`.lights`.

The public names below are importable from the package itself (``from
camoptics.radiometry.photometric import photometric_stereo, integrate_normals``), each imported
from its module on first use (:mod:`camoptics.core.lazy`):

==========================  =======================================================================
photometric stereo          :func:`photometric_stereo`, :class:`PhotometricResult`,
                            :func:`angular_error_deg`, :func:`two_light_stereo`,
                            :func:`colour_photometric_stereo`, :func:`hayakawa_factorisation`,
                            :func:`estimate_intensities`, :func:`calibrate_lookup_table`,
                            :func:`lookup_normals`
lights                      :func:`chrome_sphere_lights`, :func:`~camoptics.radiometry.photometric.lights.read_lights`,
                            :func:`write_lights`
surfaces                    :func:`integrate_normals`, :func:`integrate_gradients`,
                            :func:`bilateral_integration`, :func:`principal_curvatures`,
                            :func:`gradients_to_normals`, :func:`normals_to_gradients`,
                            :func:`height_to_normals`
shape from shading          :func:`shape_from_shading`, ``SFSResult``, :func:`evaluate_sfs`
reflectance maps            :func:`reflectance_map`, :class:`ReflectanceMap`
data sets and scenes        :func:`read_photometric_folder`, :func:`read_diligent`,
                            :class:`PhotometricDataset`, :func:`read_normal_map`,
                            :class:`Scene`, :func:`sphere_scene`, :func:`make_scene`
                            (rendering: :func:`camoptics.radiometry.photometric.render.render`)
==========================  =======================================================================
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from camoptics.core.lazy import lazy_exports

if TYPE_CHECKING:
    from camoptics.radiometry.photometric.bini2022 import bilateral_integration
    from camoptics.radiometry.photometric.colour_multiplexed import colour_photometric_stereo
    from camoptics.radiometry.photometric.curvature import principal_curvatures
    from camoptics.radiometry.photometric.gradient import (
        gradients_to_normals,
        height_to_normals,
        normals_to_gradients,
    )
    from camoptics.radiometry.photometric.hayakawa1994 import hayakawa_factorisation
    from camoptics.radiometry.photometric.integrate import integrate_gradients, integrate_normals
    from camoptics.radiometry.photometric.intensities import estimate_intensities
    from camoptics.radiometry.photometric.io import (
        PhotometricDataset,
        read_diligent,
        read_normal_map,
        read_photometric_folder,
    )
    from camoptics.radiometry.photometric.lights import chrome_sphere_lights, read_lights, write_lights
    from camoptics.radiometry.photometric.lookup import calibrate_lookup_table, lookup_normals
    from camoptics.radiometry.photometric.maps import ReflectanceMap, reflectance_map
    from camoptics.radiometry.photometric.render import Scene, make_scene, sphere_scene
    from camoptics.radiometry.photometric.shading import SFSResult, evaluate_sfs, shape_from_shading
    from camoptics.radiometry.photometric.stereo import (
        PhotometricResult,
        angular_error_deg,
        photometric_stereo,
    )
    from camoptics.radiometry.photometric.two_light import two_light_stereo

__all__ = [
    "PhotometricDataset",
    "PhotometricResult",
    "ReflectanceMap",
    "SFSResult",
    "Scene",
    "angular_error_deg",
    "bilateral_integration",
    "calibrate_lookup_table",
    "chrome_sphere_lights",
    "colour_photometric_stereo",
    "estimate_intensities",
    "evaluate_sfs",
    "gradients_to_normals",
    "hayakawa_factorisation",
    "height_to_normals",
    "integrate_gradients",
    "integrate_normals",
    "lookup_normals",
    "make_scene",
    "normals_to_gradients",
    "photometric_stereo",
    "principal_curvatures",
    "read_diligent",
    "read_lights",
    "read_normal_map",
    "read_photometric_folder",
    "reflectance_map",
    "shape_from_shading",
    "sphere_scene",
    "two_light_stereo",
    "write_lights",
]

__getattr__, __dir__ = lazy_exports(__name__, __file__)
