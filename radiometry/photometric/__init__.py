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
"""
