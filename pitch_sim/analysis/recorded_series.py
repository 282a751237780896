"""A recorded θ, q, u series for identification, from an MCAP log or a CSV file.

The file's kind is told by its first bytes (the MCAP magic), not its name. A log is read
by ``recorded_run.load_run`` (so a damaged one is salvaged and ``Series.note`` says what it
lost); a CSV must have the header ``CSV_COLUMNS`` (optionally ``CSV_OPTIONAL``) like the
engine's trajectory.csv and analyze's series.csv, and anything else is a LogError naming
the file, the line and the column. The fit uses ``CSV_COLUMNS`` (the true state and the
applied moment); ``Series.note`` names the optional columns the file has and the fit ignores.
"""

import csv
from pathlib import Path

import numpy as np

from ..base.validation import LogError, shown
from ..logs.reader import is_mcap, regular_file
from .identification import Series

#: Columns of a series CSV the fit uses: t, the true state θ, q and the applied moment.
CSV_COLUMNS = ("t", "theta", "q", "moment")
#: Columns a series CSV may have that the fit ignores: analyze's series.csv adds theta_ref; the
#: engine's trajectory.csv with the flight-like models on adds what the controller saw and asked
#: for (``sim.trajectory.Trajectory.columns``), which a least-squares fit must not regress on.
CSV_OPTIONAL = ("theta_ref", "theta_measured", "q_measured", "command")


def read_csv(path):
    """Series from a CSV with columns t, theta, q, moment (see ``CSV_COLUMNS``); a header
    with an unknown, missing or repeated column, a row of another length or a value that is
    not a number is a LogError naming the file, the line and the column."""
    path = Path(path)
    regular_file(path)
    known = CSV_COLUMNS + CSV_OPTIONAL
    rule = f"a series CSV has columns {', '.join(CSV_COLUMNS)}, optionally {', '.join(CSV_OPTIONAL)}"
    values = {c: [] for c in CSV_COLUMNS}
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            header = [h.strip() for h in next(reader, [])]
            if not header:
                raise LogError(f"{path}: empty, no CSV header line ({rule})")
            for name in header:
                if name not in known:
                    raise LogError(f"{path}: line 1: column {name!r} is not known ({rule})")
                if header.count(name) > 1:
                    raise LogError(f"{path}: line 1: column {name!r} appears twice ({rule})")
            missing = [c for c in CSV_COLUMNS if c not in header]
            if missing:
                raise LogError(f"{path}: line 1: no column {missing[0]!r} ({rule})")
            at = [(c, header.index(c)) for c in CSV_COLUMNS]
            for row in reader:
                if not row:
                    continue
                if len(row) != len(header):
                    raise LogError(f"{path}: line {reader.line_num}: {len(row)} values, the header has {len(header)}")
                for name, i in at:
                    try:
                        values[name].append(float(row[i]))
                    except ValueError:
                        raise LogError(f"{path}: line {reader.line_num}, column {name}: {row[i][:40]!r} is not "
                                       "a number") from None
    except UnicodeDecodeError:
        raise LogError(f"{path}: neither an MCAP log nor a CSV (not UTF-8 text)") from None
    except csv.Error as exc:
        raise LogError(f"{path}: line {reader.line_num}: not CSV ({exc})") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot be read ({exc.strerror})") from None
    cols = {c: np.array(v, float) for c, v in values.items()}
    ignored = [c for c in header if c in CSV_OPTIONAL]
    note = (f"fitted on columns {', '.join(CSV_COLUMNS)} (the true state and the applied moment); ignored: "
            f"{', '.join(ignored)}") if ignored else None
    return Series(cols["t"], cols["theta"], cols["q"], cols["moment"], str(path), note)


def read_mcap(path, namespace=None):
    """Series from a recorded MCAP log (via ``recorded_run.load_run``; the loop of ``namespace``
    when it holds several), with the salvage note of
    a damaged or incomplete log."""
    from .recorded_run import NOT_USED, load_run, salvage_note

    run = load_run(path, namespace=namespace)
    notes = [n for n in (salvage_note(run),) if n]
    notes += [n for n in run.notes if NOT_USED in n]  # (recorded_run.bounded: commands not used, said)
    if run.theta_measured is not None:  # errors in the regressors would bias a least-squares fit
        notes.append("fitted on the true state (pitch/truth) and the applied moment the log holds: the sensor's "
                     "noise, bias and delay on pitch/state do not bias the estimate")
    elif run.measured_sensor:
        notes.append(measured_fit_note(run.measured_sensor))
    return Series(np.asarray(run.t, float), np.asarray(run.theta, float), np.asarray(run.q, float),
                  np.asarray(run.moment, float), str(path), "; ".join(notes) or None)


def measured_fit_note(sensor):
    """One line for a fit on the measured state of a log without pitch/truth whose scenario has the
    sensor model on (``sensor`` {name: value}): what biases the estimate and what the intervals hold.
    The fit simulates the model with the recorded (applied, exact) moment against the data, so
    white noise on θ and q is in the outputs only and does not bias it; a bias, its walk and a
    delay are not in its model (q̃ − q is not zero-mean, θ̃ lags θ) and bias it by an amount the
    intervals, which assume white residuals, do not include."""
    on = ", ".join(f"{name}={shown(value)}" for name, value in sensor.items())
    white = [n for n in ("sensor.theta_noise", "sensor.q_noise") if sensor.get(n, 0)]
    biasing = [n for n in ("sensor.q_bias", "sensor.q_bias_walk", "sensor.delay_steps") if sensor.get(n, 0)]
    head = f"fitted on the measured state (the log has no pitch/truth; the scenario's sensor model is on: {on}): "
    if white:
        head += "white noise in θ and q does not bias this output-error fit (the recorded moment is exact); "
    if biasing:
        one = len(biasing) == 1
        return head + (f"{', '.join(biasing)} {'is' if one else 'are'} not in its model and "
                       f"{'biases' if one else 'bias'} the estimate: the intervals below do not include that bias "
                       "(record pitch/truth for an unbiased fit)")
    if sensor.get("sensor.quantization", 0):
        return head + ("the quantization is counted as white noise, true only while θ and q cross many of its "
                       "steps between samples: the intervals below do not include a bias beyond that")
    return head + "the intervals below include it"


def read_series(path, namespace=None):
    """Series from ``path``: an MCAP log (by its magic bytes) via the log reader, else a CSV."""
    return read_mcap(path, namespace) if is_mcap(Path(path)) else read_csv(path)
