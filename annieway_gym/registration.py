"""Gymnasium ids of the annieway envs, registered with string entry points.

Nothing here imports highway-env or the ``envs`` package: ``gymnasium.make`` imports the entry
point on first use, as ``import highway_env`` does for its own envs. Registering twice is a no-op.
"""

from __future__ import annotations

ENVS: dict[str, tuple[str, str]] = {
    "annieway/Intersection-v0": ("envs.intersection:IntersectionEnv",
                                 "4-way stop or priority intersection with rule-obeying traffic"),
    "annieway/LaneChange-v0": ("envs.lane_change:LaneChangeEnv",
                               "multi-lane / two-way road: slow, stopped or blocked lane, oncoming traffic"),
    "annieway/Zone-v0": ("envs.zone:ZoneEnv", "parking lot: enter, park forward in, reverse out, exit"),
    "annieway/Mission-v0": ("envs.mission:MissionEnv", "an RNDF + MDF mission with traffic, blockades, pauses"),
}


def register_envs() -> None:
    """Register every id in :data:`ENVS` (idempotent)."""
    import gymnasium

    for env_id, (entry_point, _) in ENVS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)
