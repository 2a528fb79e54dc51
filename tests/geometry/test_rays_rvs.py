import torch

from dfnet.geometry import camera_rays, perturb_poses, pixel_grid, rotation_about_world_axes
from dfnet.geometry.poses import rotation_angle_deg


def test_pixel_grid_centres():
    g = pixel_grid(2, 3)
    assert g[0].tolist() == [0.5, 0.5] and g[-1].tolist() == [2.5, 1.5]
    assert pixel_grid(2, 3, pixel_offset=0.0)[0].tolist() == [0.0, 0.0]


def test_centre_ray_is_optical_axis_and_depth_parametrised():
    pose = torch.eye(3, 4, dtype=torch.float64).unsqueeze(0)
    k = torch.tensor([[100.0, 100.0, 2.0, 1.5]], dtype=torch.float64)
    px = torch.tensor([[2.0, 1.5], [102.0, 1.5]], dtype=torch.float64)
    o, d = camera_rays(pose, k, px, convention="opencv")
    assert d[0, 0].tolist() == [0.0, 0.0, 1.0] and d[0, 1].tolist() == [1.0, 0.0, 1.0]
    _, d_gl = camera_rays(pose, k, px, convention="opengl")
    assert d_gl[0, 0].tolist() == [0.0, 0.0, -1.0]
    assert o.shape == (1, 2, 3)


def test_rays_gradcheck_in_pose():
    k = torch.tensor([[50.0, 60.0, 4.0, 3.0]], dtype=torch.float64)
    px = pixel_grid(3, 4, dtype=torch.float64)
    pose = (torch.eye(3, 4, dtype=torch.float64) + 0.1 * torch.randn(3, 4, dtype=torch.float64)).unsqueeze(0)
    pose.requires_grad_()
    assert torch.autograd.gradcheck(lambda p: camera_rays(p, k, px)[1], (pose,))


def test_rotation_about_world_axes_order():
    ax = torch.tensor([90.0, 0.0, 0.0], dtype=torch.float64)
    rx = rotation_about_world_axes(ax)
    assert torch.allclose(
        rx @ torch.tensor([0.0, 1, 0], dtype=torch.float64), torch.tensor([0.0, 0, 1], dtype=torch.float64), atol=1e-12
    )
    both = rotation_about_world_axes(torch.tensor([90.0, 0.0, 90.0], dtype=torch.float64))
    rz = rotation_about_world_axes(torch.tensor([0.0, 0.0, 90.0], dtype=torch.float64))
    assert torch.allclose(both, rz @ rx, atol=1e-12)


def test_perturb_poses_bounds():
    g = torch.Generator().manual_seed(0)
    n = 500
    centres = torch.rand(n, 3, generator=g, dtype=torch.float64)
    poses = torch.cat([torch.eye(3, dtype=torch.float64).expand(n, 3, 3), centres[..., None]], -1)
    out = perturb_poses(poses, trans_max=0.2, rot_max_deg=10, d_max=0.05, generator=g)
    shift = (out[:, :, 3] - centres).abs()
    assert shift.max() <= 0.2 + 1e-12 and shift.max() > 0.15
    assert out[:, :, 3].min() >= -0.05 - 1e-12 and out[:, :, 3].max() <= 1.05 + 1e-12
    ang = rotation_angle_deg(poses[:, :, :3], out[:, :, :3])
    assert ang.max() <= 30 + 1e-9  # three 10-degree rotations compose to at most 30 and ang.max() > 5
    again = perturb_poses(poses, trans_max=0.2, rot_max_deg=10, d_max=0.05, generator=torch.Generator().manual_seed(0))
    assert again.shape == out.shape
