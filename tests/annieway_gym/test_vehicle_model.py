"""The kinematic bicycle: highway-env's equations, gear semantics, steady-state geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from annieway_gym.types import ControlCommand, Gear, Pose2D
from annieway_gym.vehicle_model import HIGHWAY_ENV_LENGTH_M, KinematicBicycle, gear_direction, x_accel_mps2


def cmd(steering: float = 0.0, accel: float = 0.0, gear: Gear = Gear.DRIVE) -> ControlCommand:
    return ControlCommand(steering, math.tan(steering) / HIGHWAY_ENV_LENGTH_M, accel, gear=gear)


def test_matches_highway_env_vehicle_step_for_step() -> None:
    kinematics = pytest.importorskip("highway_env.vehicle.kinematics")
    rng = np.random.default_rng(7)
    vehicle = kinematics.Vehicle(None, [3.0, -2.0], heading=0.4, speed=6.0)
    model = KinematicBicycle(Pose2D(3.0, -2.0, 0.4), speed_mps=6.0)
    for _ in range(300):
        c = cmd(float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-3.5, 2.0)))
        vehicle.act({"steering": c.steering_angle_rad, "acceleration": c.accel_mps2})
        vehicle.step(1.0 / 15.0)
        model.step(c, 1.0 / 15.0)
        assert model.pose.x_m == pytest.approx(vehicle.position[0], abs=1e-9)
        assert model.pose.y_m == pytest.approx(vehicle.position[1], abs=1e-9)
        assert model.pose.yaw_rad == pytest.approx(vehicle.heading, abs=1e-12)
        assert model.speed_mps == pytest.approx(vehicle.speed, abs=1e-12)


def test_straight_at_constant_speed() -> None:
    model = KinematicBicycle(Pose2D(0.0, 0.0, math.pi / 2), speed_mps=10.0)
    for _ in range(100):
        model.step(cmd(), 0.01)
    assert model.pose.x_m == pytest.approx(0.0, abs=1e-9)
    assert model.pose.y_m == pytest.approx(10.0)
    assert model.speed_mps == pytest.approx(10.0)


def test_constant_steering_drives_the_slip_circle() -> None:
    """The centre of highway-env's car runs on radius lr / sin(beta), beta = atan(tan(delta) / 2)."""
    delta = 0.25
    model = KinematicBicycle(Pose2D(0.0, 0.0, 0.0), speed_mps=5.0)
    xs, ys = [], []
    for _ in range(4000):
        model.step(cmd(delta), 0.002)
        xs.append(model.pose.x_m)
        ys.append(model.pose.y_m)
    beta = math.atan(0.5 * math.tan(delta))
    radius = 2.5 / math.sin(beta)
    # fit the circle centre on the left of the start pose, turned by the slip angle
    cx, cy = -radius * math.sin(beta), radius * math.cos(beta)
    r = np.hypot(np.asarray(xs) - cx, np.asarray(ys) - cy)
    assert np.max(np.abs(r - radius)) < 0.02


def test_reverse_accel_is_along_the_direction_of_travel() -> None:
    model = KinematicBicycle(Pose2D(0.0, 0.0, 0.0), gear=Gear.REVERSE)
    for _ in range(10):
        model.step(cmd(accel=1.0, gear=Gear.REVERSE), 0.1)
    assert model.speed_mps == pytest.approx(-1.0)
    assert model.pose.x_m < 0.0
    assert x_accel_mps2(cmd(accel=-2.0, gear=Gear.REVERSE), -1.0, 0.1) == 2.0  # braking backward motion
    assert [gear_direction(g) for g in Gear] == [0, -1, 0, 1]


def test_reverse_with_left_steering_turns_clockwise() -> None:
    model = KinematicBicycle(Pose2D(0.0, 0.0, 0.0), speed_mps=-2.0, gear=Gear.REVERSE)
    for _ in range(10):
        model.step(cmd(0.3, gear=Gear.REVERSE), 0.1)
    assert model.pose.yaw_rad < 0.0
    assert model.pose.y_m < 0.0


def test_gear_changes_only_at_standstill() -> None:
    model = KinematicBicycle(Pose2D(0.0, 0.0, 0.0), speed_mps=3.0)
    model.step(cmd(accel=1.0, gear=Gear.REVERSE), 0.1)
    assert model.gear == Gear.DRIVE and model.refused_shifts == 1
    assert model.speed_mps == pytest.approx(3.0)  # no propulsion while the shift is refused
    model.speed_mps = 0.0
    model.step(cmd(gear=Gear.REVERSE), 0.1)
    assert model.gear == Gear.REVERSE


@pytest.mark.parametrize("gear", [Gear.PARK, Gear.NEUTRAL])
def test_park_and_neutral_brake_but_never_reverse(gear: Gear) -> None:
    model = KinematicBicycle(Pose2D(0.0, 0.0, 0.0), speed_mps=0.05, gear=gear)
    for _ in range(5):
        model.step(cmd(accel=-3.0, gear=gear), 0.1)
    assert model.speed_mps == 0.0
    model.step(cmd(accel=2.0, gear=gear), 0.1)
    assert model.speed_mps == 0.0


@pytest.mark.parametrize("dt", [0.0, -0.1, math.nan, math.inf])
def test_rejects_bad_time_step(dt: float) -> None:
    with pytest.raises(ValueError, match="dt_s"):
        KinematicBicycle(Pose2D(0.0, 0.0, 0.0)).step(cmd(), dt)


def test_ego_state_reports_signed_speed_and_gear() -> None:
    model = KinematicBicycle(Pose2D(1.0, 2.0, 0.5), speed_mps=-1.5, gear=Gear.REVERSE)
    ego = model.ego_state()
    assert ego.speed_mps == -1.5 and ego.gear == Gear.REVERSE and ego.pose == Pose2D(1.0, 2.0, 0.5)
