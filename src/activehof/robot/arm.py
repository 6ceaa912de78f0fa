"""Arm kinematics on Pinocchio: a serial arm built from DH rows, FK, Jacobians and CLIK inverse
kinematics with joint limits and restarts.

Frames: every pose here is in the robot **base** frame (z up through joint 1). The ``flange``
frame is the last DH frame; the ``camera`` frame is ``flange @ camera_to_flange`` (the hand-eye
transform), an OpenCV optical frame (+z along the optical axis) like every camera in activehof.

Shapes: dof joints; S seeds (S, dof); P points (P, 3).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from activehof.robot.jaco2 import JACO2_CANDLE, JACO2_HOME, JACO2_JOINTS, DHJoint

try:
    import pinocchio as pin
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise ImportError("activehof.robot needs Pinocchio for the arm's kinematics: "
                      "pip install 'activehof[robot]' (the PyPI package 'pin')") from exc


def _dh_fixed(joint: DHJoint) -> pin.SE3:
    """The constant part of a DH row after the joint turns: Rz(offset) Tz(d) Tx(a) Rx(alpha)."""
    co, so = math.cos(joint.offset), math.sin(joint.offset)
    ca, sa = math.cos(joint.alpha), math.sin(joint.alpha)
    m = np.array([[co, -so * ca, so * sa, joint.a * co],
                  [so, co * ca, -co * sa, joint.a * so],
                  [0.0, sa, ca, joint.d],
                  [0.0, 0.0, 0.0, 1.0]])
    return pin.SE3(m)


def dh_model(joints: Sequence[DHJoint], name: str = "arm") -> pin.Model:
    """A Pinocchio model of a serial revolute arm from classic DH rows, with a ``flange`` frame.

    Joint i turns about z_{i-1} (axis sign * z, so theta = sign * q + offset); the constant rest
    of row i places joint i + 1 (and the flange after the last row). Continuous joints get
    limits of +-2 pi in the model; :class:`ArmModel` wraps them into [-pi, pi).
    """
    if len(joints) == 0:
        raise ValueError("dh_model needs at least one DH joint")
    model = pin.Model()
    model.name = name
    parent, placement = 0, pin.SE3.Identity()
    big = np.full(1, 1e3)  # effort/velocity limits: not used by kinematics
    for i, joint in enumerate(joints, start=1):
        lo, hi = (-2 * math.pi, 2 * math.pi) if joint.continuous else (joint.lower, joint.upper)
        axis = np.array([0.0, 0.0, joint.sign])
        parent = model.addJoint(parent, pin.JointModelRevoluteUnaligned(axis), placement,
                                f"joint_{i}", big, big, np.full(1, lo), np.full(1, hi))
        model.addJointFrame(parent)
        placement = _dh_fixed(joint)
    model.addFrame(pin.Frame("flange", parent, placement, pin.FrameType.OP_FRAME))
    return model


@dataclass(frozen=True)
class IKConfig:
    """Settings of the CLIK inverse kinematics (damped least squares on the log6 error)."""

    pos_tol: float = 1e-3
    """Accepted camera position error (metres)."""
    rot_tol: float = math.radians(0.5)
    """Accepted camera orientation error (radians)."""
    max_iters: int = 80
    """CLIK iterations per seed (successful solves of the Jaco2 take 10-50)."""
    step: float = 0.8
    """Fraction of the damped Gauss-Newton step taken per iteration (Pinocchio's DT)."""
    damping: float = 1e-3
    """Damping of J J^T (squared, m^2 / rad^2): keeps steps bounded near singularities."""
    max_step: float = 0.5
    """Largest joint change per iteration (radians), so that a step cannot jump branches."""
    restarts: int = 20
    """Random seeds tried after the given ones. 6 missed 7 of 3000 random reachable Jaco2
    poses and 20 none; the reachability check of every candidate view keeps 6 (REACH_IK in
    robot/reach.py)."""
    seed: int = 0
    """Seed of the random restarts (solutions are reproducible)."""


@dataclass
class IKResult:
    """Outcome of one IK solve."""

    q: np.ndarray
    """(dof,) best joint angles found (continuous joints wrapped into [-pi, pi))."""
    success: bool
    """Position and orientation errors within tolerance and every joint within its limits."""
    pos_err: float
    """Camera position error of ``q`` (metres)."""
    rot_err: float
    """Camera orientation error of ``q`` (radians)."""
    seeds_tried: int
    """Seeds tried until success (or all of them)."""


class ArmModel:
    """A serial arm with a wrist camera: FK, Jacobians, joint limits and IK (in the base frame).

    joints: DH rows. camera_to_flange: (4, 4) hand-eye transform, p_flange = T @ p_camera
    (default identity: the camera at the flange, looking along the flange's z axis).
    """

    def __init__(self, joints: Sequence[DHJoint], camera_to_flange: np.ndarray | None = None,
                 name: str = "arm", nominal: Sequence[Sequence[float]] = ()):
        self.joints = tuple(joints)
        self.model = dh_model(self.joints, name)
        self.flange_frame = self.model.getFrameId("flange")
        hand_eye = np.eye(4) if camera_to_flange is None else _check_pose(camera_to_flange,
                                                                           "camera_to_flange")
        self.camera_frame = self.model.addFrame(pin.Frame(
            "camera", self.model.frames[self.flange_frame].parentJoint,
            self.model.frames[self.flange_frame].placement * pin.SE3(hand_eye),
            pin.FrameType.OP_FRAME))
        self.camera_to_flange = hand_eye
        self.data = self.model.createData()
        self.dof = self.model.nq
        self.continuous = np.array([j.continuous for j in self.joints])
        self.lower = np.where(self.continuous, -np.inf, [j.lower for j in self.joints])
        self.upper = np.where(self.continuous, np.inf, [j.upper for j in self.joints])
        self.nominal = np.array([self.clamp(np.asarray(q, float)) for q in nominal]).reshape(
            -1, self.dof)
        self.reach_root, self.reach_radius = self._reach_bound()

    @classmethod
    def jaco2(cls, camera_to_flange: np.ndarray | None = None) -> ArmModel:
        """The Kinova Jaco2 6-DOF (activehof.robot.jaco2), seeded from its home and candle poses."""
        return cls(JACO2_JOINTS, camera_to_flange, name="jaco2_6dof",
                   nominal=(JACO2_HOME, JACO2_CANDLE))

    # --- joint space -----------------------------------------------------------------------
    def wrap(self, q: np.ndarray) -> np.ndarray:
        """Continuous joints wrapped into [-pi, pi); others unchanged. (..., dof) -> same."""
        q = np.asarray(q, dtype=float)
        wrapped = np.mod(q + np.pi, 2 * np.pi) - np.pi
        return np.where(self.continuous, wrapped, q)

    def clamp(self, q: np.ndarray) -> np.ndarray:
        """Wrap continuous joints and clip limited ones into their limits, (dof,) -> (dof,)."""
        return np.clip(self.wrap(q), self.lower, self.upper)

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        """Every limited joint of q (dof,) lies within its limits."""
        q = np.asarray(q, float)
        return bool(np.all((q >= self.lower - tol) & (q <= self.upper + tol)))

    def unwrap_near(self, q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
        """The configuration equal to q (dof,) that is nearest q_ref: continuous joints shifted
        by whole turns to within pi of q_ref (what a multi-turn actuator would be commanded)."""
        q, q_ref = np.asarray(q, float), np.asarray(q_ref, float)
        shifted = q_ref + np.mod(q - q_ref + np.pi, 2 * np.pi) - np.pi
        return np.where(self.continuous, shifted, q)

    def random_configurations(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n configurations (n, dof) uniform within the limits (continuous: [-pi, pi))."""
        lo = np.where(self.continuous, -np.pi, self.lower)
        hi = np.where(self.continuous, np.pi, self.upper)
        return rng.uniform(lo, hi, size=(n, self.dof))

    # --- kinematics ------------------------------------------------------------------------
    def _frame(self, frame: str) -> int:
        if frame == "camera":
            return self.camera_frame
        if frame == "flange":
            return self.flange_frame
        raise ValueError(f"unknown frame {frame!r}; use 'camera' or 'flange'")

    def fk(self, q: np.ndarray, frame: str = "camera") -> np.ndarray:
        """Pose (4, 4) of the ``camera`` (default) or ``flange`` frame in the base frame."""
        q = self._check_q(q)
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self._frame(frame)].homogeneous.copy()

    def jacobian(self, q: np.ndarray, frame: str = "camera") -> np.ndarray:
        """Frame Jacobian (6, dof) in the frame's own (LOCAL) coordinates: [v; omega]."""
        q = self._check_q(q)
        fid = self._frame(frame)
        return pin.computeFrameJacobian(self.model, self.data, q, fid, pin.ReferenceFrame.LOCAL)

    def chain_points(self, q: np.ndarray, per_segment: int = 4) -> np.ndarray:
        """Points (P, 3) along the arm from joint 2 to the camera, in the base frame.

        The polyline through the origins of joints 2..dof, the flange and the camera centre,
        each segment sampled at ``per_segment`` points (end points included once). Joint 1's
        origin sits on the base, which stands on the table, so it is not part of the chain
        that must clear the table.
        """
        q = self._check_q(q)
        pin.framesForwardKinematics(self.model, self.data, q)
        origins = [self.data.oMi[j].translation for j in range(2, self.model.njoints)]
        origins += [self.data.oMf[self.flange_frame].translation,
                    self.data.oMf[self.camera_frame].translation]
        nodes = np.array(origins)
        t = np.linspace(0.0, 1.0, per_segment + 1)[:-1]
        seg = nodes[:-1, None, :] + t[None, :, None] * (nodes[1:] - nodes[:-1])[:, None, :]
        return np.concatenate([seg.reshape(-1, 3), nodes[-1:]])

    def _reach_bound(self) -> tuple[np.ndarray, float]:
        """A point fixed in the base frame and the longest distance the camera can be from it.

        The distances between consecutive chain nodes (joint origins, flange, camera) are
        constant, because each pair lies on one rigid body; their sum bounds the reach from the
        first node. That node is joint 2's origin when it lies on joint 1's axis (as for the
        Jaco2: the shoulder), else joint 1's origin, the base origin.
        """
        q0 = np.zeros(self.dof)
        nodes = self.chain_points(q0, per_segment=1)
        radius = float(np.linalg.norm(np.diff(nodes, axis=0), axis=1).sum())
        axis_z = self.joints[0].sign * np.array([0.0, 0.0, 1.0])
        if np.linalg.norm(np.cross(nodes[0], axis_z)) < 1e-9:
            return nodes[0], radius
        return np.zeros(3), radius + float(np.linalg.norm(nodes[0]))

    def out_of_reach(self, position: np.ndarray) -> bool:
        """True when no configuration can put the camera centre at ``position`` (3,): a quick
        test before IK (the converse does not hold)."""
        return bool(np.linalg.norm(np.asarray(position, float) - self.reach_root)
                    > self.reach_radius)

    # --- inverse kinematics ----------------------------------------------------------------
    def ik(self, target: np.ndarray, seeds: np.ndarray | None = None,
           config: IKConfig | None = None, frame: str = "camera") -> IKResult:
        """Joint angles that put ``frame`` at ``target`` (4, 4, base frame).

        Tries ``seeds`` (S, dof) in order, then the arm's nominal configurations, then
        ``config.restarts`` random ones, and returns the first within tolerance and limits
        (else the most accurate attempt, with success False).
        """
        cfg = config or IKConfig()
        target = _check_pose(target, "IK target")
        given = np.empty((0, self.dof)) if seeds is None else np.atleast_2d(
            np.asarray(seeds, float))
        if given.shape[1] != self.dof:
            raise ValueError(f"IK seeds must be (S, {self.dof}), got {given.shape}")
        rng = np.random.default_rng(cfg.seed)
        candidates = np.concatenate([given, self.nominal,
                                     self.random_configurations(cfg.restarts, rng)])
        if len(candidates) == 0:
            raise ValueError("IK has no seed to start from: pass seeds, give the arm nominal "
                             "configurations or set IKConfig.restarts >= 1")
        best: IKResult | None = None
        for k, seed in enumerate(candidates, start=1):
            result = self.ik_from_seed(target, seed, cfg, frame)
            result.seeds_tried = k
            if result.success:
                return result
            if best is None or result.pos_err + result.rot_err < best.pos_err + best.rot_err:
                best = result
        if best is None:  # unreachable: candidates is not empty, so the loop ran
            raise RuntimeError("IK tried no seed")
        best.seeds_tried = len(candidates)
        return best

    def ik_from_seed(self, target: np.ndarray, seed: np.ndarray, config: IKConfig | None = None,
                     frame: str = "camera") -> IKResult:
        """One CLIK run from ``seed`` (dof,) towards ``target`` (4, 4, base frame)."""
        cfg = config or IKConfig()
        target_se3 = pin.SE3(_check_pose(target, "IK target"))
        q, pos_err, rot_err = self._clik(target_se3, self.clamp(self._check_q(seed)),
                                         self._frame(frame), cfg)
        ok = pos_err <= cfg.pos_tol and rot_err <= cfg.rot_tol and self.within_limits(q)
        return IKResult(q, ok, pos_err, rot_err, 1)

    def _clik(self, target: pin.SE3, q: np.ndarray, fid: int, cfg: IKConfig
              ) -> tuple[np.ndarray, float, float]:
        """One CLIK run from q: damped least squares on the log6 error with projected limits.

        Follows Pinocchio's documented inverse-kinematics example
        (stack-of-tasks/pinocchio, examples/inverse-kinematics.py: err = log6(oMf^-1 oMdes),
        J = -Jlog6(iMd^-1) J_frame, v = -J^T (J J^T + damp I)^-1 err, q = integrate(q, v DT)),
        with a capped step and the joint limits enforced after every step (projection).
        """
        model, data = self.model, self.data
        eye = np.eye(6)
        for _ in range(cfg.max_iters):
            pin.framesForwardKinematics(model, data, q)
            i_m_d = data.oMf[fid].actInv(target)
            err = pin.log6(i_m_d).vector
            pos_err, rot_err = float(np.linalg.norm(i_m_d.translation)), float(
                np.linalg.norm(err[3:]))
            if pos_err <= 0.1 * cfg.pos_tol and rot_err <= 0.1 * cfg.rot_tol:
                break
            jac = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL)
            jac = -pin.Jlog6(i_m_d.inverse()) @ jac
            v = -jac.T @ np.linalg.solve(jac @ jac.T + cfg.damping * eye, err)
            v *= cfg.step
            peak = np.max(np.abs(v))
            if peak > cfg.max_step:
                v *= cfg.max_step / peak
            q = self.clamp(pin.integrate(model, q, v))
        pin.framesForwardKinematics(model, data, q)
        i_m_d = data.oMf[fid].actInv(target)
        return (q, float(np.linalg.norm(i_m_d.translation)),
                float(np.linalg.norm(pin.log3(i_m_d.rotation))))

    def _check_q(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.dof,) or not np.all(np.isfinite(q)):
            raise ValueError(f"joint angles must be a finite ({self.dof},) vector, got shape "
                             f"{q.shape}")
        return q


def _check_pose(pose: np.ndarray, what: str) -> np.ndarray:
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        raise ValueError(f"{what} must be a finite 4x4 rigid transform, got shape {pose.shape}")
    if not np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-6) or not np.allclose(
            pose[3], [0, 0, 0, 1]):
        raise ValueError(f"{what} is not a rigid transform (its rotation is not orthonormal "
                         "or its last row is not [0, 0, 0, 1])")
    return pose
