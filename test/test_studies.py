"""pitch-sim study: the numbers of the reproduced study, the report and its figure files.

The studies run once per module in quick mode (reduced grids, coarser steps where the
study allows it); every assertion below holds on what is run."""

import json
import math
import re

import numpy as np
import pytest

from pitch_sim import cli
from pitch_sim.core.model import PitchPlant
from pitch_sim.studies import STUDIES, gains


@pytest.fixture(scope="module")
def study(quick_study):
    return quick_study


@pytest.mark.long(20)
def test_every_study_ran_in_order(study):
    _, results, data = study
    assert list(results) == list(STUDIES) == list(data["studies"])


def test_convergence_slope_is_four(study):
    m = study[1]["convergence"].metrics
    assert m["slope"] == pytest.approx(4.0, abs=0.15)
    # each halving of Δt divides the error by about 2⁴
    assert np.all(np.abs(m["local_order"][2:] - 4.0) < 0.2)


def test_timestep_stability_limits(study):
    m = study[1]["timestep"].metrics
    assert m["max_stable_dt"]["c=10"] == pytest.approx(0.284335, abs=1e-5)
    assert m["max_stable_dt"]["c=0.5"] == pytest.approx(2.0876, abs=1e-3)
    assert m["stiff_dt_0.3_stable"] is False and m["stiff_dt_0.3_radius"] > 1.2
    assert m["check_max_error"] < 1e-8


def test_damping_table_matches_theory(study):
    cases = study[1]["damping"].metrics["cases"]
    assert len(cases) == 8
    under = [c for c in cases.values() if c["damping_ratio"] < 1]
    assert len(under) == 5
    for c in under:
        assert c["overshoot"] == pytest.approx(c["overshoot_theory"], rel=0.005)
        assert c["peak_time"] == pytest.approx(c["peak_time_theory"], rel=0.005)
        assert c["settling_time"] == pytest.approx(c["settling_time_theory"], rel=0.01)
    for c in cases.values():
        assert c["theta_end_long"] == pytest.approx(0.5, abs=2e-3)
        if c["damping_ratio"] >= 1:
            assert c["overshoot"] < 1e-6 and c["peak_time"] is None
    by_c = {c["damping"]: c for c in cases.values()}
    assert by_c[4.0]["regime"] == "overdamped" and by_c[4.0]["damping_ratio"] == pytest.approx(math.sqrt(2))
    assert by_c[2 * math.sqrt(2)]["regime"] == "critically damped"
    # past critical, more damping is slower
    assert by_c[2 * math.sqrt(2)]["settling_time"] < by_c[4.0]["settling_time"] < by_c[10.0]["settling_time"]
    # c = 0.2 cannot settle in the study's 6 s window; it needs ≈ 38 s
    assert by_c[0.2]["settled_within_6s"] is False
    assert by_c[0.2]["settling_time"] == pytest.approx(38.2, abs=0.2)


def test_phase_crossings_follow_regime(study):
    for c in study[1]["phase"].metrics["cases"].values():
        assert (c["step_crossings"] > 0) == (c["damping_ratio"] < 1)
        assert c["step_distance_end"] < c["step_distance_6s"]


def test_step_vs_pd_closed_loop(study):
    cases = study[1]["step-vs-pd"].metrics["cases"]
    pd = cases["PD rejecting step"]
    assert pd["theory"]["zeta"] == pytest.approx(1.5 / (2 * math.sqrt(6)))
    assert pd["theory"]["natural_frequency"] == pytest.approx(math.sqrt(6))
    assert pd["steady_state_error"] == pytest.approx(-1 / 6, abs=1e-6)
    assert pd["overshoot"] == pytest.approx(pd["theory"]["overshoot"], rel=0.005)
    assert cases["PD tracking θ_ref"]["steady_state_error"] == pytest.approx(0.2 * 2 / 6, abs=1e-6)
    assert abs(cases["PD tracking θ_ref + feed-forward"]["steady_state_error"]) < 1e-9
    assert cases["open-loop step"]["theta_final"] == pytest.approx(0.5, abs=1e-3)
    # the sampled PD's excess overshoot over the continuous formula is O(Δt): it halves with Δt
    s = study[1]["step-vs-pd"].metrics["sampled_data"]
    excess, excess_half = s["overshoot"] - s["overshoot_theory"], s["overshoot_half_dt"] - s["overshoot_theory"]
    assert excess > 0 and excess / excess_half == pytest.approx(2.0, rel=0.05)


def test_best_gain_pair_matches_brute_force(study):
    m = study[1]["gains"].metrics
    best = m["best"]
    brute = gains.evaluate_pair(best["kp"], best["kd"], m["dt"])
    assert brute["overshoot"] <= gains.OVERSHOOT_LIMIT
    assert brute["settling_time"] == pytest.approx(best["settling_time"], abs=1e-9)
    assert brute["overshoot"] == pytest.approx(best["overshoot"], abs=1e-9)
    # every grid point with a shorter settling time overshoots more than the limit
    kps, kds = m["kp"], m["kd"]
    faster = 0
    for kp in kps[-3:]:
        for kd in kds:
            point = gains.evaluate_pair(float(kp), float(kd), m["dt"])
            if point["settling_time"] is not None and point["settling_time"] < best["settling_time"] - 1e-12:
                faster += 1
                assert point["overshoot"] > gains.OVERSHOOT_LIMIT
    assert best["zeta_cl"] < 1


def test_regimes_are_right(study):
    m = study[1]["regimes"].metrics
    assert m["regime_mismatches"] == 0
    assert m["max_overshoot_rel_error"] < 0.005
    assert m["counts"]["underdamped"] + m["counts"]["overdamped"] + m["counts"]["critical"] == m["grid"] ** 2
    assert 0.75 < m["zeta_fastest"] < 0.81
    assert m["ts_wn_critical"] == pytest.approx(5.834, abs=0.01)
    assert PitchPlant(1, 4, 2).regime() == "overdamped"
    assert PitchPlant(1, 2 * math.sqrt(2), 2).regime() == "critically damped"


def test_control_rate_limit_is_the_exact_map_and_the_engine_agrees(study):
    """The stability limit of the sampled PD loop (exact map) and the engine beside it."""
    from pitch_sim.core import closed_loop

    m = study[1]["control-rate"].metrics
    limit = m["stability_limit_m"]
    assert limit == 778  # study PD loop at Δt = 1 ms: ρ(M) crosses 1 between m = 777 and 778
    rho = [closed_loop.spectral_radius(1.0, 0.5, 2.0, 0.001, 4.0, 1.0, control_period=k) for k in (limit - 1, limit)]
    assert rho[0] < 1.0 <= rho[1]
    cases = {c["m"]: c for c in m["cases"]}
    assert cases[1]["overshoot"] == pytest.approx(36.45, abs=0.01)  # the 1 kHz loop
    assert cases[1]["zeta_eq"] == pytest.approx(0.306, abs=1e-3)  # ζ_cl of the continuous loop
    assert cases[10]["overshoot"] > cases[1]["overshoot"] and cases[100]["overshoot"] > cases[10]["overshoot"]


def test_noise_monte_carlo_agrees_with_the_lyapunov_prediction(study):
    """The noise study's independent members against the discrete Lyapunov prediction: within 3
    of their standard errors, which are a few percent of the value (quick mode: 5 members)."""
    m = study[1]["noise"].metrics
    assert m["checks"].keys() == {"gyro noise only", "every noise of pd_noisy"}
    for label, outputs in m["checks"].items():
        for name, c in outputs.items():
            assert abs(c["z"]) < 3 and 0 < c["standard_error"] < 0.1 * c["predicted_std"], (label, name, c)
    assert study[1]["noise"].parameters["members"] == 5


def test_report_figures_exist_and_are_not_empty(study):
    out, results, _ = study
    text = (out / "report.md").read_text()
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    expected = [f for r in results.values() for f in r.figures]
    assert figures == expected and len(figures) >= 8
    for name in figures:
        for ext in ("png", "svg"):
            path = out / name.replace(".png", f".{ext}")
            assert path.stat().st_size > 5000, path
    assert (out / "convergence.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e[-+]\d+)?")


def numbers_of(value):
    """Every number in a JSON value (nested dicts/lists)."""
    if isinstance(value, dict):
        return [x for v in value.values() for x in numbers_of(v)]
    if isinstance(value, list):
        return [x for v in value for x in numbers_of(v)]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return [float(value)]
    return []


def shown_matches(text, values):
    """True if the printed number ``text`` is one of ``values`` rounded as printed."""
    mantissa, _, exponent = text.partition("e")
    digits = len(mantissa.split(".")[1]) if "." in mantissa else 0
    half_unit = 0.51 * 10.0 ** (-digits) * (10.0 ** int(exponent) if exponent else 1.0)
    return any(abs(v - float(text)) <= half_unit + 1e-12 for v in values)


def test_metrics_json_holds_every_table_number(study):
    out, results, data = study
    text = (out / "report.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith("| ") and not line.startswith("| ---")]
    cells_in_report = {c.strip() for line in rows for c in re.split(r"(?<!\\)\|", line)[1:-1]}
    checked = 0
    for name, result in results.items():
        stored = data["studies"][name]["tables"]
        assert len(stored) == len(result.tables)
        for table, table_json in zip(result.tables, stored):
            for json_row, cells in zip(table_json["rows"], table.cells()):
                for value, cell in zip(json_row, cells):
                    assert cell.replace("|", "\\|") in cells_in_report, (name, cell)
                    if isinstance(value, str):
                        assert value == cell
                        continue
                    for number in NUMBER.findall(cell):
                        assert shown_matches(number, numbers_of(value)), (name, cell, value)
                        checked += 1
    assert checked > 150
    assert f"{data['studies']['convergence']['metrics']['slope']:.3f}" in text


def test_discrepancies_listed_with_numbers(study):
    out, _, data = study
    text = (out / "report.md").read_text()
    found = data["discrepancies"]
    claims = " ".join(d["claim"] for d in found)
    for phrase in ("c = 4 is the critically damped", "overdamped system", "steady", "faster stabilization",
                   "critical damping is the balance point"):
        assert phrase in claims or phrase in " ".join(d["finding"] for d in found), phrase
    assert len(found) >= 8
    for d in found:
        assert d["value"] is not None and d["claim"] in text
    c4 = next(d for d in found if "c = 4 is the critically" in d["claim"])
    assert c4["value"] == pytest.approx(math.sqrt(2))


def test_cli_runs_one_study(tmp_path, capsys):
    assert cli.main(["study", "convergence", "--out", str(tmp_path), "--quick"]) == 0
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert list(data["studies"]) == ["convergence"]
    assert "convergence slope" in capsys.readouterr().out


def test_cli_rejects_unknown_study(tmp_path, capsys):
    assert cli.main(["study", "nonsense", "--out", str(tmp_path)]) == 2
    assert "study='nonsense'" in capsys.readouterr().err


def test_via_ros_metrics_equal_offline(tmp_path):
    """One short PD scenario through plant + controller processes equals the offline run."""
    pytest.importorskip("rclpy")
    from dataclasses import replace

    from conftest import DOMAIN_ID

    from pitch_sim.studies import step_vs_pd, via_ros

    label, scenario = step_vs_pd.scenarios()[1]
    short = replace(scenario, duration=2.5)
    path = tmp_path / "pd_short.yaml"
    path.write_text(short.to_yaml())
    row = via_ros.compare_one(label, path, short, domain_id=DOMAIN_ID)
    assert row["samples"] == row["expected_samples"] == 2501
    assert row["max_theta_difference"] == 0.0 and row["max_q_difference"] == 0.0
    assert row["max_metric_difference"] <= via_ros.TOLERANCE and row["equal"]
    assert row["metrics_ros"]["overshoot"] == row["metrics_offline"]["overshoot"]


def test_noise_reading_follows_its_own_table(study):
    """Every statement of the noise study's reading is the grid's: the RMS command falls with Kd at
    Kp = 8 and 16, grows at Kp = 1, is least inside at Kp = 2 and 4 (the Kd·σ_q gust-rate term
    against the damped Kp·σ_θ one; the sensor's noise a few percent of it), and no cell is
    called unstable when every one is stable (the earlier text said the opposite of both)."""
    from pitch_sim.studies.noise import grid_reading

    result = study[1]["noise"]
    m, text = result.metrics, result.reading[1]
    command = np.array(m["command_rms"])
    assert np.all(np.isfinite(command)) and np.all(np.array(m["loop_spectral_radius"]) < 1)
    for j, kp in enumerate(m["kp"]):
        steps = np.diff(command[:, j])
        kind = "grows with Kd" if np.all(steps > 0) else "falls with Kd" if np.all(steps < 0) else "falls, then grows"
        assert f"Kp = {kp:g} (" in text.split(kind, 1)[1].split(";")[0], (kp, kind, text)
    assert "falls with Kd at Kp = 8 (0.454 → 0.268 N·m) and Kp = 16" in text
    assert "Every cell of the grid is stable" in text and "unstable" not in text.lower()
    assert "grows with Kd at Kp = 1 (" in text and np.max(m["command_sensor_share"]) < 0.1
    unstable = np.array(m["command_rms"])
    unstable[0, -1] = np.nan
    assert grid_reading(m["kp"], m["kd"], np.array(m["theta_rms"]), np.array(m["q_rms"]), unstable,
                        np.array(m["command_sensor_share"]), np.array(m["loop_spectral_radius"])).endswith(
        "Unstable with the delays and lag on (n/a in the table): (Kp = 16, Kd = 0.25).")
