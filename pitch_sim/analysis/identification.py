"""Identify I, c, k and a moment bias b from a recorded θ, q, u series by least squares.

Model: I θ'' + c θ' + k θ = u + b, sampled as the plant does it: u_n held over
[t_n, t_{n+1}) and one RK4 step per sample, x_{n+1} = Φ(h A) x_n + Γ(h A) (u_n + b)
(``integrator.rk4_map``; at the plant's Δt this *is* the logged system, not an approximation).

1. Starts (``start_estimates``): (a) the discrete-time equation error (``discrete_map``): the sampled map
   x_{n+1} = Φ x_n + Γ u_n + g fitted by linear least squares at the log's Δt and converted to
   I, c, k, b through the inverse of the RK4 polynomial (exact on noise-free data of this model,
   whatever the plant's speed); (b) the continuous regression u = I q̇ + c q + k θ − b with q̇
   from a smoothed central difference (``equation_error``; its 0.02 s smoothing blurs a plant
   whose period is a few tens of samples, the cause of issue 17's wrong optimum). The fit
   starts from the one whose free simulation is closer to the log and tries the other when
   the result does not explain the data (``MISFIT_VARIANCE``); the lower cost is kept.
2. Output error: (I, c, k, b, θ0, q0) minimise Σ ((θ_sim − θ)/σ_θ)² + ((q_sim − q)/σ_q)² where
   the model is simulated freely over the whole log with the recorded u
   (``scipy.optimize.least_squares``). Unlike the regressions this is not biased by sensor noise
   on θ and q. σ_θ, σ_q are estimated from the second differences of the log.
3. Uncertainty: covariance s²·(JᵀJ)⁻¹ with s² the weighted residual variance; standard
   errors are its diagonal's square roots. Fit quality: R² and NRMSE (RMSE / range) of the
   fitted model's free simulation against the log. When s² exceeds ``MISFIT_VARIANCE`` the
   residual is not the noise: ``Identification.misfit_note`` says so (the intervals assume it).

Identifiability: u is in N·m, so the scale of (I, c, k, b) is fixed; all four are
identifiable when u excites the dynamics (step, doublet, chirp, closed-loop commands). A
log with constant u cannot separate I, c, k from b and raises a ParameterError, as does a
fit whose column-normalised JᵀJ has a condition number above ``MAX_CONDITION``.
"""

import math
import warnings
from dataclasses import asdict, dataclass, field

import numpy as np

from ..base.validation import ParameterError, shown
from ..core.integrator import rk4_map
from ..core.linear_response import response
from .start_estimates import start_candidates

#: Relative tolerance on the uniformity of the sample times.
UNIFORM_RTOL = 1e-6
#: Shortest run of consecutive samples used from a log with missing samples.
MIN_SEGMENT = 10
#: Bytes per sample of the fit (the series read, the residuals, the simulated runs, the solver's
#: copies; measured: identify of 200 s at 1 kHz peaks 197 MB above its start, 985 B a sample);
#: the Jacobian adds 16 B per sample and unknown (``check_cost``).
FIT_SAMPLE = 1000
#: Largest |value| of a series sample (the analysis of logs refuses beyond it too).
MAX_ABS = 1e100
#: Weighted residual variance s² (1 = the noise level the log's second differences give) above
#: which the fitted model does not explain the data: the residual RMS is 10 × the noise, so it is
#: mostly a systematic misfit (a wrong optimum, a model of another form, a moment that is not the
#: applied one, a sensor delay or bias), and intervals that assume white residuals say nothing.
#: Noise-free data of the model give s² ≪ 1 (the second differences then hold the curvature).
MISFIT_VARIANCE = 100.0
#: Largest condition number of the column-normalised JᵀJ (the correlation structure of the
#: estimates, free of the parameters' units) of an identifiable fit; above it two or more
#: parameters cannot be told apart from the log (the unnormalised JᵀJ of a fast plant at
#: Δt = 10 µs reached 1e20 … 1e35 on well-excited data only through the units of I, c, k, b).
MAX_CONDITION = 1e14
NAMES = ("inertia", "damping", "stiffness", "bias")
UNITS = {"inertia": "kg·m²", "damping": "N·m·s/rad", "stiffness": "N·m/rad", "bias": "N·m",
         "theta0": "rad", "q0": "rad/s"}


@dataclass
class Series:
    """A log as arrays: t [s] (uniform), theta [rad], q [rad/s], moment [N·m] held from t_n."""

    t: np.ndarray
    theta: np.ndarray
    q: np.ndarray
    moment: np.ndarray
    source: str = ""
    note: str | None = None  # what a salvaged log lost (see analysis.salvage_note)

    @property
    def dt(self):
        """The sample step [s]: the median step; for times so far from 0 that their float spacing
        is not small against it (epoch-like stamps: 4.8e-7 s at 2.1e9 s), the span divided by the
        whole steps it holds, which the rounding of single steps does not bias."""
        steps = np.diff(self.t)
        dt = float(np.median(steps))
        if dt > 0 and 4.0 * float(np.spacing(np.max(np.abs(self.t)))) / dt > 1e-9:
            whole = np.rint(steps / dt)
            if (whole >= 1).all():
                dt = float((self.t[-1] - self.t[0]) / np.sum(whole))
        return dt


@dataclass
class Identification:
    """Estimates, standard errors and the fit quality of one identification."""

    estimates: dict
    standard_errors: dict
    correlation: dict
    fit: dict
    noise: dict
    start: dict
    samples: int
    dt: float
    bias_fitted: bool
    source: str = ""
    start_method: str = ""  # which of ``start_candidates`` the estimate was refined from
    simulated: dict = field(default_factory=dict, repr=False)

    def as_dict(self):
        d = asdict(self)
        d.pop("simulated")
        return d

    def misfit_note(self):
        """One line when the weighted residual variance exceeds ``MISFIT_VARIANCE`` (the fitted
        model does not explain the log: the intervals, which assume white residuals at the noise
        level, are not to be trusted), else None."""
        s2 = self.fit["weighted_residual_variance"]
        if not s2 > MISFIT_VARIANCE:
            return None
        return (f"the fitted model does not explain the log: weighted residual variance {s2:.3g} > "
                f"{MISFIT_VARIANCE:g} (1 = the noise level of its second differences; rule "
                "identification.MISFIT_VARIANCE), so the residual is not noise and the intervals below, which "
                "assume it is, understate the error (another form of plant, a moment that is not the applied "
                "one, a shifted or delayed series, a sensor bias?)")

    def derived(self):
        """ζ, ω_n of the fitted plant."""
        i, c, k = (self.estimates[n] for n in ("inertia", "damping", "stiffness"))
        wn = math.sqrt(k / i) if k > 0 and i > 0 else math.nan
        zeta = c / (2 * math.sqrt(i * k)) if k > 0 and i > 0 else math.nan
        return {"damping_ratio": zeta, "natural_frequency": wn}


def check_series(series, t_start=None, t_end=None):
    """Validated (optionally windowed) copy: finite, ≥ 20 samples, on a uniform Δt grid.

    Missing samples (a lossy log) are allowed: every time step must be a whole multiple of
    the median Δt; the log is then fitted segment by segment (see ``segments``).
    """
    t = np.asarray(series.t, float)
    keep = np.ones(t.size, bool)
    if t_start is not None:
        keep &= t >= t_start - 1e-12
    if t_end is not None:
        keep &= t <= t_end + 1e-12
    cols = [np.asarray(getattr(series, n), float)[keep] for n in ("t", "theta", "q", "moment")]
    t, theta, q, moment = cols
    if t.size < 20:
        raise ParameterError("log", series.source, f"has {t.size} samples in the window; at least 20 are needed")
    # The last moment only acts after the last state; it may be unknown (NaN).
    for name, values in (("t", t), ("theta", theta), ("q", q), ("moment", moment[:-1])):
        bad = ~np.isfinite(values)
        if bad.any():
            raise ParameterError(name, float(values[np.argmax(bad)]),
                                 f"must be finite (first bad sample {int(np.argmax(bad))} of {series.source})")
        big = np.abs(values) > MAX_ABS
        if big.any():
            raise ParameterError(name, float(values[np.argmax(big)]),
                                 f"must be within ±{MAX_ABS:g} (sample {int(np.argmax(big))} of {series.source}: "
                                 "a diverged or damaged series)")
    steps = np.diff(t)
    if (steps <= 0).any():
        k = int(np.argmax(steps <= 0))
        raise ParameterError("t", f"{shown(t[k + 1])} after {shown(t[k])} at sample {k + 1} of {series.source}",
                             "must increase from sample to sample (time does not go backwards)")
    dt = float(np.median(steps))
    # Times far from 0 (epoch-like stamps, 2.1e9 s) are rounded to the float's spacing there: a
    # step may differ from Δt by a few of those (Series.dt is then the span over its whole steps).
    rounding = 4.0 * float(np.spacing(np.max(np.abs(t)))) / dt if dt > 0 else 0.0
    ratio = steps / dt if dt > 0 else steps
    off_grid = np.abs(ratio - np.rint(ratio)) > UNIFORM_RTOL * np.maximum(1.0, ratio) + 1e-9 + rounding
    if dt <= 0 or (np.rint(ratio) < 1).any() or off_grid.any():
        worst = int(np.argmax(off_grid | (np.rint(ratio) < 1)))
        raise ParameterError("t", f"step {shown(steps[worst])} at sample {worst} of {series.source}",
                             f"must be a whole multiple of the median Δt = {shown(dt)} s (uniform sampling)")
    return Series(t, theta, q, moment, series.source)


def segments(series, min_samples=MIN_SEGMENT):
    """[(start, stop)] index ranges of the runs of consecutive samples (no missing Δt) with at
    least ``min_samples`` samples, longest first."""
    steps = np.diff(series.t)
    gaps = np.nonzero(steps > 1.5 * series.dt)[0]
    bounds = np.concatenate([[0], gaps + 1, [series.t.size]])
    runs = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b - a >= min_samples]
    return sorted(runs, key=lambda r: r[0] - r[1])


def simulate(params, moment, n, dt):
    """(θ, q) arrays of n samples: x_{k+1} = Φ x_k + Γ (u_k + b) from (θ0, q0) (core.linear_response)."""
    inertia, damping, stiffness, bias, theta0, q0 = params
    a = np.array([[0.0, 1.0], [-stiffness / inertia, -damping / inertia]])
    b = np.array([0.0, 1.0 / inertia])
    phi, gamma = rk4_map(a, b, dt)
    x = response(phi, gamma, (theta0, q0), np.asarray(moment[:n - 1], float) + bias)
    return x[:, 0].copy(), x[:, 1].copy()


def noise_level(x):
    """Robust white-noise σ from second differences: MAD(Δ²x)·1.4826/√6."""
    d2 = np.diff(x, 2)
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))


def noise_level_runs(runs):
    """``noise_level`` over several runs of consecutive samples (second differences within runs)."""
    d2 = np.concatenate([np.diff(r, 2) for r in runs if r.size >= 3])
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))


def check_cost(n, parameters, source):
    """ParameterError when the fit of ``n`` samples with ``parameters`` unknowns would need more
    memory than the budget (``base.budget``): checked before any work, with the size."""
    from ..base.budget import check_memory

    check_memory("log", source, n * (FIT_SAMPLE + 16 * parameters),
                 f"the fit of {n:,} samples ({parameters} unknowns)")


def _r2(y, y_fit):
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    ss_res = float(np.sum((y - y_fit) ** 2))
    return 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan


def _subseries(s, run):
    a, b = run
    return Series(s.t[a:b], s.theta[a:b], s.q[a:b], s.moment[a:b], s.source)


def feedback_law(parts, u, fit_bias, source):
    """ParameterError when ``u`` is, to rounding, a fixed linear function of θ and q (plus a
    constant when the bias is fitted): the commands of a feedback law with a constant reference
    and input (a PD log from after its step). Then (I, c, k, b) and (I, c + μK_d, k + μK_p,
    b + μu₀)/(1 + μ) fit alike for every μ: the fit would return one of them without a word."""
    cols = [np.concatenate([p.theta[:-1] for p in parts]), np.concatenate([p.q[:-1] for p in parts])]
    if fit_bias:
        cols.append(np.ones(u.size))
    a = np.column_stack(cols)
    x, *_ = np.linalg.lstsq(a, u, rcond=None)
    if np.all(np.isfinite(x)) and np.max(np.abs(a @ x - u)) <= 1e-9 * np.ptp(u):
        law = f"{x[0]:.6g}·θ + {x[1]:.6g}·q" + (f" + {x[2]:.6g}" if fit_bias else "")
        raise ParameterError("moment", f"u = {law}".replace("+ -", "- "),
                             f"must not be a fixed function of θ and q over the fitted samples of {source} "
                             "(a feedback law with a constant reference and input): I, c, k"
                             + (", b" if fit_bias else "") + " are not identifiable from it (fit a window "
                             "that holds a change of the reference or the input)")


def identify(series, fit_bias=True, t_start=None, t_end=None):
    """Identification of (I, c, k[, b]) from a Series; see the module docstring.

    A log with missing samples is fitted on its runs of consecutive samples, each simulated
    from its own fitted initial state (the moment over a gap is unknown).
    """
    from scipy.optimize import least_squares
    from scipy.sparse import lil_matrix

    s = check_series(series, t_start, t_end)
    dt = s.dt
    runs = sorted(segments(s))
    if not runs:
        raise ParameterError("log", s.source, f"has no run of {MIN_SEGMENT} consecutive samples")
    parts = [_subseries(s, r) for r in runs]
    n = sum(p.t.size for p in parts)
    check_cost(n, (4 if fit_bias else 3) + 2 * len(parts), s.source)
    u = np.concatenate([p.moment[:-1] for p in parts])
    if np.ptp(u) <= 1e-12 * max(1.0, float(np.max(np.abs(u)))):
        raise ParameterError("moment", f"constant {float(u[0])!r} N·m",
                             f"must vary over the log {s.source}: with a constant moment I, c, k and the bias "
                             "are not identifiable (use a step, doublet, chirp or closed-loop log)")
    feedback_law(parts, u, fit_bias, s.source)
    theta_all = np.concatenate([p.theta for p in parts])
    q_all = np.concatenate([p.q for p in parts])
    sigma_theta = max(noise_level_runs([p.theta for p in parts]), 1e-12 * max(1.0, float(np.ptp(theta_all))))
    sigma_q = max(noise_level_runs([p.q for p in parts]), 1e-12 * max(1.0, float(np.ptp(q_all))))
    n_global = 4 if fit_bias else 3
    states0 = []
    for p in parts:
        states0 += [p.theta[0], p.q[0]]

    def plant_of(x, k):
        bias = x[3] if fit_bias else 0.0
        j = n_global + 2 * k
        return (x[0], x[1], x[2], bias, x[j], x[j + 1])

    def simulate_all(x):
        return [simulate(plant_of(x, k), p.moment, p.t.size, dt) for k, p in enumerate(parts)]

    def residuals(x):
        out = []
        for (th, q), p in zip(simulate_all(x), parts):
            out += [(th - p.theta) / sigma_theta, (q - p.q) / sigma_q]
        return np.concatenate(out)

    def initial(start):
        return np.array([start["inertia"], start["damping"], start["stiffness"]]
                        + ([start["bias"]] if fit_bias else []) + states0, float)

    # The solver works on the parameters divided by these scales (each of order 1 at the start):
    # its finite-difference steps are relative to max(1, |x|), so in N·m·s/rad and N·m/rad a fast
    # stiff plant's bias or θ0 step moved nothing (a zero column, k = 5e11 N·m/rad at Δt = 1e-7 s).
    span_u = max(float(np.ptp(u)), float(np.max(np.abs(u))))
    span_theta = max(float(np.ptp(theta_all)), float(np.max(np.abs(theta_all))), 1e-300)
    span_q = max(float(np.ptp(q_all)), float(np.max(np.abs(q_all))), 1e-300)

    def scales(start):
        i0, c0, k0 = start["inertia"], abs(start["damping"]), abs(start["stiffness"])
        sc = [i0, max(c0, 1e-3 * span_u / span_q), max(k0, 1e-3 * span_u / span_theta)]
        sc += [span_u] if fit_bias else []
        return np.array(sc + [span_theta, span_q] * len(parts), float)

    def cost_of(x0):
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            try:
                c = float(np.sum(residuals(x0) ** 2))
            except (np.linalg.LinAlgError, ValueError, ZeroDivisionError):
                return math.inf
        return c if math.isfinite(c) else math.inf

    starts = start_candidates(parts, dt, fit_bias)
    ranked = sorted(((cost_of(initial(st)), i, method, st) for i, (method, st) in enumerate(starts)),
                    key=lambda r: (r[0], r[1]))
    x_size = n_global + 2 * len(parts)
    lower = np.full(x_size, -np.inf)
    lower[0] = 1e-12
    options = {}
    if len(parts) > 1:
        sparsity = lil_matrix((2 * n, x_size), dtype=int)
        row = 0
        for k, p in enumerate(parts):
            rows = slice(row, row + 2 * p.t.size)
            sparsity[rows, :n_global] = 1
            sparsity[rows, n_global + 2 * k:n_global + 2 * k + 2] = 1
            row += 2 * p.t.size
        options = {"jac_sparsity": sparsity, "tr_solver": "lsmr"}
    dof = max(1, 2 * n - x_size)
    # A series the model cannot follow can drive the trust region to overflow: that is a refusal
    # in one line (below, or here when the solver itself fails), not warnings and a traceback.
    best, failure, evaluations = None, None, 0
    for _, _, method, start in ranked:
        sc = scales(start)
        try:
            with warnings.catch_warnings(), np.errstate(all="ignore"):
                warnings.simplefilter("ignore", RuntimeWarning)
                sol = least_squares(lambda xs: residuals(xs * sc), initial(start) / sc, bounds=(lower / sc, np.inf),
                                    x_scale="jac", method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=400,
                                    **options)
                cost = float(np.sum(sol.fun ** 2))
        except (np.linalg.LinAlgError, ValueError) as exc:
            failure = failure or exc
            continue
        evaluations += int(sol.nfev)
        if math.isfinite(cost) and (best is None or cost < best[0]):
            best = (cost, sol, sc, method, start)
        if best is not None and best[0] / dof <= MISFIT_VARIANCE:
            break  # (the model explains the data: the other starts are not needed)
    if best is None:
        raise ParameterError("log", s.source, f"the fit of I, c, k diverged ({failure or 'its cost overflowed'}): the series is not the "
                             "response of a plant of this form")
    _, sol, sc, method, start = best
    x = sol.x * sc
    s2 = float(np.sum(sol.fun ** 2) / dof)
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            jac = (sol.jac.toarray() if hasattr(sol.jac, "toarray") else np.asarray(sol.jac)) / sc  # ∂r/∂p
            norms = np.sqrt(np.sum(jac ** 2, axis=0))
            usable = np.all(np.isfinite(jac)) and np.all(norms > 0) and np.all(np.isfinite(norms))
            jtj_n = (jac / norms).T @ (jac / norms) if usable else None  # column-normalised JᵀJ
            cond = float(np.linalg.cond(jtj_n)) if usable else math.inf
    except (np.linalg.LinAlgError, ValueError):
        cond = math.inf
    if not math.isfinite(cond) or cond > MAX_CONDITION:
        raise ParameterError("log", s.source, f"does not excite the dynamics enough to identify "
                             f"I, c, k{', b' if fit_bias else ''} (condition number of the column-normalised JᵀJ "
                             f"{cond:.3g} > {MAX_CONDITION:g})")
    cov = np.linalg.inv(jtj_n) / np.outer(norms, norms) * s2
    se_all = np.sqrt(np.diag(cov))
    names = ["inertia", "damping", "stiffness"] + (["bias"] if fit_bias else []) + ["theta0", "q0"]
    idx = list(range(n_global + 2))
    estimates = dict(zip(("inertia", "damping", "stiffness", "bias", "theta0", "q0"),
                         (float(v) for v in plant_of(x, 0))))
    se = {name: float(se_all[i]) for name, i in zip(names, idx)}
    if not fit_bias:
        se["bias"] = 0.0
    sub = cov[np.ix_(idx, idx)]
    corr = sub / np.outer(se_all[idx], se_all[idx])
    sims = simulate_all(x)
    th = np.concatenate([a for a, _ in sims])
    q = np.concatenate([b for _, b in sims])
    fit = {"r2_theta": _r2(theta_all, th), "r2_q": _r2(q_all, q),
           "nrmse_theta": float(np.sqrt(np.mean((th - theta_all) ** 2)) / max(np.ptp(theta_all), 1e-300)),
           "nrmse_q": float(np.sqrt(np.mean((q - q_all) ** 2)) / max(np.ptp(q_all), 1e-300)),
           "rms_residual_theta": float(np.sqrt(np.mean((th - theta_all) ** 2))),
           "rms_residual_q": float(np.sqrt(np.mean((q - q_all) ** 2))),
           "weighted_residual_variance": s2, "condition_number": cond, "evaluations": evaluations,
           "segments": len(parts), "missing_samples": int(round((s.t[-1] - s.t[0]) / dt)) + 1 - s.t.size,
           "unused_samples": s.t.size - n}
    return Identification(
        estimates=estimates, standard_errors=se,
        correlation={"parameters": names, "matrix": corr.tolist()},
        fit=fit, noise={"theta": sigma_theta, "q": sigma_q}, start=start, samples=n, dt=dt,
        bias_fitted=fit_bias, source=s.source, start_method=method,
        simulated={"t": np.concatenate([p.t for p in parts]), "theta": th, "q": q})


def fit_figure(series, result):
    """θ and q of the log with the fitted model's free simulation, and the residuals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = result.simulated["t"]
    keep = np.isin(series.t, t)
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 8))
    axes[0].plot(series.t[keep], series.theta[keep], ".", ms=1.5, color="grey", label="log")
    axes[0].plot(t, result.simulated["theta"], lw=1.2, label="fitted model (free simulation)")
    axes[0].set_ylabel("θ [rad]")
    axes[1].plot(series.t[keep], series.q[keep], ".", ms=1.5, color="grey", label="log")
    axes[1].plot(t, result.simulated["q"], lw=1.2, label="fitted model")
    axes[1].set_ylabel("q [rad/s]")
    axes[2].plot(t, series.theta[keep] - result.simulated["theta"], lw=0.6, label="θ residual [rad]")
    axes[2].plot(t, series.q[keep] - result.simulated["q"], lw=0.6, label="q residual [rad/s]")
    axes[2].set_ylabel("residual")
    axes[2].set_xlabel("t [s]")
    e = result.estimates
    axes[0].set_title(f"Identified I = {e['inertia']:.4g} kg·m², c = {e['damping']:.4g} N·m·s/rad, "
                      f"k = {e['stiffness']:.4g} N·m/rad, b = {e['bias']:.3g} N·m")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
