"""Camera geometry: the project's conventions, written down once.

Conventions (every other module follows these; conversions happen only in the data parsers and in
the one documented function for each conversion):

- A pose is a camera-to-world rigid transform ``world_from_cam`` stored as a 3x4 matrix ``[R|t]``
  acting on column vectors: ``x_world = R @ x_cam + t``. ``t`` is the camera centre in the world.
- The 12-D pose vector is the row-major flattening of that 3x4 matrix:
  ``(R00, R01, R02, t0, R10, R11, R12, t1, R20, R21, R22, t2)``.
- Units: metres and degrees at every public boundary (radians only inside functions).
- Quaternions are ``(w, x, y, z)``, scalar first, unit norm, ``w >= 0`` on output.
- Camera axes: ``"opencv"`` is x right, y down, z forward (the raw frame of every dataset here);
  ``"opengl"`` is x right, y up, z backward (the APR and NeRF frames, as in the official DFNet).
  :func:`opencv_from_opengl` converts a pose between them.
- Pixels: pixel ``(u, v)`` (column, row, 0-based) covers the square ``[u, u+1) x [v, v+1)`` in
  continuous image coordinates, so its centre is ``(u + 0.5, v + 0.5)``; intrinsics ``fx, fy, cx, cy``
  are in that same continuous frame (COLMAP / nerfstudio convention). The official DFNet code casts
  rays through ``(u, v)`` with ``cx = W/2``; pass ``pixel_offset=0.0`` to reproduce it.
- Three pose frames: ``raw`` (the dataset's metric frame, OpenCV axes), ``apr`` (re-centred on an
  average pose and conjugated to OpenGL axes; still metric; what DFNet regresses), ``nerf`` (the APR
  frame with translation-only rescaling; what NeRF-H renders). See :mod:`dfnet.data.normalization`.

Shapes: B batch, N rays or poses, S samples, H W image size.
"""

from dfnet.geometry.poses import (
    OPENGL_FROM_OPENCV,
    camera_frame_errors,
    compose,
    error_medians,
    invert,
    matrix_from_pose12,
    matrix_from_quaternion,
    opencv_from_opengl,
    pose12_from_matrix,
    pose_errors,
    project_to_so3,
    quaternion_from_matrix,
    rotation_angle_deg,
    to_homogeneous,
)
from dfnet.geometry.rays import camera_rays, pixel_grid
from dfnet.geometry.rvs import perturb_poses, rotation_about_world_axes
from dfnet.geometry.se3 import pivot_update, se3_exp, so3_exp, so3_log

__all__ = [
    "OPENGL_FROM_OPENCV",
    "camera_frame_errors",
    "camera_rays",
    "compose",
    "error_medians",
    "invert",
    "matrix_from_pose12",
    "matrix_from_quaternion",
    "opencv_from_opengl",
    "perturb_poses",
    "pivot_update",
    "pixel_grid",
    "pose12_from_matrix",
    "pose_errors",
    "project_to_so3",
    "quaternion_from_matrix",
    "rotation_about_world_axes",
    "rotation_angle_deg",
    "se3_exp",
    "so3_exp",
    "so3_log",
    "to_homogeneous",
]
