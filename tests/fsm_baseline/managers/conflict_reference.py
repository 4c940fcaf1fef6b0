"""The plain measurement of one predicted path against the ego path, shared by the MTC's exactness tests."""

from __future__ import annotations

import math

import numpy as np

from annieway_gym.types import TrackedObject
from annieway_gym.world.geometry import cumulative_length
from fsm_baseline.managers.traffic import _stops_first


def path_conflict(ego_path: np.ndarray, ego_s: np.ndarray, clear: np.ndarray, path: np.ndarray,
                  obj: TrackedObject, speed_mps: float, radius_m: float, stops: np.ndarray) -> tuple | None:
    """``conflicts_with``'s tuple for the first ego sample within reach of ``path`` (all pairs), or ``None``:
    no sample within reach, or the object stops at a stop line first."""
    d = np.hypot(ego_path[:, None, 0] - path[None, :, 0], ego_path[:, None, 1] - path[None, :, 1])
    close = d < radius_m + 0.5 * obj.width_m
    if not close.any():
        return None
    i, j = np.argwhere(close)[0]
    if len(stops) and _stops_first(path, j, stops, obj):
        return None
    dist = max(float(cumulative_length(path)[j]) - 0.5 * obj.length_m, 0.0)
    arrival = dist / speed_mps if speed_mps > 0.1 else (0.0 if dist <= radius_m else math.inf)
    return (obj.object_id, float(ego_s[i]), dist, arrival, float(clear[i]))
