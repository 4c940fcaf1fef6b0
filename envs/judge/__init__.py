"""The judge: per-episode metrics, the DARPA Urban Challenge §5.2 criteria and a nuPlan-style score.

Use :class:`EpisodeJudge` live (``add_frame`` every policy step, ``report`` at the end) or
:func:`judge_episode` over a recorded list of snapshots; both give the same report. Definitions,
units, thresholds and sources: ``docs/judge.md``.
"""

from envs.judge.core import EpisodeJudge, judge_episode
from envs.judge.params import MPH, CollisionEvent, JudgeParams

__all__ = ["MPH", "CollisionEvent", "EpisodeJudge", "JudgeParams", "judge_episode"]
