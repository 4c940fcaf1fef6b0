"""Progress monitoring: each state names its progress measure and timeout (paper §IV-A, §IV-B5).

Progress is any improvement of at least ``min_progress_m`` (AnnieWAY's recovery progress
indicator, 0.5 m) of a monotone measure: distance travelled along the route, or distance to a
zone goal decreasing. No improvement within the state's timeout means "stalled": the state's
group goes to its recover state.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(slots=True)
class ProgressMonitor:
    """Tracks the best value of a progress measure and when it last improved."""

    timeout_s: float
    min_progress_m: float = 0.5
    best: float = float("-inf")
    last_improvement_s: float = 0.0
    started: bool = False

    def reset(self, time_s: float, measure: float) -> None:
        self.best = measure
        self.last_improvement_s = time_s
        self.started = True

    def update(self, time_s: float, measure: float) -> None:
        """Feed the current value of the measure (larger is better)."""
        if not self.started:
            self.reset(time_s, measure)
        elif measure >= self.best + self.min_progress_m:
            self.best = measure
            self.last_improvement_s = time_s

    def stalled(self, time_s: float) -> bool:
        return self.started and time_s - self.last_improvement_s >= self.timeout_s

    def idle_s(self, time_s: float) -> float:
        return time_s - self.last_improvement_s if self.started else 0.0
