"""Viewer layouts for a pitch loop: Foxglove (built with foxglove-sdk's layout model) and
PlotJuggler, for the loop of any namespace (ROS-free).

Panels: θ (measured on pitch/state, true on pitch/truth when the sensor model is on) with
θ_ref (pitch/reference); q; the commanded (pitch/moment) and applied (the state's effort)
moment; the phase portrait θ–q as an XY plot; the plant's /diagnostics and the loop's announced
parameters (pitch/parameters). The shipped files ``layouts/pitch_sim.foxglove.json`` and
``layouts/pitch_sim.plotjuggler.xml`` are these for the root namespace (``pitch-sim layouts``
writes them for another), and open a pitch_sim MCAP log as it is, or a live_view connection.
"""

from xml.sax.saxutils import quoteattr

#: (panel title, [(series label, message path)]) of the time plots; paths in Foxglove's syntax.
PLOTS = (
    ("θ and θ_ref [rad]", [("θ (pitch/state)", "pitch/state.position[0]"), ("θ true (pitch/truth)", "pitch/truth.position[0]"),
                           ("θ_ref", "pitch/reference.data")]),
    ("q [rad/s]", [("q (pitch/state)", "pitch/state.velocity[0]"), ("q true (pitch/truth)", "pitch/truth.velocity[0]")]),
    ("moment [N·m]", [("commanded (pitch/moment)", "pitch/moment.data"), ("applied (effort)", "pitch/state.effort[0]")]),
)
PHASE = ("phase portrait θ–q", "pitch/state.position[0]", "pitch/state.velocity[0]")


def _topic(namespace, relative):
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{relative}"


def paths(namespace="/"):
    """Every message path the layouts plot (Foxglove syntax, absolute topics)."""
    out = [_topic(namespace, p) for _, series in PLOTS for _, p in series]
    return out + [_topic(namespace, PHASE[1]), _topic(namespace, PHASE[2])]


def foxglove_layout(namespace="/"):
    """The Foxglove layout (JSON text) for the loop of ``namespace``."""
    import foxglove.layouts as fl

    def plot(title, series):
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=_topic(namespace, p), label=label, enabled=True, timestamp_method="receiveTime")
                   for label, p in series], show_legend=True, x_axis_val="timestamp"))

    title, x, y = PHASE
    phase = fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=_topic(namespace, y), x_value_path=_topic(namespace, x), label="q against θ",
                             enabled=True, timestamp_method="receiveTime")],
        x_axis_val="custom", x_axis_path=fl.PlotXAxisPath(value=_topic(namespace, x), enabled=True),
        x_axis_label="θ [rad]", y_axis_label="q [rad/s]", show_legend=False))
    plots = fl.SplitContainer(direction="column", items=[fl.SplitItem(proportion=1, content=plot(t, s))
                                                         for t, s in PLOTS])
    side = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=2, content=phase),
        fl.SplitItem(proportion=1, content=fl.DiagnosticsSummaryPanel(
            title="diagnostics", config=fl.DiagnosticsSummaryConfig(topic_to_render="/diagnostics"))),
        fl.SplitItem(proportion=1, content=fl.RawMessagesPanel(
            title="parameters", config=fl.RawMessagesConfig(topic_path=_topic(namespace, "pitch/parameters")))),
    ])
    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=plots), fl.SplitItem(proportion=2, content=side)]))
    return layout.to_json() + "\n"


def _plotjuggler_curve(path):
    """PlotJuggler's name of a Foxglove-style path: /pitch/state.position[0] ->
    /pitch/state/pitch/position (its ROS 2 parser names a JointState's fields by joint)."""
    topic, field = path.split(".", 1)
    if "[0]" in field:
        return f"{topic}/pitch/{field.split('[', 1)[0]}"
    return f"{topic}/{field}"


def plotjuggler_layout(namespace="/"):
    """The PlotJuggler layout (XML text) for the loop of ``namespace``."""
    colors = ("#1f77b4", "#d62728", "#2ca02c")
    areas = []
    for title, series in PLOTS:
        curves = "".join(f'\n       <curve name={quoteattr(_plotjuggler_curve(_topic(namespace, p)))} color="{colors[i]}"/>'
                         for i, (_, p) in enumerate(series))
        areas.append(f'     <DockArea name={quoteattr(title)}>\n      <plot mode="TimeSeries" style="Lines">'
                     f'\n       <range left="0" right="1" top="1" bottom="-1"/>\n       <limitY/>{curves}'
                     '\n      </plot>\n     </DockArea>')
    title, x, y = PHASE
    cx, cy = _plotjuggler_curve(_topic(namespace, x)), _plotjuggler_curve(_topic(namespace, y))
    areas.append(f'     <DockArea name={quoteattr(title)}>\n      <plot mode="XYPlot" style="Lines">'
                 '\n       <range left="-1" right="1" top="1" bottom="-1"/>\n       <limitY/>'
                 f'\n       <curve name={quoteattr(cy + "[" + cx + "]")} curve_x={quoteattr(cx)} curve_y={quoteattr(cy)} '
                 'color="#9467bd"/>\n      </plot>\n     </DockArea>')
    sizes = ";".join(["0.25"] * len(areas))
    body = "\n".join(areas)
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<root>\n <tabbed_widget name="Main Window" parent="main_window">'
            f'\n  <Tab tab_name="pitch_sim" containers="1">\n   <Container>\n    <DockSplitter orientation="-" '
            f'sizes="{sizes}" count="{len(areas)}">\n{body}\n    </DockSplitter>\n   </Container>\n  </Tab>'
            '\n  <currentTabIndex index="0"/>\n </tabbed_widget>\n <use_relative_time_offset enabled="1"/>'
            '\n <Plugins>\n  <plugin ID="DataLoad MCAP"/>\n  <plugin ID="ROS2 Topic Subscriber"/>\n </Plugins>'
            '\n</root>\n')
