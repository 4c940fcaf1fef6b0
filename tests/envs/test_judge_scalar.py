"""The judge's Python-float paths against the array forms they stand for (the same values, the same picks)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs.judge._geometry import Polyline, wrap
from envs.judge._map import MapIndex
from envs.judge.darpa import IntersectionJudge
from envs.judge.params import JudgeParams
from tests.envs.test_judge_support import sample_graph, sample_mission


def _index() -> MapIndex:
    return MapIndex(sample_graph(), sample_mission((1,)), None, JudgeParams())


def test_float_remainder_is_numpys() -> None:
    """``wrap`` on Python floats (``%``) gives numpy's ``remainder`` results, signed zeros and ties included."""
    rng = np.random.default_rng(0)
    a = np.concatenate([rng.uniform(-50, 50, 20000), [-math.pi, math.pi, 0.0, -0.0, 3 * math.pi, -3 * math.pi,
                                                      2 * math.pi, -2 * math.pi, 1e-300, -1e-300]])
    ref = wrap(a)
    got = np.array([(v + math.pi) % (2.0 * math.pi) - math.pi for v in a.tolist()])
    assert np.array_equal(np.signbit(ref), np.signbit(got)) and ref.tobytes() == got.tobytes()


@pytest.mark.parametrize("seed", range(3))
def test_stop_gate_point_is_the_array_gate(seed: int) -> None:
    m = _index()
    rng = np.random.default_rng(seed)
    assert len(m.stop_nodes)
    for _ in range(300):
        row = int(rng.integers(len(m.stop_nodes)))
        x0, y0 = m.stop_xy[row]
        fx, fy = float(x0 + rng.normal(0, 4)), float(y0 + rng.normal(0, 4))
        yaw = float(m.stop_heading[row] + rng.normal(0, 1.0))
        along, _, ok = m.stop_gate(np.array([fx]), np.array([fy]), np.array([yaw]))
        a, ok_1 = m.stop_gate_point(fx, fy, yaw, row)
        assert a == float(along[0, row]) and ok_1 == bool(ok[0, row])


@pytest.mark.parametrize("seed", range(3))
def test_nearest_gate_scalar_and_array_paths_agree(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    m = _index()
    judge = IntersectionJudge(m, JudgeParams())
    rng = np.random.default_rng(seed)
    n_rows = len(m.stop_nodes_l)
    assert n_rows <= 32  # the scalar path
    found = 0
    for _ in range(300):
        row = int(rng.integers(n_rows))
        x0, y0 = m.stop_xy[row]
        fx, fy = float(x0 + rng.normal(0, 3)), float(y0 + rng.normal(0, 3))
        yaw = float(m.stop_heading[row] + rng.normal(0, 0.5))
        scalar = judge._nearest_gate(fx, fy, yaw, -5.0, 3.0)
        monkeypatch.setattr(m, "stop_nodes_l", m.stop_nodes_l * 40)  # the array path (many stop lines)
        array = judge._nearest_gate(fx, fy, yaw, -5.0, 3.0)
        monkeypatch.undo()
        assert scalar == array
        found += scalar[0] >= 0
    assert found > 50


@pytest.mark.parametrize("seed", range(3))
def test_project_points_is_project(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(200):
        n = int(rng.integers(2, 12))
        pts = np.cumsum(rng.uniform(-3, 5, (n, 2)), axis=0)
        if rng.random() < 0.2:
            pts[1] = pts[0]  # a zero-length segment
        line = Polyline(pts)
        xs = (pts[rng.integers(n, size=4)] + rng.normal(0, 6, (4, 2)))
        s, o, _ = line.project(xs[:, 0], xs[:, 1])
        s2, o2 = line.project_points(xs[:, 0].tolist(), xs[:, 1].tolist())
        assert s.tolist() == s2 and o.tolist() == o2


def test_bundle_projection_of_an_edge_does_not_depend_on_the_bundle() -> None:
    """The route progress reuses the lane fix's per-edge projections: one edge, any bundle, the same values."""
    m = _index()
    rng = np.random.default_rng(0)
    edges = [e.index for e in m.graph.edges if len(e.polyline) >= 2][:40]
    for _ in range(100):
        a = tuple(int(e) for e in rng.choice(edges, size=6, replace=False))
        b = (*(int(e) for e in rng.choice(edges, size=5, replace=False)), a[2])
        x, y = (float(v) for v in m.graph.edges[a[2]].polyline[0] + rng.normal(0, 5, 2))
        sa, oa, _ = m.bundle(a)[0].project_point(x, y)
        sb, ob, _ = m.bundle(b)[0].project_point(x, y)
        assert (sa[2], oa[2]) == (sb[-1], ob[-1])


@pytest.mark.parametrize("seed", range(3))
def test_within_reach_is_the_hypot_test(seed: int) -> None:
    from envs.judge.core import _within_reach

    rng = np.random.default_rng(seed)
    for _ in range(300):
        n = int(rng.integers(0, 12))
        x, y = (float(v) for v in rng.uniform(-500, 500, 2))
        length, width = float(rng.uniform(3, 6)), float(rng.uniform(1.5, 2.5))
        olen, owid = rng.uniform(3, 6, n), rng.uniform(1.5, 2.5, n)
        r = (length + olen) / 2.0 + (width + owid) / 2.0
        ang = rng.uniform(-math.pi, math.pi, n)
        dist = r * rng.choice([0.5, 1.0, 1.0 - 1e-12, 1.0 + 1e-12, 1.5], n)  # on the bound too
        ox, oy = x + dist * np.cos(ang), y + dist * np.sin(ang)
        ref = np.flatnonzero(np.hypot(ox - x, oy - y) < r).tolist()
        assert _within_reach(x, y, length, width, ox, oy, olen, owid) == ref


@pytest.mark.parametrize("seed", range(3))
def test_ttc_candidates_are_the_array_selection(seed: int) -> None:
    from types import SimpleNamespace

    from envs.judge._geometry import ego_frame
    from envs.judge.core import _ttc_candidates

    rng = np.random.default_rng(seed)
    for _ in range(300):
        n = int(rng.integers(1, 12))
        f = SimpleNamespace(x_m=float(rng.uniform(-300, 300)), y_m=float(rng.uniform(-300, 300)),
                            yaw_rad=float(rng.uniform(-4, 4)), length_m=5.0, width_m=2.0,
                            speed_mps=float(rng.uniform(0, 12)), ids=np.arange(1, n + 1, dtype=np.int64),
                            ov=rng.uniform(0, 12, n), olen=rng.uniform(3, 6, n), owid=rng.uniform(1.5, 2.5, n))
        ang, dist = rng.uniform(-math.pi, math.pi, n), rng.uniform(0, 120, n)
        f.ox, f.oy = f.x_m + dist * np.cos(ang), f.y_m + dist * np.sin(ang)
        changing, direction = bool(rng.random() < 0.5), float(rng.choice([1.0, -1.0]))
        contact = {("obj", int(i)): 0 for i in f.ids if rng.random() < 0.2}
        lon, lat = ego_frame(f.x_m, f.y_m, f.yaw_rad, f.ox, f.oy)
        half_len = (f.length_m + f.olen) / 2.0
        reach = (f.speed_mps + f.ov) * 3.0 + half_len + (f.width_m + f.owid) / 2.0
        lateral = changing & (np.abs(lon) < half_len)
        sel = (np.hypot(lon, lat) < reach) & ((lon * direction > 0.0) | lateral)
        sel &= ~np.array([("obj", int(i)) in contact for i in f.ids], dtype=bool)
        assert _ttc_candidates(f, 3.0, direction, changing, contact) == np.flatnonzero(sel).tolist()  # type: ignore[arg-type]


def _ttc_near_array(f: object, k: np.ndarray, signed_speed: float, steps: np.ndarray) -> np.ndarray:
    """The circumcircle test of ``EpisodeJudge._ttc`` at every step (before its TTC-so-far cut), as arrays."""
    from types import SimpleNamespace

    assert isinstance(f, SimpleNamespace)
    ex = f.x_m + signed_speed * math.cos(f.yaw_rad) * steps
    ey = f.y_m + signed_speed * math.sin(f.yaw_rad) * steps
    vx, vy = f.ov[k] * np.cos(f.oyaw[k]), f.ov[k] * np.sin(f.oyaw[k])
    ox = f.ox[k][None] + vx[None] * steps[:, None]
    oy = f.oy[k][None] + vy[None] * steps[:, None]
    reach2 = (math.hypot(f.length_m, f.width_m) / 2.0 + np.hypot(f.olen[k], f.owid[k]) / 2.0 + 1e-6) ** 2
    return np.asarray((ox - ex[:, None]) ** 2 + (oy - ey[:, None]) ** 2 <= reach2[None])


@pytest.mark.parametrize("seed", range(3))
def test_ttc_skip_only_where_no_step_comes_near(seed: int) -> None:
    """``_may_come_near`` says no only where the array test finds no (step, object) pair within reach: objects
    passing close, grazing the reach at one step, standing, and at the horizon's ends."""
    from types import SimpleNamespace

    from envs.judge.core import _may_come_near

    rng = np.random.default_rng(seed)
    steps = np.arange(1, 51) * 0.1
    said_no = said_yes = 0
    for _ in range(3000):
        m = int(rng.integers(1, 6))
        f = SimpleNamespace(x_m=float(rng.uniform(-50, 50)), y_m=float(rng.uniform(-50, 50)),
                            yaw_rad=float(rng.uniform(-math.pi, math.pi)), length_m=5.0, width_m=2.0,
                            ox=rng.uniform(-80, 80, m), oy=rng.uniform(-80, 80, m),
                            oyaw=rng.uniform(-math.pi, math.pi, m), ov=rng.choice([0.0, 5.0, 10.0], m),
                            olen=rng.uniform(4.3, 5.0, m), owid=rng.uniform(1.8, 2.0, m))
        speed = float(rng.choice([0.0, 3.0, 9.0, -2.0]))
        if rng.random() < 0.3:  # an object whose path grazes the ego's at some step
            t = float(rng.choice(steps))
            reach = math.hypot(5.0, 2.0) / 2.0 + math.hypot(f.olen[0], f.owid[0]) / 2.0
            ang = float(rng.uniform(-math.pi, math.pi))
            scale = reach * float(rng.choice([0.999, 1.0, 1.001]))
            gx = f.x_m + speed * math.cos(f.yaw_rad) * t + scale * math.cos(ang)
            gy = f.y_m + speed * math.sin(f.yaw_rad) * t + scale * math.sin(ang)
            f.ox[0] = gx - f.ov[0] * math.cos(f.oyaw[0]) * t
            f.oy[0] = gy - f.ov[0] * math.sin(f.oyaw[0]) * t
        picked = sorted(rng.choice(m, int(rng.integers(1, m + 1)), replace=False).tolist())
        near = _ttc_near_array(f, np.array(picked), speed, steps)
        if _may_come_near(f, picked, speed, float(steps[0]), float(steps[-1])):  # type: ignore[arg-type]
            said_yes += 1
        else:
            said_no += 1
            assert not near.any()
    assert said_no > 500 and said_yes > 500


def _lead_all(corridor: object, ego_s: float, ego_len: float, ids: np.ndarray, ox: np.ndarray, oy: np.ndarray,
              oyaw: np.ndarray, ov: np.ndarray, olen: np.ndarray, range_m: float) -> object:
    """``_lead`` before the candidate filter: every object projected on the corridor."""
    from envs.judge import darpa

    line = corridor.line  # type: ignore[attr-defined]
    s, o, h = line.project(ox, oy)
    gap = s - ego_s - (ego_len + olen) / 2.0
    same = (np.abs(wrap(oyaw - h)) < math.radians(45)) | (ov < 0.5)
    ok = (np.abs(o) <= corridor.half_width_m) & (s > ego_s) & (gap <= range_m) & same & (s <= line.length_m)  # type: ignore[attr-defined]
    if not ok.any():
        return None
    k = int(np.flatnonzero(ok)[np.argmin(gap[ok])])
    return darpa.Lead(int(ids[k]), float(gap[k]), float(ov[k]), float(olen[k]), float(s[k]))


@pytest.mark.parametrize("seed", range(3))
def test_lead_with_candidates_is_the_full_projection(seed: int) -> None:
    """The lead picked from the candidate objects is the one picked from all: straight, curved, kinked and
    doubling-back corridors, objects on and beside them, at the range's end, before and past the line's ends."""
    from envs.judge._map import Corridor
    from envs.judge.core import _lead

    rng = np.random.default_rng(seed)
    found = 0
    for shape in range(60):
        n = int(rng.integers(2, 60))
        u = np.linspace(0.0, 1.0, n)
        if shape % 4 == 0:
            pts = np.column_stack([u * rng.uniform(20, 150), np.zeros(n)])
        elif shape % 4 == 1:
            a = rng.uniform(0.5, 4.0) * u
            r = rng.uniform(8, 40)
            pts = np.column_stack([r * np.sin(a), r * (1 - np.cos(a))])
        elif shape % 4 == 2:
            pts = np.cumsum(rng.normal(0, 1, (n, 2)) + np.array([3.0, 0.0]), axis=0)
        else:
            half = n // 2 + 1
            pts = np.column_stack([np.concatenate([np.arange(half), np.arange(n - half)[::-1]]) * 2.0, np.zeros(n)])
        line = Polyline(pts.astype(float))
        corridor = Corridor(line, 0, float(rng.uniform(1.5, 2.5)))
        for _ in range(30):
            m = int(rng.integers(1, 9))
            st = rng.uniform(-10.0, line.length_m + 10.0, m)
            xy = np.array([line.point_at(float(v)) for v in st])
            side = rng.choice([0.0, 1.0, 2.5, 10.0], m) * rng.uniform(-1, 1, m)
            heading = rng.uniform(-math.pi, math.pi, m)
            ox = xy[:, 0] - np.sin(heading) * side + rng.normal(0, 0.3, m)
            oy = xy[:, 1] + np.cos(heading) * side + rng.normal(0, 0.3, m)
            args = (corridor, float(rng.uniform(-2.0, line.length_m)), 5.0, np.arange(m, dtype=np.int64) + 1, ox, oy,
                    rng.uniform(-math.pi, math.pi, m), rng.choice([0.0, 5.0], m), rng.uniform(4.3, 5.0, m),
                    float(rng.choice([10.0, 60.0])))
            want = _lead_all(*args)
            assert _lead(*args) == want
            found += want is not None
    assert found > 100


def test_drivable_areas_are_built_once_per_graph_and_tolerance() -> None:
    """Every episode's index on one graph shares the united areas (a fresh union is the same shape); another
    tolerance gets its own."""
    import dataclasses

    g = sample_graph()
    a = MapIndex(g, sample_mission((1,)), None, JudgeParams())
    b = MapIndex(g, sample_mission((1,)), None, JudgeParams())
    assert a.area is b.area and a.zone_polys is b.zone_polys
    fresh, zones = a._union_areas()
    assert fresh is not None and a.area is not None and fresh.equals(a.area)
    assert zones.keys() == a.zone_polys.keys()
    wider = dataclasses.replace(JudgeParams(), drivable_tolerance_m=JudgeParams().drivable_tolerance_m + 1.0)
    c = MapIndex(g, sample_mission((1,)), None, wider)
    assert c.area is not a.area and c.area is not None and c.area.area > a.area.area
