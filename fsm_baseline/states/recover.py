"""Free-space behaviours: ``DriveKTurn``, ``DriveRecover``, ``GetBackOnTrack``, ``GlobalRecover``.

Work in progress in this revision: the states exist; their behaviour (K-turn and free
navigation through ``fsm_baseline.planning``) is being completed.
"""

from __future__ import annotations

from fsm_baseline.hsm.engine import Result, reacts
from fsm_baseline.hsm.events import EvProcess
from fsm_baseline.states.drive import Drive
from fsm_baseline.states.replan import Replan
from fsm_baseline.states.top import Active, PlannerState


class _Stopping(PlannerState):
    @reacts(EvProcess, targets=())
    def on_process(self, ev: EvProcess) -> Result:
        self.ctx.output = self.ctx.stop_now(self.ctx.params.comfort_decel_mps2)
        return self.discard()


class DriveKTurn(_Stopping):
    parent = Drive


class DriveRecover(_Stopping):
    parent = Drive


class GetBackOnTrack(_Stopping):
    parent = Replan


class GlobalRecover(_Stopping):
    parent = Active
