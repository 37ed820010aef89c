"""Plain-numpy quaternion helpers of the benchmarks' numpy baselines (Hamilton, scalar
first, body -> NED): the reference implementations the numba kernels are timed against."""

from __future__ import annotations

import math

import numpy as np


def qmul(a, b):
    """Hamilton product a (x) b."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])  # fmt: skip


def qexp(th):
    """Unit quaternion of the rotation vector th (rad)."""
    a = np.linalg.norm(th)
    s = 0.5 if a < 1e-12 else np.sin(a / 2) / a
    return np.concatenate([[np.cos(a / 2)], s * th])


def qlog(q):
    """Rotation vector (rad) of the unit quaternion q."""
    if q[0] < 0:
        q = -q
    n = np.linalg.norm(q[1:])
    return 2.0 * q[1:] if n < 1e-12 else 2.0 * math.atan2(n, q[0]) / n * q[1:]


def qrot(q):
    """Rotation matrix (body -> NED) of the unit quaternion q."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def conj(q):
    """Conjugate (inverse of a unit quaternion)."""
    return np.array([q[0], -q[1], -q[2], -q[3]])
