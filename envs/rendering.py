"""``render_mode="rgb_array"``: lanes, stop lines, zones, the route and the planned trajectory.

A highway-env ``EnvViewer`` whose ``display`` draws the road graph directly (polylines in numpy,
culled to the window) instead of highway-env's per-stripe lane drawing, then the vehicles with
highway-env's ``VehicleGraphics``. Screen y points down, as in highway-env.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pygame
from highway_env.envs.common.graphics import EnvViewer
from highway_env.vehicle.graphics import VehicleGraphics

from annieway_gym.world.road_graph import EdgeKind

if TYPE_CHECKING:  # pragma: no cover
    from envs.base import AnnieAbstractEnv

BACKGROUND = (90, 140, 80)
ROAD = (100, 100, 100)
ZONE = (150, 150, 150)
MARKING = (240, 240, 240)
YELLOW = (230, 200, 40)
STOP = (255, 255, 255)
ROUTE = (60, 120, 255)
PLAN = (0, 230, 120)
OBSTACLE = (180, 40, 40)
PARKED = (120, 120, 160)


class AnnieViewer(EnvViewer):
    """Draws an :class:`AnnieAbstractEnv` (see the module docstring)."""

    def __init__(self, env: AnnieAbstractEnv) -> None:
        super().__init__(env)
        self.annie_env = env

    def _px(self, pts: np.ndarray) -> list[tuple[int, int]]:
        s = self.sim_surface
        out = (np.asarray(pts, dtype=float) - np.asarray(s.origin, dtype=float)) * s.scaling
        return [(int(x), int(y)) for x, y in out]

    def _visible(self, pts: np.ndarray, margin_m: float = 10.0) -> bool:
        s = self.sim_surface
        lo = np.asarray(s.origin, dtype=float) - margin_m
        hi = lo + np.array([s.get_width(), s.get_height()]) / s.scaling + 2 * margin_m
        return bool(np.any(np.all((pts >= lo) & (pts <= hi), axis=1))) or bool(
            np.all(pts.min(axis=0) <= hi) and np.all(pts.max(axis=0) >= lo) and len(pts) > 1)

    def display(self) -> None:  # noqa: C901  (one layer after the other)
        if not self.enabled:
            return
        env = self.annie_env
        surf = self.sim_surface
        surf.move_display_window_to(self.window_position())
        surf.fill(BACKGROUND)
        g = env.graph
        for zone in g.zones.values():
            if len(zone.perimeter_xy_m) >= 3 and self._visible(zone.perimeter_xy_m, 50.0):
                pygame.draw.polygon(surf, ZONE, self._px(zone.perimeter_xy_m))
                pygame.draw.lines(surf, MARKING, True, self._px(zone.perimeter_xy_m), 2)
        lanes = [e for e in g.edges if e.kind in (EdgeKind.LANE, EdgeKind.VIRTUAL) and self._visible(e.polyline)]
        for e in lanes:
            pygame.draw.lines(surf, ROAD, False, self._px(e.polyline), max(surf.pix(e.width_m), 1)) \
                if len(e.polyline) > 1 else None
        for e in lanes:
            if e.kind is not EdgeKind.LANE or len(e.polyline) < 2:
                continue
            d = np.gradient(e.polyline, axis=0)
            n = np.column_stack([-d[:, 1], d[:, 0]]) / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)[:, None]
            for side, kind in ((1.0, e.left_boundary), (-1.0, e.right_boundary)):
                if kind is None:
                    continue
                colour = YELLOW if "yellow" in kind else MARKING
                pygame.draw.lines(surf, colour, False, self._px(e.polyline + side * n * e.width_m / 2), 1)
            if g.nodes[e.dst].is_stop:
                a = e.polyline[-1] + n[-1] * e.width_m / 2
                b = e.polyline[-1] - n[-1] * e.width_m / 2
                p, q = self._px(np.array([a, b]))
                pygame.draw.line(surf, STOP, p, q, max(surf.pix(0.5), 2))
        for zone in g.zones.values():
            for wp1, wp2 in zone.spots.values():
                a, b = g.nodes[wp1], g.nodes[wp2]
                p, q = self._px(np.array([[a.x_m, a.y_m], [b.x_m, b.y_m]]))
                pygame.draw.line(surf, MARKING, p, q, 1)
        path = env.reference_path
        if path is not None and len(path.points) > 1:
            pygame.draw.lines(surf, ROUTE, False, self._px(path.points), 2)
        traj = env.action_type.planned_trajectory()
        if traj is not None and len(traj) > 1:
            pygame.draw.lines(surf, PLAN, False, self._px(np.column_stack([traj.x_m, traj.y_m])), 3)
        for ob in env.obstacles:
            pygame.draw.polygon(surf, OBSTACLE, self._px(np.array(ob.polygon_m)))
        from envs.world_adapter import rectangle

        for car in env.parked:
            poly = rectangle(car.pose.x_m, car.pose.y_m, car.pose.yaw_rad, car.length_m, car.width_m)
            pygame.draw.polygon(surf, PARKED, self._px(np.array(poly)))
        for v in env.road.vehicles:
            VehicleGraphics.display(v, surf, offscreen=self.offscreen)
        if not self.offscreen:
            self.screen.blit(surf, (0, 0))
            pygame.display.flip()
