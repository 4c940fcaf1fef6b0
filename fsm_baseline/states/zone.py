"""``Zone`` (paper Fig. 9): parking lots and obstacle fields, driven by the zone planner.

Work in progress in this revision: the states exist with their transitions; their behaviour
(zone planner goals, progress monitoring) is being completed.
"""

from __future__ import annotations

from fsm_baseline.hsm.engine import Result, reacts
from fsm_baseline.hsm.events import EvProcess
from fsm_baseline.states.top import Active, PlannerState


class Zone(PlannerState):
    parent = Active
    initial = "ZoneApproach"

    @reacts(EvProcess, targets=())
    def on_process(self, ev: EvProcess) -> Result:
        self.ctx.output = self.ctx.stop_now(self.ctx.params.comfort_decel_mps2)
        return self.discard()


class ZoneApproach(PlannerState):
    parent = Zone


class ZoneEntering(PlannerState):
    parent = Zone


class ZoneParking(PlannerState):
    parent = Zone


class ZoneParked(PlannerState):
    parent = Zone


class ZoneDriveToExit(PlannerState):
    parent = Zone


class ZoneRecover(PlannerState):
    parent = Zone
