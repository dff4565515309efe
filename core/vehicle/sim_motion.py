"""How the MAVLink vehicle simulator moves: straight at its target, within speed limits.

A deliberately simple multirotor: each physics tick moves the pose toward the target
setpoint at no more than the horizontal speed, climb rate and yaw rate of its settings,
and lands exactly on the target once it is within one tick's reach. No inertia, no
wind: the link and the loop are what the simulator exists to exercise.
"""

from __future__ import annotations

import math

from core.sim.kinematics import Pose, wrap_angle


def fly_toward(
    pose: Pose,
    target: Pose,
    dt: float,
    *,
    max_speed_m_s: float,
    max_climb_m_s: float,
    max_yaw_rate_deg_s: float,
) -> Pose:
    """The pose ``dt`` seconds later, flying from ``pose`` at ``target``.

    The ground is the caller's: the pose may be below it when the target is, so that
    arrival is judged against the target itself.
    """
    p = pose
    dx, dy, dz = target.x - p.x, target.y - p.y, target.z - p.z
    dist = math.hypot(dx, dy)
    step = max_speed_m_s * dt
    x, y = (
        (target.x, target.y) if dist <= step else (p.x + dx * step / dist, p.y + dy * step / dist)
    )
    climb = max_climb_m_s * dt
    z = target.z if abs(dz) <= climb else p.z + math.copysign(climb, dz)
    dyaw = wrap_angle(target.yaw - p.yaw)
    turn = math.radians(max_yaw_rate_deg_s) * dt
    yaw = target.yaw if abs(dyaw) <= turn else wrap_angle(p.yaw + math.copysign(turn, dyaw))
    return Pose(x, y, z, yaw)
