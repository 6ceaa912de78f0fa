"""Reachability of camera poses: IK within tolerance and limits, and an arm that clears the table
and the object.

Everything is in the robot base frame. The collision model is deliberately simple and
conservative: points sampled along the arm's chain (joint origins, flange, camera centre; see
:meth:`ArmModel.chain_points`) must stay ``clearance`` above the table plane and outside a
keep-out sphere around the object. The clearance stands in for the links' radius (the Jaco2's
actuators are about 4-5 cm in radius).

Shapes: n poses (n, 4, 4); dof joints.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from activehof.robot.arm import ArmModel, IKConfig

REASONS = ("ok", "no_ik", "collision")
"""Per-pose outcome: reached; no IK solution within tolerance and limits; every solution found
hits the table or the object."""

REACH_IK = IKConfig(restarts=6)
"""IK settings of the reachability check. It solves every candidate view at every step, from
every seed when the nearest solution is wanted, so it keeps 6 random restarts: at the robot
cell's radius 40 restarts found no more reachable views (docs/robot.md), while each restart
adds to the ~60 ms an unreachable pose costs."""


@dataclass(frozen=True)
class Workspace:
    """Obstacles of the cell, base frame."""

    table_z: float = 0.0
    """Height of the table surface in the base frame (metres; 0 = the base stands on it)."""
    clearance: float = 0.05
    """How far above the table every chain point must stay (metres): link radius + margin."""
    keep_out_center: tuple[float, float, float] | None = None
    """Centre of a sphere the arm must not enter (the object's bounding sphere), or None."""
    keep_out_radius: float = 0.0
    """Radius of that sphere (metres), margin included."""

    def __post_init__(self) -> None:
        if self.clearance < 0 or self.keep_out_radius < 0:
            raise ValueError("Workspace clearance and keep_out_radius must be >= 0 metres")

    def is_clear(self, points: np.ndarray) -> bool:
        """True when every point (P, 3) is above the table by the clearance and outside the
        keep-out sphere."""
        points = np.asarray(points, float)
        if np.any(points[:, 2] < self.table_z + self.clearance):
            return False
        if self.keep_out_center is not None and self.keep_out_radius > 0:
            d = np.linalg.norm(points - np.asarray(self.keep_out_center), axis=1)
            if np.any(d < self.keep_out_radius):
                return False
        return True


@dataclass
class ReachResult:
    """Reachability of n poses."""

    mask: np.ndarray
    """(n,) bool: the arm reaches the pose."""
    q: np.ndarray
    """(n, dof) joint solutions (continuous joints unwrapped near the reference); NaN rows where
    unreachable."""
    reason: np.ndarray
    """(n,) str: one of :data:`REASONS`."""
    seconds: float
    """Wall time of the whole check."""

    @property
    def n_unreachable(self) -> int:
        return int((~self.mask).sum())

    def summary(self) -> dict:
        """Counts per outcome, plus the mean IK time per pose in milliseconds."""
        out: dict[str, float] = {r: int((self.reason == r).sum()) for r in REASONS}
        out["ms_per_pose"] = 1e3 * self.seconds / max(1, len(self.mask))
        return out


def solve_reachable(arm: ArmModel, target: np.ndarray, workspace: Workspace,
                    q_ref: np.ndarray | None = None, config: IKConfig | None = None,
                    nearest: bool = False) -> tuple[np.ndarray | None, str]:
    """A collision-free IK solution (dof,) for a camera pose ``target`` (4, 4, base frame).

    Seeds: ``q_ref`` (the current joints: a nearby solution means a short move), the same
    configuration turned about joint 1 towards the target (the base joint of an arm like the
    Jaco2 is vertical, so this aims the whole arm), the arm's nominal poses turned the same
    way, and random restarts. Returns the first valid solution, or with ``nearest`` (and a
    q_ref) the valid solution of all seeds closest to q_ref in summed |dq|: an arm with
    several IK branches (elbow, wrist) then takes the shortest move. The solution comes
    unwrapped near q_ref: (q, "ok"); else (None, reason).
    """
    cfg = config or REACH_IK
    if arm.out_of_reach(np.asarray(target)[:3, 3]):
        return None, "no_ik"
    seeds = [] if q_ref is None else [np.asarray(q_ref, float)]
    seeds += [_aim_joint1(arm, s, target) for s in [*seeds, *arm.nominal]]
    rng = np.random.default_rng(cfg.seed)
    # Each attempt is one seed, so that a converged but colliding solution does not stop the
    # search: the next seed may land on the other elbow or wrist branch.
    attempts = np.concatenate([np.array(seeds).reshape(-1, arm.dof),
                               arm.random_configurations(cfg.restarts, rng)])
    found_any, best, best_cost = False, None, np.inf
    for seed in attempts:
        result = arm.ik_from_seed(target, seed, cfg)
        if not result.success:
            continue
        found_any = True
        if not workspace.is_clear(arm.chain_points(result.q)):
            continue
        q = result.q if q_ref is None else arm.unwrap_near(result.q, q_ref)
        if not nearest or q_ref is None:
            return q, "ok"
        cost = float(np.abs(q - q_ref).sum())
        if cost < best_cost:
            best, best_cost = q, cost
    if best is not None:
        return best, "ok"
    return None, ("collision" if found_any else "no_ik")


def reachable(arm: ArmModel, poses: np.ndarray, workspace: Workspace,
              q_ref: np.ndarray | None = None, config: IKConfig | None = None,
              nearest: bool = False) -> ReachResult:
    """Which camera poses (n, 4, 4, base frame) the arm reaches without hitting the workspace.

    Each pose is solved by :func:`solve_reachable` from ``q_ref``, independently of the
    others, so the answer does not depend on the order of the poses.
    """
    poses = np.asarray(poses, float)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"poses must be (n, 4, 4) camera poses, got shape {poses.shape}")
    t0 = time.perf_counter()
    n = len(poses)
    mask = np.zeros(n, dtype=bool)
    q = np.full((n, arm.dof), np.nan)
    reason = np.empty(n, dtype=object)
    for i, pose in enumerate(poses):
        qi, why = solve_reachable(arm, pose, workspace, q_ref, config, nearest)
        reason[i] = why
        if qi is not None:
            mask[i], q[i] = True, qi
    return ReachResult(mask, q, reason.astype(str), time.perf_counter() - t0)


def _aim_joint1(arm: ArmModel, q: np.ndarray, target: np.ndarray) -> np.ndarray:
    """q with joint 1 turned so that the camera's azimuth about the base z axis matches the
    target's (joint 1 of the arm turns about the base's z axis, with the sign of its DH row)."""
    current = arm.fk(arm.clamp(q))[:3, 3]
    goal = np.asarray(target)[:3, 3]
    delta = np.arctan2(goal[1], goal[0]) - np.arctan2(current[1], current[0])
    out = np.array(q, float)
    out[0] += delta / arm.joints[0].sign
    return arm.clamp(out)
