"""Plain-text tables of metrics for terminals and reports."""

import math

#: (key, heading, format) for the standard metrics table.
COLUMNS = (
    ("y_final", "θ_final [rad]", "{:.6g}"),
    ("steady_state_error", "e_ss [rad]", "{:.4g}"),
    ("overshoot", "OS [%]", "{:.3f}"),
    ("peak_time", "t_peak [s]", "{:.4f}"),
    ("rise_time", "t_rise [s]", "{:.4f}"),
    ("settling_time", "t_settle [s]", "{:.4f}"),
    ("iae", "IAE", "{:.5g}"),
    ("effort_abs", "∫|u|dt", "{:.5g}"),
    ("effort_max", "max|u|", "{:.4g}"),
)


def cell(value, fmt):
    """Format one value; None/NaN become 'n/a', an unsettled settling time 'not settled'."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return fmt.format(value)


def metrics_table(rows, columns=COLUMNS):
    """Text table, one row per (name, metrics mapping) in ``rows`` (a dict)."""
    header = ["case"] + [h for _, h, _ in columns]
    body = []
    for name, m in rows.items():
        line = [str(name)]
        for key, _, fmt in columns:
            value = m.get(key)
            if key == "settling_time" and value is None and m.get("settled") is False:
                line.append("not settled")
            else:
                line.append(cell(value, fmt))
        body.append(line)
    widths = [max(len(r[i]) for r in [header] + body) for i in range(len(header))]

    def fmt_row(r):
        return "  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths)))
    return "\n".join([fmt_row(header), fmt_row(["-" * w for w in widths])] + [fmt_row(r) for r in body])
