"""Step-response metrics of sampled responses, vectorised over a batch of responses.

Units: t in s, y in the response's unit (θ in rad for pitch_sim), u in N·m; times are
reported in s *measured from the step* (t − t_step); percentages are of |Δ|.

Definitions (one response y over sample times t, step at t_step):

* Window: the samples with t ≥ t_step − 1e-9 (post-step window); all metrics use only
  these. Its length is T = t[-1] − t_step [s].
* y_initial defaults to y at t_step, linearly interpolated (the first sample when
  t_step ≤ t[0]); y_final is ``final_value``. The commands always supply it by the rule of
  ``pitch_sim.response.final_value`` (model → estimated → last sample) through
  ``evaluation.evaluate``/``judge``; called bare, y_final falls back to the last sample
  (StepMetrics.final_value_source = "last_sample", else "given"). Step size
  Δ = y_final − y_initial (signed), s = sign(Δ).
  steady_state_error = reference − y_final (None without a reference).
* overshoot [%] = 100·max(0, max_window s·(y − y_final)) / |Δ|;
  undershoot [%] = 100·max(0, max_window −s·(y − y_initial)) / |Δ| (initial move
  opposite to the step direction).
* peak, peak_time: the sample maximising s·y over the window, refined by the vertex of
  the parabola through it and its two neighbours when it is interior; otherwise (e.g. a
  monotone response peaking at the last sample) the sample itself. peak_time [s] is
  from the step.
* rise_time [s]: time between the first crossings of y_initial + lo·Δ and
  y_initial + hi·Δ ((lo, hi) = ``rise_limits``, 10–90 % by default), each linearly
  interpolated between samples (a level already reached at the first window sample is
  crossed there). None when y never reaches the upper level.
* settled, settling_time [s]: the band is |y − y_final| ≤ settling_band·|Δ| around the
  final value. The response is ``settled`` only if it is inside the band from its last
  exit to the end of the data AND that stretch lasts at least settle_hold·T; then
  settling_time is the linearly interpolated time of that last exit, minus t_step (0 when
  the window never leaves the band). Otherwise settled = False and settling_time = None:
  a response that passes into the band only at the very end of the data is not settled.
  With the last sample as y_final the last sample is in the band by construction, which
  is why the commands judge against the model's or an estimated final value.
* Errors e = target − y, target = reference if given, else y_final, by the trapezoidal
  rule over the window: iae = ∫|e| dt, ise = ∫e² dt, itae = ∫(t − t_step)|e| dt
  (units y·s, y²·s, y·s²).
* Control effort (u zero-order held over each sample interval, so left Riemann sums over
  the window intervals): effort_abs = Σ|u_i|(t_{i+1} − t_i) [N·m·s],
  effort_sq = Σu_i²(t_{i+1} − t_i) [N²·m²·s], effort_max = max_window |u| [N·m].

Bad input raises :class:`~pitch_sim.base.validation.ParameterError` naming the argument:
t not 1-D or not strictly increasing, shape mismatches, NaN/inf (with the first bad
index), fewer than 3 window samples, t_step outside [t[0], t[-1]), a zero step size
(|Δ| ≤ 1e-12·max(1, max|y|), naming the batch member), settling_band not in (0, 1),
rise_limits not 0 < lo < hi < 1, settle_hold not in [0, 1).

Differences from python-control's ``step_info`` (control/timeresp.py): it reports
times as they appear in T (from t = 0, no step instant), snaps rise, settling and peak
to samples (first sample at or past each level, the sample after the last one outside
the band, the sample of largest |y|) instead of interpolating; takes the final value
from the system's DC gain (or the last sample for data) and measures levels, band and
overshoot relative to that value, i.e. it assumes the response starts from 0; and has
no notion of "not settled": it reports the sample after the last band exit whatever it
is (NaN only if the very last sample is outside the band, which cannot happen with the
last-sample final value), so a response still ringing at the end gets a settling time.
"""

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..base.validation import ParameterError, finite, shown

#: Samples with t ≥ t_step − WINDOW_EPS are in the post-step window [s].
WINDOW_EPS = 1e-9
#: |Δ| ≤ ZERO_STEP_RTOL·max(1, max|y|) counts as a zero step.
ZERO_STEP_RTOL = 1e-12


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one step response; see the module docstring for definitions and units."""

    y_initial: float
    y_final: float
    step_size: float
    steady_state_error: float | None
    overshoot: float | None
    undershoot: float | None
    peak: float
    peak_time: float
    rise_time: float | None
    settling_time: float | None
    settled: bool
    iae: float
    ise: float
    itae: float
    effort_abs: float | None
    effort_sq: float | None
    effort_max: float | None
    #: False when y_final equals y_initial (no step; see evaluation.judge): percentages n/a.
    step: bool = True
    #: Where y_final came from: model | estimated | last_sample (final_value rule), or given.
    final_value_source: str = "given"
    final_value_uncertainty: float | None = None
    final_value_note: str = ""
    #: Why the step metrics (overshoot … settling, the error integrals) do not apply, e.g. the
    #: data end before the step or hold fewer than 3 samples after it; '' when they do.
    not_applicable: str = ""

    def as_dict(self):
        """The fields as a plain dict."""
        return asdict(self)


def step_metrics(t, y, t_step=0.0, *, u=None, y_initial=None, final_value=None,
                 reference=None, settling_band=0.02, rise_limits=(0.1, 0.9),
                 settle_hold=0.1):
    """Metrics of one response y(t) (1-D, same length as t) to a step at t_step [s]."""
    y = np.asarray(y, dtype=float)
    if y.ndim != 1:
        raise ParameterError("y", f"array of shape {y.shape}", "must be 1-D")
    _check_finite("y", y)
    if u is not None:
        u = np.asarray(u, dtype=float)
        if u.ndim != 1:
            raise ParameterError("u", f"array of shape {u.shape}", "must be 1-D")
        _check_finite("u", u)
        u = u[np.newaxis]
    out = step_metrics_batch(
        t, y[np.newaxis], t_step, u=u, y_initial=y_initial, final_value=final_value,
        reference=reference, settling_band=settling_band, rise_limits=rise_limits,
        settle_hold=settle_hold)
    values = {key: value[0].item() for key, value in out.items()}
    for key in ("rise_time", "settling_time"):
        if math.isnan(values[key]):
            values[key] = None
    if reference is None:
        values["steady_state_error"] = None
    if u is None:
        values.update(effort_abs=None, effort_sq=None, effort_max=None)
    if final_value is None:
        values.update(final_value_source="last_sample", final_value_note="y_final = last sample (none given)")
    return StepMetrics(**values)


def step_metrics_batch(t, y, t_step=0.0, *, u=None, y_initial=None, final_value=None,
                       reference=None, settling_band=0.02, rise_limits=(0.1, 0.9),
                       settle_hold=0.1):
    """Metrics of responses y (shape (..., n)) sampled at t (shape (n,)), step at t_step [s].

    u is None or broadcastable to y.shape; y_initial, final_value and reference are
    None or broadcastable to y.shape[:-1]. Returns a dict keyed by the StepMetrics field
    names of float arrays of shape y.shape[:-1] (``settled`` is bool); NaN marks
    rise_time/settling_time that do not exist, steady_state_error without a reference
    and the effort entries without u.
    """
    t, y, u, t_step = check_signals(t, y, u, t_step)
    band, lo, hi, hold = _check_options(settling_band, rise_limits, settle_hold)
    batch_shape = y.shape[:-1]
    n = t.size
    y = y.reshape(-1, n)

    first, j, w = step_window(t, t_step)
    tw = t[first:]
    tau = tw - t_step
    yw = y[:, first:]

    y0 = _member_values("y_initial", y_initial, batch_shape)
    if y0 is None:
        y0 = (1.0 - w) * y[:, j] + w * y[:, j + 1]
    yf = _member_values("final_value", final_value, batch_shape)
    if yf is None:
        yf = y[:, -1].copy()
    ref = _member_values("reference", reference, batch_shape)

    delta = yf - y0
    zero = zero_step(delta, y)
    if zero.any():
        k = int(np.argmax(zero))
        raise ParameterError("y", f"member {_member_index(k, batch_shape)}",
                             f"step size is zero (y_final - y_initial = {shown(delta[k])})")
    sign = np.sign(delta)
    size = np.abs(delta)
    col = (slice(None), np.newaxis)
    z = sign[col] * (yw - y0[col]) / size[col]

    overshoot = 100.0 * _positive_part((sign[col] * (yw - yf[col])).max(axis=-1)) / size
    undershoot = 100.0 * _positive_part((-sign[col] * (yw - y0[col])).max(axis=-1)) / size
    peak_sy, peak_t = _refined_peak(tw, sign[col] * yw)
    rise = _first_crossing(tw, z, hi) - _first_crossing(tw, z, lo)
    settling, settled = _settling(tw, z, band, t_step, hold * (t[-1] - t_step))

    target = yf if ref is None else ref
    err = np.abs(target[col] - yw)
    result = {
        "y_initial": y0,
        "y_final": yf,
        "step_size": delta,
        "steady_state_error": np.full_like(yf, np.nan) if ref is None else ref - yf,
        "overshoot": overshoot,
        "undershoot": undershoot,
        "peak": sign * peak_sy,
        "peak_time": peak_t - t_step,
        "rise_time": rise,
        "settling_time": np.where(settled, settling, np.nan),
        "settled": settled,
        "iae": _trapezoid(err, tw),
        "ise": _trapezoid(err * err, tw),
        "itae": _trapezoid(tau * err, tw),
    }
    if u is None:
        for key in ("effort_abs", "effort_sq", "effort_max"):
            result[key] = np.full_like(yf, np.nan)
    else:
        uw = np.abs(u[..., first:])
        dt = np.diff(tw)
        effort = {"effort_abs": uw[..., :-1] @ dt, "effort_sq": uw[..., :-1] ** 2 @ dt,
                  "effort_max": uw.max(axis=-1)}
        for key, value in effort.items():
            result[key] = np.broadcast_to(value, batch_shape).copy()
    return {key: value.reshape(batch_shape) for key, value in result.items()}


def zero_step(delta, y):
    """True where a step of size ``delta`` counts as zero for the response(s) ``y`` (last axis:
    time): |Δ| ≤ ZERO_STEP_RTOL·max(1, max|y|)."""
    return np.abs(delta) <= ZERO_STEP_RTOL * np.maximum(1.0, np.abs(y).max(axis=-1))


def step_window(t, t_step):
    """(first, j, w): the post-step window starts at sample ``first``; the default y_initial
    is (1 − w)·y[j] + w·y[j + 1] (y at t_step, linearly interpolated). t is increasing."""
    first = int(np.searchsorted(t, t_step - WINDOW_EPS, side="left"))
    if t.size - first < 3:
        raise ParameterError("t_step", t_step, f"leaves {t.size - first} samples in the "
                             "post-step window; it needs at least 3 samples")
    j = int(np.searchsorted(t, t_step, side="right")) - 1
    w = (t_step - t[j]) / (t[j + 1] - t[j])
    return first, j, w


def check_signals(t, y, u, t_step):
    """(t, y, u, t_step) as float arrays, or a ParameterError naming the signal that breaks
    the module doc's rules (1-D increasing finite t, y and u on it, t_step inside t)."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise ParameterError("t", f"array of shape {t.shape}", "must be 1-D")
    _check_finite("t", t)
    steps = np.diff(t)
    if (steps <= 0).any():
        i = int(np.argmax(steps <= 0))
        raise ParameterError("t", f"t[{i + 1}]={shown(t[i + 1])} after t[{i}]={shown(t[i])}",
                             "must be strictly increasing")
    y = np.asarray(y, dtype=float)
    if y.ndim == 0 or y.shape[-1] != t.size:
        raise ParameterError("y", f"array of shape {y.shape}",
                             f"last axis must have len(t)={t.size} samples")
    _check_finite("y", y)
    if u is not None:
        u = np.asarray(u, dtype=float)
        if u.ndim == 0 or u.shape[-1] != t.size:
            raise ParameterError("u", f"array of shape {u.shape}",
                                 f"last axis must have len(t)={t.size} samples")
        try:
            fits = np.broadcast_shapes(u.shape, y.shape) == y.shape
        except ValueError:
            fits = False
        if not fits:
            raise ParameterError("u", f"array of shape {u.shape}",
                                 f"must broadcast to y's shape {y.shape}")
        _check_finite("u", u)
    t_step = finite("t_step", t_step)
    if t.size == 0 or not t[0] <= t_step < t[-1]:
        span = f"[{shown(t[0])}, {shown(t[-1])})" if t.size else "[] (t is empty)"
        raise ParameterError("t_step", t_step, f"must lie in [t[0], t[-1]) = {span}")
    return t, y, u, t_step


def _check_finite(name, values):
    bad = ~np.isfinite(values)
    if bad.any():
        index = np.unravel_index(int(np.argmax(bad)), values.shape)
        where = ", ".join(str(int(i)) for i in index)
        raise ParameterError(name, values[index].item(),
                             f"must be finite (first non-finite value at {name}[{where}])")


def _check_options(settling_band, rise_limits, settle_hold):
    band = finite("settling_band", settling_band)
    if not 0.0 < band < 1.0:
        raise ParameterError("settling_band", settling_band, "must lie in (0, 1)")
    try:
        lo, hi = (float(v) for v in rise_limits)
    except (TypeError, ValueError):
        raise ParameterError("rise_limits", rise_limits, "must be a pair (lo, hi)") from None
    if not 0.0 < lo < hi < 1.0:
        raise ParameterError("rise_limits", rise_limits, "must satisfy 0 < lo < hi < 1")
    hold = finite("settle_hold", settle_hold)
    if not 0.0 <= hold < 1.0:
        raise ParameterError("settle_hold", settle_hold, "must lie in [0, 1)")
    return band, lo, hi, hold


def _member_values(name, value, batch_shape):
    """Optional per-member scalar(s), broadcast and flattened to (members,)."""
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    try:
        arr = np.broadcast_to(arr, batch_shape)
    except ValueError:
        raise ParameterError(name, f"array of shape {arr.shape}",
                             f"must broadcast to the batch shape {batch_shape}") from None
    _check_finite(name, arr)
    return arr.reshape(-1).copy()


def _member_index(k, batch_shape):
    index = np.unravel_index(k, batch_shape)
    return int(index[0]) if len(index) == 1 else tuple(int(i) for i in index)


def _positive_part(x):
    """max(0, x) without negative zeros."""
    return np.where(x > 0.0, x, 0.0)


def _refined_peak(t, sy):
    """Max of sy per row and its time, refined by a 3-point parabola when interior."""
    m = t.size
    rows = np.arange(sy.shape[0])
    k = np.argmax(sy, axis=-1)
    kc = np.clip(k, 1, m - 2)
    ya, yb, yc = sy[rows, kc - 1], sy[rows, kc], sy[rows, kc + 1]
    h1 = t[kc] - t[kc - 1]
    h2 = t[kc + 1] - t[kc]
    d1 = (yb - ya) / h1
    d2 = (yc - yb) / h2
    curv = (d2 - d1) / (h1 + h2)
    slope = d1 + curv * h1
    curved = curv < 0.0
    safe = np.where(curved, curv, -1.0)
    x = np.where(curved, np.clip(-slope / (2.0 * safe), -h1, h2), 0.0)
    interior = (k > 0) & (k < m - 1)
    value = np.where(interior, yb + slope * x + curv * x * x, sy[rows, k])
    time = np.where(interior, t[kc] + x, t[k])
    return value, time


def _first_crossing(t, z, level):
    """Interpolated time z first reaches level per row (t[0] if already there, else NaN)."""
    rows = np.arange(z.shape[0])
    above = z >= level
    k = np.argmax(above, axis=-1)
    km = np.maximum(k - 1, 0)
    za, zb = z[rows, km], z[rows, k]
    rising = k > 0
    frac = np.where(rising, (level - za) / np.where(rising, zb - za, 1.0), 0.0)
    time = t[km] + frac * (t[k] - t[km])
    return np.where(above.any(axis=-1), time, np.nan)


def _settling(t, z, band, t_step, hold):
    """(last band exit time from t_step, settled) per row for the band |z − 1| ≤ band."""
    m = t.size
    rows = np.arange(z.shape[0])
    outside = np.abs(z - 1.0) > band
    ever_out = outside.any(axis=-1)
    last = m - 1 - np.argmax(outside[:, ::-1], axis=-1)
    nxt = np.minimum(last + 1, m - 1)
    za, zb = z[rows, last], z[rows, nxt]
    level = np.where(za > 1.0, 1.0 + band, 1.0 - band)
    inside_end = last < m - 1
    frac = np.where(inside_end, (level - za) / np.where(inside_end, zb - za, 1.0), 0.0)
    exit_time = t[last] + frac * (t[nxt] - t[last])
    settled = ~ever_out | (inside_end & (t[-1] - exit_time >= hold))
    return np.where(ever_out, exit_time - t_step, 0.0), settled


def _trapezoid(values, t):
    return 0.5 * ((values[:, 1:] + values[:, :-1]) @ np.diff(t))
