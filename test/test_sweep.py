"""pitch-sim sweep: members equal engine.simulate + step_metrics, final values, Dask, CLI."""

import math

import numpy as np
import pytest

from pitch_sim.base.resources import config_path
from pitch_sim.base.validation import ParameterError
from pitch_sim.cli import main
from pitch_sim.core.inputs import Pulse
from pitch_sim.core.scenario import Scenario
from pitch_sim.response.final_value import model_final_value
from pitch_sim.sweep import space
from pitch_sim.sweep.run import member_scenario, run_sweep, simulate_member
from pitch_sim.sweep.spec import best, meets, parse_spec

FIELDS = ("y_initial", "y_final", "step_size", "overshoot", "undershoot", "peak", "peak_time", "rise_time",
          "settling_time", "iae", "ise", "itae", "effort_abs", "effort_sq", "effort_max", "steady_state_error")


def scenario(name, duration):
    s = Scenario.from_yaml(config_path(name))
    s.duration = duration
    return s


def axes(**texts):
    return [space.parse_axis(name, text) for name, text in texts.items()]


def assert_members_equal_simulate(sweep, members):
    for index in members:
        single = simulate_member(sweep, index)
        for key in FIELDS:
            mine, ref = float(sweep.results[key][index]), single[key]
            ref = math.nan if ref is None else float(ref)
            if math.isnan(ref):
                assert math.isnan(mine), (index, key, mine)
            else:
                assert abs(mine - ref) <= 1e-12 * max(1.0, abs(ref)), (index, key, mine, ref)
        assert bool(sweep.results["settled"][index]) == single["settled"], index
        assert single["final_value_source"] == "model" and sweep.results["final_value_source"][index] == "model"


def test_random_members_with_saturation_and_integral_equal_simulate():
    sweep = run_sweep(scenario("pd_track", 4.0), axes(
        inertia="normal:1.0:0.1", damping="uniform:0.2:1.5", stiffness="uniform:1:4", kp="uniform:0:20",
        kd="uniform:0.5:6", ki="0,2.5", moment_limit="uniform:0.3:3", integral_limit="0.4",
        theta_ref="uniform:-0.4:0.4", feedforward_stiffness="1.5", theta0="uniform:-0.1:0.1",
        dt="0.001,0.002"), samples=40, seed=3, block_members=50)
    r = sweep.results
    assert sweep.size == 160 and r["stable"].all()
    scored = r["final_value_source"] == "model"
    saturated = np.isclose(r["effort_max"], sweep.members["moment_limit"], rtol=0, atol=1e-15)
    assert 10 < (saturated & scored).sum() < sweep.size          # the limit binds for part of the members
    assert r["saturated_equilibrium"].any() and (r["final_value_case"] == "integral_clamped").any()
    # no model value (PI whose equilibrium needs more than the limit): reported, not scored
    unknown = ~scored
    assert (r["final_value_case"][unknown] == "saturated_with_integral").all() and np.isnan(r["overshoot"][unknown]).all()
    picks = np.random.default_rng(7).choice(np.flatnonzero(scored), 12, replace=False)
    extra = [int(np.flatnonzero(saturated & scored)[0]), int(np.flatnonzero(r["saturated_equilibrium"])[0]),
             int(np.flatnonzero(r["final_value_case"] == "integral_clamped")[0])]
    assert_members_equal_simulate(sweep, list(picks) + extra)


def test_disturbance_and_open_loop_members_equal_simulate():
    sweep = run_sweep(scenario("pd", 5.0), axes(kp="0:20:6", kd="0.5:8:4", moment_limit="1.2",
                                               magnitude="uniform:0.5:2"), samples=2, seed=1)
    assert sweep.shape == (6, 4, 2)
    assert_members_equal_simulate(sweep, [0, 7, 20, 33, 47])
    open_loop = run_sweep(scenario("step_c0.5", 6.0), axes(damping="0.2:4:5", stiffness="1,3"))
    assert_members_equal_simulate(open_loop, range(open_loop.size))
    assert np.allclose(open_loop.results["y_final"], 1.0 / open_loop.members["stiffness"], rtol=1e-14)


def test_final_values_are_the_core_rule_of_each_member():
    sweep = run_sweep(scenario("pd", 6.0), axes(kp="0,4,12", kd="-3,1,3", ki="0,1.5", moment_limit="0.5,5",
                                               integral_limit="0.3"))
    r = sweep.results
    for index in range(sweep.size):
        found, why = model_final_value(member_scenario(sweep, index))
        if found is None:
            assert r["final_value_source"][index] == "none" and np.isnan(r["y_final"][index]), why
        else:
            assert r["y_final"][index] == pytest.approx(found.value, rel=1e-14, abs=1e-15)
    assert {"linear", "saturated", "unstable"} <= set(r["final_value_case"])


def test_saturated_final_value_is_where_the_loop_ends():
    sweep = run_sweep(scenario("pd", 40.0), axes(moment_limit="0.6", kp="4", kd="3"))
    long = simulate_member(sweep, 0)
    assert sweep.results["saturated_equilibrium"][0]
    assert sweep.results["y_final"][0] == pytest.approx((1.0 - 0.6) / 2.0, rel=1e-14)
    assert long["settled"] and sweep.results["settled"][0]


def test_unstable_members_are_flagged_not_scored():
    sweep = run_sweep(scenario("pd", 12.0), axes(kd="-3,1"))
    r = sweep.results
    assert list(r["stable"]) == [False, True]
    assert r["final_value_case"][0] == "unstable" and np.isnan(r["overshoot"][0])
    ok = meets(r, parse_spec("overshoot<=100"))
    assert list(ok) == [False, True] and best(r, ok) == 1


def test_blocks_and_threads_do_not_change_results():
    s = scenario("pd", 4.0)
    ax = axes(kp="0:20:9", kd="0:6:7", moment_limit="1.5")
    a = run_sweep(s, ax, scheduler="sync", block_members=2048)
    b = run_sweep(s, ax, scheduler="threads", workers=2, block_members=5)
    for key in a.results:
        np.testing.assert_array_equal(a.results[key], b.results[key])


def test_local_dask_distributed_cluster_gives_identical_results():
    from distributed import LocalCluster

    s = scenario("pd", 4.0)
    ax = axes(inertia="normal:1:0.1", kp="uniform:2:12", kd="uniform:0.5:4", moment_limit="1.2")
    local = run_sweep(s, ax, samples=300, seed=5, scheduler="sync")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        remote = run_sweep(s, ax, samples=300, seed=5, scheduler=cluster.scheduler_address, block_members=64)
    for key in local.results:
        np.testing.assert_array_equal(local.results[key], remote.results[key])


def test_axis_forms_and_errors():
    assert space.parse_axis("kp", "0:20:5").values == (0.0, 5.0, 10.0, 15.0, 20.0)
    assert space.parse_axis("kd", "1,2.5").values == (1.0, 2.5)
    assert space.parse_axis("inertia", "normal:1:0.1").distribution == "normal"
    for name, text, rule in (("kp", "0:20", "must be VALUE"), ("kp", "a,b", "must be VALUE"),
                             ("kp", "0:1:0", "COUNT >= 1"), ("dt", "uniform:0.001:0.002", "not a distribution"),
                             ("inertia", "normal:1:-1", "STD >= 0")):
        with pytest.raises(ParameterError, match=rule):
            space.parse_axis(name, text)
    with pytest.raises(ParameterError, match="members fall outside"):
        run_sweep(scenario("pd", 2.0), axes(inertia="normal:0:1"), samples=50)
    with pytest.raises(ParameterError, match="whole number of steps"):
        run_sweep(scenario("pd", 2.0), axes(dt="0.0007"))
    assert parse_spec("overshoot<=5, settling<2") == [("overshoot", "<=", 5.0), ("settling_time", "<", 2.0)]


@pytest.mark.parametrize("name, text", [("moment_limit", "inf:inf:1"), ("integral_limit", "inf:inf:1"),
                                        ("kp", "0:inf:3"), ("kp", "nan:1:2"), ("kp", "1e308:-1e308:3")])
def test_a_range_with_an_end_that_is_not_finite_is_refused_before_numpy_warns(name, text):
    """Found by bench/fuzz_inputs.py: numpy.linspace of inf:inf:1 warned on stderr (a nan axis)
    before the sweep's refusal."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ParameterError, match="a range's ends must be finite"):
            space.parse_axis(name, text)


def test_cli_grid_writes_map_and_best(tmp_path, capsys):
    out = tmp_path / "map"
    assert main(["sweep", "pd", "--kp", "0:20:11", "--kd", "0:10:11", "--moment-limit", "2",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "best (min settling_time): kp=" in text and "re-run as pitch-sim simulate does" in text
    import pyarrow.parquet as pq

    table = pq.read_table(out / "members.parquet")
    assert table.num_rows == 121 and {"kp", "kd", "overshoot", "meets_spec"} <= set(table.column_names)
    assert (out / "map.png").stat().st_size > 10_000 and (out / "members.csv").exists()


def test_a_small_sweep_prints_a_rate_with_a_sensible_unit(tmp_path, capsys):
    """12 members of 6001 states: '72 k traj-steps … = … k traj-steps/s', not '0.1 M … = 0 M traj-steps/s'."""
    import re

    from pitch_sim.commands.sweep import scaled

    assert [scaled(v) for v in (72_012, 38_312.4, 223.4e6, 1.5e9, 12.0)] == ["72 k", "38.3 k", "223 M", "1.5 G", "12"]
    assert main(["sweep", "pd", "--kp", "1:12:12", "--no-plots", "--scheduler", "sync", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert re.search(r"^72 k traj-steps with metrics in \S+ s = \d[\d.]* [kM]? ?traj-steps/s \(sync\)$", text, re.M), text
    assert " 0 M traj-steps/s" not in text


def test_cli_monte_carlo_writes_histograms(tmp_path, capsys):
    out = tmp_path / "mc"
    assert main(["sweep", "pd", "--inertia", "normal:1.0:0.1", "--damping", "uniform:0.3:0.7",
                 "--stiffness", "normal:2:0.2", "--moment-limit", "2", "--samples", "400", "--seed", "1",
                 "--spec", "overshoot<=40,settling<=3", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "400 members" in text and "meet the spec" in text
    assert (out / "histograms.png").exists()


@pytest.mark.parametrize("scenario, axes", [
    ("pd", [("inertia", "normal:1:0.3"), ("damping", "uniform:0.1:0.9"), ("moment_limit", "uniform:0.2:3")]),
    ("pd", [("kd", "0:3:7"), ("dt", "0.001,0.0008,0.0012")]),
    ("step_c1", [("stiffness", "1:4:5"), ("magnitude", "-1,0,2")]),
])
def test_window_samples_in_pairs_give_the_numbers_of_one_at_a_time(scenario, axes, monkeypatch):
    """sample_pair's two window samples in one pass equal the kernel's sample-by-sample passes to
    the bit: saturation, level crossings, odd and even window starts, a last chunk smaller than
    MEMBERS, the open loop."""
    from pitch_sim.sweep import kernel, scheduler
    from pitch_sim.sweep.run import run_sweep

    sc = Scenario.from_yaml(config_path(scenario))
    parsed = [space.parse_axis(name, text) for name, text in axes]
    paired = run_sweep(sc, parsed, samples=700, seed=3, scheduler="sync")
    monkeypatch.setattr(scheduler, "_block", lambda par, args: kernel.run_block(par[0], *args, *par[1], False))
    single = run_sweep(sc, parsed, samples=700, seed=3, scheduler="sync")
    assert paired.results.keys() == single.results.keys()
    for name, values in single.results.items():
        np.testing.assert_array_equal(paired.results[name], values, err_msg=name)
    assert np.isfinite(single.results["iae"]).sum() > single.size // 2
    if "moment_limit" in dict(axes):  # (members that saturate and members that do not)
        assert 0 < np.count_nonzero(single.results["saturated"]) < single.size


def test_monte_carlo_histograms_count_every_member_with_a_value(tmp_path):
    """Each histogram of a Monte Carlo counts its metric's finite values (numpy's bins, one
    filled outline an axis) and the figure is a readable PNG."""
    import matplotlib.image
    import matplotlib.pyplot as plt
    from matplotlib.patches import StepPatch

    from pitch_sim.sweep import report
    from pitch_sim.sweep.run import run_sweep

    sweep = run_sweep(Scenario.from_yaml(config_path("pd")), [space.parse_axis("inertia", "normal:1:0.3"),
                                                             space.parse_axis("moment_limit", "uniform:0.2:3")],
                      samples=300, seed=2, scheduler="sync")
    ok = np.ones(sweep.size, bool)
    fig = report._histograms(plt, sweep, ok, ())
    try:
        for ax, (name, _) in zip(fig.axes, report.SUMMARY_METRICS):
            values = sweep.results[name]
            (patch,) = [p for p in ax.patches if isinstance(p, StepPatch)]
            assert patch.get_data().values.sum() == np.count_nonzero(np.isfinite(values)) > 0
    finally:
        plt.close(fig)
    (path,) = report.figures(sweep, ok, None, tmp_path)
    assert matplotlib.image.imread(path).shape[:2] == (504, 3960)


@pytest.mark.parametrize("argv, needle", [
    (["--kp", "0:20"], "--kp='0:20' is invalid"),
    (["--spec", "overshoot=5"], "--spec='overshoot=5' is invalid"),
    (["--objective", "speed"], "--objective='speed' is invalid"),
    (["--dt", "normal:0.001:0.0001"], "--dt='normal:0.001:0.0001' is invalid: dt takes values or a range, not a distribution"),
    (["--scheduler", "gpu"], "--scheduler='gpu' is invalid"),
    (["--scheduler", "tcp://127.0.0.1:9"], "--scheduler='tcp://127.0.0.1:9' is invalid: no dask scheduler"),
])
def test_cli_bad_input_is_one_line_exit_2(argv, needle, capsys, tmp_path):
    assert main(["sweep", "pd", "--out", str(tmp_path)] + argv) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1


def test_no_step_members_are_judged_like_evaluate():
    # a pulse ends where it started: no step; peak and band are relative to the largest deviation
    s = scenario("pd", 6.0)
    s.inputs = Pulse(time=2.0, magnitude=1.0, width=0.5)
    sweep = run_sweep(s, axes(kp="uniform:1:12", kd="uniform:0.5:5", moment_limit="uniform:0.4:2"), samples=8, seed=4)
    r = sweep.results
    assert not r["step"].any() and np.isnan(r["overshoot"]).all() and np.isfinite(r["peak"]).all()
    assert_members_equal_simulate(sweep, range(sweep.size))
    still = run_sweep(scenario("pd_track", 3.0), axes(theta_ref="0,0.2"))      # θ ≡ 0 at θ_ref = 0
    assert list(still.results["step"]) == [False, True]
    assert_members_equal_simulate(still, [0, 1])


def test_multirate_members_equal_simulate():
    s = scenario("pd_track", 3.0)
    s.control_period = 5
    sweep = run_sweep(s, axes(kp="uniform:1:15", kd="uniform:0.5:4", ki="uniform:0:2", moment_limit="0.8"),
                      samples=6, seed=2)
    assert_members_equal_simulate(sweep, range(sweep.size))


def test_tables_written_in_parts_are_one_write_of_the_table(tmp_path):
    """members.csv is written as two halves in threads (report.write_tables): the same bytes as
    pyarrow's one write_csv of the table, one header, every member once; the Parquet file holds
    the same table."""
    import io

    import pyarrow as pa
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    from pitch_sim.base import outputs
    from pitch_sim.sweep import report

    sweep = run_sweep(scenario("pd", 3.0), axes(kp="uniform:1:8", kd="uniform:0.5:2"), samples=7, seed=3)
    ok = meets(sweep.results, parse_spec("overshoot<=50"))
    with outputs.batch(tmp_path):
        written, notes = report.write_tables(sweep, ok, tmp_path)
    assert written == [tmp_path / "members.csv", tmp_path / "members.parquet"] and notes == []
    whole = io.BytesIO()
    table = pa.table(report.columns(sweep, ok))
    pcsv.write_csv(table, whole)
    text = (tmp_path / "members.csv").read_bytes()
    assert text == whole.getvalue() and text.count(b"\n") == 8 and text.count(b'"member"') == 1
    back = pq.read_table(tmp_path / "members.parquet")
    assert back.column_names == table.column_names
    for name in table.column_names:  # (NaN = NaN)
        a, b = back[name].to_numpy(zero_copy_only=False), table[name].to_numpy(zero_copy_only=False)
        assert a.dtype == b.dtype and (np.array_equal(a, b, equal_nan=True) if a.dtype.kind == "f" else (a == b).all())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["members.csv", "members.parquet"]


def test_tables_without_pyarrow_are_csv_only(tmp_path, monkeypatch):
    import csv
    import sys

    from pitch_sim.sweep import report

    sweep = run_sweep(scenario("pd", 4.0), axes(kp="2,4,8", kd="1"))
    ok = meets(sweep.results, parse_spec("overshoot<=50"))
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    written, notes = report.write_tables(sweep, ok, tmp_path)
    assert written == [tmp_path / "members.csv"] and "pyarrow is not installed" in notes[0]
    rows = list(csv.DictReader(open(tmp_path / "members.csv")))
    assert len(rows) == 3 and float(rows[2]["kp"]) == 8.0
    assert float(rows[1]["overshoot"]) == sweep.results["overshoot"][1]


@pytest.mark.parametrize("text, rule", [
    ("settling<=1e400", "VALUE must be a finite number"),  # (inf: was accepted while overshoot<=inf was refused)
    ("overshoot<=nan", "VALUE must be a finite number"),
    ("overshoot<=inf", "VALUE must be a finite number"),
    (" ", "has an empty condition"),  # (blank: '' is none)
    ("overshoot>=5,overshoot<=3", "no overshoot meets >= 5 and <= 3 together: every member would fail"),
    ("os>5,overshoot<5,overshoot<=5", "no overshoot meets > 5 and < 5 together"),
])
def test_a_spec_no_member_can_meet_or_without_a_finite_value_is_refused(text, rule):
    """Issue 17 audit, lesser gaps: each of these ran a sweep that no member could pass or that
    read a limit of inf."""
    with pytest.raises(ParameterError) as refused:
        parse_spec(text)
    assert rule in str(refused.value) and "\n" not in str(refused.value)
    assert parse_spec("overshoot>=5,overshoot<=5") == [("overshoot", ">=", 5.0), ("overshoot", "<=", 5.0)]
    assert parse_spec("") == []


def test_a_duration_past_the_plant_range_is_refused_without_an_overflow_warning(tmp_path, capsys):
    """Found by bench/fuzz_inputs.py: --duration 1e308 overflowed the step count (numpy's
    RuntimeWarning on stderr) and the refusal said 'needs about inf PB'; the plant's range, as
    simulate and run check it, keeps the count finite."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        code = main(["sweep", "pd_noisy", "--kp", "normal:4:0.5", "--duration", "1e308", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err == "pitch-sim sweep: error: duration=1e+308 is invalid: must be in [0, 1e+09] s", err
    assert "inf" not in err and not list(tmp_path.iterdir())


def test_a_constant_dt_counts_in_the_time_grid_cost(tmp_path, capsys, monkeypatch):
    """The cost check took the scenario's Δt unless --dt was a grid: --dt 1e-6 alone ran 1e8 steps
    past a 1 GB budget."""
    monkeypatch.setenv("PITCH_SIM_MEMORY_BUDGET", "1G")
    assert main(["sweep", "pd", "--kp", "1,2", "--dt", "1e-6", "--duration", "100", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "a time grid of up to 100,000,000 steps (duration / dt)" in err and len(err.splitlines()) == 1, err


@pytest.mark.parametrize("argv, figure", [
    (["--moment-limit", "2:1:4", "--feedforward-stiffness", "0.664,4.717"], "map.png"),  # no member meets the spec
    (["--moment-limit", "2:1:4", "--spec", "overshoot<=1"], "curves.png"),
])
def test_figures_without_a_member_meeting_the_spec_draw_no_empty_legend(argv, figure, tmp_path, capsys):
    """Found by bench/fuzz_inputs.py: the map's legend holds only the best member's star, so a sweep
    where no member meets the spec printed matplotlib's 'No artists with labels found to put in
    legend' at exit 0."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code = main(["sweep", "pd", "--duration", "3", "--scheduler", "sync", "--out", str(tmp_path)] + argv)
    out, err = capsys.readouterr()
    assert code == 0 and "best: no member meets the spec" in out
    assert err == "" and not [w for w in caught if "legend" in str(w.message)], [str(w.message) for w in caught]
    assert (tmp_path / figure).stat().st_size > 10_000


def test_an_edit_of_any_kernel_module_drops_the_cache_of_all_four(tmp_path, monkeypatch):
    """numba checks a cached function against its own file only; flight_kernel.fill_normals
    inlines normals.fill_pair, so an edit of normals.py alone ran the old fill_normals (found
    when an FMA change to normals.box_muller measured nothing in the kernel). A changed digest
    of the four sources drops every cache entry of the four modules, and only theirs."""
    from pitch_sim.sweep import kernel

    names = ["kernel.run_block-49.py311.nbi", "kernel.run_block-49.py311.1.nbc",
             "flight_kernel.fill_normals-66.py311.nbi", "normals.fill_pair-73.py311.1.nbc",
             "running.window_sample-99.py311.nbi", "space.other-1.py311.nbi"]
    for name in names:
        (tmp_path / name).write_bytes(b"stale")
    (tmp_path / "kernel.sources.sha256").write_text("an older digest")
    monkeypatch.setattr(kernel.run_block._cache, "_cache_path", str(tmp_path))
    kernel.drop_stale_cache()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kernel.sources.sha256", "space.other-1.py311.nbi"]
    (tmp_path / "normals.fill_pair-73.py311.1.nbc").write_bytes(b"current")
    kernel.drop_stale_cache()  # (the digest matches now: nothing goes)
    assert (tmp_path / "normals.fill_pair-73.py311.1.nbc").exists()
