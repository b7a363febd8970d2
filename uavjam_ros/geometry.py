"""Distances between the UAV and the ground nodes, and the coverage ellipse (MODEL.md
section 1), written once. Ground nodes are at z = 0; the UAV flies at `altitude_m`."""
from __future__ import annotations

import numpy as np


def uav_sq_dist_m2(q_xy: np.ndarray, w_xy: np.ndarray, altitude_m: float) -> np.ndarray:
    """D_X[n] = |q[n] - w_X|^2 in 3-D (ground node at z = 0); broadcasts over leading axes."""
    q, w = np.asarray(q_xy, float), np.asarray(w_xy, float)
    # Coordinate by coordinate: no (..., 2) temporary (2-3x faster than an einsum of it).
    dx = q[..., 0] - w[..., 0]
    dy = q[..., 1] - w[..., 1]
    dx *= dx
    dy *= dy
    dx += dy
    dx += altitude_m ** 2
    return dx


def uav_dist_m(q_xy: np.ndarray, w_xy: np.ndarray, altitude_m: float) -> np.ndarray:
    """|q[n] - w_X| in 3-D: the UAV-to-node distance."""
    return np.sqrt(uav_sq_dist_m2(q_xy, w_xy, altitude_m))


def ground_dist_m(p_xy: np.ndarray, w_xy: np.ndarray) -> np.ndarray:
    """|p - w| on the ground (last axis), e.g. Alice to Bob or Bob to an Eve point."""
    return np.linalg.norm(np.asarray(p_xy, float) - np.asarray(w_xy, float), axis=-1)


def ellipse_slack_m(q_xy: np.ndarray, alice_xy: np.ndarray, bob_xy: np.ndarray, a_m: float,
                    altitude_m: float) -> np.ndarray:
    """2a - (|(q, H) - w_a| + |(q, H) - w_b|): >= 0 where the UAV may fly (the 3-D ellipse)."""
    return 2.0 * a_m - (uav_dist_m(q_xy, alice_xy, altitude_m)
                        + uav_dist_m(q_xy, bob_xy, altitude_m))


def scenario_ellipse_slack_m(sc, q_xy: np.ndarray) -> np.ndarray:
    """ellipse_slack_m with the scenario's Alice, Bob, a and altitude."""
    return ellipse_slack_m(q_xy, np.asarray(sc.alice_m[:2], float),
                           np.asarray(sc.bob_m[:2], float), sc.ellipse_a_m, sc.altitude_m)


def fleet_separation_m(q_xy: np.ndarray, altitudes_m) -> np.ndarray:
    """min over pairs k != j of |q_k[n] - q_j[n]| (3-D) per slot n (MODEL.md section 8);
    q_xy is (K, N, 2), altitudes_m (K,); +inf per slot for one vehicle."""
    q = np.asarray(q_xy, float)
    h = np.asarray(altitudes_m, float)
    out = np.full(q.shape[1], np.inf)
    for k in range(q.shape[0]):
        for j in range(k):
            d = q[k] - q[j]
            out = np.minimum(out, np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2 + (h[k] - h[j]) ** 2))
    return out
