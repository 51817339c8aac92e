"""Unit quaternions (w, x, y, z) and the sign-free rotation angle between them."""
from __future__ import annotations

import numpy as np
import torch


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Rotation matrices to unit quaternions (w, x, y, z) with w >= 0.

    Args:
        R: (..., 3, 3) rotation matrices.

    Returns:
        (..., 4) unit quaternions.
    """
    R = np.asarray(R, dtype=np.float64)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    # Shepperd's method: pick the largest of the four candidates to avoid dividing by ~0.
    cand = np.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1
    )
    k = np.argmax(cand, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(cand, k[..., None], -1)[..., 0], 1e-12)) * 2
    q = np.empty(R.shape[:-2] + (4,))
    r = R
    qs = [
        np.stack([s / 4, (r[..., 2, 1] - r[..., 1, 2]) / s, (r[..., 0, 2] - r[..., 2, 0]) / s,
                  (r[..., 1, 0] - r[..., 0, 1]) / s], -1),
        np.stack([(r[..., 2, 1] - r[..., 1, 2]) / s, s / 4, (r[..., 0, 1] + r[..., 1, 0]) / s,
                  (r[..., 0, 2] + r[..., 2, 0]) / s], -1),
        np.stack([(r[..., 0, 2] - r[..., 2, 0]) / s, (r[..., 0, 1] + r[..., 1, 0]) / s, s / 4,
                  (r[..., 1, 2] + r[..., 2, 1]) / s], -1),
        np.stack([(r[..., 1, 0] - r[..., 0, 1]) / s, (r[..., 0, 2] + r[..., 2, 0]) / s,
                  (r[..., 1, 2] + r[..., 2, 1]) / s, s / 4], -1),
    ]
    for i in range(4):
        q = np.where((k == i)[..., None], qs[i], q)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) to rotation matrices.

    Args:
        q: (..., 4) quaternions (normalised here).

    Returns:
        (..., 3, 3) rotation matrices.
    """
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quaternion_angle(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Sign-free rotation angle theta = 2 acos(|q1 . q2|) in radians.

    Args:
        q1: (..., 4) unit quaternions.
        q2: (..., 4) unit quaternions, broadcastable with ``q1``.

    Returns:
        (...) angles in [0, pi].
    """
    # 4 atan2(|q1 - s q2|, |q1 + s q2|) equals 2 acos(|q1 . q2|) but stays accurate near 0,
    # where acos of a rounded dot product loses half the digits.
    s = torch.where((q1 * q2).sum(-1, keepdim=True) < 0, -1.0, 1.0).to(q1.dtype)
    q2s = q2 * s
    return 4 * torch.atan2((q1 - q2s).norm(dim=-1), (q1 + q2s).norm(dim=-1))


def quaternion_angle_np(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """NumPy twin of :func:`quaternion_angle` for the data-preparation side."""
    q1, q2 = np.asarray(q1, np.float64), np.asarray(q2, np.float64)
    q2s = q2 * np.where(np.sum(q1 * q2, -1, keepdims=True) < 0, -1.0, 1.0)
    return 4 * np.arctan2(np.linalg.norm(q1 - q2s, axis=-1), np.linalg.norm(q1 + q2s, axis=-1))


def quaternion_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a * b (the rotation b, then a); (..., 4) (w, x, y, z), broadcastable."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        dim=-1,
    )


def z_quaternion(angle: torch.Tensor) -> torch.Tensor:
    """Rotation about the camera's optical axis (z) by ``angle`` radians; (B,) -> (B, 4) (w, x, y, z)."""
    h = angle / 2
    z = torch.zeros_like(h)
    return torch.stack([torch.cos(h), z, z, torch.sin(h)], dim=-1)


def rotate_pose(q: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Object-to-camera rotations after rolling the camera: ``Rz(angle) R``.

    Args:
        q: (B, 4) quaternions (w, x, y, z).
        angle: (B,) radians.

    Returns:
        (B, 4) quaternions.
    """
    return quaternion_multiply(z_quaternion(angle.to(q.dtype)), q)
