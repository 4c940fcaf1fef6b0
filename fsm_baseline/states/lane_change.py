"""``LaneChange`` (paper Fig. 6). Work in progress in this revision."""

from __future__ import annotations

from fsm_baseline.hsm.engine import Result, reacts
from fsm_baseline.hsm.events import EvProcess
from fsm_baseline.states.drive import Drive
from fsm_baseline.states.top import PlannerState


class LaneChange(PlannerState):
    parent = Drive
    initial = "LaneChangePrepare"


class LaneChangePrepare(PlannerState):
    parent = LaneChange

    @reacts(EvProcess, targets=("DriveOnLane",))
    def on_process(self, ev: EvProcess) -> Result:
        return self.transit("DriveOnLane")


for _name in ("ChangeToLeftLane", "ChangeToRightLane", "ChangeToLeftOppositeLane", "DriveOnOppositeLane",
              "ChangeBackFromOppositeLane", "LaneChangeAbort", "LaneChangeRecover"):
    globals()[_name] = type(_name, (PlannerState,), {"parent": LaneChange, "__module__": __name__,
                                                     "__qualname__": _name})
