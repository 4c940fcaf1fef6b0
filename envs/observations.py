"""Observation types for RL, in numpy (highway-env's ``Kinematics`` builds a pandas frame per step).

``kinematics``: one flat float32 vector, in the ego frame and scaled to about [-1, 1]:
``[ego (4) | route (6) | vehicles_count x 7]`` with
ego = speed, lateral offset from the route, sin and cos of the heading error to the route;
route = distance to the next stop line, next intersection, next checkpoint (over
``distance_scale_m``, clipped to 1), lane change left / right available, on a route lane;
vehicle rows (nearest first) = presence, x, y, vx, vy, cos and sin of the relative heading.

``occupancy_grid``: ``(3, H, W)`` float32, ego-centred and aligned with its heading: occupancy,
vx and vy (scaled) of the objects whose centre falls in a cell.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.observation import ObservationType

if TYPE_CHECKING:  # pragma: no cover
    from envs.base import AnnieAbstractEnv

EGO_FEATURES = 4
ROUTE_FEATURES = 6
VEHICLE_FEATURES = 7
SPEED_SCALE_MPS = 20.0


class AnnieObservation(ObservationType):
    name = ""

    def __init__(self, env: AnnieAbstractEnv, **config: Any) -> None:
        super().__init__(env)
        self.env: AnnieAbstractEnv = env


class KinematicsObservation(AnnieObservation):
    name = "kinematics"

    def __init__(self, env: AnnieAbstractEnv, vehicles_count: int = 8, perception_distance_m: float = 100.0,
                 distance_scale_m: float = 100.0, **config: Any) -> None:
        super().__init__(env)
        self.vehicles_count = int(vehicles_count)
        self.perception_distance_m = float(perception_distance_m)
        self.distance_scale_m = float(distance_scale_m)
        if self.vehicles_count < 0:
            raise ValueError("observation.vehicles_count must be >= 0")

    def space(self) -> spaces.Box:
        n = EGO_FEATURES + ROUTE_FEATURES + self.vehicles_count * VEHICLE_FEATURES
        return spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)

    def observe(self) -> np.ndarray:
        env = self.env
        ego = env.vehicle.pose
        feats = env.route_features()
        # scalars on Python floats (``min(max(x, -1), 1)`` is ``np.clip`` for one value, NaN included)
        ego_part = [min(max(env.vehicle.plant.speed_mps / SPEED_SCALE_MPS, -1.0), 1.0),
                    min(max(feats["lateral_offset_m"] / 4.0, -1.0), 1.0),
                    math.sin(feats["heading_error_rad"]), math.cos(feats["heading_error_rad"])]
        scale = self.distance_scale_m
        route_part = [min(feats["stop_line_m"] / scale, 1.0), min(feats["intersection_m"] / scale, 1.0),
                      min(feats["checkpoint_m"] / scale, 1.0), float(feats["lane_left"]), float(feats["lane_right"]),
                      float(feats["on_route"])]
        rows = [0.0] * (self.vehicles_count * VEHICLE_FEATURES)
        objs = env.object_arrays()  # (M, 6): x, y, yaw, speed, length, width
        if len(objs) and self.vehicles_count:
            dx, dy = objs[:, 0] - ego.x_m, objs[:, 1] - ego.y_m
            dist = np.hypot(dx, dy)
            order = np.argsort(dist, kind="stable")
            order = order[dist[order] < self.perception_distance_m][: self.vehicles_count]
            c, s = math.cos(ego.yaw_rad), math.sin(ego.yaw_rad)
            ve = env.vehicle.plant.speed_mps
            reach = self.perception_distance_m
            dxl, dyl, yaw_l, v_l = dx.tolist(), dy.tolist(), objs[:, 2].tolist(), objs[:, 3].tolist()
            for r, j in enumerate(order.tolist()):
                rx, ry = dxl[j] * c + dyl[j] * s, -dxl[j] * s + dyl[j] * c
                dh = yaw_l[j] - ego.yaw_rad
                cos_dh, sin_dh = math.cos(dh), math.sin(dh)
                vx, vy = v_l[j] * cos_dh - ve, v_l[j] * sin_dh
                rows[r * VEHICLE_FEATURES:(r + 1) * VEHICLE_FEATURES] = [
                    1.0, rx / reach, ry / reach, vx / SPEED_SCALE_MPS, vy / SPEED_SCALE_MPS, cos_dh, sin_dh]
        out = np.array(ego_part + route_part + rows)
        return np.clip(out, -1.0, 1.0).astype(np.float32)


class OccupancyGridObservation(AnnieObservation):
    name = "occupancy_grid"

    def __init__(self, env: AnnieAbstractEnv, grid_size_m: float = 60.0, grid_step_m: float = 2.0,
                 **config: Any) -> None:
        super().__init__(env)
        self.grid_size_m = float(grid_size_m)
        self.grid_step_m = float(grid_step_m)
        if self.grid_step_m <= 0 or self.grid_size_m < self.grid_step_m:
            raise ValueError("observation.grid_size_m must be >= grid_step_m > 0")
        self.cells = round(self.grid_size_m / self.grid_step_m)

    def space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(3, self.cells, self.cells), dtype=np.float32)

    def observe(self) -> np.ndarray:
        env = self.env
        ego = env.vehicle.pose
        grid = np.zeros((3, self.cells, self.cells), dtype=np.float32)
        objs = env.object_arrays()
        if len(objs):
            c, s = math.cos(ego.yaw_rad), math.sin(ego.yaw_rad)
            dx, dy = objs[:, 0] - ego.x_m, objs[:, 1] - ego.y_m
            rx, ry = dx * c + dy * s, -dx * s + dy * c
            ix = np.floor((rx + self.grid_size_m / 2) / self.grid_step_m).astype(int)
            iy = np.floor((ry + self.grid_size_m / 2) / self.grid_step_m).astype(int)
            ok = (ix >= 0) & (ix < self.cells) & (iy >= 0) & (iy < self.cells)
            dh = objs[:, 2] - ego.yaw_rad
            vx = np.clip(objs[:, 3] * np.cos(dh) / SPEED_SCALE_MPS, -1, 1)
            vy = np.clip(objs[:, 3] * np.sin(dh) / SPEED_SCALE_MPS, -1, 1)
            grid[0, iy[ok], ix[ok]] = 1.0
            grid[1, iy[ok], ix[ok]] = vx[ok]
            grid[2, iy[ok], ix[ok]] = vy[ok]
        return grid


OBSERVATION_TYPES: dict[str, type[AnnieObservation]] = {
    "kinematics": KinematicsObservation, "occupancy_grid": OccupancyGridObservation}
