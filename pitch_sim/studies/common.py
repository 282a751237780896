"""Shared pieces of the studies: the result record, tables, figures, progress, the study plant.

Every number a study shows in a table is kept in its ``Table.rows`` (raw values) and so
lands in metrics.json next to the formatted cell in report.md.
"""

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from ..core.model import PitchPlant

#: The study's airframe: I = 1 kg·m², k = 2 N·m/rad (c varies), step U0 = 1 N·m at t = 2 s.
INERTIA = 1.0
STIFFNESS = 2.0
STEP_MOMENT = 1.0
STEP_TIME = 2.0
STUDY_DT = 0.001
STUDY_DURATION = 6.0
#: The study's damping values [N·m·s/rad] (its figure 4 uses 0.2, 4, 10; §3 lists 0.5–2).
STUDY_DAMPINGS = (0.2, 0.5, 1.0, 1.5, 2.0, 4.0, 10.0)


def study_plant(damping):
    """PitchPlant(I = 1, c = damping, k = 2)."""
    return PitchPlant(INERTIA, damping, STIFFNESS)


def critical_damping():
    """c_crit = 2 √(I k) of the study airframe [N·m·s/rad]."""
    return study_plant(0.0).critical_damping


def damping_set():
    """The study's c values plus c_crit, sorted: [(label, c)]."""
    values = sorted(set(STUDY_DAMPINGS) | {critical_damping()})
    return [(f"c = {c:g}" if c != critical_damping() else f"c = c_crit = {c:.4g}", c) for c in values]


@dataclass
class Table:
    """A report table: caption, columns [(heading, format)], rows of raw values."""

    caption: str
    columns: list
    rows: list

    def cells(self):
        """Formatted rows (strings)."""
        return [[fmt_cell(v, f) for v, (_, f) in zip(row, self.columns)] for row in self.rows]

    def markdown(self):
        """GitHub-flavoured markdown table."""
        def esc(text):
            return text.replace("|", "\\|")
        head = [esc(h) for h, _ in self.columns]
        lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
        lines += ["| " + " | ".join(esc(c) for c in r) + " |" for r in self.cells()]
        return "\n".join(lines)

    def text(self):
        """Plain aligned text for the terminal."""
        rows = [[h for h, _ in self.columns]] + self.cells()
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        return "\n".join("  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows)

    def as_dict(self):
        """JSON form: caption, headings and the raw values."""
        return {"caption": self.caption, "columns": [h for h, _ in self.columns],
                "rows": [[json_value(v) for v in row] for row in self.rows]}


def fmt_cell(value, fmt):
    """Format one cell: None/NaN → 'n/a', bools → yes/no, strings as they are; ``fmt`` is a
    format string or a callable(value) -> str."""
    if callable(fmt):
        return fmt(value)
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, str):
        return value
    if isinstance(value, float) and math.isinf(value):
        return "∞"
    text = fmt.format(value)
    if text.startswith("-") and not any(ch in "123456789" for ch in text.split("e")[0]):
        text = text[1:]
    return text


def json_value(value):
    """Plain JSON-able value (NaN/inf → None, numpy scalars → Python)."""
    if isinstance(value, dict):
        return {k: json_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_value(v) for v in value]
    if isinstance(value, np.ndarray):
        return [json_value(v) for v in value.tolist()]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


def settling_cell(value):
    """Cell for {"settled", "settling_time", "needed", "window"}: the time, or 'not settled
    within W s (needs X s)'."""
    if value["settled"]:
        return f"{value['settling_time']:.3f}"
    return f"not settled within {value['window']:g} s (needs {value['needed']:.2f} s)"


def none_if_nan(value):
    """float(value), or None for NaN."""
    value = float(value)
    return None if math.isnan(value) else value


@dataclass
class Discrepancy:
    """A statement of the study that the numbers contradict."""

    claim: str
    finding: str
    value: float
    unit: str = ""

    def as_dict(self):
        return {"claim": self.claim, "finding": self.finding, "value": json_value(self.value),
                "unit": self.unit}


@dataclass
class StudyResult:
    """What one study produced; ``figures`` are file names (PNG) relative to the output folder."""

    name: str
    title: str
    reading: list
    figures: list = field(default_factory=list)
    tables: list = field(default_factory=list)
    metrics: dict = field(default_factory=dict)
    parameters: dict = field(default_factory=dict)
    discrepancies: list = field(default_factory=list)
    printed: list = field(default_factory=list)
    seconds: float = 0.0

    def as_dict(self):
        return {"title": self.title, "reading": self.reading, "figures": self.figures,
                "parameters": json_value(self.parameters), "metrics": json_value(self.metrics),
                "tables": [t.as_dict() for t in self.tables],
                "discrepancies": [d.as_dict() for d in self.discrepancies],
                "seconds": self.seconds}


def save_figure(fig, out_dir, name):
    """Write out_dir/name.png and .svg; return 'name.png'."""
    from ..analysis import plots

    plots.save(fig, out_dir / name, formats=("png", "svg"))
    return f"{name}.png"


class Progress:
    """``progress(done, total)`` callback printing to stderr once a job runs > ``after`` s."""

    def __init__(self, label, after=1.0, stream=None):
        self.label = label
        self.after = after
        self.stream = stream or sys.stderr
        self.start = time.monotonic()
        self.last = -math.inf
        self.shown = False

    def __call__(self, done, total):
        now = time.monotonic()
        if now - self.start < self.after and not self.shown:
            return
        if done < total and now - self.last < 0.5:
            return
        self.last = now
        self.shown = True
        end = "\n" if done >= total else "\r"
        self.stream.write(f"  {self.label}: {done}/{total} ({100.0 * done / total:.0f} %, "
                          f"{now - self.start:.1f} s){end}")
        self.stream.flush()


def theoretical_overshoot(zeta):
    """100·exp(−ζπ/√(1−ζ²)) [%] for 0 ≤ ζ < 1, 0 for ζ ≥ 1 (second order, no zero, from rest)."""
    zeta = np.asarray(zeta, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        os_ = 100.0 * np.exp(-zeta * math.pi / np.sqrt(1.0 - zeta ** 2))
    return np.where(zeta < 1.0, os_, 0.0)


def theoretical_peak_time(plant):
    """π / ω_d [s] for an underdamped plant, else None."""
    wd = plant.damped_frequency
    return math.pi / wd if wd > 0 else None


def exact_step_metrics(plant, moment=STEP_MOMENT, duration=200.0, dt=1e-3, **options):
    """Step metrics of the closed-form step response from rest (t_step = 0) on a fine grid."""
    from ..response.metrics import step_metrics

    t = np.arange(int(round(duration / dt)) + 1) * dt
    theta, _ = plant.step_response(t, moment, 0.0)
    return step_metrics(t, theta, 0.0, final_value=plant.steady_state(moment), **options)
