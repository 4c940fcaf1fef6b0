"""Trajectory tracking in closed loop (controller + bicycle, and highway-env's vehicle), faults, limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from annieway_gym.control import ControllerParams, TrajectoryController
from annieway_gym.types import ControlCommand, EgoState, Gear, Pose2D, Trajectory, TurnSignal
from annieway_gym.vehicle_model import KinematicBicycle, gear_direction, x_accel_mps2
from tests.annieway_gym import trajectories as refs
from tests.annieway_gym.closed_loop import Log, bicycle_at, run, start_state

RATES_S = [0.1, 0.05, 0.02]  # 10, 20, 50 Hz
P = ControllerParams()


def assert_within_limits(log: Log, params: ControllerParams = P) -> None:
    """Every command is finite, within the steering/accel limits, and the steering rate holds between calls."""
    steer = np.array([c.steering_angle_rad for c in log.commands])
    accel = np.array([c.accel_mps2 for c in log.commands])
    assert np.all(np.isfinite(steer)) and np.all(np.isfinite(accel))
    assert np.max(np.abs(steer)) <= params.max_steering_rad + 1e-12
    assert np.all(accel <= params.max_accel_mps2 + 1e-12) and np.all(accel >= -params.max_decel_mps2 - 1e-12)
    dt = np.diff(log.t_s)
    assert np.all(np.abs(np.diff(steer)) <= params.max_steering_rate_rps * dt + 1e-9)


# ---------------------------------------------------------------------------------------------- tracking


@pytest.mark.parametrize("dt", RATES_S)
def test_straight_at_10mps(dt: float) -> None:
    """Starting 0.5 m to the side and 1 m/s slow, it settles onto the line and the speed."""
    ref = refs.straight(10.0, 20.0)
    car = bicycle_at(ref, dy_m=0.5)
    car.speed_mps = 9.0
    log = run(ref, TrajectoryController(), car, 20.0, dt_s=dt)
    assert log.lateral_m[0] == pytest.approx(0.5) and log.speed_error_mps[0] == pytest.approx(1.0)
    assert log.after(3.0, "lateral_m").max() < 0.1
    assert log.after(3.0, "speed_error_mps").max() < 0.3
    assert log.x_m[-1] == pytest.approx(10.0 * (20.0 - dt), abs=0.5)
    assert set(log.faults) == {None}
    assert_within_limits(log)


@pytest.mark.parametrize("dt", RATES_S)
def test_circle_radius_20m_at_8mps(dt: float) -> None:
    ref = refs.arc(20.0, 8.0, 12.0)
    log = run(ref, TrajectoryController(), bicycle_at(ref), 12.0, dt_s=dt)
    assert max(log.lateral_m) < 0.3
    assert log.after(3.0, "speed_error_mps").max() < 0.3
    # it went round, not along a chord: 12 s at 8 m/s is 96 m of a 125.7 m circle
    end = ref.state_at(12.0)
    assert math.hypot(log.x_m[-1] - end[0], log.y_m[-1] - end[1]) < 1.0
    assert_within_limits(log)


@pytest.mark.parametrize("left", [True, False])
def test_circle_both_directions(left: bool) -> None:
    ref = refs.arc(20.0, 8.0, 12.0, left=left)
    log = run(ref, TrajectoryController(), bicycle_at(ref), 12.0, dt_s=0.05)
    assert max(log.lateral_m) < 0.3
    assert (log.y_m[-1] > 0) == left


@pytest.mark.parametrize("dt", RATES_S)
def test_s_curve(dt: float) -> None:
    ref = refs.s_curve(8.0, 1.0 / 25.0, 80.0, 20.0)
    log = run(ref, TrajectoryController(), bicycle_at(ref), 20.0, dt_s=dt)
    assert max(log.lateral_m) < 0.3
    assert log.after(2.0, "speed_error_mps").max() < 0.3
    assert_within_limits(log)


@pytest.mark.parametrize("dt", RATES_S)
def test_stop_and_go(dt: float) -> None:
    ref = refs.stop_and_go(cruise_mps=8.0)
    stop_x = ref.stop_s_m[0]  # the path runs along +x from the origin
    log = run(ref, TrajectoryController(), bicycle_at(ref), ref.duration_s, dt_s=dt)
    t, x, v = np.asarray(log.t_s), np.asarray(log.x_m), np.asarray(log.speed_mps)
    assert np.max(v) == pytest.approx(8.0, abs=0.3)
    assert np.min(v) >= -1e-9, "rolled backwards in DRIVE"  # (braking to zero leaves float rounding)
    assert np.max(x[t < 18.0]) <= stop_x + 0.5, "overshot the stop point"
    waiting = (t > 16.5) & (t < 18.5)  # the plan stands still from 16 s to 19 s
    assert np.all(np.abs(x[waiting] - stop_x) < 0.5), "did not stop at the stop point"
    assert np.ptp(x[waiting]) < 1e-6 and np.all(np.abs(v[waiting]) < 1e-9), "crept or oscillated while waiting"
    assert x[-1] > stop_x + 10.0, "did not go again"
    assert max(log.lateral_m) < 0.01
    assert {c.gear for c in log.commands} == {Gear.DRIVE}
    assert_within_limits(log)


@pytest.mark.parametrize("dt", RATES_S)
def test_reverse_straight_at_2mps(dt: float) -> None:
    ref = refs.reverse_straight(2.0, 10.0)
    log = run(ref, TrajectoryController(), bicycle_at(ref), 10.0, dt_s=dt)
    assert max(log.lateral_m) < 0.05
    assert log.after(1.0, "speed_error_mps").max() < 0.3
    assert log.x_m[-1] == pytest.approx(-2.0 * (10.0 - dt), abs=0.5)  # went backwards, still facing +x
    assert np.allclose(np.cos(log.yaw_rad), 1.0, atol=1e-6)
    assert {c.gear for c in log.commands} == {Gear.REVERSE}
    assert_within_limits(log)


@pytest.mark.parametrize("dt", RATES_S)
def test_reverse_arc_at_2mps(dt: float) -> None:
    ref = refs.reverse_arc(12.0, 2.0, 12.0)
    log = run(ref, TrajectoryController(), bicycle_at(ref), 12.0, dt_s=dt)
    assert max(log.lateral_m) < 0.3
    assert log.after(2.0, "speed_error_mps").max() < 0.3
    end = ref.state_at(12.0)
    assert math.hypot(log.x_m[-1] - end[0], log.y_m[-1] - end[1]) < 0.5
    assert_within_limits(log)


@pytest.mark.parametrize("dt", RATES_S)
def test_converges_from_1m_and_10deg_offset(dt: float) -> None:
    ref = refs.straight(10.0, 15.0)
    log = run(ref, TrajectoryController(), bicycle_at(ref, dy_m=1.0, dyaw_rad=math.radians(10.0)), 15.0, dt_s=dt)
    lat = np.asarray(log.lateral_m)
    assert lat[0] == pytest.approx(1.0)
    assert log.after(4.0, "lateral_m").max() < 0.1
    assert log.after(8.0, "lateral_m").max() < 0.01
    assert np.max(lat) < 1.3, "swung further out than it started"
    y = np.asarray(log.y_m)
    assert np.min(y) > -0.3, "overshot the line by more than 0.3 m"
    assert abs(log.yaw_rad[-1]) < math.radians(0.5)
    assert_within_limits(log)


def test_converges_from_offset_in_reverse() -> None:
    ref = refs.reverse_straight(2.0, 15.0)
    log = run(ref, TrajectoryController(), bicycle_at(ref, dy_m=0.5, dyaw_rad=math.radians(5.0)), 15.0)
    assert log.after(8.0, "lateral_m").max() < 0.05
    assert abs(log.yaw_rad[-1]) < math.radians(1.0)


def test_convergence_bound_is_discriminating() -> None:
    """The same start with a feeble lateral gain misses the bound the tests use: the metric can fail."""
    ref = refs.straight(10.0, 15.0)
    weak = TrajectoryController(ControllerParams(stanley_gain_1ps=0.05))
    log = run(ref, weak, bicycle_at(ref, dy_m=1.0, dyaw_rad=math.radians(10.0)), 15.0)
    assert log.after(4.0, "lateral_m").max() > 0.1


def test_trajectory_used_until_the_next_arrives() -> None:
    """The planner sends every 0.5 s (5 cycles on one trajectory): tracking stays as good."""
    ref = refs.arc(20.0, 8.0, 12.0)
    log = run(ref, TrajectoryController(), bicycle_at(ref), 12.0, dt_s=0.1, replan_s=0.5)
    assert max(log.lateral_m) < 0.3
    assert log.after(3.0, "speed_error_mps").max() < 0.3


def test_highway_env_vehicle_tracks_as_well_as_the_bicycle() -> None:
    """Drive highway-env's own Vehicle with the commands: same bound, same path as the kernel's model."""
    kinematics = pytest.importorskip("highway_env.vehicle.kinematics")

    class HighwayPlant:
        def __init__(self, pose: Pose2D, speed: float, gear: Gear) -> None:
            self.vehicle = kinematics.Vehicle(None, [pose.x_m, pose.y_m], heading=pose.yaw_rad, speed=speed)
            self.gear = gear

        def ego_state(self) -> EgoState:
            v = self.vehicle
            return EgoState(Pose2D(float(v.position[0]), float(v.position[1]), float(v.heading)), float(v.speed),
                            gear=self.gear)

        def step(self, command: ControlCommand, dt_s: float) -> None:
            if abs(self.vehicle.speed) < 0.1:
                self.gear = command.gear
            a_x = x_accel_mps2(command, float(self.vehicle.speed), dt_s)
            self.vehicle.act({"steering": command.steering_angle_rad, "acceleration": a_x})
            self.vehicle.step(dt_s)

    dt = 1.0 / 15.0  # highway-env's simulation frequency
    for ref in (refs.arc(20.0, 8.0, 12.0), refs.s_curve(8.0, 1.0 / 25.0, 80.0, 15.0),
                refs.reverse_arc(12.0, 2.0, 10.0)):
        duration = ref.duration_s
        pose, speed = start_state(ref)
        sim = run(ref, TrajectoryController(), HighwayPlant(pose, speed, ref.trajectory.gear), duration, dt_s=dt)
        own = run(ref, TrajectoryController(), bicycle_at(ref), duration, dt_s=dt)
        assert max(sim.lateral_m) < 0.3
        assert sim.after(3.0, "speed_error_mps").max() < 0.3
        assert np.allclose(sim.x_m, own.x_m, atol=1e-6) and np.allclose(sim.y_m, own.y_m, atol=1e-6)


# ---------------------------------------------------------------------------------------------- stops, gears


def test_one_sample_standstill_trajectory_holds_a_car_at_rest() -> None:
    car = KinematicBicycle(Pose2D(5.0, 5.0, 1.0))
    controller = TrajectoryController()
    for k in range(50):
        t = 0.1 * k
        cmd = controller.command(car.ego_state(), Trajectory.standstill(Pose2D(5.0, 5.0, 1.0), start_time_s=t), t)
        assert cmd.accel_mps2 == 0.0 and cmd.gear == Gear.DRIVE and controller.last_fault is None
        car.step(cmd, 0.1)
    assert car.pose == Pose2D(5.0, 5.0, 1.0) and car.speed_mps == 0.0  # exactly: nothing moved


def test_standstill_trajectory_stops_a_moving_car_without_reversing() -> None:
    car = KinematicBicycle(Pose2D(0.0, 0.0, 0.0), speed_mps=5.0)
    controller = TrajectoryController()
    speeds = []
    for k in range(60):
        t = 0.05 * k
        stop_here = Trajectory.standstill(Pose2D(0.0, 0.0, 0.0), start_time_s=t)
        car.step(controller.command(car.ego_state(), stop_here, t), 0.05)
        speeds.append(car.speed_mps)
    assert abs(speeds[-1]) < 1e-9 and min(speeds) >= -1e-9
    # braked at the limit: 5 m/s at 3.5 m/s² is 3.6 m
    assert car.pose.x_m == pytest.approx(25.0 / (2 * P.max_decel_mps2), abs=0.5)


def test_end_of_trajectory_holds_the_stop_without_creeping() -> None:
    ref = refs.build(lambda s: 0.0, [(4.0, 1.0), (2.5, -1.6)])
    controller = TrajectoryController(ControllerParams(max_trajectory_age_s=math.inf))
    car = bicycle_at(ref)
    xs = []
    for k in range(200):  # 20 s on the one trajectory, which ends after 6.5 s
        t = 0.1 * k
        car.step(controller.command(car.ego_state(), ref.trajectory, t), 0.1)
        xs.append(car.pose.x_m)
    end_x = float(ref.trajectory.x_m[-1])
    assert abs(xs[-1] - end_x) < 0.5
    assert np.ptp(xs[100:]) < 1e-9 and abs(car.speed_mps) < 1e-9
    assert controller.last_fault is None


def test_gear_change_brakes_to_zero_first_then_reverses() -> None:
    """At 2 s the planner switches to a reverse plan from where the car is: brake, shift at rest, back up."""
    forward = refs.straight(5.0, 4.0)
    backward = refs.build(lambda s: 0.0, [(2.0, 1.0), (8.0, 0.0)], gear=Gear.REVERSE, start=Pose2D(10.0, 0.0, 0.0))
    controller = TrajectoryController()
    car = bicycle_at(forward)
    gears, speeds = [], []
    for k in range(240):
        t = 0.05 * k
        if t < 2.0:
            traj = forward.slice(t)
        else:
            cut = backward.slice(t - 2.0)
            traj = Trajectory(cut.t_s, cut.x_m, cut.y_m, cut.yaw_rad, cut.v_mps, cut.a_mps2, cut.curvature_1pm,
                              gear=Gear.REVERSE, start_time_s=t)
        cmd = controller.command(car.ego_state(), traj, t)
        gears.append(cmd.gear)
        speeds.append(car.speed_mps)
        car.step(cmd, 0.05)
    switch = gears.index(Gear.REVERSE)
    assert 0.05 * switch > 2.0 + 5.0 / P.gear_change_decel_mps2 - 0.2  # braked at the gear-change rate first
    assert abs(speeds[switch]) < P.standstill_speed_mps
    assert all(g == Gear.DRIVE for g in gears[:switch]) and all(g == Gear.REVERSE for g in gears[switch:])
    assert min(speeds[:switch]) >= -1e-9 and max(speeds[switch:]) <= 1e-9 and car.refused_shifts == 0
    assert car.speed_mps < -1.5  # backing up at the plan's 2 m/s
    assert abs(car.pose.y_m) < 1e-6 and car.pose.x_m < 0.0


def test_reverse_command_speeds_up_backwards_with_positive_accel() -> None:
    ref = refs.build(lambda s: 0.0, [(3.0, 1.0)], gear=Gear.REVERSE)
    car = bicycle_at(ref)
    controller = TrajectoryController()
    cmd = controller.command(car.ego_state(), ref.slice(0.0), 0.0)
    assert cmd.gear == Gear.REVERSE and cmd.accel_mps2 > 0.5


def test_turn_signal_passes_through() -> None:
    traj = Trajectory.standstill(Pose2D(0.0, 0.0, 0.0), turn_signal=TurnSignal.LEFT)
    cmd = TrajectoryController().command(EgoState(Pose2D(0.0, 0.0, 0.0), 0.0), traj, 0.0)
    assert cmd.turn_signal == TurnSignal.LEFT


# ---------------------------------------------------------------------------------------------- faults


def _moving_controller() -> tuple[TrajectoryController, KinematicBicycle, ControlCommand]:
    ref = refs.arc(20.0, 8.0, 5.0)
    controller = TrajectoryController()
    car = bicycle_at(ref)
    cmd = None
    for k in range(20):
        cmd = controller.command(car.ego_state(), ref.slice(0.1 * k), 0.1 * k)
        car.step(cmd, 0.1)
    assert cmd is not None and abs(cmd.steering_angle_rad) > 0.1
    return controller, car, cmd


def _assert_controlled_stop(controller: TrajectoryController, cmd: ControlCommand, held_steering: float) -> None:
    assert controller.last_fault
    assert math.isfinite(cmd.accel_mps2) and math.isfinite(cmd.steering_angle_rad)
    assert -P.emergency_decel_mps2 - 1e-12 <= cmd.accel_mps2 <= 0.0
    assert cmd.steering_angle_rad == held_steering
    assert cmd.turn_signal == TurnSignal.HAZARD


@pytest.mark.parametrize("pose", [Pose2D(math.nan, 0.0, 0.0), Pose2D(0.0, math.inf, 0.0), Pose2D(0.0, 0.0, math.nan),
                                  Pose2D(1e12, 0.0, 0.0)])
def test_bad_pose_gives_a_controlled_stop(pose: Pose2D) -> None:
    controller, car, last = _moving_controller()
    cmd = controller.command(EgoState(pose, car.speed_mps), refs.arc().slice(2.0), 2.0)
    _assert_controlled_stop(controller, cmd, last.steering_angle_rad)
    assert cmd.accel_mps2 == -P.emergency_decel_mps2


def test_nan_speed_brakes_with_the_last_known_speed() -> None:
    controller, car, last = _moving_controller()
    cmd = controller.command(EgoState(car.pose, math.nan), refs.arc().slice(2.0), 2.0)
    _assert_controlled_stop(controller, cmd, last.steering_angle_rad)
    assert cmd.accel_mps2 == -P.emergency_decel_mps2


def test_missing_or_empty_trajectory_gives_a_controlled_stop() -> None:
    controller, car, last = _moving_controller()
    cmd = controller.command(car.ego_state(), None, 2.0)
    _assert_controlled_stop(controller, cmd, last.steering_angle_rad)
    assert "no trajectory" in str(controller.last_fault)
    empty = object.__new__(Trajectory)  # finite but empty: bypasses the constructor's checks
    for name in ("t_s", "x_m", "y_m", "yaw_rad", "v_mps", "a_mps2", "curvature_1pm"):
        object.__setattr__(empty, name, np.zeros(0))
    object.__setattr__(empty, "gear", Gear.DRIVE)
    object.__setattr__(empty, "turn_signal", TurnSignal.NONE)
    object.__setattr__(empty, "start_time_s", 2.0)
    cmd = controller.command(car.ego_state(), empty, 2.1)
    _assert_controlled_stop(controller, cmd, last.steering_angle_rad)
    assert "empty" in str(controller.last_fault)


def test_trajectory_mutated_to_nan_gives_a_controlled_stop() -> None:
    controller, car, last = _moving_controller()
    bad = refs.arc().slice(2.0)
    object.__setattr__(bad, "x_m", np.full(len(bad), np.nan))
    cmd = controller.command(car.ego_state(), bad, 2.0)
    _assert_controlled_stop(controller, cmd, last.steering_angle_rad)
    assert "not finite" in str(controller.last_fault)


def test_stale_trajectory_stops_the_car_and_recovers_on_a_fresh_one() -> None:
    ref = refs.straight(10.0, 20.0)
    controller = TrajectoryController()
    car = bicycle_at(ref)
    log = run(ref, controller, car, 12.0, dt_s=0.05, publish_until_s=3.0)
    t, v = np.asarray(log.t_s), np.asarray(log.speed_mps)
    faults = [f for f in log.faults if f]
    assert faults and all("stale" in f for f in faults)
    first = log.faults.index(faults[0])
    assert t[first] == pytest.approx(3.0 - 0.1 + P.max_trajectory_age_s, abs=0.11)
    assert abs(v[-1]) < 1e-9 and np.min(v) >= -1e-9
    stop_time = t[np.argmax(np.abs(v) < 1e-9)] - t[first]
    assert stop_time == pytest.approx(10.0 / P.emergency_decel_mps2, abs=0.2)
    assert_within_limits(log)
    cmd = controller.command(car.ego_state(), Trajectory.standstill(car.pose, start_time_s=12.0), 12.0)
    assert controller.last_fault is None and cmd.accel_mps2 == 0.0


def test_trajectory_from_the_future_is_a_fault() -> None:
    controller = TrajectoryController()
    controller.command(EgoState(Pose2D(0, 0, 0), 0.0), Trajectory.standstill(Pose2D(0, 0, 0), start_time_s=50.0), 0.0)
    assert "future" in str(controller.last_fault)


def test_nan_time_gives_a_controlled_stop() -> None:
    controller, car, last = _moving_controller()
    cmd = controller.command(car.ego_state(), refs.arc().slice(2.0), math.nan)
    _assert_controlled_stop(controller, cmd, last.steering_angle_rad)


def test_reverse_controlled_stop_brakes_backward_motion() -> None:
    ref = refs.reverse_straight(2.0, 5.0)
    controller = TrajectoryController()
    car = bicycle_at(ref)
    controller.command(car.ego_state(), ref.slice(0.0), 0.0)
    cmd = controller.command(EgoState(Pose2D(math.nan, 0, 0), -2.0, gear=Gear.REVERSE), ref.slice(0.1), 0.1)
    assert cmd.gear == Gear.REVERSE and cmd.accel_mps2 == -P.emergency_decel_mps2
    assert x_accel_mps2(cmd, -2.0, 0.1) > 0.0  # pushes against the backward motion


def test_params_validation() -> None:
    with pytest.raises(ValueError):
        ControllerParams(emergency_decel_mps2=5.0)
    with pytest.raises(ValueError):
        ControllerParams(max_steering_rad=math.nan)
    with pytest.raises(ValueError):
        ControllerParams(wheelbase_m=-1.0)
    assert P.lookahead_m(10.0) == pytest.approx(P.lookahead_min_m + 10.0 * P.lookahead_time_s)


# ---------------------------------------------------------------------------------------------- property

finite = st.floats(allow_nan=False, allow_infinity=False)


@st.composite
def trajectories(draw: st.DrawFn) -> Trajectory:
    n = draw(st.integers(1, 12))
    dts = draw(st.lists(st.floats(0.01, 1.0), min_size=n, max_size=n))
    coord = st.floats(-50.0, 50.0) if draw(st.integers(0, 9)) < 8 else finite  # mostly plausible
    rows = [(float(np.sum(dts[:i])), draw(coord), draw(coord), draw(st.floats(-10.0, 10.0)),
             draw(st.floats(0.0, 40.0)), draw(st.floats(-5.0, 5.0)), draw(st.floats(-2.0, 2.0)))
            for i in range(n)]
    gear = draw(st.sampled_from(list(Gear)))
    return Trajectory.from_samples(rows, gear=gear, start_time_s=draw(st.floats(-2.0, 2.0)),
                                   turn_signal=draw(st.sampled_from(list(TurnSignal))))


@st.composite
def egos(draw: st.DrawFn) -> EgoState:
    plausible = draw(st.integers(0, 9)) < 8  # mostly near the trajectories, sometimes anything finite
    coord = st.floats(-50.0, 50.0) if plausible else finite
    yaw = st.floats(-20.0, 20.0) if plausible else finite
    speed = st.floats(-30.0, 30.0) | st.just(0.0) if plausible else finite
    return EgoState(Pose2D(draw(coord), draw(coord), draw(yaw)), draw(speed), gear=draw(st.sampled_from(list(Gear))))


@settings(max_examples=150, deadline=None)
@given(steps=st.lists(st.tuples(egos(), trajectories(), st.floats(0.0, 0.3)), min_size=1, max_size=8),
       initial_steering=st.floats(-1.0, 1.0))
def test_command_is_always_finite_and_within_limits(steps: list[tuple[EgoState, Trajectory, float]],
                                                   initial_steering: float) -> None:
    controller = TrajectoryController()
    controller.reset(initial_steering)
    previous = float(np.clip(initial_steering, -P.max_steering_rad, P.max_steering_rad))
    previous_gear: Gear | None = None
    t = 0.0
    for ego, traj, dt in steps:
        t += dt
        cmd = controller.command(ego, traj, t)
        assert math.isfinite(cmd.steering_angle_rad) and math.isfinite(cmd.accel_mps2)
        assert math.isfinite(cmd.curvature_1pm)
        assert abs(cmd.steering_angle_rad) <= P.max_steering_rad + 1e-12
        assert -P.max_decel_mps2 - 1e-12 <= cmd.accel_mps2 <= P.max_accel_mps2 + 1e-12
        assert abs(cmd.steering_angle_rad - previous) <= P.max_steering_rate_rps * controller.last_dt_s + 1e-9
        if gear_direction(cmd.gear) == 0:
            assert cmd.accel_mps2 <= 0.0
        if previous_gear is not None and cmd.gear != previous_gear:
            assert abs(ego.speed_mps) < P.standstill_speed_mps  # shifts only at standstill
        previous, previous_gear = cmd.steering_angle_rad, cmd.gear
