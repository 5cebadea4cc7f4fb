"""Rotation, quaternion and rigid-transform maths: the one place these conventions live.

Conventions (see ARCHITECTURE.md):
- quaternions are stored (w, x, y, z); they may be unnormalised, every function normalises;
- angles are radians inside the package (degrees only at file and CLI edges);
- ``T_a_b`` is a 4x4 matrix mapping homogeneous points from frame b into frame a;
- cameras use OpenCV axes (x right, y down, z forward) and world-to-camera matrices; OpenGL axes
  (x right, y up, z back) appear only where nerfstudio files are read or written.

Functions taking quaternions accept numpy arrays or torch tensors (same maths for both, so the test
reference renderer and the product share one definition). Warp kernels use Warp's own quaternion
type, which is ordered (x, y, z, w): convert with :func:`wxyz_to_xyzw` at the kernel boundary.
"""

from __future__ import annotations

import numpy as np

# OpenCV camera axes -> OpenGL camera axes (flip y and z).
CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


def _stack(xs, axis):
    if isinstance(xs[0], np.ndarray):
        return np.stack(xs, axis=axis)
    import torch

    return torch.stack(xs, dim=axis)


def quat_to_rotmat(q):
    """Rotation matrices (..., 3, 3) from quaternions (..., 4) stored w, x, y, z (normalised here).

    R = I + 2 [[-(y^2+z^2), xy - wz, xz + wy], [xy + wz, -(x^2+z^2), yz - wx], [xz - wy, yz + wx, -(x^2+y^2)]]
    for the unit quaternion (w, x, y, z). Works on numpy arrays and torch tensors (differentiable).
    """
    norm = np.linalg.norm(q, axis=-1, keepdims=True) if isinstance(q, np.ndarray) else q.norm(dim=-1, keepdim=True)
    unit = q / norm
    w, x, y, z = unit[..., 0], unit[..., 1], unit[..., 2], unit[..., 3]
    rows = [
        _stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        _stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        _stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ]
    return _stack(rows, -2)


def rotmat_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4), w >= 0, stored w, x, y, z, from rotation matrices (..., 3, 3).

    Shepperd's method: pick the largest of (trace, R00, R11, R22) for numerical stability.
    """
    R = np.asarray(R, dtype=np.float64)
    flat = R.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for i, m in enumerate(flat):
        t = np.trace(m)
        if t > max(m[0, 0], m[1, 1], m[2, 2]):
            s = 2.0 * np.sqrt(1.0 + t)
            q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
            s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
            q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
        elif m[1, 1] >= m[2, 2]:
            s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
            q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
        else:
            s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
            q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
        q = np.asarray(q)
        out[i] = q if q[0] >= 0 else -q
    return (out / np.linalg.norm(out, axis=1, keepdims=True)).reshape(R.shape[:-2] + (4,))


def wxyz_to_xyzw(q):
    """Reorder quaternions from storage order (w, x, y, z) to Warp/Rerun order (x, y, z, w)."""
    return q[..., [1, 2, 3, 0]]


def xyzw_to_wxyz(q):
    """Reorder quaternions from Warp/Rerun order (x, y, z, w) to storage order (w, x, y, z)."""
    return q[..., [3, 0, 1, 2]]


def quat_multiply(a, b):
    """Hamilton product a * b of quaternions stored w, x, y, z (rotation b first, then a).

    Works on numpy arrays and torch tensors; shapes broadcast over the leading dimensions.
    """
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return _stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        -1,
    )


def angle_between_deg(a, b):
    """The unsigned angle [deg, 0-180] between directions a and b [deg] (scalars or arrays)."""
    return np.abs((np.asarray(a) - b + 180.0) % 360.0 - 180.0)


def rot_x(angle_rad: float) -> np.ndarray:
    """Rotation by angle_rad [rad] about +x (right-handed)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> np.ndarray:
    """Rotation by angle_rad [rad] about +y (right-handed)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> np.ndarray:
    """Rotation by angle_rad [rad] about +z (right-handed)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def twist_about_z(R: np.ndarray) -> float:
    """The turn [rad] about +z in the swing-twist split R = S Rz(turn), S about a horizontal axis
    (a tilt): 2 atan2(q_z, q_w) of R's quaternion (exact, since the tilt adds nothing to q_w, q_z)."""
    q = rotmat_to_quat(R)
    return float(2.0 * np.arctan2(q[3], q[0]))


def rotvec_to_rotmat(v: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: rotation of |v| radians about v/|v|, R = I + sin(t) K + (1 - cos(t)) K^2."""
    v = np.asarray(v, dtype=np.float64)
    angle = np.linalg.norm(v)
    if angle < 1e-12:
        return np.eye(3) + skew(v)
    K = skew(v / angle)
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def rotmat_to_rotvec(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector (axis * angle [rad]) of a rotation matrix, through its quaternion."""
    q = rotmat_to_quat(R)
    s = np.linalg.norm(q[1:])
    if s < 1e-12:
        return 2.0 * q[1:]
    return q[1:] / s * (2.0 * np.arctan2(s, q[0]))


def rotation_to_z(up) -> np.ndarray:
    """A rotation taking the unit vector ``up`` to +z (the identity when it already is +z)."""
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    axis = np.cross(up, [0.0, 0.0, 1.0])
    s, c = np.linalg.norm(axis), up[2]
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    return rotvec_to_rotmat(axis / s * np.arctan2(s, c))


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix [v]_x with [v]_x w = v x w."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def is_rotation(R: np.ndarray, atol: float = 1e-6) -> bool:
    """True when R is a proper rotation: R^T R = I and det R = +1, to atol."""
    R = np.asarray(R, dtype=np.float64)
    return (
        R.shape == (3, 3)
        and bool(np.all(np.isfinite(R)))
        and np.allclose(R.T @ R, np.eye(3), atol=atol)
        and abs(np.linalg.det(R) - 1.0) < atol
    )


def make_transform(R: np.ndarray, t) -> np.ndarray:
    """4x4 rigid transform [[R, t], [0, 1]]."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform: [[R^T, -R^T t], [0, 1]]."""
    R, t = T[:3, :3], T[:3, 3]
    return make_transform(R.T, -R.T @ t)


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to points (N, 3): p' = R p + t."""
    return np.asarray(points) @ T[:3, :3].T + T[:3, 3]


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle [deg] of the rotation R (0 for identity), from trace(R) = 1 + 2 cos(angle)."""
    c = np.clip((np.trace(np.asarray(R)[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(c)))


def transform_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(rotation error [deg], translation error [m]) of T_est against T_true, from T_true^-1 T_est."""
    D = invert_transform(T_true) @ T_est
    return rotation_angle_deg(D[:3, :3]), float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]))


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """World-to-camera 4x4 (OpenCV axes) of a camera at ``eye`` looking at ``target`` [m].

    The camera's z axis points at the target, x to the right and y down in the image, with the
    world ``up`` appearing up in the image.
    """
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: viewing direction is parallel to the up vector")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R_world_cam = np.stack([x, y, z], axis=1)
    return invert_transform(make_transform(R_world_cam, eye))


def opencv_w2c_to_opengl_c2w(T_cam_world: np.ndarray) -> np.ndarray:
    """nerfstudio's camera-to-world (OpenGL axes) from a world-to-camera matrix (OpenCV axes)."""
    return invert_transform(T_cam_world) @ CV_TO_GL


def opengl_c2w_to_opencv_w2c(c2w_gl: np.ndarray) -> np.ndarray:
    """World-to-camera (OpenCV axes) from nerfstudio's camera-to-world (OpenGL axes)."""
    return invert_transform(np.asarray(c2w_gl, dtype=np.float64) @ CV_TO_GL)
