"""Matplotlib drawing of a road graph (lanes, stop lines, checkpoints, zones, spots) and a route.

Imported lazily by the command line only: nothing on the vehicle path needs matplotlib.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from annieway_gym.world.road_graph import EdgeKind, RoadGraph

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes

LANE_COLOUR = "#555555"
CONNECTOR_COLOUR = "#9a9a9a"
ROUTE_COLOUR = "#1f77b4"


def draw_road_graph(ax: Axes, graph: RoadGraph, label_checkpoints: bool = True) -> None:
    """Draw the network onto ``ax`` in local metres."""
    from matplotlib.patches import Polygon

    for zone in graph.zones.values():
        ax.add_patch(Polygon(zone.perimeter_xy_m, closed=True, facecolor="#d9f2d9", edgecolor="#2e7d32",
                             linewidth=1.0, zorder=0))
        cx, cy = zone.perimeter_xy_m.mean(axis=0)
        ax.text(cx, cy, f"zone {zone.zone_id}", fontsize=7, color="#2e7d32", ha="center", zorder=5)
        for number, (wp1, wp2) in zone.spots.items():
            _draw_spot(ax, graph, wp1, wp2, zone.spot_width_m[number])
    for edge in graph.edges:
        line = edge.polyline
        if edge.kind is EdgeKind.LANE:
            ax.plot(line[:, 0], line[:, 1], color=LANE_COLOUR, linewidth=1.2, zorder=2)
        elif edge.kind is EdgeKind.VIRTUAL:
            ax.plot(line[:, 0], line[:, 1], color=CONNECTOR_COLOUR, linewidth=0.7, linestyle="--", zorder=1)
        elif edge.kind is EdgeKind.UTURN:
            ax.plot(line[:, 0], line[:, 1], color="#b07aa1", linewidth=0.8, linestyle=":", zorder=1)
    _draw_lane_arrows(ax, graph)
    for node in graph.nodes:
        if node.is_stop:
            width = max((graph.edges[e].width_m for e in graph.in_edges[node.index]), default=3.6)
            nx, ny = -math.sin(node.heading_rad), math.cos(node.heading_rad)
            half = width / 2.0
            ax.plot([node.x_m - nx * half, node.x_m + nx * half], [node.y_m - ny * half, node.y_m + ny * half],
                    color="#d62728", linewidth=2.0, zorder=4)
    cps = [n for n in graph.nodes if n.checkpoint_id is not None]
    ax.scatter([n.x_m for n in cps], [n.y_m for n in cps], s=14, marker="o", facecolor="white",
               edgecolor="#1f3a93", linewidth=1.0, zorder=6)
    if label_checkpoints:
        for n in cps:
            ax.annotate(str(n.checkpoint_id), (n.x_m, n.y_m), xytext=(2, 2), textcoords="offset points",
                        fontsize=5, color="#1f3a93", zorder=7)


def _draw_spot(ax: Axes, graph: RoadGraph, wp1: int, wp2: int, width_m: float) -> None:
    from matplotlib.patches import Polygon

    a, b = graph.nodes[wp1], graph.nodes[wp2]
    d = np.array([b.x_m - a.x_m, b.y_m - a.y_m])
    length = float(np.hypot(*d)) or 1.0
    u = d / length
    n = np.array([-u[1], u[0]]) * width_m / 2.0
    p0 = np.array([a.x_m, a.y_m])
    p1 = p0 + u * max(length * 2.0, 5.0)  # the spot extends past its centre point
    ax.add_patch(Polygon([p0 + n, p1 + n, p1 - n, p0 - n], closed=True, fill=False, edgecolor="#2e7d32",
                         linewidth=0.6, zorder=1))


def _draw_lane_arrows(ax: Axes, graph: RoadGraph) -> None:
    for edges in graph.lane_edges.values():
        if not edges:
            continue
        mid = graph.edges[edges[len(edges) // 2]].polyline
        if len(mid) < 2:
            continue
        k = len(mid) // 2
        p, q = mid[max(k - 1, 0)], mid[min(k + 1, len(mid) - 1)]
        ax.annotate("", xy=(q[0], q[1]), xytext=(p[0], p[1]),
                    arrowprops={"arrowstyle": "-|>", "color": LANE_COLOUR, "lw": 0.8}, zorder=3)


def draw_route(ax: Axes, graph: RoadGraph, edges: Sequence[int], colour: str = ROUTE_COLOUR) -> None:
    """Overlay a route (edge indices in order) with its start marked."""
    if not edges:
        return
    for e in edges:
        line = graph.edges[e].polyline
        ax.plot(line[:, 0], line[:, 1], color=colour, linewidth=3.0, alpha=0.45, solid_capstyle="round", zorder=8)
    start = graph.edges[edges[0]].polyline[0]
    ax.plot(start[0], start[1], marker="*", markersize=12, color="#ff7f0e", zorder=9)


def save_map(graph: RoadGraph, out: str | Path, route_edges: Sequence[int] | None = None,
             title: str | None = None, **savefig: Any) -> Path:
    """Plot the graph (and a route) to an image file; returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = [n.x_m for n in graph.nodes]
    ys = [n.y_m for n in graph.nodes]
    span = max(max(xs) - min(xs), max(ys) - min(ys), 1.0)
    size = 10.0 if span > 300 else 8.0
    fig, ax = plt.subplots(figsize=(size, size))
    try:
        draw_road_graph(ax, graph, label_checkpoints=len(graph.checkpoint_node) <= 200)
        if route_edges:
            draw_route(ax, graph, route_edges)
        ax.set_aspect("equal")
        ax.set_xlabel("east [m]")
        ax.set_ylabel("north [m]")
        ax.set_title(title or graph.rndf.name or Path(graph.rndf.source).name)
        ax.grid(True, linewidth=0.3, alpha=0.5)
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=savefig.pop("dpi", 150), bbox_inches="tight", **savefig)
    finally:
        plt.close(fig)
    return out
