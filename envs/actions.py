"""Action types: ``trajectory`` (planners), ``continuous`` and ``meta`` (RL).

All three end in a ``ControlCommand`` per physics frame applied to the ego's kinematic bicycle.
``trajectory`` and ``meta`` go through the kernel's :class:`annieway_gym.control.TrajectoryController`
(the one the vehicle runtime uses): a meta action is turned into a reference trajectory along the
ego's lane at the selected speed. Invalid actions raise ``ValueError`` naming the problem; nothing
is clamped into motion.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.action import ActionType

from annieway_gym.control import ControllerParams, TrajectoryController
from annieway_gym.types import ControlCommand, Gear, Trajectory
from envs.ego import EgoVehicle
from envs.road_builder import RoutePath

if TYPE_CHECKING:  # pragma: no cover
    from envs.base import AnnieAbstractEnv

META_ACTIONS = ("KEEP_LANE", "FASTER", "SLOWER", "LANE_LEFT", "LANE_RIGHT", "STOP", "GO")
KEEP_LANE, FASTER, SLOWER, LANE_LEFT, LANE_RIGHT, STOP, GO = range(7)
MAX_LATERAL_ACCEL_MPS2 = 2.5
MAX_TRAJECTORY_CURVATURE_1PM = 1.0
MAX_TRAJECTORY_SPEED_MPS = 40.0
CONTROL_PERIOD_S = 0.1  # the controller runs at 10 Hz, as on the vehicle; commands are held between


class AnnieActionType(ActionType):
    """Base: validate, then produce one command per physics frame."""

    name = ""

    def __init__(self, env: AnnieAbstractEnv, **config: Any) -> None:
        super().__init__(env)
        self.env: AnnieAbstractEnv = env
        self.config = config

    @property
    def vehicle_class(self) -> Callable:
        return EgoVehicle

    def reset(self) -> None:
        """A new episode."""

    def validate(self, action: Any) -> Any:
        raise NotImplementedError

    def act(self, action: Any) -> None:
        """Take the (validated) action for this policy step."""
        raise NotImplementedError

    def command(self, ego: EgoVehicle, time_s: float) -> ControlCommand:
        raise NotImplementedError

    def planned_trajectory(self) -> Trajectory | None:
        return None

    def _controlled(self, controller: TrajectoryController, ego: EgoVehicle, trajectory: Trajectory | None,
                    time_s: float) -> ControlCommand:
        """The controller's command, recomputed every ``CONTROL_PERIOD_S`` and held in between."""
        last: ControlCommand | None = getattr(self, "_last_command", None)
        if last is not None and time_s < getattr(self, "_next_control_s", 0.0) - 1e-9:
            return last
        command = controller.command(ego.state(), trajectory, time_s)
        self._last_command: ControlCommand | None = command
        self._next_control_s = time_s + CONTROL_PERIOD_S
        return command

    def get_available_actions(self) -> list[int]:
        raise NotImplementedError


def _controller(env: AnnieAbstractEnv) -> TrajectoryController:
    sim_hz = float(env.config["simulation_frequency"])
    policy_hz = float(env.config["policy_frequency"])
    return TrajectoryController(ControllerParams(control_period_s=max(1.0 / sim_hz, CONTROL_PERIOD_S),
                                                 max_trajectory_age_s=max(1.0, 1.5 / policy_hz)))


class TrajectoryAction(AnnieActionType):
    """A :class:`Trajectory` from a planner, tracked by the kernel's controller until the next one."""

    name = "trajectory"

    def __init__(self, env: AnnieAbstractEnv, **config: Any) -> None:
        super().__init__(env, **config)
        self.controller = _controller(env)
        self.trajectory: Trajectory | None = None

    def space(self) -> spaces.Space:
        return TrajectorySpace(self.env)

    def reset(self) -> None:
        self.controller = _controller(self.env)
        self.trajectory = None
        self._last_command = None

    def validate(self, action: Any) -> Trajectory:
        if not isinstance(action, Trajectory):
            raise ValueError("the trajectory action expects an annieway_gym.types.Trajectory, "
                             f"got {type(action).__name__}")
        ego = self.env.vehicle.pose
        d = math.hypot(float(action.x_m[0]) - ego.x_m, float(action.y_m[0]) - ego.y_m)
        if d > 50.0:
            raise ValueError(f"trajectory starts {d:.1f} m from the ego (at most 50 m): wrong frame?")
        if float(np.max(action.v_mps)) > MAX_TRAJECTORY_SPEED_MPS:
            raise ValueError(f"trajectory speed {float(np.max(action.v_mps)):.1f} m/s exceeds "
                             f"{MAX_TRAJECTORY_SPEED_MPS} m/s")
        if float(np.max(np.abs(action.curvature_1pm))) > MAX_TRAJECTORY_CURVATURE_1PM:
            raise ValueError(f"trajectory curvature {float(np.max(np.abs(action.curvature_1pm))):.2f} 1/m exceeds "
                             f"{MAX_TRAJECTORY_CURVATURE_1PM} 1/m")
        if action.gear not in (Gear.DRIVE, Gear.REVERSE, Gear.PARK, Gear.NEUTRAL):
            raise ValueError(f"trajectory gear {action.gear!r} is not a Gear")
        return action

    def act(self, action: Any) -> None:
        self.trajectory = action
        self._last_command = None

    def command(self, ego: EgoVehicle, time_s: float) -> ControlCommand:
        return self._controlled(self.controller, ego, self.trajectory, time_s)

    def planned_trajectory(self) -> Trajectory | None:
        return self.trajectory

    def get_available_actions(self) -> list[int]:
        return []


class TrajectorySpace(spaces.Space[Trajectory]):
    """Trajectories in the env's map frame; ``sample`` is a standstill at the ego's pose."""

    def __init__(self, env: AnnieAbstractEnv) -> None:
        super().__init__(shape=None, dtype=None)
        self._env = env

    @property
    def is_np_flattenable(self) -> bool:
        return False

    def sample(self, mask: Any = None, probability: Any = None) -> Trajectory:
        ego = getattr(self._env, "vehicle", None)
        if ego is None or not isinstance(ego, EgoVehicle):
            from annieway_gym.types import Pose2D
            return Trajectory.standstill(Pose2D(0.0, 0.0, 0.0))
        return Trajectory.standstill(ego.pose, gear=ego.plant.gear, start_time_s=float(self._env.sim_time_s))

    def contains(self, x: Any) -> bool:
        return isinstance(x, Trajectory)

    def __repr__(self) -> str:
        return "TrajectorySpace()"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, TrajectorySpace)

    def __hash__(self) -> int:
        return hash("TrajectorySpace")


class ContinuousAction(AnnieActionType):
    """``[acceleration, steering]`` in [-1, 1], scaled to ``acceleration_range`` and ``steering_range``
    (highway-env's ``ContinuousAction`` ranges by default), in DRIVE."""

    name = "continuous"

    def __init__(self, env: AnnieAbstractEnv, acceleration_range: tuple[float, float] = (-5.0, 5.0),
                 steering_range: tuple[float, float] = (-math.pi / 4, math.pi / 4), **config: Any) -> None:
        super().__init__(env, **config)
        self.acceleration_range = tuple(float(a) for a in acceleration_range)
        self.steering_range = tuple(float(s) for s in steering_range)
        self.value = np.zeros(2)

    def space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def reset(self) -> None:
        self.value = np.zeros(2)

    def validate(self, action: Any) -> np.ndarray:
        try:
            arr = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"continuous action must be 2 numbers [acceleration, steering], got {action!r}") from exc
        if arr.shape != (2,):
            raise ValueError(f"continuous action must have shape (2,), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"continuous action contains NaN or inf: {arr.tolist()}")
        if np.any(np.abs(arr) > 1.0 + 1e-6):
            raise ValueError(f"continuous action out of bounds [-1, 1]: {arr.tolist()}")
        return arr

    def act(self, action: Any) -> None:
        self.value = np.asarray(action, dtype=np.float64)

    def command(self, ego: EgoVehicle, time_s: float) -> ControlCommand:
        lo, hi = self.acceleration_range
        accel = lo + (self.value[0] + 1.0) * 0.5 * (hi - lo)
        slo, shi = self.steering_range
        steer = slo + (self.value[1] + 1.0) * 0.5 * (shi - slo)
        return ControlCommand(float(steer), math.tan(steer) / ego.plant.wheelbase_m, float(accel), gear=Gear.DRIVE)

    def get_available_actions(self) -> list[int]:
        return []


class MetaAction(AnnieActionType):
    """Discrete maneuvers: keep lane, faster, slower, lane left, lane right, stop, go.

    The ego drives along its route lane (the mission route from the start pose) at one of
    ``target_speeds``; a lane change switches the reference to the neighbour lane and routes on
    from there. STOP brakes to a standstill (comfortably) and holds; GO releases it.
    """

    name = "meta"

    def __init__(self, env: AnnieAbstractEnv, target_speeds: tuple[float, ...] = (0.0, 3.0, 6.0, 9.0, 12.0),
                 initial_speed_index: int = 2, **config: Any) -> None:
        super().__init__(env, **config)
        self.target_speeds = tuple(float(v) for v in target_speeds)
        self.initial_speed_index = int(initial_speed_index)
        if not 0 <= self.initial_speed_index < len(self.target_speeds):
            raise ValueError(f"action.initial_speed_index {initial_speed_index} outside target_speeds")
        self.speed_index = self.initial_speed_index
        self.stopped = False
        self.path: RoutePath | None = None
        self.controller = _controller(env)
        self.trajectory: Trajectory | None = None

    def space(self) -> spaces.Discrete:
        return spaces.Discrete(len(META_ACTIONS))

    def reset(self) -> None:
        self.speed_index = self.initial_speed_index
        self.stopped = False
        self.path = None
        self.controller = _controller(self.env)
        self.trajectory = None
        self._last_command = None

    def validate(self, action: Any) -> int:
        arr = np.asarray(action)
        if arr.size != 1:
            raise ValueError(f"meta action must be one integer in [0, {len(META_ACTIONS)}), got shape {arr.shape}")
        value = arr.reshape(()).item()
        if isinstance(value, float):
            if not math.isfinite(value) or value != int(value):
                raise ValueError(f"meta action must be an integer in [0, {len(META_ACTIONS)}), got {value!r}")
        if not isinstance(value, int | float | np.integer):
            raise ValueError(f"meta action must be an integer, got {type(value).__name__}")
        idx = int(value)
        if not 0 <= idx < len(META_ACTIONS):
            raise ValueError(f"meta action {idx} out of bounds [0, {len(META_ACTIONS)})")
        return idx

    def get_available_actions(self) -> list[int]:
        out = [KEEP_LANE, STOP, GO]
        if self.speed_index < len(self.target_speeds) - 1:
            out.append(FASTER)
        if self.speed_index > 0:
            out.append(SLOWER)
        left, right = self.env.lane_change_options()
        if left is not None:
            out.append(LANE_LEFT)
        if right is not None:
            out.append(LANE_RIGHT)
        return sorted(out)

    def act(self, action: Any) -> None:
        a = int(action)
        env = self.env
        if self.path is None:
            self.path = env.reference_path
        if a == FASTER:
            self.speed_index = min(self.speed_index + 1, len(self.target_speeds) - 1)
        elif a == SLOWER:
            self.speed_index = max(self.speed_index - 1, 0)
        elif a == STOP:
            self.stopped = True
        elif a == GO:
            self.stopped = False
        elif a in (LANE_LEFT, LANE_RIGHT):
            left, right = env.lane_change_options()
            target = left if a == LANE_LEFT else right
            if target is not None:
                self.path = env.path_from_edge(target)
        target_speed = 0.0 if self.stopped else self.target_speeds[self.speed_index]
        ego = env.vehicle
        if self.path is None:
            self._last_command = None
            self.trajectory = Trajectory.standstill(ego.pose, start_time_s=env.sim_time_s)
            return
        self._last_command = None
        self.trajectory = path_trajectory(self.path, ego, target_speed, env.sim_time_s,
                                          horizon_s=max(6.0, 2.0 / float(env.config["policy_frequency"])))

    def command(self, ego: EgoVehicle, time_s: float) -> ControlCommand:
        return self._controlled(self.controller, ego, self.trajectory, time_s)

    def planned_trajectory(self) -> Trajectory | None:
        return self.trajectory


_SMOOTHING_KERNEL = np.ones(5) / 5.0


def _linspace(start: float, stop: float, num: int) -> np.ndarray:
    """``np.linspace(start, stop, num)`` for ``num >= 2`` float endpoints: numpy's own steps (an ``arange``
    times the step, plus the start, the end point set to ``stop``) without its Python-level set-up."""
    div = num - 1
    delta = stop - start
    step = delta / div
    y = np.arange(0, num, dtype=np.float64)
    if step == 0:
        y /= div
        y *= delta
    else:
        y *= step
    y += start
    y[-1] = stop
    return y


def _unwrap(h: np.ndarray) -> np.ndarray:
    """``np.unwrap(h)``: where no step reaches pi numpy's correction is all zeros, and its result is
    ``h[0]`` followed by ``h[1:] + 0.0`` (the cumulative sum of zeros added); otherwise numpy's own."""
    dd = np.diff(h)
    if not (np.abs(dd) < math.pi).all():
        return np.unwrap(h)
    up = h + 0.0
    up[0] = h[0]
    return up


def path_trajectory(path: RoutePath, ego: EgoVehicle, target_speed_mps: float, start_time_s: float,
                    horizon_s: float = 6.0, accel_mps2: float = 1.5, decel_mps2: float = 2.5,
                    step_m: float = 1.0) -> Trajectory:
    """A trajectory along ``path`` from the ego's projection: speed ramps to the target, capped in curves."""
    pose = ego.pose
    s0, _ = path.project(pose.x_m, pose.y_m)
    v0 = max(float(ego.plant.speed_mps), 0.0)
    length = max(v0, target_speed_mps) * horizon_s + 10.0
    end = min(s0 + length, path.length_m)
    n = max(math.ceil((end - s0) / step_m), 1) + 1
    st = _linspace(s0, max(end, s0 + 1e-3), n)
    cum, pts, hd = path.cum, path.points, path.seg_heading
    # ``np.clip`` of integers is ``minimum(maximum(...))``, without ``clip``'s Python-level wrapper
    idx = np.minimum(np.maximum(np.searchsorted(cum, st, side="right") - 1, 0), len(hd) - 1)
    h = hd[idx]
    d = st - cum[idx]
    x = pts[idx, 0] + np.cos(h) * d
    y = pts[idx, 1] + np.sin(h) * d
    yaw = _unwrap(h)
    ds = np.maximum(np.diff(st), 1e-6)
    kappa = np.zeros(n)
    if n > 2:
        kappa[1:-1] = (yaw[2:] - yaw[:-2]) / (ds[1:] + ds[:-1])
        kappa[0], kappa[-1] = kappa[1], kappa[-2]
    # smooth the piecewise-constant polyline headings a little (vertices give curvature spikes)
    if n > 4:
        # ``np.pad(kappa, 2, mode="edge")``: the end values repeated twice
        padded = np.concatenate((kappa[:1], kappa[:1], kappa, kappa[-1:], kappa[-1:]))
        kappa = np.convolve(padded, _SMOOTHING_KERNEL, mode="valid")
    # ``np.clip`` (finite values): ``minimum(maximum(...))``
    kappa = np.minimum(np.maximum(kappa, -MAX_TRAJECTORY_CURVATURE_1PM), MAX_TRAJECTORY_CURVATURE_1PM)
    v_curve = np.sqrt(MAX_LATERAL_ACCEL_MPS2 / np.maximum(np.abs(kappa), 1e-4))
    v = np.minimum(np.full(n, target_speed_mps), v_curve)
    if end >= path.length_m - 1e-6:
        v[-1] = 0.0  # the route ends: stop at its end
    # forward pass (acceleration from the current speed) and backward pass (braking ahead)
    # the passes run on Python floats: the same IEEE arithmetic as on array elements, without the
    # per-element numpy overhead (``2.0 * decel * ds`` is ``(2.0 * decel) * ds``: the product is hoisted;
    # ``b if b > a else a`` is ``max(a, b)`` and ``b if b < a else a`` is ``min(a, b)``, without a call)
    vl, dsl = v.tolist(), ds.tolist()
    sqrt = math.sqrt
    two_decel, two_accel = 2.0 * decel_mps2, 2.0 * accel_mps2
    ol = [0.0] * n
    ol[0] = min(v0, max(vl[0], 0.0)) if target_speed_mps < v0 else v0
    prev = ol[0]
    for i in range(1, n):
        vi = vl[i]
        if prev > vi:
            q = prev ** 2 - two_decel * dsl[i - 1]
            r = sqrt(0.0 if 0.0 > q else q)
            prev = r if r > vi else vi
        else:
            r = sqrt(prev ** 2 + two_accel * dsl[i - 1])
            prev = r if r < vi else vi
        ol[i] = prev
    nxt = ol[n - 1]
    for i in range(n - 2, -1, -1):
        r = sqrt(nxt ** 2 + two_decel * dsl[i])
        oi = ol[i]
        nxt = ol[i] = r if r < oi else oi
    out = np.array(ol)
    out[0] = v0 if out[0] > v0 and target_speed_mps >= v0 else out[0]
    stop = np.nonzero(out[1:] <= 1e-3)[0]
    m = int(stop[0]) + 2 if len(stop) else n
    out, x, y, yaw, kappa, ds = out[:m], x[:m], y[:m], yaw[:m], kappa[:m], ds[:m - 1]
    vm = np.maximum(0.5 * (out[1:] + out[:-1]), 0.05)
    t = np.concatenate([[0.0], np.cumsum(ds / vm)])
    a = np.zeros(len(out))
    if len(out) > 1:
        a[:-1] = np.diff(out) / np.maximum(np.diff(t), 1e-6)
    return Trajectory(t_s=t, x_m=x, y_m=y, yaw_rad=yaw, v_mps=out, a_mps2=a, curvature_1pm=kappa,
                      gear=Gear.DRIVE, start_time_s=start_time_s)


ACTION_TYPES: dict[str, type[AnnieActionType]] = {
    "trajectory": TrajectoryAction, "continuous": ContinuousAction, "meta": MetaAction}
