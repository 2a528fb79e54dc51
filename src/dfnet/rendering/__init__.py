"""Volume rendering as pure functions: encodings, depth sampling, compositing and ``render_rays``.

The radiance field is always passed in as a callable (see :mod:`dfnet.rendering.render`), so the
renderer is tested with analytic fields and every field backend plugs in the same way.
"""

from dfnet.rendering.compositing import (
    Composite,
    alpha_from_density,
    composite,
    composite_nerfw,
    deltas_from_depths,
    transmittance,
    transmittance_from_density,
)
from dfnet.rendering.encodings import (
    plane_coords,
    plane_features,
    plane_sample,
    positional_encoding,
    positional_encoding_dim,
    total_variation,
    volume_features,
)
from dfnet.rendering.render import FieldFn, FieldOutput, RenderOutput, render_rays
from dfnet.rendering.sampling import midpoints, sample_pdf, stratified_depths, uniform_bins

__all__ = [
    "Composite",
    "FieldFn",
    "FieldOutput",
    "RenderOutput",
    "alpha_from_density",
    "composite",
    "composite_nerfw",
    "deltas_from_depths",
    "midpoints",
    "plane_coords",
    "plane_features",
    "plane_sample",
    "positional_encoding",
    "positional_encoding_dim",
    "render_rays",
    "sample_pdf",
    "stratified_depths",
    "total_variation",
    "transmittance",
    "transmittance_from_density",
    "uniform_bins",
    "volume_features",
]
