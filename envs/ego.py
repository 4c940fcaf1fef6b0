"""The ego: a highway-env ``Vehicle`` whose state is the kernel's kinematic bicycle.

The plant is :class:`annieway_gym.vehicle_model.KinematicBicycle`, the same model the controller
is tuned and tested against, so a ``ControlCommand`` means the same thing here, in the tests and on
the vehicle runtime. The ego finds its lane with :class:`envs.road_builder.LaneTracker` (local
search) instead of highway-env's global nearest-lane scan.
"""

from __future__ import annotations

import math

from highway_env.road.road import Road
from highway_env.vehicle.kinematics import Vehicle

from annieway_gym.types import ControlCommand, EgoState, Gear, Pose2D
from annieway_gym.vehicle_model import HIGHWAY_ENV_LENGTH_M, KinematicBicycle
from envs.road_builder import LaneTracker, RoadNetworkIndex

EGO_WIDTH_M = 2.0


class EgoVehicle(Vehicle):
    """The controlled vehicle; :meth:`apply` advances it by one physics frame."""

    def __init__(self, road: Road, index: RoadNetworkIndex, tracker: LaneTracker, pose: Pose2D,
                 speed_mps: float = 0.0, gear: Gear = Gear.DRIVE) -> None:
        super().__init__(None, [pose.x_m, pose.y_m], pose.yaw_rad, speed_mps)  # no road: no global lane search
        self.road = road
        self.LENGTH = HIGHWAY_ENV_LENGTH_M
        self.WIDTH = EGO_WIDTH_M
        self.index = index
        self.tracker = tracker
        self.plant = KinematicBicycle(pose=pose, speed_mps=speed_mps, gear=gear)
        self.last_command = ControlCommand(0.0, 0.0, 0.0, gear=gear)
        self.color = (50, 200, 0)
        self._locate()

    def _locate(self) -> None:
        p = self.plant.pose
        edge = self.tracker.update(p.x_m, p.y_m, p.yaw_rad)
        if edge is not None:
            self.lane_index = self.index.lane_of_edge[edge]
            self.lane = self.index.lanes[edge]
        else:
            self.lane_index, self.lane = None, None  # type: ignore[assignment]

    def apply(self, command: ControlCommand, dt_s: float) -> None:
        """Hold ``command`` for ``dt_s`` seconds (the simulator's physics frame)."""
        self.last_command = command
        self.plant.step(command, dt_s)
        p = self.plant.pose
        self.position[0], self.position[1] = p.x_m, p.y_m
        self.heading = p.yaw_rad
        self.speed = self.plant.speed_mps
        self.action = {"steering": command.steering_angle_rad, "acceleration": self.plant.accel_x_mps2}
        self._locate()

    def act(self, action: dict | str | None = None) -> None:
        pass  # driven by the env's action type through ``apply``

    def step(self, dt: float) -> None:
        self.apply(self.last_command, dt)

    def state(self) -> EgoState:
        # ``plant.ego_state()`` with this footprint, built once (the controller asks every control period)
        p = self.plant
        return EgoState(pose=p.pose, speed_mps=p.speed_mps, accel_mps2=p.accel_x_mps2, yaw_rate_rps=p.yaw_rate_rps,
                        gear=p.gear, length_m=self.LENGTH, width_m=self.WIDTH)

    @property
    def pose(self) -> Pose2D:
        return self.plant.pose

    def brake_command(self, decel_mps2: float = 3.0) -> ControlCommand:
        """Brake to a standstill in the current gear, steering held (operator pause, crash)."""
        v = abs(self.plant.speed_mps)
        gear = self.plant.gear
        accel = -min(decel_mps2, v * 10.0) if v > 0.0 else 0.0
        steer = self.last_command.steering_angle_rad
        return ControlCommand(steer, math.tan(steer) / self.plant.wheelbase_m, accel, gear=gear)
