"""The contracts every package speaks: world snapshots in, trajectories and commands out.

They are small, frozen and typed, with units in the field names, so that the same planner runs in
the simulator, on a log replay and on the vehicle (see ARCHITECTURE in the docs). Nothing here
imports a simulator.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NoReturn

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:  # pragma: no cover - typing only
    from annieway_gym.world.road_graph import RoadGraph

FloatArray = npt.NDArray[np.float64]


class ContractError(ValueError):
    """A contract object was built from values it cannot hold (NaN, wrong shape, bad order)."""


class Gear(enum.IntEnum):
    """Transmission state requested by a trajectory or command."""

    PARK = 0
    REVERSE = 1
    NEUTRAL = 2
    DRIVE = 3


class TurnSignal(enum.IntEnum):
    """Indicator lamps."""

    NONE = 0
    LEFT = 1
    RIGHT = 2
    HAZARD = 3


class ObjectKind(enum.Enum):
    """What a tracked object is, as far as perception can tell."""

    VEHICLE = "vehicle"
    PEDESTRIAN = "pedestrian"
    STATIC = "static"
    UNKNOWN = "unknown"


class OperatorSignal(enum.Enum):
    """Commands from the operator (DARPA's pause/run radio)."""

    PAUSE = "pause"
    RUN = "run"


class Maneuver(enum.Enum):
    """High-level maneuvers the mission planner annotates route edges with (paper §III)."""

    FOLLOW_LANE = "follow_lane"
    TURN_LEFT = "turn_left"
    TURN_RIGHT = "turn_right"
    STRAIGHT = "straight"
    LANE_CHANGE_LEFT = "lane_change_left"
    LANE_CHANGE_RIGHT = "lane_change_right"
    U_TURN = "u_turn"
    ENTER_ZONE = "enter_zone"
    PARK = "park"
    LEAVE_SPOT = "leave_spot"
    EXIT_ZONE = "exit_zone"


def _require_finite(name: str, *values: float) -> None:
    for value in values:
        if not math.isfinite(value):
            raise ContractError(f"{name} must be finite, got {value!r}")


@dataclass(frozen=True, slots=True)
class Pose2D:
    """Position in the local metric map frame (x east, y north) and heading (counter-clockwise from x)."""

    x_m: float
    y_m: float
    yaw_rad: float

    def is_finite(self) -> bool:
        return math.isfinite(self.x_m) and math.isfinite(self.y_m) and math.isfinite(self.yaw_rad)

    def distance_to(self, other: Pose2D) -> float:
        return math.hypot(self.x_m - other.x_m, self.y_m - other.y_m)


@dataclass(frozen=True, slots=True)
class EgoState:
    """The own vehicle as localisation reports it.

    ``speed_mps`` is signed along the vehicle's x-axis: negative while rolling backwards.
    """

    pose: Pose2D
    speed_mps: float
    accel_mps2: float = 0.0
    yaw_rate_rps: float = 0.0
    gear: Gear = Gear.DRIVE
    length_m: float = 4.8
    width_m: float = 1.8


@dataclass(frozen=True, slots=True)
class TrackedObject:
    """A dynamic object from perception: pose, speed along its heading, footprint."""

    object_id: int
    pose: Pose2D
    speed_mps: float
    length_m: float = 4.8
    width_m: float = 1.8
    kind: ObjectKind = ObjectKind.VEHICLE
    accel_mps2: float = 0.0


@dataclass(frozen=True, slots=True)
class StaticObstacle:
    """A static obstacle as a closed polygon (x, y vertices in metres), e.g. a road blockade."""

    obstacle_id: int
    polygon_m: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        if len(self.polygon_m) < 3:
            raise ContractError(f"obstacle {self.obstacle_id}: a polygon needs at least 3 vertices")
        for x, y in self.polygon_m:
            _require_finite(f"obstacle {self.obstacle_id} vertex", x, y)


@dataclass(frozen=True, slots=True)
class WorldSnapshot:
    """Everything the planner sees in one cycle: time, ego, objects, obstacles, operator."""

    time_s: float
    ego: EgoState
    objects: tuple[TrackedObject, ...] = ()
    static_obstacles: tuple[StaticObstacle, ...] = ()
    operator: OperatorSignal | None = None


@dataclass(frozen=True, slots=True)
class SpeedLimit:
    """An MDF speed limit in metres per second; ``None`` where the MDF leaves it undefined (0 mph)."""

    min_mps: float | None
    max_mps: float | None


@dataclass(frozen=True, slots=True)
class Mission:
    """Checkpoint ids in the order they must be visited, and speed limits per segment or zone id."""

    checkpoints: tuple[int, ...]
    speed_limits: Mapping[int, SpeedLimit] = field(default_factory=dict)
    name: str = ""


@dataclass(frozen=True, slots=True)
class EpisodeInit:
    """What the planner is given when an episode (or a vehicle run) starts."""

    road_graph: RoadGraph
    mission: Mission
    start_pose: Pose2D


_TRAJECTORY_FIELDS = ("t_s", "x_m", "y_m", "yaw_rad", "v_mps", "a_mps2", "curvature_1pm")
_FLOAT64 = np.dtype(np.float64)


@dataclass(frozen=True)
class Trajectory:
    """Sampled states over time that the controller tracks; what the planner emits every cycle.

    All arrays have the same length N >= 1; ``t_s`` is strictly increasing and relative to
    ``start_time_s``. ``v_mps`` is the signed-free speed magnitude along the path: the driving
    direction is the ``gear`` (a path with a cusp is emitted as two trajectories).
    """

    t_s: FloatArray
    x_m: FloatArray
    y_m: FloatArray
    yaw_rad: FloatArray
    v_mps: FloatArray
    a_mps2: FloatArray
    curvature_1pm: FloatArray
    gear: Gear = Gear.DRIVE
    turn_signal: TurnSignal = TurnSignal.NONE
    start_time_s: float = 0.0

    def __post_init__(self) -> None:
        # Every planner cycle builds several, so the checks are batched: one finiteness pass over
        # the arrays (over the 7-row block they are views of, when they are, as the planner's compiled
        # profile makes them; else laid end to end), and no copies (nor conversions) of arrays that
        # already are float64. Only a failing trajectory takes the field-by-field path, which names
        # the first bad field.
        given = [self.t_s, self.x_m, self.y_m, self.yaw_rad, self.v_mps, self.a_mps2, self.curvature_1pm]
        arrays = [a if type(a) is np.ndarray and a.dtype == _FLOAT64 else np.asarray(a, dtype=np.float64)
                  for a in given]
        t = arrays[0]
        n = t.shape
        shaped = len(n) == 1 and n[0] > 0 and all(a.shape == n for a in arrays)
        block = t.base
        # views of one block lie in its memory: a finite block has finite views (else measure them)
        finite = shaped and ((type(block) is np.ndarray and block.shape == (7, n[0])
                              and all(a.base is block for a in arrays) and bool(np.isfinite(block).all()))
                             or bool(np.isfinite(np.concatenate(arrays)).all()))
        if not finite:
            self._reject(arrays)
        for name, arr, was in zip(_TRAJECTORY_FIELDS, arrays, given, strict=True):
            arr.setflags(write=False)
            if arr is not was:
                object.__setattr__(self, name, arr)
        if t.size > 1 and not (t[1:] > t[:-1]).all():  # for finite values the same as diff > 0
            raise ContractError("trajectory t_s must be strictly increasing")
        if arrays[4].min() < 0:
            raise ContractError("trajectory v_mps must be >= 0 (driving direction is the gear)")
        _require_finite("trajectory start_time_s", self.start_time_s)

    def _reject(self, arrays: list[FloatArray]) -> NoReturn:
        """Raise for the first field, in field order, that is not a finite 1-D array of the common length."""
        n = arrays[0].shape
        for name, arr in zip(_TRAJECTORY_FIELDS, arrays, strict=True):
            if arr.ndim != 1 or arr.shape != n or arr.size == 0:
                raise ContractError(f"trajectory field {name} must be a 1-D array of length {n}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ContractError(f"trajectory field {name} contains NaN or inf")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        raise AssertionError("unreachable: _reject is called only for a bad trajectory")  # pragma: no cover

    def __len__(self) -> int:
        return int(self.t_s.size)

    @classmethod
    def from_samples(
        cls,
        samples: Sequence[tuple[float, float, float, float, float, float, float]],
        gear: Gear = Gear.DRIVE,
        turn_signal: TurnSignal = TurnSignal.NONE,
        start_time_s: float = 0.0,
    ) -> Trajectory:
        """Build from rows ``(t, x, y, yaw, v, a, curvature)``."""
        arr = np.asarray(samples, dtype=np.float64).reshape(-1, 7)
        return cls(t_s=arr[:, 0].copy(), x_m=arr[:, 1].copy(), y_m=arr[:, 2].copy(), yaw_rad=arr[:, 3].copy(),
                   v_mps=arr[:, 4].copy(), a_mps2=arr[:, 5].copy(), curvature_1pm=arr[:, 6].copy(), gear=gear,
                   turn_signal=turn_signal, start_time_s=start_time_s)

    @classmethod
    def standstill(cls, pose: Pose2D, gear: Gear = Gear.DRIVE, start_time_s: float = 0.0,
                   turn_signal: TurnSignal = TurnSignal.NONE) -> Trajectory:
        """A one-sample trajectory that holds the car at ``pose``."""
        return cls.from_samples([(0.0, pose.x_m, pose.y_m, pose.yaw_rad, 0.0, 0.0, 0.0)], gear=gear,
                                turn_signal=turn_signal, start_time_s=start_time_s)


@dataclass(frozen=True, slots=True)
class ControlCommand:
    """What the controller gives the simulator ego or the CAN adapter.

    ``accel_mps2`` is along the direction of travel that ``gear`` selects: positive speeds the car
    up forwards in DRIVE and backwards in REVERSE (the acceleration along the vehicle x-axis is
    ``accel_mps2`` in DRIVE and ``-accel_mps2`` in REVERSE); in PARK and NEUTRAL it is <= 0 (brake).
    ``curvature_1pm`` is ``tan(steering_angle_rad) / wheelbase``, positive when steered left.
    """

    steering_angle_rad: float
    curvature_1pm: float
    accel_mps2: float
    gear: Gear = Gear.DRIVE
    turn_signal: TurnSignal = TurnSignal.NONE

    def __post_init__(self) -> None:
        _require_finite("control command", self.steering_angle_rad, self.curvature_1pm, self.accel_mps2)
