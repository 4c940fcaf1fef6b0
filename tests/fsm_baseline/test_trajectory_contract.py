"""Trajectory's construction check: what it accepts, what it rejects and with which message."""

from __future__ import annotations

import numpy as np
import pytest

from annieway_gym.types import ContractError, Trajectory

FIELDS = ("t_s", "x_m", "y_m", "yaw_rad", "v_mps", "a_mps2", "curvature_1pm")


def _arrays(n: int = 5) -> dict[str, np.ndarray]:
    out = {f: np.linspace(0.0, 1.0, n) + k for k, f in enumerate(FIELDS)}
    out["t_s"] = np.arange(n, dtype=np.float64) * 0.2
    return out


def test_float64_arrays_are_kept_and_frozen() -> None:
    given = _arrays()
    traj = Trajectory(**given)
    for f in FIELDS:
        assert getattr(traj, f) is given[f] and not getattr(traj, f).flags.writeable


def test_other_inputs_become_frozen_float64_arrays() -> None:
    given = {f: v.tolist() for f, v in _arrays().items()}
    given["x_m"] = np.arange(5)  # integers
    traj = Trajectory(**given)  # type: ignore[arg-type]
    for f in FIELDS:
        arr = getattr(traj, f)
        assert isinstance(arr, np.ndarray) and arr.dtype == np.float64 and not arr.flags.writeable
    assert traj.x_m.tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]


def test_huge_finite_values_are_accepted() -> None:
    given = _arrays()
    given["x_m"] = np.full(5, 1e308)  # their sum overflows; every value is finite
    given["y_m"] = np.full(5, -1e308)
    assert len(Trajectory(**given)) == 5


@pytest.mark.parametrize("field", FIELDS)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_value_names_its_field(field: str, bad: float) -> None:
    given = _arrays()
    given[field] = given[field].copy()
    given[field][2] = bad
    with pytest.raises(ContractError, match=f"trajectory field {field} contains NaN or inf"):
        Trajectory(**given)


def test_the_first_bad_field_is_named() -> None:
    given = _arrays()
    given["y_m"][1] = np.nan
    given["a_mps2"][1] = np.inf
    with pytest.raises(ContractError, match="field y_m contains"):
        Trajectory(**given)


def test_shapes_and_order_are_checked() -> None:
    given = _arrays()
    given["v_mps"] = np.zeros(4)
    with pytest.raises(ContractError, match=r"field v_mps must be a 1-D array of length \(5,\), got \(4,\)"):
        Trajectory(**given)
    with pytest.raises(ContractError, match="field t_s must be a 1-D array"):
        Trajectory(**{f: np.zeros(0) for f in FIELDS})
    with pytest.raises(ContractError, match="field t_s must be a 1-D array"):
        Trajectory(**{f: np.zeros((2, 2)) for f in FIELDS})
    given = _arrays()
    given["t_s"] = np.array([0.0, 0.2, 0.2, 0.4, 0.6])
    with pytest.raises(ContractError, match="t_s must be strictly increasing"):
        Trajectory(**given)
    given = _arrays()
    given["v_mps"] = np.array([0.0, 1.0, -1e-9, 1.0, 1.0])
    with pytest.raises(ContractError, match="v_mps must be >= 0"):
        Trajectory(**given)
    with pytest.raises(ContractError, match="start_time_s must be finite"):
        Trajectory(**_arrays(), start_time_s=float("nan"))


def test_rows_of_one_block_are_checked_through_the_block() -> None:
    """The arrays as views of one 7-row block (as the compiled profile makes them): a NaN in a row
    is named by its field; a NaN in block memory no field shows does not reject the trajectory."""
    block = np.vstack([_arrays()[f] for f in FIELDS])
    assert len(Trajectory(*block)) == 5
    for k, f in enumerate(FIELDS):
        bad = block.copy()
        bad[k, 2] = np.nan
        with pytest.raises(ContractError, match=f"field {f} "):
            Trajectory(*bad)
    hidden = block.copy()
    hidden[6, 1] = np.inf  # curvature's row, while the curvature given is the acceleration's row
    traj = Trajectory(*hidden[:6], curvature_1pm=hidden[5])
    assert np.array_equal(traj.curvature_1pm, block[5])
