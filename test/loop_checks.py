"""Checks on a recorded PD loop shared by the fault and network tests (not a test module)."""

import numpy as np

from pitch_sim.logs.reader import read_log
from pitch_sim.nodes.plant_diagnostics import plant_values


def recorded(path):
    """(t, θ, q, effort) of pitch/state and the plant's last /diagnostics values in a log.

    A lockstep plant publishes its first state again while the answer is overdue
    (``states_resent``); the recorder logs each copy (it records what it received). Copies
    (a state with the previous one's stamp) are checked to carry the same values and dropped;
    their number is ``diagnostics["copies in log"]``."""
    log = read_log(path)
    c = log.columns("pitch/state")
    stamps = c["sec"].astype(np.int64) * 1_000_000_000 + c["nanosec"]
    copy = np.concatenate([[False], np.diff(stamps) == 0])
    series = [c["position"], c["velocity"], c["effort"]]
    for values in series:
        np.testing.assert_array_equal(values[copy], values[np.flatnonzero(copy) - 1])
    diagnostics = {}
    for _, _, msg in log.decoded("/diagnostics"):
        diagnostics = plant_values(msg) or diagnostics
    diagnostics["copies in log"] = int(copy.sum())
    return (stamps[~copy] / 1e9, *(values[~copy] for values in series), diagnostics)


def assert_in_phase(t, theta, q, effort, kp, kd, step_time, step=1.0):
    """Every lockstep step of a PD run (θ_ref = 0, a step input of ``step`` N·m at
    ``step_time``) used the answer to its own state, u_n − input(t_n) = Kp(0 − θ_n) − Kd·q_n,
    or held the previous command (the hold policy after a timeout). Returns the held steps."""
    command = effort[1:] - np.where(t[:-1] >= step_time, step, 0.0)
    answered = command == kp * (0.0 - theta[:-1]) - kd * q[:-1]
    before = np.concatenate([[0.0], command[:-1]])  # a new plant's hold policy holds 0
    held = (command == before) & ~answered
    assert np.all(answered | held), np.flatnonzero(~(answered | held))[:10]
    return int(held.sum())
