"""Motion cost in joint space (what the motion-aware planner of activehof.planning.motion
weighs against coverage gain).

The cost of moving from q_a to q_b is a norm of the joint change dq = q_b - q_a (radians):

* ``"l1"`` (default): sum_j w_j |dq_j|, the total rotation of all actuators. It does not depend
  on how a controller synchronises the joints, and adds up over a path.
* ``"l2"``: sqrt(sum_j w_j dq_j^2), the length of the straight joint-space segment.
* ``"linf"``: max_j w_j |dq_j|, the duration of a synchronous move at one speed for every joint.

For continuous joints (a mask), dq is wrapped into [-pi, pi): a multi-turn actuator takes the
short way. An episode's cost is the sum over its consecutive views. The utility
``gain - weight * cost`` is the trade-off of ig_active_reconstruction (Isler et al., ICRA 2016,
its weighted linear utility) and of MA-SCVP (Pan et al.), which weighs coverage against motion.

Shapes: K configurations (K, dof); n candidates.
"""

from __future__ import annotations

import numpy as np

NORMS = ("l1", "l2", "linf")


def joint_deltas(q_from: np.ndarray, q_to: np.ndarray,
                 continuous: np.ndarray | None = None) -> np.ndarray:
    """q_to - q_from (..., dof), continuous joints wrapped into [-pi, pi)."""
    dq = np.asarray(q_to, float) - np.asarray(q_from, float)
    if continuous is None:
        return dq
    wrapped = np.mod(dq + np.pi, 2 * np.pi) - np.pi
    return np.where(np.asarray(continuous, bool), wrapped, dq)


def motion_cost(dq: np.ndarray, norm: str = "l1", weights: np.ndarray | None = None
                ) -> np.ndarray:
    """The cost of joint changes dq (..., dof) under ``norm`` with per-joint ``weights`` (dof,)."""
    if norm not in NORMS:
        raise ValueError(f"unknown motion norm {norm!r}; use one of {NORMS}")
    dq = np.abs(np.asarray(dq, float))
    w = np.ones(dq.shape[-1]) if weights is None else np.asarray(weights, float)
    if w.shape != (dq.shape[-1],) or np.any(w < 0):
        raise ValueError(f"weights must be {dq.shape[-1]} non-negative numbers, got {w}")
    if norm == "l1":
        return (w * dq).sum(axis=-1)
    if norm == "l2":
        return np.sqrt((w * dq**2).sum(axis=-1))
    return (w * dq).max(axis=-1)


def step_costs(path: np.ndarray, norm: str = "l1", weights: np.ndarray | None = None,
               continuous: np.ndarray | None = None) -> np.ndarray:
    """Cost (K - 1,) of each move along a joint path (K, dof)."""
    path = np.asarray(path, float)
    if path.ndim != 2:
        raise ValueError(f"a joint path must be (K, dof), got shape {path.shape}")
    return motion_cost(joint_deltas(path[:-1], path[1:], continuous), norm, weights)


def path_cost(path: np.ndarray, norm: str = "l1", weights: np.ndarray | None = None,
              continuous: np.ndarray | None = None) -> float:
    """Total cost of a joint path (K, dof): the sum of its moves (0 for one configuration)."""
    return float(step_costs(path, norm, weights, continuous).sum())


def candidate_costs(q_now: np.ndarray, q_candidates: np.ndarray, norm: str = "l1",
                    weights: np.ndarray | None = None,
                    continuous: np.ndarray | None = None) -> np.ndarray:
    """Cost (n,) of moving from q_now (dof,) to each candidate's joints (n, dof); inf where a
    candidate has no solution (a NaN row, as :class:`~activehof.robot.reach.ReachResult` gives).
    Both broadcast over leading axes: q (K, 1, dof) and q (1, K, dof) give the (K, K) costs
    between every pair."""
    q_candidates = np.atleast_2d(np.asarray(q_candidates, float))
    cost = motion_cost(joint_deltas(q_now, q_candidates, continuous), norm, weights)
    return np.where(np.isnan(cost), np.inf, cost)
