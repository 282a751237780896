"""The shipped viewer layouts (issue 20): what ``pitch-sim layouts`` generates, for any namespace,
and every series they plot is a numeric field of a pitch_sim log (pd_noisy: the measured and the
true state, the commanded and the applied moment), so every panel opens populated."""

import json
import re
import subprocess
import sys
import xml.dom.minidom
from pathlib import Path

import numpy as np
import pytest

from pitch_sim.analysis.layouts import foxglove_layout, paths, plotjuggler_layout

ROOT = Path(__file__).resolve().parent.parent
pytest.importorskip("foxglove")


def test_the_shipped_layouts_are_the_generated_ones():
    assert (ROOT / "layouts" / "pitch_sim.foxglove.json").read_text() == foxglove_layout()
    assert (ROOT / "layouts" / "pitch_sim.plotjuggler.xml").read_text() == plotjuggler_layout()


def test_layouts_for_a_namespace(tmp_path):
    out = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "layouts", "--namespace", "uav2", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    layout = json.loads((tmp_path / "pitch_sim.foxglove.json").read_text())
    text = json.dumps(layout)
    assert "/uav2/pitch/state.position[0]" in text and '"/pitch/state' not in text
    assert layout["version"] == 1 and layout["content"]["type"] == "split"
    dom = xml.dom.minidom.parse(str(tmp_path / "pitch_sim.plotjuggler.xml"))
    curves = [c.getAttribute("name") for c in dom.getElementsByTagName("curve")]
    assert "/uav2/pitch/state/pitch/position" in curves and "/uav2/pitch/moment/data" in curves
    xy = [c for c in dom.getElementsByTagName("curve") if c.getAttribute("curve_x")]
    assert xy and xy[0].getAttribute("curve_x") == "/uav2/pitch/state/pitch/position"


@pytest.mark.parametrize("namespace", ["!!", "1a", "a//b", "/uav 1"])
def test_a_namespace_that_is_no_ros_name_is_refused(namespace, tmp_path, capsys):
    """layouts --namespace '!!' wrote layouts for topics no node can have (issue 17 audit, lesser gaps)."""
    from pitch_sim.cli import main

    assert main(["layouts", "--namespace", namespace, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"--namespace={namespace!r} is invalid: is no ROS namespace" in err, err
    assert not list(tmp_path.iterdir())


def test_every_plotted_series_is_a_field_of_a_pitch_sim_log(tmp_path_factory):
    """The layouts' message paths resolved in the log of ``pitch-sim run pd_noisy --composed`` (the
    session's, conftest.recorded_run): each field numeric and finite in every state."""
    from conftest import recorded_run
    log = recorded_run(tmp_path_factory, "pd_noisy").log
    from pitch_sim.logs.reader import read_log
    recorded = read_log(log)
    layout = json.loads(foxglove_layout())
    used = set(re.findall(r'"(?:value|topicPath)":"([^"]+)"', json.dumps(layout, separators=(",", ":"))))
    assert set(paths()) <= used
    for path in paths():
        topic, field = path.split(".", 1)
        if topic == "/pitch/reference":
            continue  # (θ_ref: populated when a reference is published; none in this scenario)
        name = field.split("[", 1)[0]
        values = np.asarray(recorded.columns(topic)[name], float)
        assert values.size >= 6000 and np.all(np.isfinite(values)), path
    assert recorded.channel("/diagnostics") is not None and recorded.channel("/pitch/parameters") is not None
