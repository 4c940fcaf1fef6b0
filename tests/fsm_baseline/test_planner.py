"""The planner facade: a whole mission, pause/resume history, moved while paused, the error path."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest

from annieway_gym.types import (
    EgoState,
    EpisodeInit,
    Mission,
    OperatorSignal,
    Pose2D,
    StaticObstacle,
    TrackedObject,
    WorldSnapshot,
)
from annieway_gym.world.mdf import read_mdf
from annieway_gym.world.road_graph import RoadGraph
from fsm_baseline.hsm.engine import Result
from fsm_baseline.hsm.events import EvProcess
from fsm_baseline.planner import AnnieWayPlanner
from fsm_baseline.states.drive import DriveOnLane
from tests.conftest import NQE_MDFS, NQE_RNDF, SAMPLE_MDF, SAMPLE_RNDF
from tests.fsm_baseline.planner_loop import pose_on_lane, run


@pytest.fixture(scope="module")
def sample() -> RoadGraph:
    return RoadGraph.from_files(SAMPLE_RNDF, SAMPLE_MDF)


def test_drives_the_first_nqe_area_c_checkpoints_in_order() -> None:
    graph = RoadGraph.from_files(NQE_RNDF, NQE_MDFS["c"])
    full = read_mdf(NQE_MDFS["c"], graph.rndf).to_mission()
    mission = Mission(full.checkpoints[:3], full.speed_limits)
    cp0 = graph.nodes[graph.checkpoint_node[mission.checkpoints[0]]]
    r = run(graph, mission, Pose2D(cp0.x_m, cp0.y_m, cp0.heading_rad), duration_s=260.0)
    assert r.leaf[-1] == "Goal", r.sequence()
    assert r.planner is not None and r.planner.context.next_checkpoint == 3
    seq = r.sequence()
    assert seq.count("IntersectionWait") >= 2  # area C's loop has 4-way stops
    assert "Error" not in seq
    goal = graph.nodes[graph.checkpoint_node[mission.checkpoints[-1]]]
    assert math.hypot(r.x_m[-1] - goal.x_m, r.y_m[-1] - goal.y_m) < 5.0


def _start(sample: RoadGraph) -> tuple[Mission, Pose2D]:
    return Mission(checkpoints=(4,)), pose_on_lane(sample, (3, 1), 10.0)


def test_pause_saves_and_run_restores_the_configuration(sample: RoadGraph) -> None:
    mission, start = _start(sample)

    def world(t: float) -> tuple[Sequence[TrackedObject], Sequence[StaticObstacle], OperatorSignal | None]:
        if 20.0 <= t < 20.15:
            return (), (), OperatorSignal.PAUSE
        if 30.0 <= t < 30.15:
            return (), (), OperatorSignal.RUN
        return (), (), None

    r = run(sample, mission, start, world, duration_s=40.0)
    before = r.leaf[r.t_s.index(next(t for t in r.t_s if t >= 19.9))]
    paused = [s for t, s in zip(r.t_s, r.leaf, strict=True) if 20.2 <= t < 29.9]
    assert paused and set(paused) == {"PauseShortTerm"}
    speeds = [v for t, v in zip(r.t_s, r.speed_mps, strict=True) if 26.0 <= t < 29.9]
    assert max(abs(v) for v in speeds) < 0.05  # braked to a standstill
    after = r.leaf[r.t_s.index(next(t for t in r.t_s if t >= 30.2))]
    assert after == before  # deep history: the mission resumes where it was
    assert r.planner is not None
    assert any(rec.target == "Active" for rec in r.planner.machine.trace)


def test_moved_while_paused_discards_the_history(sample: RoadGraph) -> None:
    mission, start = _start(sample)
    planner = AnnieWayPlanner()
    planner.reset(EpisodeInit(sample, mission, start))
    ego = EgoState
    planner.step(WorldSnapshot(0.0, ego(start, 0.0)))
    assert planner.active_leaf == "DriveOnLane"
    planner.step(WorldSnapshot(0.1, ego(start, 0.0), operator=OperatorSignal.PAUSE))
    assert planner.active_leaf == "PauseShortTerm"
    assert planner.machine.history_of("Active") is not None
    moved = pose_on_lane(sample, (3, 1), 30.0)
    planner.step(WorldSnapshot(0.2, ego(moved, 0.0)))
    assert planner.machine.history_of("Active") is None
    planner.step(WorldSnapshot(0.3, ego(moved, 0.0), operator=OperatorSignal.RUN))
    assert any(rec.entered[:2] == ("Active", "Drive") and "DriveStart" in rec.entered
               for rec in planner.last.transitions)


def _assert_controlled_stop(traj: object, speed: float, decel: float) -> None:
    v = np.asarray(traj.v_mps)  # type: ignore[attr-defined]
    assert np.all(np.isfinite(traj.x_m)) and np.all(np.isfinite(v))  # type: ignore[attr-defined]
    assert v[0] == pytest.approx(speed, abs=1e-6) and v[-1] == 0.0
    assert np.all(np.diff(v) <= 1e-9)
    assert np.all(np.asarray(traj.a_mps2) >= -decel - 1e-9)  # type: ignore[attr-defined]


def test_exception_in_a_reaction_ends_in_error_with_a_controlled_stop(sample: RoadGraph,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    mission, start = _start(sample)
    planner = AnnieWayPlanner()
    planner.reset(EpisodeInit(sample, mission, start))
    ego = EgoState
    planner.step(WorldSnapshot(0.0, ego(start, 8.0)))
    assert planner.active_leaf == "DriveOnLane"

    def broken(self: DriveOnLane, ev: EvProcess) -> Result:
        raise ZeroDivisionError("injected fault")

    monkeypatch.setattr(DriveOnLane.on_process, "__code__", broken.__code__)
    traj = planner.step(WorldSnapshot(0.1, ego(start, 8.0)))
    assert planner.active_leaf == "Error"
    assert planner.last.error is not None and "injected fault" in planner.last.error
    _assert_controlled_stop(traj, 8.0, planner.params.error_decel_mps2)
    for k in range(5):  # the process keeps running; the car keeps stopping
        traj = planner.step(WorldSnapshot(0.2 + 0.1 * k, ego(start, 4.0)))
        assert planner.active_leaf == "Error"
        _assert_controlled_stop(traj, 4.0, planner.params.error_decel_mps2)


def test_nan_pose_and_missing_map_go_to_error(sample: RoadGraph) -> None:
    mission, start = _start(sample)
    ego = EgoState
    planner = AnnieWayPlanner()
    planner.reset(EpisodeInit(sample, mission, start))
    planner.step(WorldSnapshot(0.0, ego(start, 5.0)))
    traj = planner.step(WorldSnapshot(0.1, ego(Pose2D(math.nan, 0.0, 0.0), 5.0)))
    assert planner.active_leaf == "Error" and "not finite" in (planner.last.error or "")
    assert np.all(np.isfinite(traj.x_m)) and np.all(traj.v_mps == 0.0)
    lost = AnnieWayPlanner()
    lost.reset(EpisodeInit(None, mission, start))  # type: ignore[arg-type]
    lost.step(WorldSnapshot(0.0, ego(start, 0.0)))
    assert lost.active_leaf == "Error" and "no road graph" in (lost.context.error_message or "")


def test_a_broken_track_is_ignored_not_fatal(sample: RoadGraph) -> None:
    mission, start = _start(sample)
    ego = EgoState
    planner = AnnieWayPlanner()
    planner.reset(EpisodeInit(sample, mission, start))
    bad = TrackedObject(3, Pose2D(math.nan, 1.0, 0.0), 1.0)
    traj = planner.step(WorldSnapshot(0.0, ego(start, 5.0), (bad,)))
    assert planner.active_leaf == "DriveOnLane"
    assert np.all(np.isfinite(traj.v_mps)) and "ignoring tracks" in planner.context.log[-1]


def test_unreachable_mission_is_an_error_state_not_an_exception(sample: RoadGraph) -> None:
    planner = AnnieWayPlanner()
    planner.reset(EpisodeInit(sample, Mission(checkpoints=(999,)), pose_on_lane(sample, (3, 1), 10.0)))
    ego = EgoState
    planner.step(WorldSnapshot(0.0, ego(pose_on_lane(sample, (3, 1), 10.0), 0.0)))
    assert planner.active_leaf == "Error" and "checkpoint 999" in (planner.context.error_message or "")
