"""The judge's per-frame fast paths against the forms they replace (kept here as reference implementations)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from annieway_gym.routing import MissionPlanner
from envs.judge._geometry import Polyline, box_corners, boxes_overlap
from envs.judge._map import MapIndex
from envs.judge.darpa import FrameView, IntersectionJudge, _Registration
from envs.judge.params import JudgeParams
from tests.envs.test_judge_support import Path, sample_graph, sample_mission

LANE = (1, 1)


def _ttc_first_step_array(f: SimpleNamespace, picked: list[int], speed: float, steps: np.ndarray,
                          below_s: float) -> int:
    """``EpisodeJudge._ttc_boxes`` as a function: the first step index with an overlap among the (step, object)
    pairs whose circumcircles meet before ``below_s``, -1 for none."""
    k = np.array(picked, dtype=np.int64)
    ex = f.x_m + speed * math.cos(f.yaw_rad) * steps
    ey = f.y_m + speed * math.sin(f.yaw_rad) * steps
    vx, vy = f.ov[k] * np.cos(f.oyaw[k]), f.ov[k] * np.sin(f.oyaw[k])
    ox = f.ox[k][None] + vx[None] * steps[:, None]
    oy = f.oy[k][None] + vy[None] * steps[:, None]
    reach2 = (math.hypot(f.length_m, f.width_m) / 2.0 + np.hypot(f.olen[k], f.owid[k]) / 2.0 + 1e-6) ** 2
    near = ((ox - ex[:, None]) ** 2 + (oy - ey[:, None]) ** 2 <= reach2[None]) & (steps < below_s)[:, None]
    tn, mn = np.nonzero(near)
    if not len(tn):
        return -1
    ego = box_corners(ex[tn], ey[tn], f.yaw_rad, f.length_m, f.width_m)
    objs = box_corners(ox[tn, mn], oy[tn, mn], f.oyaw[k][mn], f.olen[k][mn], f.owid[k][mn])
    hit = boxes_overlap(ego, objs)
    return int(tn[hit].min()) if hit.any() else -1


def _touching(f: SimpleNamespace, speed: float, t_s: float, gap_m: float, axis: int, sign: float) -> None:
    """Put object 0 where, at time ``t_s``, its box is ``gap_m`` from the ego's along one of the four box axes."""
    c, s = math.cos(f.yaw_rad), math.sin(f.yaw_rad)
    cb, sb = math.cos(f.oyaw[0]), math.sin(f.oyaw[0])
    dot, cross = c * cb + s * sb, c * sb - s * cb
    hl, hw, hlo, hwo = f.length_m / 2, f.width_m / 2, f.olen[0] / 2, f.owid[0] / 2
    u, r = [((c, s), hl + hlo * abs(dot) + hwo * abs(cross)), ((-s, c), hw + hlo * abs(cross) + hwo * abs(dot)),
            ((cb, sb), hlo + hl * abs(dot) + hw * abs(cross)), ((-sb, cb), hwo + hl * abs(cross) + hw * abs(dot))][axis]
    gx = f.x_m + speed * c * t_s + sign * (r + gap_m) * u[0]
    gy = f.y_m + speed * s * t_s + sign * (r + gap_m) * u[1]
    f.ox[0] = gx - f.ov[0] * math.cos(f.oyaw[0]) * t_s
    f.oy[0] = gy - f.ov[0] * math.sin(f.oyaw[0]) * t_s


@pytest.mark.parametrize("seed", range(3))
def test_first_contact_step_is_the_array_box_test(seed: int) -> None:
    """Where ``_first_contact_step`` answers, it is the array form's answer: boxes overlapping, apart and touching
    within rounding along each axis, at map-sized coordinates, same-speed followers, with a TTC so far."""
    from envs.judge.core import _first_contact_step

    rng = np.random.default_rng(seed)
    steps = np.arange(1, 51) * 0.1
    answers = {"undecided": 0, "hit": 0, "miss": 0}
    for _ in range(4000):
        m = int(rng.integers(1, 6))
        base = float(rng.choice([0.0, 300.0, 5000.0]))
        f = SimpleNamespace(x_m=base + float(rng.uniform(-50, 50)), y_m=base + float(rng.uniform(-50, 50)),
                            yaw_rad=float(rng.uniform(-math.pi, math.pi)), length_m=float(rng.uniform(4.0, 5.5)),
                            width_m=float(rng.uniform(1.7, 2.2)), ox=base + rng.uniform(-60, 60, m),
                            oy=base + rng.uniform(-60, 60, m), oyaw=rng.uniform(-math.pi, math.pi, m),
                            ov=rng.choice([0.0, 5.0, 10.0], m), olen=rng.uniform(4.3, 5.0, m),
                            owid=rng.uniform(1.8, 2.0, m))
        speed = float(rng.choice([0.0, 3.0, 9.0, -2.0]))
        if rng.random() < 0.3:  # parallel, at the ego's speed or another
            f.oyaw[0] = f.yaw_rad + float(rng.choice([0.0, math.pi / 2, rng.uniform(-1, 1)]))
            f.ov[0] = abs(speed) * float(rng.choice([1.0, rng.uniform(0, 2)]))
        if rng.random() < 0.6:
            gap = float(rng.choice([-0.3, -1e-9, 0.0, 1e-12, 1e-9, 1e-5, 0.3]))
            _touching(f, speed, float(rng.choice(steps)), gap, int(rng.integers(4)), float(rng.choice([1.0, -1.0])))
        picked = sorted(rng.choice(m, int(rng.integers(1, m + 1)), replace=False).tolist())
        below = float(rng.choice([math.inf, 2.0, 0.35]))
        got = _first_contact_step(f, picked, speed, steps.tolist(), 0.1, below)  # type: ignore[arg-type]
        if got is None:
            answers["undecided"] += 1
            continue
        want = _ttc_first_step_array(f, picked, speed, steps, below)
        assert got == want
        answers["hit" if want >= 0 else "miss"] += 1
    assert answers["hit"] > 300 and answers["miss"] > 1000
    assert answers["undecided"] < 0.15 * sum(answers.values())  # only pairs touching within rounding


def test_ttc_fast_path_keeps_the_episode_report(monkeypatch: pytest.MonkeyPatch) -> None:
    """The episode judge with every TTC box test left to the array form gives the same report."""
    import envs.judge.core as core
    from tests.envs.test_judge import _rear_end

    frames = _rear_end()
    g = sample_graph()
    fast = core.judge_episode(g, sample_mission((1, 2)), None, frames)
    monkeypatch.setattr(core, "_first_contact_step", lambda *args: None)
    slow = core.judge_episode(g, sample_mission((1, 2)), None, frames)
    assert fast == slow and fast["min_ttc_s"] is not None


def _random_line(rng: np.random.Generator, n: int) -> Polyline:
    kind = int(rng.integers(4))
    u = np.linspace(0.0, 1.0, n)
    if kind == 0:
        pts = np.cumsum(rng.uniform(-3, 5, (n, 2)), axis=0)
    elif kind == 1:
        a = rng.uniform(0.5, 6.0) * u
        r = rng.uniform(5, 40)
        pts = np.column_stack([r * np.sin(a), r * (1 - np.cos(a))])
    elif kind == 2:  # doubling back on itself: equal distances to several segments
        half = n // 2 + 1
        pts = np.column_stack([np.concatenate([np.arange(half), np.arange(n - half)[::-1]]) * 2.0, np.zeros(n)])
    else:
        pts = np.column_stack([u * 100.0, np.zeros(n)])
        pts[rng.integers(1, n, size=2)] = pts[rng.integers(1, n)]  # repeated vertices
    pts = pts + rng.choice([0.0, 1000.0, -3000.0])
    return Polyline(pts.astype(float))


@pytest.mark.parametrize("seed", range(3))
def test_pruned_projection_is_project(seed: int) -> None:
    """Stations, offsets and headings of the run-pruned scan are :meth:`Polyline.project`'s, on long lines
    (straight, curved, random, doubling back, with repeated vertices) and points near, far and on them."""
    rng = np.random.default_rng(seed)
    for _ in range(150):
        line = _random_line(rng, int(rng.integers(2, 90)))
        base = line.points[rng.integers(len(line.points), size=6)]
        xs = base + rng.normal(0, 1, (6, 2)) * rng.choice([0.0, 0.5, 5.0, 50.0], (6, 1))
        s, o, h = line.project(xs[:, 0], xs[:, 1])
        s2, o2 = line.project_points(xs[:, 0].tolist(), xs[:, 1].tolist())
        assert s.tolist() == s2 and o.tolist() == o2
        for j in range(len(xs)):
            assert line.project_point(float(xs[j, 0]), float(xs[j, 1])) == (float(s[j]), float(o[j]), float(h[j]))


def _point_at_reference(line: Polyline, station_m: float) -> tuple[float, float]:
    """``Polyline.point_at`` on the arrays (the form the list tables replace)."""
    import bisect

    cum = line.cum.tolist()
    i = min(max(bisect.bisect_right(cum, station_m) - 1, 0), len(cum) - 2)
    f = (station_m - cum[i]) / float(line.seg_len[i])
    return float(line.ax[i]) + f * float(line.sx[i]), float(line.ay[i]) + f * float(line.sy[i])


def test_point_at_is_the_array_form() -> None:
    rng = np.random.default_rng(0)
    for _ in range(100):
        line = _random_line(rng, int(rng.integers(2, 40)))
        for st in rng.uniform(-5.0, line.length_m + 5.0, 10).tolist():
            assert line.point_at(st) == _point_at_reference(line, st)


def test_corridors_are_shared_by_episodes_on_a_graph_and_route() -> None:
    """Indexes of one graph and route share corridors (the same as a fresh build); another route gets its own."""
    g = sample_graph()
    path = Path.lane(LANE)
    mission = sample_mission((1, 2))
    route = MissionPlanner(g).plan(mission, path.pose(120.0))
    a = MapIndex(g, mission, route, JudgeParams())
    b = MapIndex(g, mission, route, JudgeParams())
    for i, e in enumerate(route.edges[:6]):
        ca = a.corridor(e, i)
        assert b.corridor(e, i) is ca
        b._corridors.pop((e, i))
        fresh = b.corridor(e, i)
        assert fresh is not ca and np.array_equal(fresh.line.points, ca.line.points)
        assert (fresh.start_edge, fresh.half_width_m) == (ca.start_edge, ca.half_width_m)
    other = MapIndex(g, mission, None, JudgeParams())
    assert other._corridors is not a._corridors
    e = route.edges[0]
    assert np.array_equal(other.corridor(e, None).line.points, a.corridor(e, None).line.points)


@pytest.mark.parametrize("seed", range(3))
def test_hypot_below_is_numpys(seed: int) -> None:
    from envs.judge.darpa import _hypot_below

    rng = np.random.default_rng(seed)
    for _ in range(3000):
        bound = float(rng.uniform(1.0, 200.0))
        ang = float(rng.uniform(-math.pi, math.pi))
        d = bound * float(rng.choice([0.5, 1.0 - 1e-12, 1.0, 1.0 + 1e-12, 1.0 + 1e-9, 2.0]))
        dx, dy = d * math.cos(ang), d * math.sin(ang)
        want = bool(np.hypot(np.array([dx]), np.array([dy]))[0] < bound)
        assert _hypot_below(dx, dy, bound) == want


def test_precedence_stops_are_the_array_table() -> None:
    m = MapIndex(sample_graph(), sample_mission((1,)), None, JudgeParams())
    rows = np.flatnonzero(m.stop_precedence).tolist()
    assert [r for r, _, _ in m.precedence_stops] == rows
    assert all((x, y) == (float(m.stop_xy[r, 0]), float(m.stop_xy[r, 1])) for r, x, y in m.precedence_stops)


@pytest.mark.parametrize("seed", range(3))
def test_overlapping_is_the_corner_box_test(seed: int) -> None:
    """``_overlapping`` picks the objects ``boxes_overlap`` finds on the corners (where it answers): boxes apart,
    overlapping and touching within rounding along each axis, at map-sized coordinates."""
    from envs.judge.core import _overlapping

    rng = np.random.default_rng(seed)
    answers = {"undecided": 0, "hit": 0, "miss": 0}
    for _ in range(3000):
        m = int(rng.integers(1, 5))
        base = float(rng.choice([0.0, 300.0, 5000.0]))
        f = SimpleNamespace(x_m=base + float(rng.uniform(-5, 5)), y_m=base + float(rng.uniform(-5, 5)),
                            yaw_rad=float(rng.uniform(-math.pi, math.pi)), length_m=float(rng.uniform(4.0, 5.5)),
                            width_m=float(rng.uniform(1.7, 2.2)), ox=base + rng.uniform(-8, 8, m),
                            oy=base + rng.uniform(-8, 8, m), oyaw=rng.uniform(-math.pi, math.pi, m),
                            ov=np.zeros(m), olen=rng.uniform(0.5, 5.0, m), owid=rng.uniform(0.5, 2.0, m))
        if rng.random() < 0.6:
            gap = float(rng.choice([-0.3, -1e-9, 0.0, 1e-12, 1e-9, 1e-5, 0.3]))
            _touching(f, 0.0, 0.0, gap, int(rng.integers(4)), float(rng.choice([1.0, -1.0])))
        near = sorted(rng.choice(m, int(rng.integers(1, m + 1)), replace=False).tolist())
        got = _overlapping(f, near)  # type: ignore[arg-type]
        k = np.array(near)
        ego = box_corners(f.x_m, f.y_m, f.yaw_rad, f.length_m, f.width_m)
        hit = boxes_overlap(ego[None], box_corners(f.ox[k], f.oy[k], f.oyaw[k], f.olen[k], f.owid[k]))
        if got is None:
            answers["undecided"] += 1
            continue
        assert got == k[hit].tolist()
        answers["hit" if got else "miss"] += 1
    assert answers["hit"] > 300 and answers["miss"] > 300
    assert answers["undecided"] < 0.25 * sum(answers.values())


@pytest.mark.parametrize("seed", range(3))
def test_surely_near_only_where_the_projection_is_within(seed: int) -> None:
    """``surely_near`` says yes only where the projection gives every point an offset within the bound and a
    station on the line: points inside, outside and at the bound, beyond the ends, with wrong station hints."""
    rng = np.random.default_rng(seed)
    said_yes = 0
    for _ in range(300):
        line = _random_line(rng, int(rng.integers(2, 60)))
        bound = float(rng.uniform(1.0, 3.0))
        st = float(rng.uniform(-3.0, line.length_m + 3.0)) + rng.uniform(-3.0, 3.0, 4)  # a footprint's corners
        feet = np.array([line.point_at(float(v)) for v in st])
        ang = rng.uniform(-math.pi, math.pi, 4)
        weights = [0.3, 0.3, 0.2, 0.05, 0.05, 0.05, 0.05]
        dist = bound * rng.choice([0.2, 0.5, 0.9, 1.0 - 1e-7, 1.0, 1.1, 3.0], 4, p=weights)
        xs, ys = feet[:, 0] + dist * np.cos(ang), feet[:, 1] + dist * np.sin(ang)
        hint = float(st[0] + rng.choice([0.0, 0.0, 5.0, -20.0]))
        if line.surely_near(xs.tolist(), ys.tolist(), bound, hint):
            said_yes += 1
            s, o, _ = line.project(xs, ys)
            assert np.all(np.abs(o) <= bound) and np.all(s >= -1e-9) and np.all(s <= line.length_m + 1e-9)
    assert said_yes > 20


@pytest.mark.parametrize("seed", range(3))
def test_each_within_a_lane_is_the_lane_excess_test(seed: int) -> None:
    """``_each_within_a_lane`` says yes exactly where ``lane_excess`` over the candidate edges is within the
    tolerance at every point: footprint corners about lanes of the sample graph, inside, beside and beyond
    them, with and without the lane fix's projections of the centre."""
    from envs.judge.core import _each_within_a_lane

    m = MapIndex(sample_graph(), sample_mission((1,)), None, JudgeParams())
    rng = np.random.default_rng(seed)
    lanes = [e.index for e in m.graph.edges if len(e.polyline) >= 2 and m.candidates(e.index)]
    tol = JudgeParams().drivable_tolerance_m
    yes = 0
    for _ in range(300):
        edge = int(rng.choice(lanes))
        edges = m.candidates(edge)
        line = m.line(edge)
        st = float(rng.uniform(-5.0, line.length_m + 5.0))
        x, y = line.point_at(st)
        x, y = x + float(rng.normal(0, 1.5)), y + float(rng.normal(0, 1.5))
        if rng.random() < 0.8:
            m.fix_on(edges, x, y, 0.0)  # the centre's projections on the edges
        else:
            m.last_point = None
        xs = (x + rng.uniform(-2.7, 2.7, 4)).tolist()
        ys = (y + rng.uniform(-2.7, 2.7, 4)).tolist()
        want = bool(np.all(m.lane_excess(edges, np.array(xs), np.array(ys)) <= tol))
        assert _each_within_a_lane(m, edges, xs, ys, tol, x, y) == want
        yes += want
    assert 30 < yes < 270


@pytest.mark.parametrize("seed", range(2))
def test_in_areas_xy_is_contains_xy(seed: int) -> None:
    """The cell-classified area test is ``in_areas`` (``contains_xy``): points all over the map, on and within
    rounding of the areas' boundary, on cell borders, and not finite."""
    import shapely

    m = MapIndex(sample_graph(), sample_mission((1,)), None, JudgeParams())
    assert m.area is not None
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = m.area.bounds
    boundary = shapely.get_coordinates(shapely.boundary(m.area))
    pts = [rng.uniform([x0 - 20, y0 - 20], [x1 + 20, y1 + 20], (4000, 2)),
           boundary[rng.integers(len(boundary), size=2000)] + rng.normal(0, 1, (2000, 2)) *
           rng.choice([0.0, 1e-12, 1e-6, 1e-3, 0.5], (2000, 1)),
           np.round(rng.uniform([x0, y0], [x1, y1], (500, 2)) / 2.0) * 2.0]  # on cell borders
    xy = np.vstack(pts)
    xs, ys = xy[:, 0].tolist(), xy[:, 1].tolist()
    got = [v for k in range(0, len(xs), 4) for v in m.in_areas_xy(xs[k:k + 4], ys[k:k + 4])]
    assert got == m.in_areas(xy[:, 0], xy[:, 1]).tolist()
    assert 0 < sum(got) < len(got)
    assert m.in_areas_xy([math.nan, 1e300], [0.0, math.inf]) == m.in_areas(np.array([math.nan, 1e300]),
                                                                          np.array([0.0, math.inf])).tolist()


def _update_objects_reference(self: IntersectionJudge, f: FrameView) -> None:
    """``IntersectionJudge._update_objects`` with the array selections (the form the float paths replace)."""
    m, p = self.m, self.p
    active = self.active
    for oid, reg in list(active.items()):
        k = f.id_index.get(oid)
        if k is None:
            reg.departed_s = f.t_s
            del active[oid]
            continue
        yaw_k, half_k = float(f.oyaw[k]), 0.5 * float(f.olen[k])
        a, ok_k = m.stop_gate_point(float(f.ox[k]) + half_k * math.cos(yaw_k),
                                    float(f.oy[k]) + half_k * math.sin(yaw_k), yaw_k, reg.row)
        if not ok_k or a >= max(reg.stop_along_m + p.depart_m, p.depart_line_m) or a < -p.stop_window_back_m:
            reg.departed_s = f.t_s
            del active[oid]
    if not len(f.ids) or not m.stop_precedence.any():
        return
    near = np.hypot(m.stop_xy[:, 0] - f.x_m, m.stop_xy[:, 1] - f.y_m) < 120.0
    rows = np.flatnonzero(near & m.stop_precedence)
    waiting = np.flatnonzero((f.ov < p.stop_speed_mps) & f.ovehicle)
    if not len(rows) or not len(waiting):
        return
    yaws = f.oyaw[waiting]
    halves = (0.5 * f.olen[waiting]).tolist()
    cos_l, sin_l = np.cos(yaws).tolist(), np.sin(yaws).tolist()
    back, front = -p.register_back_m, p.register_front_m
    for k, yaw_k, half_k, c_k, s_k in zip(waiting.tolist(), yaws.tolist(), halves, cos_l, sin_l, strict=True):
        oid = int(f.ids[k])
        if oid in active:
            continue
        fx, fy = float(f.ox[k]) + half_k * c_k, float(f.oy[k]) + half_k * s_k
        best_row, best_a = -1, 0.0
        for row in rows.tolist():
            a, ok = m.stop_gate_point(fx, fy, yaw_k, row)
            if ok and a >= back and a <= front and (best_row < 0 or abs(a) < abs(best_a)):
                best_row, best_a = row, a
        if best_row < 0:
            continue
        reg = _Registration(oid, best_row, m.stop_intersection_l[best_row], f.t_s, best_a)
        active[oid] = reg
        self.history.append(reg)


@pytest.mark.parametrize("departs_s", [None, 10.0, 3.0])
def test_registrations_are_the_array_forms(departs_s: float | None, monkeypatch: pytest.MonkeyPatch) -> None:
    """Stop-line registrations of other vehicles (waiting, departing, several at once) and the report are those
    of the array selections, frame by frame."""
    from envs.judge.core import EpisodeJudge
    from tests.envs.test_judge_support import Actor, Motion, episode, lane_station, stop_at

    lane, other_lane = (4, 1), (13, 1)
    pieces: tuple[tuple[float, float], ...] = ((departs_s, 0.0), (20.0, 2.0)) if departs_s else ()
    others = (Actor(Path.lane(other_lane), Motion(lane_station(other_lane, "13.1.7") - 0.5, 0.0, pieces), object_id=7),
              Actor(Path.lane(other_lane), Motion(lane_station(other_lane, "13.1.7") - 9.0, 0.0), object_id=8))
    s_stop = lane_station(lane, "4.1.4")
    ego = Actor(Path.lane(lane), stop_at(s_stop - 40.0, 5.0, s_stop - 0.3, wait_s=2.0, then_accel_mps2=1.5,
                                         then_s=6.0))
    frames = episode(ego, others, 25.0)

    def run() -> tuple[list[tuple[object, ...]], dict[str, object]]:
        judge = EpisodeJudge(sample_graph(), sample_mission((1, 2)))
        seen: list[tuple[object, ...]] = []
        for snap in frames:
            judge.add_frame(snap)
            seen.append(tuple((r.object_id, r.row, r.arrival_s, r.stop_along_m, r.departed_s)
                              for r in judge._inter.history))
        return seen, judge.report()

    fast = run()
    monkeypatch.setattr(IntersectionJudge, "_update_objects", _update_objects_reference)
    assert run() == fast
    assert fast[0][-1]  # registrations happened
