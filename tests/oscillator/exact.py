"""Exact solution of the coupled oscillators (test reference)."""
from __future__ import annotations

import numpy as np


def exact_solution(times, m1, m2, k1, k2, kc, x10, x20, v10=0.0, v20=0.0):
    """Positions and velocities [x1, x2, v1, v2] at ``times`` (matrix exponential)."""
    from scipy.linalg import expm
    K = np.array([[k1 + kc, -kc], [-kc, k2 + kc]])
    Minv = np.diag([1.0 / m1, 1.0 / m2])
    A = np.zeros((4, 4))
    A[:2, 2:] = np.eye(2)
    A[2:, :2] = -Minv @ K
    s0 = np.array([x10, x20, v10, v20])
    return np.array([expm(A * t) @ s0 for t in times])
