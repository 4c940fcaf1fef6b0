"""What the states that drive with the free-space planners share (Zone, DriveKTurn, the recoveries).

The planners in :mod:`fsm_baseline.planning` work with rear-axle poses and a footprint given by
:class:`VehicleParams`; the controller tracks poses of the car's centre (``docs/control.md``).
This module converts between the two, builds the drivable areas of free navigation from the road
graph, and follows a planned path one gear segment at a time, emitting a fresh trajectory every
cycle (the controller refuses trajectories older than a second).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon, box
from shapely.geometry.base import BaseGeometry

from annieway_gym.types import EgoState, FloatArray, Gear, Pose2D, StaticObstacle, TrackedObject, Trajectory, TurnSignal
from annieway_gym.world.road_graph import EdgeKind, NodeKind, RoadGraph
from fsm_baseline.params import PlannerParams
from fsm_baseline.planning.params import SpeedParams, VehicleParams, ZonePlannerParams
from fsm_baseline.planning.trajectory import PathSegment, segment_trajectory, split_at_cusps
from fsm_baseline.planning.zone_planner import ZonePlan

ROAD_EDGE_KINDS = (EdgeKind.LANE, EdgeKind.VIRTUAL, EdgeKind.UTURN)
LANE_MARGIN_M = 0.5  # free navigation may use this much beyond a lane's nominal edge (the road's shoulder)


def vehicle_params(params: PlannerParams, ego: EgoState) -> VehicleParams:
    """The ego's footprint and kinematics as the free-space planners model them (rear-axle reference)."""
    lr = params.free_space_ref_from_rear_axle_m
    return VehicleParams(length_m=ego.length_m, width_m=ego.width_m, wheelbase_m=params.free_space_wheelbase_m,
                         rear_overhang_m=max(0.5 * ego.length_m - lr, 0.0),
                         turning_radius_m=params.free_space_turning_radius_m)


def planner_params(params: PlannerParams, ego: EgoState, base: ZonePlannerParams | None = None) -> ZonePlannerParams:
    """Zone planner parameters for the ego, at the zone speed."""
    base = base or ZonePlannerParams()
    speed = replace(base.speed, max_forward_speed_mps=params.zone_speed_mps,
                    max_reverse_speed_mps=min(base.speed.max_reverse_speed_mps, params.zone_speed_mps))
    return replace(base, vehicle=vehicle_params(params, ego), speed=speed)


def rear_axle_pose(params: PlannerParams, pose: Pose2D) -> Pose2D:
    """The rear-axle pose of a car whose centre is at ``pose``."""
    lr = params.free_space_ref_from_rear_axle_m
    return Pose2D(pose.x_m - lr * math.cos(pose.yaw_rad), pose.y_m - lr * math.sin(pose.yaw_rad), pose.yaw_rad)


def centre_pose(params: PlannerParams, rear: Pose2D) -> Pose2D:
    lr = params.free_space_ref_from_rear_axle_m
    return Pose2D(rear.x_m + lr * math.cos(rear.yaw_rad), rear.y_m + lr * math.sin(rear.yaw_rad), rear.yaw_rad)


def to_reference_point(traj: Trajectory, ref_from_rear_axle_m: float, turn_signal: TurnSignal = TurnSignal.NONE
                       ) -> Trajectory:
    """A rear-axle trajectory of the planners as the controller's centre-point trajectory.

    The centre of a bicycle whose rear axle runs on curvature ``k`` moves at
    ``sqrt(1 + (lr k)^2)`` times the speed, on curvature ``k / sqrt(1 + (lr k)^2)``, in the
    direction ``body yaw + atan(lr k)`` (in both gears: the controller turns REVERSE tangents by pi).
    """
    lr = ref_from_rear_axle_m
    k = traj.curvature_1pm
    stretch = np.sqrt(1.0 + (lr * k) ** 2)
    yaw = traj.yaw_rad
    return Trajectory(t_s=traj.t_s.copy(), x_m=traj.x_m + lr * np.cos(yaw), y_m=traj.y_m + lr * np.sin(yaw),
                      yaw_rad=yaw + np.arctan(lr * k), v_mps=traj.v_mps * stretch, a_mps2=traj.a_mps2 * stretch,
                      curvature_1pm=k / stretch, gear=traj.gear, turn_signal=turn_signal,
                      start_time_s=traj.start_time_s)


def nearby_obstacles(static: tuple[StaticObstacle, ...], objects: tuple[TrackedObject, ...], pose: Pose2D,
                     radius_m: float) -> list[StaticObstacle | TrackedObject]:
    """Static obstacles and tracked objects within ``radius_m`` of ``pose`` (what the planners must avoid)."""
    out: list[StaticObstacle | TrackedObject] = []
    for o in static:
        xs = [p[0] for p in o.polygon_m]
        ys = [p[1] for p in o.polygon_m]
        if math.hypot(0.5 * (min(xs) + max(xs)) - pose.x_m, 0.5 * (min(ys) + max(ys)) - pose.y_m) <= radius_m:
            out.append(o)
    out.extend(o for o in objects if math.hypot(o.pose.x_m - pose.x_m, o.pose.y_m - pose.y_m) <= radius_m)
    return out


def lane_strip(polyline: FloatArray, width_m: float, margin_m: float = LANE_MARGIN_M, round_caps: bool = False
               ) -> BaseGeometry:
    """The area of a lane: its centre line grown by half its width and a margin."""
    line = LineString(np.asarray(polyline, dtype=np.float64))
    return line.buffer(0.5 * width_m + margin_m, cap_style="round" if round_caps else "flat")


def road_area(graph: RoadGraph, points_xy_m: list[tuple[float, float]], margin_m: float,
              include_zones: bool = True) -> BaseGeometry:
    """The road network near ``points_xy_m`` (their bounding box grown by ``margin_m``) as one area.

    Free navigation ignores traffic rules: every lane strip (either direction), every intersection
    connector and every zone perimeter in the window counts; only the outer boundaries limit the car.
    """
    xs = [p[0] for p in points_xy_m]
    ys = [p[1] for p in points_xy_m]
    window = box(min(xs) - margin_m, min(ys) - margin_m, max(xs) + margin_m, max(ys) + margin_m)
    wx0, wy0, wx1, wy1 = window.bounds
    parts: list[BaseGeometry] = []
    for e in graph.edges:
        connector = e.kind is EdgeKind.ZONE and (graph.nodes[e.src].kind is NodeKind.LANE
                                                 or graph.nodes[e.dst].kind is NodeKind.LANE)
        if (e.kind not in ROAD_EDGE_KINDS and not connector) or len(e.polyline) < 2:
            continue
        lo, hi = e.polyline.min(axis=0), e.polyline.max(axis=0)
        if hi[0] < wx0 - 5 or lo[0] > wx1 + 5 or hi[1] < wy0 - 5 or lo[1] > wy1 + 5:
            continue
        # round caps: consecutive edges meet at an angle, flat caps would leave wedge gaps at bends
        width = min(max(e.width_m, 4.0), 6.0) if connector else e.width_m
        parts.append(lane_strip(e.polyline, width, round_caps=True))
    if include_zones:
        for z in graph.zones.values():
            if len(z.perimeter_xy_m) >= 3:
                parts.append(Polygon(z.perimeter_xy_m).buffer(0))
    if not parts:
        return window.buffer(-0.5 * (wx1 - wx0))  # empty
    return shapely.union_all(parts).intersection(window).buffer(1e-3).buffer(-1e-3)


class PathFollower:
    """Follows a planned free-space path gear segment by gear segment.

    Each cycle it projects the rear axle on the current segment (never backwards), re-times the
    rest of the segment from the current speed, and converts it to the centre reference. A
    segment is done when the car stands within ``segment_end_m`` of its end; then the next one
    (the other gear) starts. ``finished`` is true once the last segment is done. ``off_end`` is
    true while the car has no path left on its segment but stands away from the segment's end (a
    tracking error larger than the end tolerance): the follower only holds there, the caller
    must plan again from where the car is.
    """

    def __init__(self, plan: ZonePlan, speed: SpeedParams, ref_from_rear_axle_m: float,
                 segment_end_m: float = 0.6) -> None:
        self.plan = plan
        self.speed = speed
        self.lr = ref_from_rear_axle_m
        self.segment_end_m = segment_end_m
        self.segments: list[PathSegment] = split_at_cusps(plan.poses, plan.directions) if plan.found else []
        self.k = 0
        self.j = 0
        self.finished = not self.segments
        self.off_end = False
        self.gear_changes = 0

    @property
    def segment(self) -> PathSegment | None:
        return self.segments[self.k] if self.k < len(self.segments) else None

    @property
    def gear(self) -> Gear:
        seg = self.segment or (self.segments[-1] if self.segments else None)
        return seg.gear if seg is not None else Gear.DRIVE

    @property
    def end_pose(self) -> Pose2D | None:
        if not self.segments:
            return None
        p = self.segments[-1].poses[-1]
        return Pose2D(float(p[0]), float(p[1]), float(p[2]))

    def remaining_m(self) -> float:
        """Path length still to drive (all segments)."""
        total = 0.0
        for i in range(self.k, len(self.segments)):
            poses = self.segments[i].poses[self.j if i == self.k else 0:]
            if poses.shape[0] >= 2:
                total += float(np.sum(np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1]))))
        return total

    def remaining_poses(self) -> FloatArray:
        if self.finished:
            return np.zeros((0, 3))
        rest = [self.segments[self.k].poses[self.j:]] + [s.poses for s in self.segments[self.k + 1:]]
        return np.vstack(rest)

    def _project(self, rear: Pose2D) -> None:
        seg = self.segments[self.k]
        window = seg.poses[self.j: self.j + 120]
        d = np.hypot(window[:, 0] - rear.x_m, window[:, 1] - rear.y_m)
        self.j += int(np.argmin(d))

    def step(self, ego: EgoState, rear: Pose2D, now_s: float, turn_signal: TurnSignal = TurnSignal.NONE
             ) -> Trajectory:
        """This cycle's trajectory (centre reference); advances the segment when the current one is done."""
        while not self.finished:
            seg = self.segments[self.k]
            self._project(rear)
            end = seg.poses[-1]
            rest_xy = seg.poses[self.j:, :2]
            rest_m = float(np.sum(np.hypot(*np.diff(rest_xy, axis=0).T))) if rest_xy.shape[0] > 1 else 0.0
            gap_m = math.hypot(end[0] - rear.x_m, end[1] - rear.y_m)
            # abreast of the end (the tracking error may leave the car a little beside it) or on it
            at_end = gap_m <= self.segment_end_m or (rest_m <= self.segment_end_m and gap_m <= 2.5 * self.segment_end_m)
            if at_end and abs(ego.speed_mps) < 0.1:
                self.k += 1
                self.j = 0
                self.off_end = False
                if self.k >= len(self.segments):
                    self.finished = True
                else:
                    self.gear_changes += int(self.segments[self.k].gear != seg.gear)
                continue
            rest = seg.poses[self.j:]
            self.off_end = not at_end and rest_m <= self.segment_end_m and abs(ego.speed_mps) < 0.1
            if rest.shape[0] < 3 or at_end:  # at the end but still rolling: hold at the end point
                return self._hold(Pose2D(float(end[0]), float(end[1]), float(end[2])), seg.gear, now_s, turn_signal)
            moving_right_way = (ego.speed_mps >= 0.0) == (seg.direction > 0) and ego.gear == seg.gear
            v0 = abs(ego.speed_mps) if moving_right_way else 0.0
            traj = segment_trajectory(PathSegment(rest, seg.direction), self.speed, now_s, v0)
            return to_reference_point(traj, self.lr, turn_signal)
        end_pose = self.end_pose or rear
        return self._hold(end_pose, self.gear, now_s, turn_signal)

    def _hold(self, rear_end: Pose2D, gear: Gear, now_s: float, turn_signal: TurnSignal) -> Trajectory:
        c = Pose2D(rear_end.x_m + self.lr * math.cos(rear_end.yaw_rad),
                   rear_end.y_m + self.lr * math.sin(rear_end.yaw_rad), rear_end.yaw_rad)
        return Trajectory.standstill(c, gear=gear, start_time_s=now_s, turn_signal=turn_signal)
