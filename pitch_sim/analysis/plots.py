"""Figures: θ/q/u time series with the settling band and peak marked, and θ–q phase portraits.

Uses matplotlib's non-interactive Agg backend; every axis is labelled with its unit.
"""

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def response_figure(t, theta, q, moment, metrics=None, t_step=0.0, title="", settling_band=0.02):
    """Three stacked panels θ(t), q(t), u(t); ``metrics`` (a mapping) adds band and peak."""
    fig, (ax_th, ax_q, ax_u) = plt.subplots(3, 1, sharex=True, figsize=(8, 7.5))
    ax_th.plot(t, theta, lw=1.4, label="θ")
    if metrics:
        _mark_metrics(ax_th, metrics, t_step, settling_band)
    ax_th.set_ylabel("θ [rad]")
    ax_th.legend(loc="best", fontsize=8)
    ax_q.plot(t, q, color="tab:orange", lw=1.2)
    ax_q.set_ylabel("q [rad/s]")
    ax_u.step(t, moment, where="post", color="tab:red", lw=1.2)
    ax_u.set_ylabel("u [N·m]")
    ax_u.set_xlabel("t [s]")
    for ax in (ax_th, ax_q, ax_u):
        ax.grid(alpha=0.3)
    if title:
        ax_th.set_title(title)
    fig.tight_layout()
    return fig


def _finite(value):
    """True for a finite number (metrics that do not apply are None)."""
    return value is not None and math.isfinite(value)


def _mark_metrics(ax, metrics, t_step, settling_band):
    """θ_final, the settling band, the peak and the settling instant on ``ax``, each only where
    it applies: a response without a post-step window (``not_applicable``: the data end before
    the step, begin after it, or hold fewer than 3 samples after it) has no band, peak or
    settling; a θ_final that is not a finite number is not drawn."""
    yf = metrics.get("y_final")
    if not _finite(yf):
        return
    source = (metrics.get("final_value_source") or "given").replace("_", " ")
    ax.axhline(yf, color="k", lw=0.8, ls="--", label=f"θ_final ({source})")
    peak, peak_time = metrics.get("peak"), metrics.get("peak_time")
    if not (_finite(peak) and _finite(peak_time)):
        return
    # no step: the band is relative to the largest deviation (evaluation.judge)
    dy = abs(metrics["step_size"]) if metrics.get("step", True) else abs(peak - yf)
    if _finite(dy):
        ax.axhspan(yf - settling_band * dy, yf + settling_band * dy, color="tab:green", alpha=0.15,
                   label=f"±{settling_band:.0%} band")
    ax.plot(t_step + peak_time, peak, "rv", label="peak")
    if _finite(metrics.get("settling_time")):
        ax.axvline(t_step + metrics["settling_time"], color="tab:green", lw=0.8, label="settled")


def phase_figure(curves, title="Phase portrait"):
    """θ–q portrait of ``curves`` {label: (θ, q)}, start (○) and end (×) marked."""
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    for label, (theta, q) in curves.items():
        line, = ax.plot(theta, q, lw=1.2, label=label)
        if not len(theta):
            continue  # (no samples: nothing to mark)
        ax.plot(theta[0], q[0], "o", color=line.get_color(), mfc="none")
        ax.plot(theta[-1], q[-1], "x", color=line.get_color())
    ax.set_xlabel("θ [rad]")
    ax.set_ylabel("q [rad/s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    return fig


def save(fig, path, formats=("png",)):
    """Save ``fig`` as path.<fmt> for each format, each whole or not at all
    (``base.outputs``); return the written paths."""
    from ..base.outputs import save_figure

    written = []
    try:
        for fmt in formats:
            out = f"{path}.{fmt}"
            save_figure(fig, out, fmt)
            written.append(out)
    finally:
        plt.close(fig)
    return written


#: Figures draw at most about this many samples per curve (every k-th sample of longer runs).
PLOT_POINTS = 50_000


def plot_slice(n):
    """Slice taking every k-th of n samples so that at most ~PLOT_POINTS are drawn."""
    return slice(None, None, max(1, -(-n // PLOT_POINTS)))


def compare_figure(runs):
    """θ, q, u of several recorded runs {label: analysis.Run} overlaid (three panels)."""
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7.5))
    for label, run in runs.items():
        sl = plot_slice(run.t.size)
        axes[0].plot(run.t[sl], run.theta[sl], lw=1.3, label=label)
        axes[1].plot(run.t[sl], run.q[sl], lw=1.1, label=label)
        axes[2].step(run.t[sl], run.moment[sl], where="post", lw=1.1, label=label)
    for ax, unit in zip(axes, ("θ [rad]", "q [rad/s]", "u [N·m]")):
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[2].set_xlabel("t [s]")
    axes[0].set_title("Recorded runs compared")
    fig.tight_layout()
    return fig
