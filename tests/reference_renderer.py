"""Dense pure-torch reference of growsplat.raster (tests only): every pixel against every Gaussian.

An independent statement of the rendering model of growsplat/raster.py (its quaternion rotation
included), written with torch ops so
that autograd supplies its gradients and it runs in float64: EWA projection with the 0.3 px^2
dilation and the 1.3 x FOV clamp of the Jacobian, near plane z > 0.01 m, per-pixel alpha
min(0.99, o exp(-q / 2)) kept where q <= 9 and alpha >= 1/255, depth order, stop once the
transmittance would fall below 1e-4, background behind. O(H W N) memory: small scenes only.

Also the test scenes (random and degenerate splats, cameras) shared by the rasterizer tests.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from growsplat.camera import PinholeCamera
from growsplat.geometry import rot_x, rot_y
from growsplat.splats import Splats

NEAR_M = 0.01
DILATION = 0.3
FOV_CLAMP = 1.3


def hamilton(a, b):
    """Quaternion product a b of (..., 4) arrays or tensors stored w, x, y, z."""
    aw, ax, ay, az = (a[..., i] for i in range(4))
    bw, bx, by, bz = (b[..., i] for i in range(4))
    parts = [aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
             aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw]  # fmt: skip
    return torch.stack(parts, -1) if isinstance(a, torch.Tensor) else np.stack(parts, -1)


def rotation_from_quaternion(q):
    """(..., 3, 3) rotations of (..., 4) quaternions (w, x, y, z; normalised here), built apart from
    growsplat.geometry.quat_to_rotmat: column i is the vector part of q e_i q* (Hamilton products)."""
    torch_input = isinstance(q, torch.Tensor)
    unit = q / (q.norm(dim=-1, keepdim=True) if torch_input else np.linalg.norm(q, axis=-1, keepdims=True))
    conj = unit * (torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=q.dtype) if torch_input else np.array([1.0, -1, -1, -1]))
    columns = []
    for i in range(3):
        e = torch.zeros_like(unit) if torch_input else np.zeros_like(unit)
        e[..., i + 1] = 1.0
        columns.append(hamilton(hamilton(unit, e), conj)[..., 1:])
    return torch.stack(columns, -1) if torch_input else np.stack(columns, -1)


def sh_basis(dirs: torch.Tensor, degree: int) -> torch.Tensor:
    """Real SH basis (..., (degree + 1)^2) at unit directions (..., 3), 3DGS order and signs.

    Y_l^m for m < 0 is sqrt(2) Im, for m > 0 sqrt(2) Re of the complex SH with the Condon-Shortley
    phase (scipy's), written out as polynomials of x, y, z; test_reference_sh_matches_scipy checks it.
    """
    x, y, z = dirs[..., 0], dirs[..., 1], dirs[..., 2]
    pi = math.pi
    out = [torch.full_like(x, 0.5 / math.sqrt(pi))]
    if degree >= 1:
        k1 = math.sqrt(3.0 / (4.0 * pi))
        out += [-k1 * y, k1 * z, -k1 * x]
    if degree >= 2:
        k2 = 0.5 * math.sqrt(15.0 / pi)
        out += [
            k2 * x * y,
            -k2 * y * z,
            0.25 * math.sqrt(5.0 / pi) * (3.0 * z * z - 1.0),
            -k2 * x * z,
            0.5 * k2 * (x * x - y * y),
        ]
    if degree >= 3:
        out += [
            -0.25 * math.sqrt(35.0 / (2.0 * pi)) * y * (3.0 * x * x - y * y),
            0.5 * math.sqrt(105.0 / pi) * x * y * z,
            -0.25 * math.sqrt(21.0 / (2.0 * pi)) * y * (5.0 * z * z - 1.0),
            0.25 * math.sqrt(7.0 / pi) * z * (5.0 * z * z - 3.0),
            -0.25 * math.sqrt(21.0 / (2.0 * pi)) * x * (5.0 * z * z - 1.0),
            0.25 * math.sqrt(105.0 / pi) * z * (x * x - y * y),
            -0.25 * math.sqrt(35.0 / (2.0 * pi)) * x * (x * x - 3.0 * y * y),
        ]
    return torch.stack(out, dim=-1)


def render_reference(
    splats: Splats,
    camera: PinholeCamera,
    background=(0.0, 0.0, 0.0),
    sh_degree: int | None = None,
    dtype: torch.dtype = torch.float64,
) -> dict[str, torch.Tensor]:
    """rgb (H, W, 3), alpha (H, W), depth (H, W) and means2d (N, 2, retains its grad), in ``dtype``."""
    s = splats.map(lambda t: t.to(dtype))
    degree = splats.sh_degree if sh_degree is None else sh_degree
    T = torch.as_tensor(camera.T_cam_world, dtype=dtype)
    R, t = T[:3, :3], T[:3, 3]
    p = s.means @ R.T + t
    visible = p[:, 2] > NEAR_M
    z = torch.where(visible, p[:, 2], torch.ones_like(p[:, 2]))
    rot = rotation_from_quaternion(s.quats)
    M = R @ rot * torch.exp(s.log_scales)[:, None, :]
    cov_cam = M @ M.transpose(1, 2)
    w, h = camera.width, camera.height
    mx = (FOV_CLAMP - 1.0) * 0.5 * w / camera.fx
    my = (FOV_CLAMP - 1.0) * 0.5 * h / camera.fy
    u = torch.clamp(p[:, 0] / z, -(camera.cx + 0.5) / camera.fx - mx, (w - 0.5 - camera.cx) / camera.fx + mx)
    v = torch.clamp(p[:, 1] / z, -(camera.cy + 0.5) / camera.fy - my, (h - 0.5 - camera.cy) / camera.fy + my)
    zero = torch.zeros_like(z)
    J = torch.stack(
        [
            torch.stack([camera.fx / z, zero, -camera.fx * u / z], -1),
            torch.stack([zero, camera.fy / z, -camera.fy * v / z], -1),
        ],
        -2,
    )
    cov2d = J @ cov_cam @ J.transpose(1, 2) + DILATION * torch.eye(2, dtype=dtype)
    Q = torch.linalg.inv(cov2d)
    means2d = torch.stack([camera.fx * p[:, 0] / z + camera.cx, camera.fy * p[:, 1] / z + camera.cy], -1)
    if means2d.requires_grad:
        means2d.retain_grad()
    dirs = s.means - torch.as_tensor(camera.centre_world, dtype=dtype)
    dirs = dirs / dirs.norm(dim=-1, keepdim=True)
    k = (degree + 1) ** 2
    colors = torch.clamp(0.5 + torch.einsum("nk,nkc->nc", sh_basis(dirs, degree), s.sh[:, :k]), min=0.0)
    opacity = torch.sigmoid(s.logit_opacities)

    ys, xs = torch.meshgrid(torch.arange(h, dtype=dtype), torch.arange(w, dtype=dtype), indexing="ij")
    pix = torch.stack([xs.reshape(-1), ys.reshape(-1)], -1)
    d = pix[:, None, :] - means2d[None]
    q = torch.einsum("pni,nij,pnj->pn", d, Q, d)
    alpha = torch.clamp(opacity[None] * torch.exp(-0.5 * q), max=0.99)
    alpha = alpha * ((q <= 9.0) & (alpha >= 1.0 / 255.0) & visible[None]).to(dtype)
    order = torch.argsort(torch.where(visible, z, torch.full_like(z, math.inf)).detach(), stable=True)
    alpha = alpha[:, order]
    keep = torch.cumprod(1.0 - alpha, dim=1) >= 1e-4
    alpha = alpha * keep.to(dtype)
    T_after = torch.cumprod(1.0 - alpha, dim=1)
    T_before = torch.cat([torch.ones_like(T_after[:, :1]), T_after[:, :-1]], dim=1)
    weights = alpha * T_before
    T_final = T_after[:, -1] if alpha.shape[1] else torch.ones(pix.shape[0], dtype=dtype)
    bg = torch.as_tensor(background, dtype=dtype)
    rgb = weights @ colors[order] + T_final[:, None] * bg
    depth = weights @ z[order]
    return {
        "rgb": rgb.reshape(h, w, 3),
        "alpha": (1.0 - T_final).reshape(h, w),
        "depth": depth.reshape(h, w),
        "means2d": means2d,
    }


def look_at_camera(width: int = 64, height: int = 48, distance_m: float = 1.0, f_px: float = 70.0, tilt_rad=0.3):
    """A camera at ``distance_m`` from the origin looking at it, tilted about x and y."""
    R = rot_x(tilt_rad) @ rot_y(-0.5 * tilt_rad)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [0.02, -0.01, distance_m]
    return PinholeCamera(width, height, f_px, 1.1 * f_px, (width - 1) / 2 + 1.3, (height - 1) / 2 - 0.7, T)


def random_splats(n: int, generator: torch.Generator, sh_degree: int = 3, extent_m: float = 0.5) -> Splats:
    """n Gaussians in a cube of side ``extent_m`` at the origin, scales 5 mm..5 cm, any orientation."""
    k = (sh_degree + 1) ** 2
    return Splats(
        means=(torch.rand(n, 3, generator=generator) - 0.5) * extent_m,
        quats=torch.randn(n, 4, generator=generator),
        log_scales=torch.log(0.005 + 0.045 * torch.rand(n, 3, generator=generator)),
        logit_opacities=torch.randn(n, generator=generator) * 1.5,
        sh_dc=torch.randn(n, 3, generator=generator) * 0.8,
        sh_rest=torch.randn(n, k - 1, 3, generator=generator) * 0.2,
    )


def degenerate_splats(camera: PinholeCamera, generator: torch.Generator) -> tuple[Splats, torch.Tensor]:
    """Hard cases plus a few ordinary Gaussians; returns (splats, mask of those that must be culled).

    Rows: tiny (0.01 mm), huge (0.4 m), needle-thin, nearly opaque, almost transparent, behind the
    camera, inside the near plane, partly off-screen left/right/top/bottom, far off-screen (culled by
    the frustum test), and 10 random ones.
    """
    R = camera.T_cam_world[:3, :3]

    def world(x_cam):
        return R.T @ (np.asarray(x_cam, dtype=np.float64) - camera.T_cam_world[:3, 3])

    def ray(px, py, z):
        return world([(px - camera.cx) / camera.fx * z, (py - camera.cy) / camera.fy * z, z])

    w, h = camera.width, camera.height
    rows = [
        (ray(20.3, 15.2, 1.0), [1e-5] * 3, 2.0, False),
        (ray(30.0, 25.0, 1.2), [0.4, 0.3, 0.35], 0.0, False),
        (ray(40.0, 20.0, 0.9), [0.1, 1e-4, 1e-4], 1.0, False),
        (ray(10.0, 30.0, 0.8), [0.02, 0.03, 0.02], 8.0, False),
        (ray(50.0, 10.0, 0.8), [0.02, 0.03, 0.02], -5.0, False),
        (ray(30.0, 20.0, -0.5), [0.05] * 3, 2.0, True),
        (world([0.0, 0.0, 0.005]), [0.05] * 3, 2.0, True),
        (ray(-3.0, 20.0, 1.0), [0.02] * 3, 1.0, False),
        (ray(w + 2.0, 30.0, 1.0), [0.02] * 3, 1.0, False),
        (ray(32.0, -3.0, 1.0), [0.02] * 3, 1.0, False),
        (ray(12.0, h + 2.5, 1.0), [0.02] * 3, 1.0, False),
        (ray(-200.0, 20.0, 1.0), [0.01] * 3, 1.0, True),
        (ray(30.0, 3 * h, 1.0), [0.01] * 3, 1.0, True),
    ]
    special = Splats(
        means=torch.tensor(np.array([r[0] for r in rows]), dtype=torch.float32),
        quats=torch.randn(len(rows), 4, generator=generator),
        log_scales=torch.log(torch.tensor([r[1] for r in rows], dtype=torch.float32)),
        logit_opacities=torch.tensor([r[2] for r in rows], dtype=torch.float32),
        sh_dc=torch.randn(len(rows), 3, generator=generator),
        sh_rest=torch.randn(len(rows), 15, 3, generator=generator) * 0.2,
    )
    ordinary = random_splats(10, generator)
    culled = torch.tensor([r[3] for r in rows] + [False] * 10)
    return Splats(**{k: torch.cat([v, getattr(ordinary, k)]) for k, v in special.tensors().items()}), culled
