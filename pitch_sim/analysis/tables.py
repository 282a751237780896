"""Plain-text tables of metrics for terminals and reports."""

import math

#: (key, heading, format) for the standard metrics table.
COLUMNS = (
    ("y_final", "θ_final [rad]", "{:.5g}"),
    ("final_value_source", "θ_final from", "{}"),
    ("steady_state_error", "e_ss [rad]", "{:.4g}"),
    ("overshoot", "OS [%]", "{:.2f}"),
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


def source_cell(m):
    """'model', 'estimated ±u' or 'last sample' for a metrics mapping's final value."""
    source = m.get("final_value_source")
    if source is None:
        return "n/a"
    if source == "estimated" and m.get("final_value_uncertainty") is not None:
        return f"estimated ±{m['final_value_uncertainty']:.2g}"
    return source.replace("_", " ")


def metrics_table(rows, columns=COLUMNS):
    """Text table, one row per (name, metrics mapping) in ``rows`` (a dict), then one note line per
    row whose θ_final is not the model's (why, and how it was found) or that has no step."""
    header = ["case"] + [h for _, h, _ in columns]
    body, notes = [], []
    for name, m in rows.items():
        line = [str(name)]
        for key, _, fmt in columns:
            value = m.get(key)
            if key == "settling_time" and value is None and m.get("settled") is False and not m.get("not_applicable"):
                line.append("not settled")
            elif key == "final_value_source":
                line.append(source_cell(m))
            else:
                line.append(cell(value, fmt))
        body.append(line)
        if m.get("final_value_source") in ("estimated", "last_sample"):
            notes.append(f"{name}: θ_final {source_cell(m)}: {m.get('final_value_note', '')}")
        if m.get("not_applicable"):
            notes.append(f"{name}: {m['not_applicable']}")
        elif m.get("step") is False:
            notes.append(f"{name}: no step (θ_final = θ at the step): OS, rise n/a; t_peak is the largest "
                         "deviation from θ_final, the band is ±2 % of it")
    widths = [max(len(r[i]) for r in [header] + body) for i in range(len(header))]

    def fmt_row(r):
        return "  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths)))
    return "\n".join([fmt_row(header), fmt_row(["-" * w for w in widths])] + [fmt_row(r) for r in body]
                     + [f"note: {n}" for n in notes])
