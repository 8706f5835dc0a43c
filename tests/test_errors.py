"""How messages show values, ranges and counts (bowsim_core.errors) and name their field."""

from __future__ import annotations

import numpy as np
import pytest

from bowsim_core.errors import ParameterError, interval, plural, show
from bowsim_core.gesture.controls import BadInputPolicy
from bowsim_core.model.params import ModelParams, validate_controls


def test_numpy_numbers_are_shown_as_numbers():
    e = ParameterError("F_nom", np.float64(0.395), "[0, 0.3]")
    assert str(e) == "F_nom = 0.395 is outside the allowed range [0, 0.3]"
    assert show((np.float64(0.25), np.float64(0.5))) == "(0.25, 0.5)"
    assert show([np.int64(3), 0.1234567]) == "[3, 0.1235]"
    assert show(np.True_) == "true" and show("drop") == "'drop'"


def test_numbers_get_sensible_digits():
    assert show(0.1234567891) == "0.1235"
    assert show(31500.0) == "31500" and show(88200.0) == "88200"  # not 3.15e+04
    assert show(2.5e-7) == "2.5e-07" and show(float("nan")) == "nan"


def test_a_value_never_reads_as_the_bound_it_breaks():
    """0.09999962 (the first sample of a slide from beta = 0.1) beside a range starting at
    0.1 gets the digits that tell them apart."""
    e = ParameterError("beta", 0.09999962207105069, interval(0.1, 0.5, lo_open=False))
    assert str(e) == "beta = 0.0999996 is outside the allowed range [0.1, 0.5)"
    assert show(0.1, "[0.1, 0.5)") == "0.1"  # equal to the bound: no extra digits


def test_ranges_are_written_as_intervals():
    assert interval(0.0174, 0.5, lo_open=False) == "[0.0174, 0.5)"
    assert interval(0.0, None, lo_open=False, unit="N") == "[0, inf) N"
    assert interval(None, None) == "(-inf, inf)"
    with pytest.raises(ParameterError, match=r"^string\.Q = -5 is outside the allowed range "
                                             r"\(0, inf\)$"):
        ModelParams.from_dict({"string": {"Q": -5.0}})
    with pytest.raises(ParameterError, match=r"^beta\[2\] = 0\.5 is outside the allowed range "
                                             r"\(0, 0\.5\)$"):
        validate_controls(beta=np.array([0.1, 0.2, 0.5]))


def test_counts_take_the_right_number():
    assert plural(1, "window") == "1 window" and plural(0, "window") == "0 windows"
    assert plural(3, "extra column") == "3 extra columns"


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"mode": "drop"}, "bad_input = 'drop' is not one of clamp, reject"),
    ({"max_force_slew": 0.0}, "max_force_slew = 0 is outside the allowed range (0, inf)"),
])
def test_bad_input_policy_errors_name_the_parameter(kwargs, message):
    with pytest.raises(ParameterError) as exc:
        BadInputPolicy(**kwargs)
    assert str(exc.value) == message
    assert exc.value.field == ("bad_input" if "mode" in kwargs else "max_force_slew")
