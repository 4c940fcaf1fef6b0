"""``Replan`` (paper Fig. 7, §IV-C): reroute around blocked edges, then get back on track.

``Reroute`` marks the blocked edge (set by whoever detected the blockade), plans a new route from
the current pose and heading through the remaining checkpoints (the start edge is the first
edge by distance and direction that is not blocked and reaches the next checkpoint) and hands
over to ``GetBackOnTrack``, which brings the car onto the new route's first lane: with the K-turn
planner when that lane is the oncoming one beside the car (a U-turn at a blockade), else with free
navigation. No route at all: ``GlobalRecover``.
"""

from __future__ import annotations

from annieway_gym.routing import RouteError
from fsm_baseline.hsm.engine import Result, reacts
from fsm_baseline.hsm.events import EvProcess
from fsm_baseline.states.top import Active, PlannerState


class Replan(PlannerState):
    parent = Active
    initial = "Reroute"


class Reroute(PlannerState):
    parent = Replan

    @reacts(EvProcess, targets=(("GetBackOnTrack", "new route"), ("GlobalRecover", "no route")))
    def on_process(self, ev: EvProcess) -> Result:
        ctx = self.ctx
        graph = ctx.require_graph()
        blocked = ctx.extras.pop("blocked_edge", None)
        if isinstance(blocked, int):
            graph.mark_blocked(blocked)
            ctx.say(f"edge {graph.edge_name(blocked)} marked blocked")
        if ctx.mission_planner is None or ctx.mission is None or ctx.tracker is None:
            raise RuntimeError("Reroute without a mission")
        ctx.output = ctx.stop_now(ctx.params.comfort_decel_mps2)
        try:
            route = ctx.mission_planner.plan(ctx.mission, ctx.ego.pose, first_checkpoint=ctx.next_checkpoint)
        except RouteError as exc:
            ctx.say(f"reroute failed: {exc}")
            return self.transit("GlobalRecover", reason=str(exc))
        ctx.set_route(route, first_checkpoint=ctx.next_checkpoint)
        ctx.say(f"rerouted: {len(route.edges)} edges, {route.expected_time_s:.0f} s expected")
        return self.transit("GetBackOnTrack", reason="new route from the current pose")
