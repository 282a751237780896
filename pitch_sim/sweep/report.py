"""A sweep's outputs: the per-member table (CSV, Parquet), summary.json, heat maps, histograms.

Table columns: ``member`` (flat index, C order over the grid shape), the value of every
swept parameter (SI units, names as in ``space.PARAMETERS``), ``stable``,
``final_value_source`` (model, or none), ``final_value_case`` (``final_value.MODEL_CASES``),
``saturated_equilibrium``, ``meets_spec``, the metric fields of ``StepMetrics`` (NaN where a
metric does not exist: not settled, unstable or zero step), and the metrics that mean something
under noise: ``rms_error`` = √(ISE/T) [rad], ``rms_moment`` = √(∫u²dt/T) [N·m] over the window
T, and ``saturated`` [% of the window's steps at the moment limit].
"""

import json
from concurrent.futures import ThreadPoolExecutor, wait

import numpy as np

from ..base.outputs import in_background, replaced, save_figure, write_text

from .spec import SUMMARY_METRICS

METRIC_COLUMNS = ("y_initial", "y_final", "step_size", "steady_state_error", "overshoot", "undershoot",
                  "peak", "peak_time", "rise_time", "settling_time", "settled", "iae", "ise", "itae",
                  "effort_abs", "effort_sq", "effort_max", "rms_error", "rms_moment", "saturated", "step")


def columns(sweep, ok):
    """{name: array} of the members table (see module doc)."""
    swept = [a.name for a in sweep.grid + sweep.random]
    out = {"member": np.arange(sweep.size)}
    out.update({name: sweep.members[name] for name in swept})
    out.update(stable=sweep.results["stable"], final_value_source=sweep.results["final_value_source"].astype(str),
               final_value_case=sweep.results["final_value_case"].astype(str),
               saturated_equilibrium=sweep.results["saturated_equilibrium"], meets_spec=ok)
    out.update({name: sweep.results[name] for name in METRIC_COLUMNS})
    return out


def write_tables(sweep, ok, out):
    """members.csv and members.parquet in ``out`` (pyarrow); without pyarrow members.csv only
    (Python's csv module) and a note. Returns (paths written, notes)."""
    data = columns(sweep, ok)
    try:
        import pyarrow as pa
        import pyarrow.csv as pcsv
        import pyarrow.parquet as pq
    except ImportError:
        import csv

        with replaced(out / "members.csv", "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(data)
            for row in zip(*(v.tolist() for v in data.values())):
                writer.writerow(row)
        return [out / "members.csv"], ["members.parquet not written: pyarrow is not installed (pip install pyarrow)"]
    arrow = pa.table(data)
    half = (arrow.num_rows + 1) // 2

    def csv_part(rows, header):
        sink = pa.BufferOutputStream()
        pcsv.write_csv(rows, sink, pcsv.WriteOptions(include_header=header))
        return sink.getvalue()

    def parquet():
        with replaced(out / "members.parquet") as fh:
            pq.write_table(arrow, fh)

    # (pyarrow's writers run in C++ without the GIL, one thread each: the two halves of the CSV
    # and the Parquet file at once; the parts are the same bytes as one write_csv, test_sweep)
    table = in_background(parquet)  # (a thread whose ``replaced`` joins the batch)
    try:
        with ThreadPoolExecutor(2) as pool:
            parts = [pool.submit(csv_part, arrow.slice(0, half), True), pool.submit(csv_part, arrow.slice(half), False)]
            with replaced(out / "members.csv") as fh:
                for part in parts:
                    fh.write(part.result())
    finally:
        wait([table])  # (the Parquet file finished before the set can end, whatever the CSV met)
    table.result()
    return [out / "members.csv", out / "members.parquet"], []


def write_summary(path, info):
    return write_text(path, json.dumps(info, indent=2, default=_json))


def _json(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def figures(sweep, ok, best, out, conditions=()):
    """Heat maps of a 2-D grid, metric curves of a 1-D grid, histograms otherwise (Monte Carlo)."""
    import matplotlib.pyplot as plt

    from ..analysis import plots  # noqa: F401  (selects the Agg backend)

    if len(sweep.grid) == 2 and not sweep.random:
        fig = _heat_maps(plt, sweep, ok, best)
        name = "map"
    elif len(sweep.grid) == 1 and not sweep.random:
        fig = _curves(plt, sweep, ok, best)
        name = "curves"
    else:
        fig = _histograms(plt, sweep, ok, conditions)
        name = "histograms"
    path = out / f"{name}.png"
    try:  # (zlib level 1: the PNG is ~20 % larger and written in a third of the time of level 6)
        save_figure(fig, path, "png", compress_level=1)
    finally:
        plt.close(fig)
    return [path]


def _label(name):
    from .space import param

    p = param(name)
    return f"{name} [{p.unit}]" if p.unit else name


def _heat_maps(plt, sweep, ok, best):
    ax_x, ax_y = sweep.grid
    x, y = np.asarray(ax_x.values), np.asarray(ax_y.values)
    fig, axes = plt.subplots(1, len(SUMMARY_METRICS), figsize=(5.5 * len(SUMMARY_METRICS), 4.6))
    extent = [x[0], x[-1], y[0], y[-1]]
    feasible = ok.reshape(sweep.shape).astype(float)
    for ax, (name, label) in zip(axes, SUMMARY_METRICS):
        values = sweep.results[name].reshape(sweep.shape)
        img = ax.imshow(values.T, origin="lower", extent=extent, aspect="auto", interpolation="nearest",
                        cmap="magma_r" if name == "settling_time" else "viridis")
        fig.colorbar(img, ax=ax, label=label)
        contour = 0 < feasible.sum() < feasible.size and min(x.size, y.size) > 1
        if contour:
            ax.contour(x, y, feasible.T, levels=[0.5], colors="tab:red", linewidths=1)
        if best is not None:
            i, j = np.unravel_index(best, sweep.shape)
            ax.plot(x[i], y[j], "r*", ms=14, mec="k", label=f"best: {ax_x.name} = {x[i]:g}, {ax_y.name} = {y[j]:g}")
        ax.set_xlabel(_label(ax_x.name))
        ax.set_ylabel(_label(ax_y.name))
        ax.set_title(label + (" (blank: not settled)" if name == "settling_time" else ""))
    _legend(axes[0], fontsize=7, loc="upper left")  # (the best member's star: none when no member meets the spec)
    met = int(np.count_nonzero(ok))
    fig.suptitle(f"{sweep.scenario.name}: " + ("red contour = edge of the members meeting the spec" if contour
                                               else _meeting(met, ok.size)))
    fig.tight_layout()
    return fig


def _curves(plt, sweep, ok, best):
    (axis,) = sweep.grid
    x = np.asarray(axis.values)
    fig, axes = plt.subplots(len(SUMMARY_METRICS), 1, sharex=True, figsize=(7, 8))
    for ax, (name, label) in zip(axes, SUMMARY_METRICS):
        values = sweep.results[name]
        ax.plot(x, values, "-", lw=1.2)
        if ok.any():
            ax.plot(x[ok], values[ok], "o", ms=3, color="tab:green", label="meets spec")
        if best is not None:
            ax.plot(x[best], values[best], "r*", ms=12, mec="k", label="best")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    _legend(axes[0], fontsize=8)
    axes[0].set_title(f"{sweep.scenario.name}: {_meeting(int(np.count_nonzero(ok)), ok.size)}", fontsize=9)
    axes[-1].set_xlabel(_label(axis.name))
    fig.tight_layout()
    return fig


def _legend(ax, **kwargs):
    """A legend of ``ax``'s labelled artists, none when it has none (matplotlib warns on an empty one)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kwargs)


def _meeting(met, size):
    """'no member meets the spec', 'every member …', 'k of n members …'."""
    if met == 0:
        return "no member meets the spec"
    if met == size:
        return "every member meets the spec"
    return f"{met} of {size} members meet the spec"


def _histograms(plt, sweep, ok, conditions):
    fig, axes = plt.subplots(1, len(SUMMARY_METRICS), figsize=(5.5 * len(SUMMARY_METRICS), 4.2))
    limits = {name: value for name, _, value in conditions}
    for ax, (name, label) in zip(axes, SUMMARY_METRICS):
        values = sweep.results[name]
        finite = values[np.isfinite(values)]
        if finite.size:  # (counted by numpy, drawn as one filled outline: 60 bars were 60 artists to draw)
            counts, edges = np.histogram(finite, bins=min(60, max(10, finite.size // 50)))
            ax.stairs(counts, edges, fill=True, color="tab:blue", alpha=0.8)
        if name in limits:
            ax.axvline(limits[name], color="tab:red", lw=1.2, label=f"spec {limits[name]:g}")
            ax.legend(fontsize=8)
        missing = values.size - finite.size
        ax.set_xlabel(label)
        ax.set_ylabel("members")
        ax.set_title(f"{label}" + (f" ({missing} without a value)" if missing else ""))
        ax.grid(alpha=0.3)
    fig.suptitle(f"{sweep.scenario.name}: {sweep.size} members, {100 * ok.mean():.1f} % meet the spec")
    # (fixed margins, not tight_layout, whose extra drawing pass of six axes is a third of the
    # figure's time; the labels are one line each and fit these margins)
    fig.subplots_adjust(left=0.035, right=0.995, bottom=0.13, top=0.84, wspace=0.28)
    return fig
