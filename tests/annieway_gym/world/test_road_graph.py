"""Road graph: annotations, lane links, intersections and queries on known places of real maps."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from annieway_gym.types import Pose2D
from annieway_gym.world.graph_builder import build_road_graph
from annieway_gym.world.rndf import read_rndf
from annieway_gym.world.road_graph import Annotation, EdgeKind, NodeKind, RoadGraph
from tests.conftest import NQE_RNDF, SAMPLE_MDF, SAMPLE_RNDF


@pytest.fixture(scope="module")
def sample() -> RoadGraph:
    return RoadGraph.from_files(SAMPLE_RNDF, SAMPLE_MDF)


@pytest.fixture(scope="module")
def nqe() -> RoadGraph:
    return RoadGraph.from_files(NQE_RNDF)


def test_every_waypoint_is_a_node_and_every_lane_is_a_chain(sample: RoadGraph) -> None:
    assert len(sample.nodes) == len(sample.rndf.waypoints) == 164
    for seg in sample.rndf.segments.values():
        for lane in seg.lanes.values():
            edges = sample.lane_edges[lane.id]
            assert len(edges) == len(lane.waypoints) - 1
            for a, b in itertools.pairwise(edges):
                assert sample.edges[a].dst == sample.edges[b].src


def test_projection_is_metric_and_centred(sample: RoadGraph) -> None:
    # 1.1.1 -> 1.1.2 is 0.000856 deg of longitude at 38.875 deg N, about 74.2 m, plus a little latitude.
    e = sample.edge_between("1.1.1", "1.1.2")
    a, b = sample.node("1.1.1"), sample.node("1.1.2")
    chord = math.hypot(b.x_m - a.x_m, b.y_m - a.y_m)
    expected = math.hypot(0.000856 * 111_320 * math.cos(math.radians(38.8754)), 0.000058 * 110_950)
    assert chord == pytest.approx(expected, rel=5e-3)
    assert e.length_m >= chord - 1e-9
    xs = [n.x_m for n in sample.nodes]
    assert min(xs) < 0 < max(xs)


def test_stop_lines_and_checkpoints_on_nodes(sample: RoadGraph) -> None:
    assert sample.node("2.1.5").is_stop
    assert not sample.node("2.1.4").is_stop
    assert sample.node("2.1.2").checkpoint_id == 7
    assert sample.checkpoint_node[7] == sample.node("2.1.2").index
    assert sum(n.is_stop for n in sample.nodes) == len(sample.rndf.stops()) == 21
    assert sample.node("14.1.2").checkpoint_id == 12


def test_exit_becomes_virtual_edge_with_stop_entry(sample: RoadGraph) -> None:
    e = sample.edge_between("2.1.5", "1.2.1")
    assert e.kind is EdgeKind.VIRTUAL
    assert e.annotations & Annotation.VIRTUAL
    assert sample.node("2.1.5").is_exit and sample.node("1.2.1").is_entry
    assert e.intersection is not None
    inter = sample.intersections[e.intersection]
    assert sample.node("2.1.5").index in inter.stop_entries
    assert not e.annotations & Annotation.PRIORITY_LANE  # it starts at a stop line


def test_four_way_stop_intersection(sample: RoadGraph) -> None:
    stops = {sample.node(w).index for w in ("4.1.4", "4.2.4", "13.1.7", "13.2.2")}
    matches = [i for i in sample.intersections if stops <= set(i.entry_nodes)]
    assert len(matches) == 1
    inter = matches[0]
    assert inter.is_all_way_stop
    assert set(inter.stop_entries) == stops
    # straight through crossings conflict with each other
    assert any(inter.conflicts[e] for e in inter.virtual_edges)
    for e, others in inter.conflicts.items():
        for o in others:
            assert e in sample.edges[o].crossing or o in sample.edges[e].crossing


def test_priority_entries_are_annotated(sample: RoadGraph) -> None:
    prio = [i for i in sample.intersections if i.priority_entries]
    assert prio
    for inter in prio:
        for e in inter.virtual_edges:
            edge = sample.edges[e]
            assert bool(edge.annotations & Annotation.PRIORITY_LANE) == (not sample.nodes[edge.src].is_stop)


def test_lane_change_only_across_broken_lines(sample: RoadGraph) -> None:
    # Michigan Ave: 1.1 (double_yellow on the left) and 1.2 run the same way, broken_white between them.
    e11 = sample.edge_between("1.1.1", "1.1.2")
    assert e11.left_neighbour is None and not e11.can_change_left
    assert e11.right_neighbour is not None
    assert sample.edges[e11.right_neighbour].lane_id == (1, 2)
    assert e11.can_change_right and e11.annotations & Annotation.LANE_CHANGE
    e12 = sample.edge_between("1.2.2", "1.2.3")
    assert e12.left_neighbour is not None and sample.edges[e12.left_neighbour].lane_id == (1, 1)
    changes = [e for e in sample.out_edges[sample.node("1.1.1").index]
               if sample.edges[e].kind is EdgeKind.LANE_CHANGE]
    assert changes and all(sample.nodes[sample.edges[c].dst].waypoint_id[:2] == (1, 2) for c in changes)


def test_two_way_road_has_oncoming_and_no_lane_change(sample: RoadGraph) -> None:
    e = sample.edge_between("3.1.1", "3.1.2")
    assert e.oncoming and sample.edges[e.oncoming[0]].lane_id == (3, 2)
    assert e.left_neighbour is None and not e.annotations & Annotation.LANE_CHANGE
    back = sample.edges[e.oncoming[0]]
    assert any(sample.edges[o].lane_id == (3, 1) for o in back.oncoming)


def test_uturn_exit_is_kturn(sample: RoadGraph) -> None:
    e = sample.edge_between("4.2.7", "4.1.1")
    assert e.kind is EdgeKind.UTURN and e.annotations & Annotation.KTURN
    assert abs(e.turn_angle_rad) > math.radians(120)


def test_zone_edges_spots_and_exits(sample: RoadGraph) -> None:
    zone = sample.zones[14]
    assert zone.perimeter_xy_m.shape == (6, 2)
    assert [sample.nodes[n].name for n in zone.exit_nodes] == ["14.0.5"]
    assert [sample.nodes[n].name for n in zone.entry_nodes] == ["14.0.2"]
    assert sorted(zone.spots) == [1, 2, 3, 4, 5, 6]
    into = sample.edge_between("12.1.2", "14.0.2")
    out = sample.edge_between("14.0.5", "11.1.1")
    assert into.kind is out.kind is EdgeKind.ZONE and into.annotations & Annotation.ZONE
    park = sample.edge_between("14.1.1", "14.1.2")
    leave = sample.edge_between("14.1.2", "14.1.1")
    assert park.kind is leave.kind is EdgeKind.SPOT
    assert sample.node("14.1.2").kind is NodeKind.SPOT and sample.node("14.0.1").kind is NodeKind.PERIMETER
    assert sample.edge_between("14.0.2", "14.3.1").kind is EdgeKind.ZONE


def test_speed_limits_from_mdf(sample: RoadGraph) -> None:
    # Sample MDF: segment 1 is 10..25 mph, segment 2 has an undefined minimum and 20 mph maximum.
    assert sample.edge_between("1.1.1", "1.1.2").max_speed_mps == pytest.approx(25 * 0.44704)
    e2 = sample.edge_between("2.1.1", "2.1.2")
    assert e2.max_speed_mps == pytest.approx(20 * 0.44704) and e2.min_speed_mps is None
    # a connector takes the lower limit of the areas it joins (2 -> 1)
    assert sample.edge_between("2.1.5", "1.2.1").max_speed_mps == pytest.approx(20 * 0.44704)


def test_nearest_edges_orders_by_distance_and_heading(sample: RoadGraph) -> None:
    e = sample.edge_between("3.1.1", "3.1.2")
    mid = e.polyline[len(e.polyline) // 2]
    yaw = math.atan2(*(e.polyline[-1] - e.polyline[0])[::-1])
    forward = sample.nearest_edges(Pose2D(float(mid[0]), float(mid[1]), yaw))
    assert forward[0].edge == e.index and forward[0].distance_m < 0.5
    backward = sample.nearest_edges(Pose2D(float(mid[0]), float(mid[1]), yaw + math.pi))
    assert sample.edges[backward[0].edge].lane_id == (3, 2)  # the oncoming lane matches a reversed heading
    assert sample.nearest_edges(Pose2D(1e5, 1e5, 0.0)) == []


def test_station_and_distance_along(sample: RoadGraph) -> None:
    edges = sample.lane_edges[(1, 2)]
    e = sample.edges[edges[0]]
    x, y = e.polyline[len(e.polyline) // 2]
    s = sample.station_on_edge(e.index, float(x), float(y))
    assert 0 < s < e.length_m
    total = sum(sample.edges[i].length_m for i in edges)
    assert sample.distance_along(edges) == pytest.approx(total)
    assert sample.distance_along(edges, start_station_m=s) == pytest.approx(total - s)
    line = sample.lane_polyline((1, 2))
    assert np.allclose(line[0], [sample.node("1.2.1").x_m, sample.node("1.2.1").y_m])
    pts = sample.sample_edge(e.index, step_m=2.0)
    assert np.all(np.hypot(*np.diff(pts, axis=0).T) <= 2.0 + 1e-6)


def test_blocked_annotation_round_trip(sample: RoadGraph) -> None:
    e = sample.edge_between("1.2.1", "1.2.2").index
    sample.mark_blocked(e)
    assert sample.edges[e].is_blocked and sample.blocked_edges == [e]
    sample.clear_blocked()
    assert not sample.edges[e].is_blocked and sample.blocked_edges == []


def test_nqe_graph(nqe: RoadGraph) -> None:
    s = nqe.summary()
    assert s["nodes"] == 405 and s["zones"] == 3
    pairs = sum(len(ln.waypoints) - 1 for seg in nqe.rndf.segments.values() for ln in seg.lanes.values())
    assert sum(len(v) for v in nqe.lane_edges.values()) == pairs
    # lane 19 crosses intersections along itself: its exits to its own next waypoint make those
    # lane edges the intersection connectors
    through = [nqe.edge_between("19.1.2", "19.1.3"), nqe.edge_between("19.2.7", "19.2.8")]
    assert all(e.kind is EdgeKind.VIRTUAL and e.lane_id == (19, e.lane_id[1]) for e in through)
    assert s["edges_lane"] == pairs - 4
    exits = {(nqe.node_of[x.exit_id], nqe.node_of[x.entry_id]) for x in nqe.rndf.exits}
    connectors = [e for e in nqe.edges if (e.src, e.dst) in exits]
    assert len(connectors) == len(exits) == len(nqe.rndf.exits)
    assert {e.kind for e in connectors} <= {EdgeKind.VIRTUAL, EdgeKind.UTURN, EdgeKind.ZONE}
    # K-turns added at dead ends start at the last waypoint of a lane that has no exit
    for e in nqe.edges_of_kind(EdgeKind.UTURN):
        if (e.src, e.dst) not in exits:
            lane = nqe.nodes[e.src].waypoint_id[:2]
            assert nqe.edges[nqe.lane_edges[lane][-1]].dst == e.src
            assert not nqe.nodes[e.src].is_exit
    assert all(np.all(np.isfinite(e.polyline)) for e in nqe.edges)


def test_networkx_export_keeps_the_cheapest_parallel_edge(sample: RoadGraph) -> None:
    g = sample.to_networkx()
    assert g.number_of_nodes() == len(sample.nodes)
    for u, v, data in g.edges(data=True):
        candidates = [sample.edges[e].length_m for e in sample.out_edges[u] if sample.edges[e].dst == v]
        assert data["weight"] == min(candidates)


def test_builds_every_shipped_rndf(darpa_dir) -> None:  # type: ignore[no-untyped-def]
    for path in sorted(darpa_dir.glob("*rndf*.txt")):
        graph = build_road_graph(read_rndf(path))
        assert len(graph.nodes) == len(graph.rndf.waypoints)
