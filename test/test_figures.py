"""Figures of responses whose metrics do not all apply (issue 17): a response that ends
before the step, holds fewer than 3 samples after it or none at all is drawn without the
band, peak and settling marks, never a traceback (analysis.plots)."""

import numpy as np
import pytest

from pitch_sim.analysis import plots
from pitch_sim.cli import main


@pytest.mark.parametrize("argv", [
    ["pd", "--duration", "1"],  # ends before the step at 2 s
    ["pd", "--input-time", "1e9"],
    ["pd", "--duration", "1e-300"],
    ["pd", "--duration", "2.001"],  # fewer than 3 samples after the step
])
def test_a_response_without_a_post_step_window_is_drawn(argv, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["simulate", *argv, "--out", str(out)]) == 0, capsys.readouterr().err
    assert "Traceback" not in capsys.readouterr().err
    assert (out / "response.png").stat().st_size > 0 and (out / "phase.png").stat().st_size > 0


def test_metrics_that_do_not_apply_and_no_samples_are_not_marked(tmp_path):
    metrics = dict(y_final=0.2, step_size=0.2, step=False, peak=None, peak_time=None, settling_time=None,
                   final_value_source="model", not_applicable="the data end before the step")
    t = np.linspace(0.0, 1.0, 11)
    fig = plots.response_figure(t, 0 * t, 0 * t, 0 * t, metrics, t_step=2.0)
    assert [line.get_label() for line in fig.axes[0].get_lines()] == ["θ", "θ_final (model)"]
    plots.save(fig, tmp_path / "r")
    fig = plots.response_figure(t[:0], t[:0], t[:0], t[:0], dict(metrics, y_final=float("nan")), t_step=0.0)
    plots.save(fig, tmp_path / "empty")
    plots.save(plots.phase_figure({"none": (t[:0], t[:0])}), tmp_path / "phase")
    assert (tmp_path / "r.png").exists() and (tmp_path / "empty.png").exists() and (tmp_path / "phase.png").exists()
