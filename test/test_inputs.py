"""Input profiles u(t) and their construction from parameters."""

import math

import numpy as np
import pytest

from pitch_sim.base.validation import ParameterError
from pitch_sim.core.inputs import Chirp, Doublet, Pulse, Sine, Step, Zero, describe_input, make_input


def test_step_switches_at_its_time_including_sampled_times():
    u = Step(2.0, 1.5)
    t = np.arange(6001) * 0.001
    values = u(t)
    assert values[1999] == 0.0 and values[2000] == 1.5 and values[-1] == 1.5
    assert u(1.999) == 0.0 and u(2.0) == 1.5


def test_pulse_doublet_sine_chirp_values():
    assert Pulse(1.0, 2.0, 0.5)(np.array([0.9, 1.0, 1.49, 1.5])).tolist() == [0, 2, 2, 0]
    assert Doublet(1.0, 2.0, 0.5)(np.array([0.9, 1.2, 1.7, 2.0])).tolist() == [0, 2, -2, 0]
    assert Sine(0.0, 2.0, 0.25)(1.0) == pytest.approx(2.0)
    c = Chirp(0.0, 1.0, 0.0, 2.0, 4.0)
    assert c(1.0) == pytest.approx(math.sin(2 * math.pi * 0.25))
    assert c(5.0) == 0.0
    assert Zero()(np.ones(3)).tolist() == [0, 0, 0]


def test_make_input_round_trip_and_errors():
    spec = {"type": "pulse", "time": 1.0, "magnitude": 2.0, "width": 0.25}
    assert describe_input(make_input(spec)) == spec
    with pytest.raises(ParameterError, match="input.type='ramp'"):
        make_input({"type": "ramp"})
    with pytest.raises(ParameterError, match="input.width"):
        make_input({"type": "step", "width": 1.0})
    with pytest.raises(ParameterError, match="input.width=0.0 .* > 0"):
        make_input({"type": "pulse", "width": 0.0})
    with pytest.raises(ParameterError, match="input.magnitude"):
        make_input({"type": "step", "magnitude": float("nan")})
