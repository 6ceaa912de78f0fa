"""The Kinova Jaco2 6-DOF arm (j2n6s300, curved 60-degree wrist) from its published DH table.

Source: Kinova, "Jaco2 6 DOF Advanced Specification Guide" (DH parameters, classic convention),
the table Kinova also ships in its kinova-ros driver; the lengths agree with the j2n6s300 URDF of
``Kinovarobotics/kinova-ros`` (kinova_description/urdf/j2n6s300.xacro: base-to-shoulder
0.15675 + 0.11875 = D1, upper arm 0.410 = D2, forearm 0.2073 = D3, wrist links
|(0.03703, 0.06414)| = 0.0741 = D4 = D5 at pi/3 to each other, hand 0.1600 = D6).

Classic DH, one row per joint: T_{i-1,i} = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i), with the
Kinova joint angle q_i (what the arm's firmware reports) entering as theta_i = sign_i q_i +
offset_i. Values are in docs/robot.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class DHJoint:
    """One revolute joint in the classic DH convention, with its limits."""

    alpha: float
    """Twist about x_i (radians)."""
    a: float
    """Link length along x_i (metres)."""
    d: float
    """Offset along z_{i-1} (metres)."""
    sign: float = 1.0
    """theta_i = sign * q + offset: +1 or -1 (the Jaco's first joint turns the other way)."""
    offset: float = 0.0
    """Constant added to theta_i (radians)."""
    lower: float = -math.pi
    """Lowest joint angle q (radians); ignored for a continuous joint."""
    upper: float = math.pi
    """Highest joint angle q (radians); ignored for a continuous joint."""
    continuous: bool = False
    """The actuator turns without limit (angles are equal modulo 2 pi)."""

    def __post_init__(self) -> None:
        if self.sign not in (1.0, -1.0):
            raise ValueError(f"DHJoint.sign must be +1 or -1, got {self.sign}")
        if not self.continuous and not self.lower < self.upper:
            raise ValueError(f"DHJoint limits need lower < upper, got {self.lower}, {self.upper}")


# Lengths of the Jaco2 6-DOF (metres), Kinova's names.
D1, D2, D3, D4, D5, D6, E2 = 0.2755, 0.4100, 0.2073, 0.0741, 0.0741, 0.1600, 0.0098
WRIST_HALF_ANGLE = math.pi / 6  # "aa": half of the 60-degree bend of each wrist actuator
_SA, _S2A = math.sin(WRIST_HALF_ANGLE), math.sin(2 * WRIST_HALF_ANGLE)
D4B = D3 + _SA / _S2A * D4
D5B = _SA / _S2A * D4 + _SA / _S2A * D5
D6B = _SA / _S2A * D5 + D6

# Kinova's mechanical limits of the Jaco2 6-DOF: actuators 2 and 3 stop at 47..313 and
# 19..341 degrees; actuators 1, 4, 5 and 6 turn continuously.
JACO2_JOINTS: tuple[DHJoint, ...] = (
    DHJoint(alpha=math.pi / 2, a=0.0, d=D1, sign=-1.0, offset=0.0, continuous=True),
    DHJoint(alpha=math.pi, a=D2, d=0.0, offset=-math.pi / 2,
            lower=math.radians(47), upper=math.radians(313)),
    DHJoint(alpha=math.pi / 2, a=0.0, d=-E2, offset=math.pi / 2,
            lower=math.radians(19), upper=math.radians(341)),
    DHJoint(alpha=2 * WRIST_HALF_ANGLE, a=0.0, d=-D4B, continuous=True),
    DHJoint(alpha=2 * WRIST_HALF_ANGLE, a=0.0, d=-D5B, offset=-math.pi, continuous=True),
    DHJoint(alpha=math.pi, a=0.0, d=-D6B, offset=math.pi / 2, continuous=True),
)

# Named configurations in Kinova angles (radians). HOME is the driver's home position; CANDLE
# points the arm straight up (every actuator at 180 degrees).
JACO2_HOME = (4.80, 2.92, 1.00, 4.20, 1.44, 1.32)
JACO2_CANDLE = (math.pi,) * 6
