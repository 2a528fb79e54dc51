"""The embedded procedural scene: a textured room rendered with exact ground truth (``dfnet make-scene``).

Modules: :mod:`layout` (room and furniture), :mod:`intersect` (vectorised ray casting),
:mod:`noise`, :mod:`surfaces` and :mod:`furniture` (procedural textures on 3-D points),
:mod:`render` (shading), :mod:`trajectory` (camera paths), :mod:`exposure` (auto-exposure and
transient occluders), :mod:`writer` (``make_scene``, the 7-Scenes layout on disk).
"""

from dfnet.data.synthetic.writer import make_scene

__all__ = ["make_scene"]
