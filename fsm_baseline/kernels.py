"""The planner's compiled loops, loaded before its first cycle.

Each ``*_kernels`` module of the planner compiles its loops with numba on first use and caches the
machine code next to its source. The first use after an install compiles (a few seconds), later
processes load the cache (milliseconds). :func:`warm_up` does either for every kernel module, and
:class:`fsm_baseline.planner.AnnieWayPlanner` calls it when it is built, so no planning cycle ever
compiles: a vehicle runtime pays the cost when it loads the planner, not while it drives.
"""

from __future__ import annotations

import importlib

KERNEL_MODULES = (
    "fsm_baseline.managers.traffic_kernels",
    "fsm_baseline.motion.kernels",
    "fsm_baseline.safety_kernels",
    "fsm_baseline.scene.projection_kernels",
)
_warm = False


def warm_up() -> None:
    """Compile or load every kernel of the planner (once per process)."""
    global _warm
    if _warm:
        return
    for name in KERNEL_MODULES:
        importlib.import_module(name).warm_up()
    _warm = True
