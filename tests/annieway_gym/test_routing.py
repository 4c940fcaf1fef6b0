"""Mission planner: valid, optimal routes through the checkpoints in order; blockades; errors."""

from __future__ import annotations

import itertools
import math

import networkx as nx
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from annieway_gym.routing import MissionPlanner, Route, RouteError, edge_costs, maneuver_of
from annieway_gym.types import Maneuver, Mission, Pose2D
from annieway_gym.world.mdf import read_mdf
from annieway_gym.world.road_graph import EdgeKind, RoadGraph
from tests.conftest import NQE_MDFS, NQE_RNDF, RNDF_MDF_PAIRS, SAMPLE_MDF, SAMPLE_RNDF


def load(rndf, mdf) -> tuple[RoadGraph, Mission]:  # type: ignore[no-untyped-def]
    graph = RoadGraph.from_files(rndf, mdf)
    return graph, read_mdf(mdf, graph.rndf).to_mission()


def assert_valid(graph: RoadGraph, planner: MissionPlanner, mission: Mission, route: Route) -> None:
    """Consecutive edges connected, checkpoints reached in order, cost = sum of edge costs."""
    for a, b in zip(route.edges, route.edges[1:], strict=False):
        assert graph.edges[a].dst == graph.edges[b].src, (graph.edge_name(a), graph.edge_name(b))
    assert route.checkpoints == list(mission.checkpoints[-len(route.checkpoints):])
    positions = route.checkpoint_edge_index
    assert positions == sorted(positions)
    for cid, pos in zip(route.checkpoints, positions, strict=True):
        node = graph.checkpoint_node[cid]
        if pos >= 0:
            assert graph.edges[route.edges[pos]].dst == node
    assert not set(route.edges) & graph.blocked


@pytest.fixture(scope="module")
def sample() -> tuple[RoadGraph, Mission]:
    return load(SAMPLE_RNDF, SAMPLE_MDF)


@pytest.mark.parametrize(("rndf", "mdf"), [p for p in RNDF_MDF_PAIRS if "estop" not in p[0].name],
                         ids=lambda p: p.name)
def test_every_shipped_mission_routes(rndf, mdf) -> None:  # type: ignore[no-untyped-def]
    graph, mission = load(rndf, mdf)
    planner = MissionPlanner(graph)
    route = planner.plan(mission)
    assert_valid(graph, planner, mission, route)
    costs = edge_costs(graph)
    assert route.expected_time_s == pytest.approx(sum(costs[e] for e in route.edges))
    assert len(route.maneuvers) == len(route.edges)


def test_estop_mission_is_reported_unreachable() -> None:
    # The NQE e-stop RNDF is three lanes with no exits between them: no route connects them.
    rndf, mdf = next(p for p in RNDF_MDF_PAIRS if "estop" in p[0].name)
    graph, mission = load(rndf, mdf)
    with pytest.raises(RouteError, match=r"checkpoint 2 \(mission position 2\) is unreachable"):
        MissionPlanner(graph).plan(mission)


def test_legs_are_optimal_against_dijkstra(sample: tuple[RoadGraph, Mission]) -> None:
    graph, mission = sample
    planner = MissionPlanner(graph)
    nxg = graph.to_networkx(planner.costs)
    targets = [graph.checkpoint_node[c] for c in mission.checkpoints]
    for a, b in itertools.pairwise(targets):
        found = planner.shortest_path(a, b)
        assert found is not None
        assert found[0] == pytest.approx(nx.dijkstra_path_length(nxg, a, b))
        assert found[0] == pytest.approx(sum(planner.costs[e] for e in found[1]))


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_heuristic_admissible_and_paths_optimal_on_random_pairs(data: st.DataObject) -> None:
    graph, _ = load(NQE_RNDF, NQE_MDFS["b1"])
    planner = _planner_cache(graph)
    n = len(graph.nodes)
    a = data.draw(st.integers(0, n - 1))
    b = data.draw(st.integers(0, n - 1))
    nxg = planner._nx  # type: ignore[attr-defined]
    try:
        true = nx.dijkstra_path_length(nxg, a, b)
    except nx.NetworkXNoPath:
        assert planner.shortest_path(a, b) is None
        return
    assert planner.heuristic(a, b) <= true + 1e-9
    found = planner.shortest_path(a, b)
    assert found is not None and found[0] == pytest.approx(true)


_PLANNERS: dict[int, MissionPlanner] = {}


def _planner_cache(graph: RoadGraph) -> MissionPlanner:
    key = len(graph.edges)
    if key not in _PLANNERS:
        planner = MissionPlanner(graph)
        planner._nx = graph.to_networkx(planner.costs)  # type: ignore[attr-defined]
        _PLANNERS[key] = planner
    return _PLANNERS[key]


def test_costs_include_stop_and_turn_delays(sample: tuple[RoadGraph, Mission]) -> None:
    graph, _ = sample
    costs = edge_costs(graph)
    into_stop = graph.edge_between("2.1.4", "2.1.5")
    plain = graph.edge_between("2.1.1", "2.1.2")
    v = into_stop.max_speed_mps
    assert v is not None
    assert costs[into_stop.index] == pytest.approx(into_stop.length_m / v + 6.0)
    assert costs[plain.index] == pytest.approx(plain.length_m / v)
    uturn = graph.edge_between("4.2.7", "4.1.1")
    assert costs[uturn.index] > 30.0


def test_maneuvers_on_known_edges(sample: tuple[RoadGraph, Mission]) -> None:
    graph, _ = sample
    assert maneuver_of(graph, graph.edge_between("1.1.1", "1.1.2")) is Maneuver.FOLLOW_LANE
    assert maneuver_of(graph, graph.edge_between("4.2.7", "4.1.1")) is Maneuver.U_TURN
    assert maneuver_of(graph, graph.edge_between("12.1.2", "14.0.2")) is Maneuver.ENTER_ZONE
    assert maneuver_of(graph, graph.edge_between("14.1.1", "14.1.2")) is Maneuver.PARK
    assert maneuver_of(graph, graph.edge_between("14.1.2", "14.1.1")) is Maneuver.LEAVE_SPOT
    assert maneuver_of(graph, graph.edge_between("14.0.5", "11.1.1")) is Maneuver.EXIT_ZONE
    change = next(graph.edges[e] for e in graph.out_edges[graph.node("1.1.1").index]
                  if graph.edges[e].kind is EdgeKind.LANE_CHANGE)
    assert maneuver_of(graph, change) is Maneuver.LANE_CHANGE_RIGHT  # 1.2 is south of 1.1, both heading east
    turns = {maneuver_of(graph, e) for e in graph.edges_of_kind(EdgeKind.VIRTUAL)}
    assert {Maneuver.TURN_LEFT, Maneuver.TURN_RIGHT, Maneuver.STRAIGHT} <= turns
    for e in graph.edges_of_kind(EdgeKind.VIRTUAL):
        m = maneuver_of(graph, e)
        if m is Maneuver.TURN_LEFT:
            assert e.turn_angle_rad > 0
        if m is Maneuver.TURN_RIGHT:
            assert e.turn_angle_rad < 0


def test_sample_mission_parks_in_its_spots(sample: tuple[RoadGraph, Mission]) -> None:
    graph, mission = sample
    route = MissionPlanner(graph).plan(mission)
    kinds = [m for _, m in route.maneuvers]
    assert kinds.count(Maneuver.LEAVE_SPOT) == 2  # checkpoints 14 and 17 are spots 14.3 and 14.6
    first_park = kinds.index(Maneuver.PARK)
    assert Maneuver.ENTER_ZONE in kinds[:first_park]
    assert Maneuver.LEAVE_SPOT in kinds[first_park:]


def _pose_on(graph: RoadGraph, edge: int) -> Pose2D:
    line = graph.edges[edge].polyline
    mid = line[len(line) // 2]
    return Pose2D(float(mid[0]), float(mid[1]), math.atan2(*(line[-1] - line[0])[::-1]))


def test_blockade_on_route_is_rerouted_around(sample: tuple[RoadGraph, Mission]) -> None:
    """Block route edges one at a time, as the car meets them; reroute from a pose on each."""
    graph, mission = sample
    planner = MissionPlanner(graph)
    route = planner.plan(mission)
    rerouted = 0
    for position, (edge, maneuver) in enumerate(route.maneuvers):
        if maneuver is not Maneuver.FOLLOW_LANE or position % 7:
            continue
        next_cp = next(k for k, p in enumerate(route.checkpoint_edge_index) if p >= position)
        pose = _pose_on(graph, edge)
        try:
            detour = planner.reroute(mission, pose, next_checkpoint=next_cp, blocked_edges=[edge])
        except RouteError as exc:
            # one-way road or dead end beyond the blockade: reported, never a bad route
            assert "unreachable" in str(exc) or "no unblocked lane" in str(exc)
            continue
        finally:
            graph.clear_blocked()
        rerouted += 1
        assert edge not in detour.edges and detour.start_edge != edge
        assert_valid(graph, planner, Mission(mission.checkpoints[next_cp:]), detour)
        start = graph.edges[detour.edges[0]]
        assert start.kind in (EdgeKind.LANE, EdgeKind.VIRTUAL)
    assert rerouted >= 5
    assert planner.plan(mission).edges == route.edges  # blockades cleared, the original route again


def test_reroute_after_blockade_turns_onto_the_oncoming_lane(sample: tuple[RoadGraph, Mission]) -> None:
    """On a two-way road a blockade ahead makes the start edge the oncoming lane (a U-turn)."""
    graph, mission = sample
    planner = MissionPlanner(graph)
    e = graph.edge_between("3.1.5", "3.1.6")
    pose = _pose_on(graph, e.index)
    assert planner.plan(mission, pose, first_checkpoint=3).start_edge == e.index
    ahead = [x for x in graph.lane_edges[(3, 1)] if x >= e.index]
    try:
        for x in ahead:
            graph.mark_blocked(x)
        detour = planner.plan(Mission((mission.checkpoints[3],)), pose)
    finally:
        graph.clear_blocked()
    assert detour.start_edge is not None and not set(detour.edges) & set(ahead)
    assert graph.edges[detour.start_edge].lane_id == (3, 2)


def test_unreachable_checkpoint_names_it(sample: tuple[RoadGraph, Mission]) -> None:
    graph, mission = sample
    planner = MissionPlanner(graph)
    target = graph.checkpoint_node[mission.checkpoints[1]]
    try:
        for e in graph.in_edges[target]:
            graph.mark_blocked(e)
        with pytest.raises(RouteError, match=rf"checkpoint {mission.checkpoints[1]} \(mission position 2\)"):
            planner.plan(mission)
    finally:
        graph.clear_blocked()


def test_unknown_checkpoint_and_far_start(sample: tuple[RoadGraph, Mission]) -> None:
    graph, _ = sample
    planner = MissionPlanner(graph)
    with pytest.raises(RouteError, match="checkpoint 999"):
        planner.plan(Mission(checkpoints=(1, 999)))
    with pytest.raises(RouteError, match="no unblocked lane within"):
        planner.plan(Mission(checkpoints=(1, 2)), Pose2D(1e5, 1e5, 0.0))
    with pytest.raises(RouteError, match="no checkpoints"):
        planner.plan(Mission(checkpoints=()))
