"""The states missing from a log, counted on its Δt grid (ROS-free, numpy).

A log's states should be stamped t_0 + n·Δt. Stamps jittered by less than ``GRID_JITTER`` of Δt
are counted on the grid through their mean phase (``missing_states``); without a scenario the
period is the stamps' own (``stamp_period``: their median spacing is off by a few 1e-3 under
jitter). Stamps on no grid are counted from their spacing, and the text says so. Times [s].
"""

import math

import numpy as np


#: Largest distance [Δt] of a stamp from its point of a Δt grid for which stamps off the grid
#: (jittered) are still counted on it: below ½, two stamps never share a grid point.
GRID_JITTER = 0.45


def missing_states(t, dt, estimated=False):
    """(indices n after which states are missing, '… states missing …' text or None) of a
    state series (increasing stamps ``t``) of period ``dt`` (``estimated``: the median spacing,
    without a scenario; then refined to the stamps' own period, ``stamp_period``).

    The states are counted on a Δt grid: each stamp's nearest point of the grid through the
    stamps' mean phase, which is the stamp itself when the stamps are on the grid; the times
    given are those of the missing grid points, so a gap of one state is one instant between
    its neighbours. Stamps jittered by more than GRID_JITTER of Δt (or drifting off the grid)
    have no grid to count on: the missing states are then counted from the spacing of the
    stamps, rounded to Δt, and each gap is given as the open interval between the states that
    bound it (a spacing of 1.5 Δt may be one state missing or none)."""
    if t.size < 2 or not (dt > 0 and math.isfinite(dt)):  # (one state, or stamps standing still)
        return np.zeros(0, np.int64), None
    for period in ([dt, stamp_period(t, dt)] if estimated else [dt]):
        x = (t - t[0]) / period
        phase = float(np.angle(np.mean(np.exp(2j * np.pi * (x - np.floor(x))))) / (2 * np.pi))
        n = np.rint(x - phase)
        steps = np.diff(n).astype(np.int64)
        on_grid = bool(np.all(np.abs(x - phase - n) <= GRID_JITTER) and np.all(steps >= 1))
        if on_grid:
            dt = period
            break
    else:
        steps = np.rint(np.diff(t) / dt).astype(np.int64)
    holes = np.flatnonzero(steps > 1)
    if not holes.size:
        return holes, None
    if on_grid:
        def at(k):
            return float(t[0] + (k + phase) * dt)
        spans = "t = " + ", ".join(f"{at(n[i] + 1):g} … {at(n[i + 1] - 1):g} s" for i in holes[:3].tolist())
    else:
        spans = ", ".join(f"between t = {t[i]:g} and {t[i + 1]:g} s" for i in holes[:3].tolist())
    text = (f"{int(np.sum(steps[holes] - 1))} states missing in {holes.size} gap(s) ({spans}"
            + (", …" if holes.size > 3 else "") + ")")
    if not on_grid:
        text += (f"; the stamps are on no {dt:g} s grid to within {GRID_JITTER * 100:g} % of it (jittered or "
                 "drifting): the missing states are counted from their spacing")
    return holes, text


def stamp_period(t, dt, first=256, spread=0.03):
    """The period of stamps ``t`` near ``dt``, their median spacing, which jitter makes inexact by
    up to a few 1e-3 (enough to drift off the grid within a thousand states): the period on whose
    grid the stamps' phases agree best (the largest |mean exp(2πi t/period)|), searched within
    ``spread`` of ``dt`` on the ``first`` stamps, then on 4 times as many around the best until
    all count, on candidates close enough that the phase of the last stamp moves by at most 1/8
    turn from one to the next; then the least-squares fit of the stamps on their grid points."""
    x = t - t[0]
    m, period, span, count = min(first, x.size), dt, spread, 65
    while True:
        candidates = period * (1 + np.linspace(-span, span, count))
        agreement = [abs(np.mean(np.exp(2j * np.pi * x[:m] / c))) for c in candidates]
        period = float(candidates[int(np.argmax(agreement))])
        step = 2 * span / (count - 1)
        if m == x.size:
            break
        m = min(4 * m, x.size)
        span = 2 * step
        count = max(5, int(np.ceil(2 * span * m * 8)) + 1)
    u = x / period
    phase = float(np.angle(np.mean(np.exp(2j * np.pi * (u - np.floor(u))))) / (2 * np.pi))
    k = np.rint(u - phase)
    k -= k.mean()
    fitted = float(np.dot(k, x - x.mean()) / np.dot(k, k)) if np.any(k) else period
    return fitted if fitted > 0 and math.isfinite(fitted) else dt
