"""A kinematic bicycle model: the plant the controller is tested against, and the software-in-the-loop vehicle.

The equations are those of highway-env's ``kinematics.Vehicle.step`` (written out here because the
kernel never imports the simulator), generalised to a reference point anywhere between the axles:

    beta      = atan(lr / L * tan(delta))           slip angle at the reference point
    x', y'    = v * (cos(yaw + beta), sin(yaw + beta))
    yaw'      = v * cos(beta) * tan(delta) / L      (= v * sin(beta) / lr for lr > 0)
    v'        = a_x                                 acceleration along the vehicle x-axis

with ``L`` the wheelbase and ``lr`` the distance from the rear axle to the reference point. highway-env
uses ``L = lr * 2 = Vehicle.LENGTH = 5 m`` (the reference point is the centre of the car), which
gives its ``beta = arctan(1/2 * tan(delta))``. Position and heading are integrated with the speed
at the start of the step and the speed afterwards (explicit Euler), in the same order as highway-env,
so that a command sequence gives the same states in both.

``speed_mps`` is signed along the vehicle x-axis (negative while rolling backwards), as in
highway-env. The command's ``accel_mps2`` is along the direction of travel its gear selects (see
``ControlCommand``): the model turns it into ``a_x`` with ``x_accel_mps2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from annieway_gym.types import ControlCommand, EgoState, Gear, Pose2D

#: highway-env's ``Vehicle.LENGTH``; its bicycle has the wheelbase equal to the length.
HIGHWAY_ENV_LENGTH_M = 5.0


def gear_direction(gear: Gear) -> int:
    """+1 for DRIVE, -1 for REVERSE, 0 for the gears that do not drive (PARK, NEUTRAL)."""
    if gear == Gear.DRIVE:
        return 1
    if gear == Gear.REVERSE:
        return -1
    return 0


def x_accel_mps2(command: ControlCommand, speed_mps: float, dt_s: float) -> float:
    """The acceleration along the vehicle x-axis that ``command`` asks for at signed ``speed_mps``.

    DRIVE and REVERSE: ``accel_mps2`` along the gear's direction of travel. PARK and NEUTRAL give
    no propulsion: a negative ``accel_mps2`` brakes whatever motion there is, without reversing it.
    """
    direction = gear_direction(command.gear)
    if direction != 0:
        return direction * command.accel_mps2
    brake_mps2 = min(max(-command.accel_mps2, 0.0), abs(speed_mps) / dt_s)
    return -math.copysign(brake_mps2, speed_mps)


@dataclass
class KinematicBicycle:
    """The state (pose of the reference point, signed speed, gear) and one explicit Euler step.

    A gear change is engaged only at standstill (below ``shift_speed_mps``), as a transmission
    would; a request while rolling is ignored and counted in ``refused_shifts``.
    """

    pose: Pose2D
    speed_mps: float = 0.0
    gear: Gear = Gear.DRIVE
    wheelbase_m: float = HIGHWAY_ENV_LENGTH_M
    ref_from_rear_axle_m: float = HIGHWAY_ENV_LENGTH_M / 2.0
    max_speed_mps: float = 40.0
    shift_speed_mps: float = 0.1
    steering_rad: float = 0.0
    accel_x_mps2: float = 0.0
    yaw_rate_rps: float = 0.0
    refused_shifts: int = field(default=0)

    def step(self, command: ControlCommand, dt_s: float) -> None:
        """Advance the state by ``dt_s`` seconds holding ``command`` (zero-order hold)."""
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be a positive finite number, got {dt_s!r}")
        if command.gear != self.gear:
            if abs(self.speed_mps) <= self.shift_speed_mps:
                self.gear = command.gear
            else:
                self.refused_shifts += 1
        effective = command if command.gear == self.gear else ControlCommand(
            command.steering_angle_rad, command.curvature_1pm, 0.0, gear=self.gear)
        delta = effective.steering_angle_rad
        a_x = x_accel_mps2(effective, self.speed_mps, dt_s)
        # highway-env's clip_actions: the speed saturates at +-max_speed_mps.
        if self.speed_mps > self.max_speed_mps:
            a_x = min(a_x, self.max_speed_mps - self.speed_mps)
        elif self.speed_mps < -self.max_speed_mps:
            a_x = max(a_x, -self.max_speed_mps - self.speed_mps)
        beta = math.atan(self.ref_from_rear_axle_m / self.wheelbase_m * math.tan(delta))
        v = self.speed_mps
        yaw = self.pose.yaw_rad
        yaw_rate = v * math.cos(beta) * math.tan(delta) / self.wheelbase_m
        self.pose = Pose2D(self.pose.x_m + v * math.cos(yaw + beta) * dt_s,
                           self.pose.y_m + v * math.sin(yaw + beta) * dt_s,
                           yaw + yaw_rate * dt_s)
        self.speed_mps = v + a_x * dt_s
        self.steering_rad = delta
        self.accel_x_mps2 = a_x
        self.yaw_rate_rps = yaw_rate

    def ego_state(self) -> EgoState:
        """The state as localisation would report it (speed signed along the x-axis)."""
        return EgoState(pose=self.pose, speed_mps=self.speed_mps, accel_mps2=self.accel_x_mps2,
                        yaw_rate_rps=self.yaw_rate_rps, gear=self.gear,
                        length_m=HIGHWAY_ENV_LENGTH_M, width_m=2.0)
