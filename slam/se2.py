"""SE2 pose helpers: poses are (x, y, theta) in metres and radians, vectorised over leading axes.

A pose ``a`` maps points from its own frame to the parent frame: p_parent = R(a.theta) p + a.xy.
``compose(a, b)`` is a * b (b expressed in a's frame), ``relative(a, b)`` is inv(a) * b.
"""

from __future__ import annotations

import numpy as np


def wrap_angle(theta):
    """Angle(s) in radians wrapped to [-pi, pi)."""
    return (np.asarray(theta) + np.pi) % (2.0 * np.pi) - np.pi


def rotation(theta: float) -> np.ndarray:
    """2x2 rotation matrix R(theta), theta in radians."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def compose(a, b) -> np.ndarray:
    """a * b for poses (..., 3): b given in a's frame, result in a's parent frame."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def inverse(a) -> np.ndarray:
    """inv(a) for poses (..., 3)."""
    a = np.asarray(a, float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -c * a[..., 0] - s * a[..., 1]
    y = s * a[..., 0] - c * a[..., 1]
    return np.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def relative(a, b) -> np.ndarray:
    """inv(a) * b: pose b expressed in the frame of pose a."""
    return compose(inverse(a), b)


def transform_points(pose, points) -> np.ndarray:
    """Points (N, 2) in the pose's frame, returned (N, 2) in its parent frame (metres)."""
    x, y, theta = np.asarray(pose, float)
    pts = np.asarray(points, float)
    c, s = np.cos(theta), np.sin(theta)
    # element-wise, not pts @ R.T: numpy hands even an (N, 2) x (2, 2) product to a threaded
    # BLAS, whose threads fight the SLAM workers and the merger for the cores (0.03 ms alone,
    # 0.85 ms in a loaded run)
    out = np.empty(pts.shape)
    out[..., 0] = c * pts[..., 0] - s * pts[..., 1] + x
    out[..., 1] = s * pts[..., 0] + c * pts[..., 1] + y
    return out


def to_matrix(pose) -> np.ndarray:
    """3x3 homogeneous matrix of a pose (x, y, theta)."""
    m = np.eye(3)
    m[:2, :2] = rotation(pose[2])
    m[:2, 2] = pose[:2]
    return m


def from_matrix(m) -> np.ndarray:
    """Pose (x, y, theta) of a 3x3 rigid homogeneous matrix (scale, if any, must be removed)."""
    m = np.asarray(m, float)
    return np.array([m[0, 2], m[1, 2], np.arctan2(m[1, 0], m[0, 0])])
