"""Figures: θ/q/u time series with the settling band and peak marked, and θ–q phase portraits.

Uses matplotlib's non-interactive Agg backend; every axis is labelled with its unit.
"""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def response_figure(t, theta, q, moment, metrics=None, t_step=0.0, title="", settling_band=0.02):
    """Three stacked panels θ(t), q(t), u(t); ``metrics`` (a mapping) adds band and peak."""
    fig, (ax_th, ax_q, ax_u) = plt.subplots(3, 1, sharex=True, figsize=(8, 7.5))
    ax_th.plot(t, theta, lw=1.4, label="θ")
    if metrics:
        yf = metrics["y_final"]
        # no step: the band is relative to the largest deviation (evaluation.judge)
        dy = abs(metrics["step_size"]) if metrics.get("step", True) else abs(metrics["peak"] - yf)
        source = metrics.get("final_value_source", "given").replace("_", " ")
        ax_th.axhline(yf, color="k", lw=0.8, ls="--", label=f"θ_final ({source})")
        ax_th.axhspan(yf - settling_band * dy, yf + settling_band * dy, color="tab:green", alpha=0.15,
                      label=f"±{settling_band:.0%} band")
        ax_th.plot(t_step + metrics["peak_time"], metrics["peak"], "rv", label="peak")
        if metrics.get("settling_time") is not None:
            ax_th.axvline(t_step + metrics["settling_time"], color="tab:green", lw=0.8, label="settled")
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


def phase_figure(curves, title="Phase portrait"):
    """θ–q portrait of ``curves`` {label: (θ, q)}, start (○) and end (×) marked."""
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    for label, (theta, q) in curves.items():
        line, = ax.plot(theta, q, lw=1.2, label=label)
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
