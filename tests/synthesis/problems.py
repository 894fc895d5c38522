"""Test mp-QPs as synthesis requests: a condensed MPC of a chain of integrators, sized by its horizon."""

from __future__ import annotations

from typing import Any

import numpy as np


def double_integrator_request(
    name: str,
    horizon: int,
    *,
    u_max: float = 1.0,
    x_max: float = 10.0,
    r_weight: float = 0.1,
    time_limit: float = 300.0,
    order: int = 2,
) -> dict[str, Any]:
    """min Σ x'x + r u'u over ``horizon`` steps, |u| ≤ u_max, |x| ≤ x_max; θ = x(0) ∈ [-x_max, x_max]ⁿ.

    ``order`` = 2 is the double integrator; 3 a triple integrator, whose partition is far larger.
    """
    n, N = order, horizon
    A = np.triu(np.ones((n, n)))
    B = np.array([[1.0 / (n - i)] for i in range(n)])
    # X = Sx x0 + Su U
    Sx = np.vstack([np.linalg.matrix_power(A, k + 1) for k in range(N)])
    Su = np.zeros((n * N, N))
    for k in range(N):
        for j in range(k + 1):
            Su[n * k : n * k + n, j : j + 1] = np.linalg.matrix_power(A, k - j) @ B
    H = 2 * (Su.T @ Su + r_weight * np.eye(N))
    F = 2 * Su.T @ Sx
    G = np.vstack([np.eye(N), -np.eye(N), Su, -Su])
    w = np.concatenate([u_max * np.ones(2 * N), x_max * np.ones(2 * n * N)])
    E = np.vstack([np.zeros((2 * N, n)), -Sx, Sx])
    return {
        "name": name,
        "kind": "mpqp",
        "spec": {
            "H": H.tolist(),
            "f": [0.0] * N,
            "F": F.tolist(),
            "A": G.tolist(),
            "b": w.tolist(),
            "B": E.tolist(),
            "theta_min": [-x_max] * n,
            "theta_max": [x_max] * n,
            "outputs": [0],
            "parameter_names": [f"x{i + 1}" for i in range(n)],
            "limits": {"time_limit": time_limit},
        },
    }
