"""Crazyflie 2.1 physical, controller and battery parameters as data, each with its unit and source."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

GRAVITY = 9.81  # m/s², firmware GRAVITY_MAGNITUDE


@dataclass(frozen=True)
class Quadrotor:
    """Rigid-body and motor parameters of a stock Crazyflie 2.1 (X configuration)."""

    mass: float = 0.029  # kg; firmware default `CF_MASS` (crazyflie-firmware platform_defaults_cf2.h)
    arm: float = 0.046  # m, centre to motor axis (Bitcraze datasheet, 92 mm motor-to-motor diagonal)
    inertia: tuple[float, float, float] = (1.395e-5, 1.436e-5, 2.173e-5)  # kg·m² (Förster 2015, ETH thesis)
    max_motor_thrust: float = 0.12  # N per motor, stock 7x16 motors + propellers (thrust-to-weight ≈ 1.7)
    motor_time_constant: float = 0.02  # s, first-order motor/propeller lag ("tens of ms", Förster 2015)
    torque_per_thrust: float = 0.005964  # m, yaw drag torque / thrust of one propeller (Förster 2015)
    drag: tuple[float, float, float] = (0.5e-2, 0.5e-2, 1.0e-2)  # N/(m/s)², parasitic drag (rotorpy)
    #: Relative σ of each motor's thrust error (air turbulence, propeller and motor variation), an
    #: Ornstein–Uhlenbeck walk with the correlation time below; calibrated so that a hovering drone with
    #: motion capture keeps Crazyswarm's 0.58 cm mean error (Preiss et al. 2017). 0 for the ideal drone.
    thrust_noise: float = 0.008
    thrust_noise_time: float = 0.05  # s

    def allocation(self) -> np.ndarray:
        """Matrix (4, 4) mapping motor thrusts (M1..M4, N) to [thrust (N), roll, pitch, yaw torque (N·m)].

        Motor order of the Crazyflie X frame (x forward): M1 front-right (+x, -y), M2 back-right (-x, -y),
        M3 back-left (-x, +y), M4 front-left (+x, +y); M1 and M3 turn counter-clockwise seen from above.
        """
        r = self.arm / np.sqrt(2.0)
        x = np.array([r, -r, -r, r])
        y = np.array([-r, -r, r, r])
        spin = np.array([-1.0, 1.0, -1.0, 1.0])  # sign of the reaction torque about +z
        return np.vstack([np.ones(4), y, -x, spin * self.torque_per_thrust])


@dataclass(frozen=True)
class MellingerGains:
    """Mellinger controller gains in acceleration units (firmware defaults divided by the 0.029 kg mass).

    The firmware's attitude gains are PWM-scaled; here the attitude loop is written as angular acceleration
    (s⁻² on the rotation error, s⁻¹ on the rate error), tuned for the same ≈ 20 rad/s bandwidth.
    """

    kp_xy: float = 13.8  # s⁻², 0.4 / 0.029 (controller_mellinger.c kp_xy)
    kd_xy: float = 6.9  # s⁻¹, 0.2 / 0.029
    ki_xy: float = 1.72  # s⁻³, 0.05 / 0.029
    i_range_xy: float = 2.0  # m·s, integral clamp (i_range_xy)
    kp_z: float = 43.0  # s⁻², 1.25 / 0.029
    kd_z: float = 13.8  # s⁻¹, 0.4 / 0.029
    ki_z: float = 1.72  # s⁻³, 0.05 / 0.029
    i_range_z: float = 0.4  # m·s (i_range_z)
    kr_xy: float = 400.0  # s⁻², roll/pitch rotation error
    kw_xy: float = 36.0  # s⁻¹, roll/pitch rate error
    kr_z: float = 120.0  # s⁻², yaw rotation error
    kw_z: float = 20.0  # s⁻¹, yaw rate error
    max_tilt: float = np.radians(35.0)  # rad, limits the commanded horizontal acceleration


@dataclass(frozen=True)
class Battery:
    """One-cell LiPo voltage model: linear discharge while the motors run plus a sag under load."""

    full: float = 4.15  # V at rest, freshly charged 250 mAh cell
    drain_per_second: float = 0.0016  # V per second of flight (≈ 7 min from full to 3.4 V)
    sag_at_full_thrust: float = 0.35  # V drop when every motor runs at its maximum thrust
    empty: float = 3.0  # V, the firmware's critical level; the model never reports less


@dataclass(frozen=True)
class Rates:
    """Loop rates of the firmware that the simulation reproduces."""

    planner_hz: int = 100  # RATE_HL_COMMANDER
    physics_hz: int = 500  # controller/estimator rate (ATTITUDE_RATE), also the integration step


@dataclass(frozen=True)
class Vehicle:
    """Everything the simulator needs to know about one model of drone."""

    quad: Quadrotor = field(default_factory=Quadrotor)
    gains: MellingerGains = field(default_factory=MellingerGains)
    battery: Battery = field(default_factory=Battery)
    rates: Rates = field(default_factory=Rates)


CRAZYFLIE_21 = Vehicle()
