"""PX4's horizontal auto-mode trajectory: jerk-limited, braking into every waypoint as PositionSmoothing does.

Why: PX4 does not fly a waypoint like a spring. Its trajectory generator (``PositionSmoothing``,
``VelocitySmoothing``) limits jerk (MPC_JERK_AUTO, 4 m/s^3) and acceleration (MPC_ACC_HOR, 3 m/s^2)
and caps the speed so that it can still brake to the waypoint with those limits
(``math::trajectory::computeMaxSpeedFromDistance``). Close to a waypoint that cap is low (0.6 m/s at
1 m, 1.3 m/s at 2.3 m), so on PX4 SITL a photo 2.5 m from the last took 2.5-3 s and the vehicle was
still moving at ~0.8 m/s when the hold of a 2 m acceptance radius ended and the photo was taken
(recorded box survey, 2026-12-23). The simulator's old point mass (speed ~ 1.2/s x distance, average
acceleration 2 m/s^2) arrived sooner and slower: first-to-last photo 155 s vs PX4's 214 s.

The vehicle trails the setpoint through PX4's position and velocity loops and SIH's drag
(:class:`Tracker`), so it reaches a waypoint's acceptance radius later than the setpoint does.

>>> round(max_speed_from_distance(4.0, 3.0, 1.0), 2), round(max_speed_from_distance(4.0, 3.0, 15.0), 2)
(0.62, 6.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Tracker", "Trajectory", "max_speed_from_distance"]


def max_speed_from_distance(jerk: float, accel: float, distance: float, final_speed: float = 0.0) -> float:
    """The fastest speed from which the vehicle can still brake to ``final_speed`` within ``distance``
    with the given jerk and acceleration limits (PX4 ``TrajMath.hpp``, the same formula)."""
    b = 4.0 * accel * accel / jerk
    c = -2.0 * accel * max(0.0, distance) - final_speed * final_speed
    return max(0.5 * (-b + math.sqrt(b * b - 4.0 * c)), final_speed)


def _clamp_norm(x: float, y: float, limit: float) -> tuple[float, float]:
    norm = math.hypot(x, y)
    if norm <= limit or norm < 1e-12:
        return x, y
    return x / norm * limit, y / norm * limit


@dataclass
class Trajectory:
    """The horizontal trajectory setpoint (north, east; velocity; acceleration) in the estimator's frame."""

    n: float = 0.0
    e: float = 0.0
    vn: float = 0.0
    ve: float = 0.0
    an: float = 0.0
    ae: float = 0.0

    def reset(self, n: float, e: float, vn: float, ve: float) -> None:
        """Start from the vehicle's state (PX4 resets the smoothing when a flight task starts)."""
        self.n, self.e, self.vn, self.ve, self.an, self.ae = n, e, vn, ve, 0.0, 0.0

    def step(
        self, dt: float, target: tuple[float, float], speed: float, accel: float, jerk: float
    ) -> tuple[float, float]:
        """Advance ``dt`` towards ``target`` (stopping there) and return the new setpoint velocity."""
        dn, de = target[0] - self.n, target[1] - self.e
        dist = math.hypot(dn, de)
        cap = min(speed, max_speed_from_distance(jerk, accel, dist))
        want_n, want_e = (dn / dist * cap, de / dist * cap) if dist > 1e-4 else (0.0, 0.0)
        dvn, dve = want_n - self.vn, want_e - self.ve
        dv = math.hypot(dvn, dve)
        # The acceleration that still lets the jerk limit bring it back to 0 as the velocity arrives.
        a_mag = min(accel, math.sqrt(2.0 * jerk * dv), dv / dt)
        a_goal = (dvn / dv * a_mag, dve / dv * a_mag) if dv > 1e-9 else (0.0, 0.0)
        dan, dae = _clamp_norm(a_goal[0] - self.an, a_goal[1] - self.ae, jerk * dt)
        self.an, self.ae = self.an + dan, self.ae + dae
        self.vn, self.ve = self.vn + self.an * dt, self.ve + self.ae * dt
        self.n, self.e = self.n + self.vn * dt, self.e + self.ve * dt
        return self.vn, self.ve


@dataclass
class Tracker:
    """PX4's position and velocity loops flying the SIH airframe after the trajectory setpoint.

    Velocity setpoint = setpoint velocity + MPC_XY_P x position error; acceleration = setpoint
    acceleration + MPC_XY_VEL_P_ACC x velocity error + the integral (MPC_XY_VEL_I_ACC) of it; the
    airframe then loses SIH_KDV x velocity to drag (SIH's quadrotor: 1 N per m/s on 1 kg), which PX4
    does not feed forward. So along a leg the vehicle first flies ~1.8/2.8 of its setpoint speed and
    the integrator makes the rest up over seconds: on PX4 SITL the setpoint said 3.3 m/s while the
    vehicle flew 2.2 m/s (recorded box survey), and every leg took longer than the trajectory alone.
    """

    i_n: float = 0.0
    i_e: float = 0.0

    def reset(self) -> None:
        """Clear the integrator (on the ground, as PX4 does before take-off)."""
        self.i_n = self.i_e = 0.0

    def velocity(
        self,
        traj: Trajectory,
        state: tuple[float, float, float, float],
        dt: float,
        gains: tuple[float, float, float, float],
    ) -> tuple[float, float]:
        """The vehicle's velocity after ``dt``; ``state`` is (n, e, vn, ve), ``gains`` are
        (MPC_XY_P, MPC_XY_VEL_P_ACC, MPC_XY_VEL_I_ACC, SIH_KDV)."""
        n, e, vn, ve = state
        kp, kv, ki, drag = gains
        err_n = traj.vn + kp * (traj.n - n) - vn
        err_e = traj.ve + kp * (traj.e - e) - ve
        self.i_n += ki * err_n * dt
        self.i_e += ki * err_e * dt
        acc_n = traj.an + kv * err_n + self.i_n - drag * vn
        acc_e = traj.ae + kv * err_e + self.i_e - drag * ve
        return vn + acc_n * dt, ve + acc_e * dt
