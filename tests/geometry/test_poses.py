import math

import torch

from dfnet.geometry import (
    camera_frame_errors,
    compose,
    invert,
    matrix_from_pose12,
    matrix_from_quaternion,
    opencv_from_opengl,
    pivot_update,
    pose12_from_matrix,
    pose_errors,
    project_to_so3,
    quaternion_from_matrix,
    se3_exp,
    so3_exp,
    so3_log,
    to_homogeneous,
)


def random_rotations(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    q = torch.randn(n, 4, generator=g, dtype=torch.float64)
    return matrix_from_quaternion(q)


def test_pose12_row_major_round_trip():
    m = torch.arange(12, dtype=torch.float64).reshape(3, 4)
    p = pose12_from_matrix(m)
    assert p.tolist() == list(range(12))  # (R00, R01, R02, t0, R10, ...)
    assert torch.equal(matrix_from_pose12(p), m)
    assert torch.equal(pose12_from_matrix(to_homogeneous(m)), p)


def test_quaternion_hand_computed_and_round_trip():
    # 90 degrees about z: (w, x, y, z) = (cos 45, 0, 0, sin 45)
    q = torch.tensor([math.sqrt(0.5), 0, 0, math.sqrt(0.5)], dtype=torch.float64)
    r = matrix_from_quaternion(q)
    assert torch.allclose(r, torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]], dtype=torch.float64), atol=1e-12)
    rs = random_rotations(100)
    q2 = quaternion_from_matrix(rs)
    assert (q2[:, 0] >= 0).all()
    assert torch.allclose(matrix_from_quaternion(q2), rs, atol=1e-10)
    # 180-degree rotations (w = 0) survive the round trip too
    r180 = torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64))
    assert torch.allclose(matrix_from_quaternion(quaternion_from_matrix(r180)), r180, atol=1e-10)


def test_invert_and_compose():
    r = random_rotations(5)
    t = torch.randn(5, 3, 1, dtype=torch.float64)
    m = torch.cat([r, t], -1)
    ident = compose(m, invert(m))
    assert torch.allclose(ident, torch.eye(3, 4, dtype=torch.float64).expand(5, 3, 4), atol=1e-12)


def test_project_to_so3_nearest_and_det_guard():
    rs = random_rotations(20)
    noisy = rs + 1e-3 * torch.randn(20, 3, 3, dtype=torch.float64)
    p = project_to_so3(noisy)
    assert torch.allclose(p.transpose(-1, -2) @ p, torch.eye(3, dtype=torch.float64).expand(20, 3, 3), atol=1e-10)
    assert torch.allclose(torch.det(p), torch.ones(20, dtype=torch.float64))
    assert (p - rs).abs().max() < 5e-3
    reflection = torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64))
    assert torch.det(project_to_so3(reflection)) > 0


def test_project_to_so3_gradcheck():
    x = (random_rotations(2) + 0.05 * torch.randn(2, 3, 3, dtype=torch.float64)).requires_grad_()
    assert torch.autograd.gradcheck(project_to_so3, (x,))


def test_opencv_opengl_involution_flips_y_and_z():
    m = torch.cat([random_rotations(3), torch.randn(3, 3, 1, dtype=torch.float64)], -1)
    gl = opencv_from_opengl(m)
    assert torch.allclose(gl[:, :, 0], m[:, :, 0]) and torch.allclose(gl[:, :, 1], -m[:, :, 1])
    assert torch.allclose(gl[:, :, 2], -m[:, :, 2]) and torch.allclose(gl[:, :, 3], m[:, :, 3])
    assert torch.allclose(opencv_from_opengl(gl), m)


def test_pose_errors_hand_computed():
    gt = torch.eye(3, 4, dtype=torch.float64).unsqueeze(0)
    rz = matrix_from_quaternion(
        torch.tensor([math.cos(math.radians(5)), 0, 0, math.sin(math.radians(5))], dtype=torch.float64)
    )
    pred = torch.cat([rz, torch.tensor([[0.3], [0.4], [0.0]], dtype=torch.float64)], -1).unsqueeze(0)
    t_err, r_err = pose_errors(pred, gt)
    assert abs(t_err.item() - 0.5) < 1e-12
    assert abs(r_err.item() - 10.0) < 1e-9
    # non-orthonormal prediction: measured after projection, so scaling R changes nothing
    t2, r2 = pose_errors(torch.cat([rz * 1.01, pred[0, :, 3:]], -1).unsqueeze(0), gt)
    assert abs(r2.item() - 10.0) < 1e-9


def test_se3_exp_matches_so3_and_small_angle():
    w = torch.tensor([[0.0, 0.0, math.pi / 2]], dtype=torch.float64)
    assert torch.allclose(
        so3_exp(w)[0], torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]], dtype=torch.float64), atol=1e-12
    )
    xi = torch.zeros(1, 6, dtype=torch.float64)
    xi[0, 3:] = torch.tensor([1.0, 2.0, 3.0])
    assert torch.allclose(se3_exp(xi)[0, :, 3], torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64))
    x = (1e-3 * torch.randn(3, 6, dtype=torch.float64)).requires_grad_()
    assert torch.autograd.gradcheck(se3_exp, (x,))


def test_pivot_update_keeps_the_pivot_fixed_and_reduces_to_the_plain_update():
    g = torch.Generator().manual_seed(1)
    xi = 0.2 * torch.randn(4, 6, generator=g, dtype=torch.float64)
    depth = torch.tensor([0.5, 1.0, 2.0, 3.0], dtype=torch.float64)
    rot_only = torch.cat([xi[:, :3], torch.zeros(4, 3, dtype=torch.float64)], -1)
    m = pivot_update(rot_only, depth)
    pivot = torch.zeros(4, 3, 1, dtype=torch.float64)
    pivot[:, 2, 0] = -depth
    # a pure rotation about the pivot leaves the pivot where it was
    assert torch.allclose(m[:, :, :3] @ pivot + m[:, :, 3:], pivot, atol=1e-12)
    # depth 0: rotation about the centre, then the translation v, in camera axes
    plain = pivot_update(xi, 0.0)
    assert torch.allclose(plain[:, :, :3], so3_exp(xi[:, :3]), atol=1e-12)
    assert torch.allclose(plain[:, :, 3], xi[:, 3:], atol=1e-12)
    assert torch.autograd.gradcheck(lambda x: pivot_update(x, depth), (xi.clone().requires_grad_(),))


def test_so3_log_inverts_so3_exp_and_is_smooth_at_zero():
    w = torch.tensor([[0.3, -1.2, 0.5], [1e-10, 0.0, -2e-10], [0.0, 3.0, 0.0]], dtype=torch.float64)
    assert torch.allclose(so3_log(so3_exp(w)), w, atol=1e-12)


def test_camera_frame_errors_are_the_offset_in_the_true_cameras_axes():
    gt = torch.cat([random_rotations(4), torch.randn(4, 3, 1, dtype=torch.float64)], -1)
    turn = torch.tensor([[0.0, math.radians(2.0), 0.0]] * 4, dtype=torch.float64)  # 2 degrees about camera y
    step = torch.tensor([[0.05, 0.0, -0.02]] * 4, dtype=torch.float64)  # 5 cm right, 2 cm back, camera axes
    pred = compose(gt, torch.cat([so3_exp(turn), step[..., None]], -1))
    rot, t = camera_frame_errors(pose12_from_matrix(pred), gt)
    assert torch.allclose(rot, torch.tensor([0.0, 2.0, 0.0], dtype=torch.float64).expand(4, 3), atol=1e-9)
    assert torch.allclose(t, step, atol=1e-12)
    t_err, r_err = pose_errors(pred, gt)
    assert torch.allclose(t.norm(dim=-1), t_err) and torch.allclose(rot.norm(dim=-1), r_err)
