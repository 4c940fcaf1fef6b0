"""Small compiled helpers the planner's kernel modules share."""

from __future__ import annotations

from numba import njit


@njit(cache=True)
def surely_farther(sq_m2: float, best_sq_m2: float) -> bool:
    """Whether a point whose squared distance (``dx * dx + dy * dy``) is ``sq_m2`` is surely farther,
    by ``hypot`` too, than the one at ``best_sq_m2``: the squares carry at most a few units of
    rounding in the last place, so beyond a relative 1e-12 (and 1e-300 m^2, below which they may
    underflow) the hypots compare the same way. Spares the ``hypot`` of most segments of a scan."""
    return sq_m2 > best_sq_m2 * (1.0 + 1e-12) + 1e-300
