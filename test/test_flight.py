"""The flight-like loop (issue 19), ROS-free: seeded noise as a pure function of (seed, step),
the sensor, actuator and air models, the engine through the plant's own step, the delay margin
and the stationary covariance against simulations, the parameters and flags."""

import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pitch_sim.base.resources import config_path
from pitch_sim.base.validation import ParameterError
from pitch_sim.core import flight, parameters
from pitch_sim.core.actuator import Actuator
from pitch_sim.core.air import Air
from pitch_sim.core.delayed_loop import FlightLoop, continuous_delay_margin
from pitch_sim.core.noise import BLOCK, NormalStream
from pitch_sim.core.scenario import Scenario, load_params
from pitch_sim.core.sensor import Sensor
from pitch_sim.sim.engine import simulate, simulate_scenario
from pitch_sim.sim.plant import PlantSimulation
from pitch_sim.studies.delay import envelope_rate
from pitch_sim.studies.noise import measured_std

ROOT = Path(__file__).resolve().parent.parent
FULL = {**flight.defaults()}


def values(**changes):
    return {**FULL, **{k.replace("__", "."): v for k, v in changes.items()}}


def pd_scenario(**plant):
    p, c = load_params(config_path("pd"))
    return Scenario.from_params({**p, **plant}, c)


def test_every_model_is_off_by_default_and_the_ideal_run_is_unchanged():
    for path in sorted((ROOT / "config").glob("*.yaml")):
        if path.stem != "pd_noisy":
            assert Scenario.from_yaml(path).flight == {}, path
    sim = PlantSimulation(parameters.defaults(parameters.PLANT))
    assert sim.flight is None
    sc = pd_scenario()
    a = simulate_scenario(sc)
    b = simulate(sc.plant, sc.inputs, sc.controller, dt=sc.dt, duration=sc.duration)
    assert np.array_equal(a.theta, b.theta) and a.theta_measured is None
    # a seed alone switches nothing on: the same numbers
    assert np.array_equal(simulate_scenario(pd_scenario(seed=5)).theta, a.theta)


def test_noise_is_a_pure_function_of_seed_stream_and_step():
    s = NormalStream(3, "sensor.q")
    late = [s.at(n) for n in (2 * BLOCK + 7, 5, BLOCK - 1, BLOCK)]
    fresh = NormalStream(3, "sensor.q")
    assert [fresh.at(n) for n in (2 * BLOCK + 7, 5, BLOCK - 1, BLOCK)] == late
    assert np.array_equal(fresh.values(BLOCK - 2, 4), [fresh.at(n) for n in range(BLOCK - 2, BLOCK + 2)])
    assert NormalStream(4, "sensor.q").at(5) != late[1] and NormalStream(3, "sensor.theta").at(5) != late[1]
    x = NormalStream(0, 0).values(0, 100_000)
    assert abs(x.mean()) < 4 / math.sqrt(x.size) and abs(x.std() - 1) < 4 / math.sqrt(2 * x.size)


def test_the_kernels_vectorised_normals_equal_numpys_to_rounding():
    """The sweep kernel's Box–Muller (fdlibm polynomials for ln, cos and sin, across members)
    against numpy's libm on the streams of many seeds, both values of a pair, and at the edges of
    its folds: u₁ = 1 and 2⁻⁵³, u₁ on both sides of √2's mantissa, u₂ at 0, ⅛, ¼, ⅜, ½, ⅝, ¾, ⅞
    and just below 1; the scalar ``normal`` equals numpy's for either parity."""
    from pitch_sim.core import noise
    from pitch_sim.sweep import normals

    def scratch(size):
        a, b = np.zeros(size), np.zeros(size)
        return a, a.view(np.uint64), b, b.view(np.uint64), np.zeros(size)
    keys = np.array([noise.stream_key(seed, stream) for seed in range(64) for stream in range(6)], np.uint64)
    for m in (0, 1, 2047, 2048, 10 ** 9):
        even, odd = np.zeros(keys.size), np.zeros(keys.size)
        normals.fill_pair(keys, m, even, odd, *scratch(keys.size))
        expected = np.array([noise.normals(int(k), 2 * m, 2) for k in keys])
        np.testing.assert_allclose(even, expected[:, 0], rtol=0, atol=4e-15)
        np.testing.assert_allclose(odd, expected[:, 1], rtol=0, atol=4e-15)
        for n in (2 * m, 2 * m + 1):
            np.testing.assert_allclose([normals.normal(k, n) for k in keys[:12]],
                                       [noise.normals(int(k), n, 1)[0] for k in keys[:12]], rtol=0, atol=4e-15)
    u1 = np.array([1.0, 2.0 ** -53, math.sqrt(2) / 2, np.nextafter(math.sqrt(2) / 2, 1), 0.5, 0.75, 1e-9, 0.3])
    u2 = np.array([0.0, 0.125, 0.25, 0.5, 0.75, 1.0 - 2.0 ** -53, 0.375, 0.625, 0.875, 0.1, 0.6, 0.9])
    grid_1, grid_2 = (g.ravel() for g in np.meshgrid(u1, u2))
    even, odd, (fa, ia, fb, ib, fc) = grid_2.copy(), np.zeros(grid_1.size), scratch(grid_1.size)
    fa[:] = grid_1
    normals.box_muller(even, odd, fa, ia, fb, ib, fc)
    radius = np.sqrt(-2.0 * np.log(grid_1))
    np.testing.assert_allclose(even, radius * np.cos(2.0 * math.pi * grid_2), rtol=0, atol=4e-15)
    np.testing.assert_allclose(odd, radius * np.sin(2.0 * math.pi * grid_2), rtol=0, atol=4e-15)


def test_sensor_delay_quantization_and_bias():
    sensor = Sensor(values(sensor__delay_steps=3, sensor__quantization=0.01, sensor__q_bias=0.02), 0.001, 0)
    truth = [(0.1 * k + 0.0012, -0.003 * k) for k in range(8)]
    seen = [sensor.measure(*x) for x in truth]
    first = (0.0, 0.02)  # step 0 quantized: θ 0.0012 -> 0, q 0 + bias 0.02
    assert seen[:3] == [pytest.approx(first)] * 3
    for n in range(3, 8):
        theta, q = truth[n - 3]
        assert seen[n] == pytest.approx((round(theta / 0.01) * 0.01, round((q + 0.02) / 0.01) * 0.01))
    walk = Sensor(values(sensor__q_bias_walk=0.5), 0.01, 9)
    e = NormalStream(9, "sensor.q_bias_walk")
    rates = [walk.measure(0.0, 0.0)[1] for _ in range(5)]
    expected = np.concatenate([[0.0], np.cumsum([0.5 * math.sqrt(0.01) * e.at(k) for k in range(4)])])
    assert rates == pytest.approx(expected.tolist(), abs=1e-15)


def test_a_quantization_step_below_the_float_resolution_leaves_the_value():
    """Found by bench/fuzz_inputs.py: simulate --sensor-quantization 4.9e-324 made x/δ = inf and
    round() an OverflowError traceback; the sweep kernel made the state inf. Both now keep x where
    x/δ is not finite (δ is finer than x's resolution), and quantize as before otherwise."""
    from pitch_sim.sweep.flight_kernel import _quantized

    sensor = Sensor(values(sensor__quantization=4.9e-324), 0.001, 0)
    assert sensor.measure(0.3, -2.5) == (0.3, -2.5)
    assert sensor.measure(math.inf, 0.0) == (math.inf, 0.0)
    for v, step, want in ((0.3, 4.9e-324, 0.3), (-2.5, 1e-320, -2.5), (0.0012, 0.01, 0.0), (0.3, 0.0, 0.3)):
        assert _quantized(v, step) == want



def test_actuator_delay_lag_and_rate_limit():
    delayed = Actuator(values(actuator__delay_steps=4), 0.001)
    assert [delayed.apply(float(c)) for c in range(1, 9)] == [0.0] * 4 + [1.0, 2.0, 3.0, 4.0]
    lag = Actuator(values(actuator__time_constant=0.05), 0.001)
    alpha = math.exp(-0.001 / 0.05)
    out = [lag.apply(1.0) for _ in range(200)]
    assert out == pytest.approx([1 - alpha ** (n + 1) for n in range(200)], rel=1e-12)
    limited = Actuator(values(actuator__rate_limit=100.0), 0.001)
    out = np.array([limited.apply(1.0) for _ in range(20)])
    assert np.allclose(np.diff(np.concatenate([[0.0], out])), [0.1] * 10 + [0.0] * 10)


def test_dryden_gust_has_its_intensity_and_correlation_time():
    air = Air(values(air__gust_intensity=2.0, air__gust_length=20.0, air__airspeed=20.0, air__gust_moment=1.0), 0.01, 4)
    gust = []
    for _ in range(200_000):  # 2000 s, 2000 scale times L/V = 1 s
        gust.append(air.gust())
        air.moment()
    std, err = measured_std(gust)
    assert abs(std - 2.0) < 3 * err, (std, err)
    # Dryden autocorrelation at lag τ = L/V: R(τ)/σ² = (1 − τ/(2T)) e^{−τ/T} at τ = T → e^{−1}/2
    g = np.asarray(gust)
    r = float(np.mean(g[:-100] * g[100:]) / np.mean(g * g))
    assert r == pytest.approx(0.5 * math.exp(-1.0), abs=0.05)


@pytest.mark.parametrize("argv", [
    ["--air-gust-length", "0.001", "--air-airspeed", "10000", "--air-gust-intensity", "1000"],  # Δt/τ = 1e4: overflow
    ["--air-gust-intensity", "1000", "--air-airspeed", "0.001"],  # τ = 5e5 s: an ill-conditioned Lyapunov solve
])
def test_a_gust_filter_that_cannot_be_sampled_is_refused_up_front(argv, tmp_path, capsys):
    """Issue 17 audit 7: scipy's RuntimeWarnings and a ValueError traceback, or a LinAlgWarning
    and exit 0, became one line naming τ and Δt/τ and the rule, exit 2, before any step."""
    from pitch_sim.cli import main

    assert main(["simulate", "pd", *argv, "--no-plots", "--out", str(tmp_path)]) == 2
    out, err = capsys.readouterr()
    assert len(err.strip().splitlines()) == 1 and "Warning" not in err, err
    assert "the sampled Dryden gust filter must be finite, positive definite and well conditioned" in err
    assert "Δt/τ = " in err and not (tmp_path / "trajectory.csv").exists()


def test_a_gust_intensity_whose_square_underflows_is_refused_up_front(tmp_path, capsys):
    """σ_w = 1e-200: σ_w² is 0 in floating point, and the variance check divided by it
    (ZeroDivisionError traceback, found by bench/fuzz_inputs.py at seed 11)."""
    from pitch_sim.cli import main

    assert main(["simulate", "pd", "--air-gust-intensity", "1e-200", "--no-plots", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and "air.gust_intensity=1e-200 is invalid: must be 0 (no gusts)" in err


def test_engine_and_plant_share_the_step_and_a_reset_repeats_the_run():
    plant, controller = load_params(config_path("pd_noisy"))
    sc = Scenario.from_params(plant, controller)
    a, b = simulate_scenario(sc), simulate_scenario(sc)
    assert np.array_equal(a.theta, b.theta) and np.array_equal(a.q_measured, b.q_measured)
    sim = PlantSimulation({**parameters.defaults(parameters.PLANT), **sc.plant_params()})
    law = sc.controller
    law.reset()
    first = []
    for n in range(300):
        first.append(sim.theta)
        sim.step(law.moment(*sim.measured, 0.0 if n == 0 else sc.dt))
    sim.reset()
    law.reset()
    again = []
    for n in range(300):
        again.append(sim.theta)
        sim.step(law.moment(*sim.measured, 0.0 if n == 0 else sc.dt))
    assert first == again == a.theta[:300].tolist()
    other = Scenario.from_params({**plant, "seed": 2}, controller)
    assert not np.array_equal(simulate_scenario(other).theta, a.theta)
    # the command is the law of the measured state; the applied moment lags it
    assert a.command[500] == pytest.approx(-4.0 * a.theta_measured[500] - 1.0 * a.q_measured[500])
    assert not np.allclose(a.moment[:-1], a.command[:-1] + 0.0)


def test_a_live_noise_change_keeps_the_run_going():
    v = {**parameters.defaults(parameters.PLANT), "sensor.q_noise": 0.01, "duration": 1.0}
    sim = PlantSimulation(v)
    for _ in range(10):
        sim.step(0.5)
    n, theta, models = sim.n, sim.theta, sim.flight
    sim.configure({**v, "sensor.q_noise": 0.5}, {"sensor.q_noise"})
    assert (sim.n, sim.theta) == (n, theta) and sim.flight is models and models.sensor.q_noise == 0.5


def test_delay_margin_of_the_study_loop_and_simulations_on_both_sides():
    loop = FlightLoop()
    margin = loop.delay_margin()
    assert margin == 329
    assert abs(margin * 1e-3 - continuous_delay_margin(1.0, 0.5, 2.0, 4.0, 1.0)) < 1e-3
    assert loop.with_delay(margin - 1).stable() and not loop.with_delay(margin).stable()
    # only the total delay counts: sensor and actuator delays are interchangeable
    assert FlightLoop(sensor_delay=200, actuator_delay=128).stable()
    assert not FlightLoop(sensor_delay=200, actuator_delay=129).stable()
    for delay in (margin - 1, margin):
        sc = pd_scenario(duration=60.0, **{"actuator.delay_steps": delay})
        traj = simulate_scenario(sc)
        rate = envelope_rate(traj.t, traj.theta, 1.0 / 6.0)
        assert rate == pytest.approx(math.log(loop.with_delay(delay).spectral_radius()), rel=0.02)
        assert (rate < 0) == (delay < margin)
    with pytest.raises(ParameterError, match="already makes the loop unstable"):
        FlightLoop(actuator_delay=400).delay_margin()


def _exact_cascade(delay, tau=0.02, dt=1e-3, kp=4.0, kd=1.0):
    """The study's PD loop with the servo lag τ as the exact zero-order-hold discretisation of the
    continuous cascade θ, q, servo output (matrix exponential), the command delayed ``delay``
    steps: (its spectral radius, its sampled response c → θ as a function of z)."""
    import scipy.linalg

    a = np.array([[0.0, 1.0, 0.0], [-2.0, -0.5, 1.0], [0.0, 0.0, -1.0 / tau]])
    m = np.zeros((4, 4))
    m[:3, :3], m[2, 3] = a, 1.0 / tau
    e = scipy.linalg.expm(m * dt)
    ad, bd = e[:3, :3], e[:3, 3]
    big = np.zeros((3 + delay, 3 + delay))
    big[:3, :3], big[:3, 2 + delay] = ad, bd
    big[3, :2] = (-kp, -kd)
    for j in range(1, delay):
        big[3 + j, 2 + j] = 1.0
    response = lambda z: np.linalg.solve(z * np.eye(3) - ad, bd)[0]  # noqa: E731
    return float(np.max(np.abs(np.linalg.eigvals(big)))), response


def test_the_lag_convention_against_the_exact_cascade():
    """doc/flight.md, *Lag*: the lag's end-of-step value held over the whole step leads the exact
    cascade servo → airframe by Δt/2 − Δt²/(12τ), so the delay margin with τ = 20 ms is 310 steps
    by the project's convention and 309 for the exact discretisation of the cascade."""
    from pitch_sim.core.integrator import rk4_map

    assert FlightLoop(time_constant=0.02).delay_margin() == 310
    assert _exact_cascade(308)[0] < 1.0 <= _exact_cascade(309)[0]
    dt, tau = 1e-3, 0.02
    phi, gamma = rk4_map(np.array([[0.0, 1.0], [-2.0, -0.5]]), np.array([0.0, 1.0]), dt)
    alpha = math.exp(-dt / tau)
    response = _exact_cascade(1)[1]
    for w in (2.0, 4.3, 10.0):
        z = np.exp(1j * w * dt)
        ours = np.linalg.solve(z * np.eye(2) - phi, gamma)[0] * (1 - alpha) / (1 - alpha / z)
        lead = (np.angle(ours) - np.angle(response(z))) / (w * dt)
        assert lead == pytest.approx(0.5 - dt / (12 * tau), abs=1e-4), w


def test_predicted_theta_std_under_gyro_noise_agrees_with_a_long_simulation():
    sc = pd_scenario(duration=1000.0, **{"input.type": "none", "sensor.q_noise": 0.01})
    predicted = math.sqrt(FlightLoop.of_scenario(sc).stationary_covariance()["theta"])
    traj = simulate_scenario(sc)
    std, err = measured_std(traj.theta[traj.t >= 20.0][:-1])
    assert abs(std - predicted) < 3 * err, (std, predicted, err)
    assert err < 0.05 * predicted


def test_the_model_final_value_includes_the_gyro_bias():
    from pitch_sim.response.final_value import model_final_value
    final, _ = model_final_value(pd_scenario(**{"sensor.q_bias": 0.06}))
    assert final.value == pytest.approx((1.0 - 1.0 * 0.06) / 6.0, rel=1e-6)


def test_the_augmented_loop_map_steps_as_the_engine():
    """core.delayed_loop's step maps (sensor and actuator delay lines, lag, integral, held command
    over a control period m > 1) propagate the same states as the engine's flight-like loop,
    linear throughout (no saturation, no noise), to rounding."""
    from pitch_sim.core.closed_loop import plant_step_map
    from pitch_sim.core.delayed_loop import Layout, step_maps

    ki, m, ds, da, tau = 1.5, 3, 2, 4, 0.01
    plant, law = load_params(config_path("pd"))
    sc = Scenario.from_params({**plant, "duration": 3.0, "input.time": 0.05, "sensor.delay_steps": ds,
                               "actuator.delay_steps": da, "actuator.time_constant": tau, "control_period": m},
                              {**law, "ki": ki})
    traj = simulate_scenario(sc)
    phi, gamma = plant_step_map(1.0, 0.5, 2.0, sc.dt)
    lay = Layout(ds, da, True, True, True)
    a_control, a_hold, _, _ = step_maps(phi, gamma, *(np.float64(v) for v in (4.0, 1.0, ki, m * sc.dt,
                                                                             math.exp(-sc.dt / tau))), lay)
    z, theta = np.zeros(lay.size), []
    for n, u in enumerate(sc.inputs(traj.t)):
        theta.append(z[0])
        z = (a_control if n % m == 0 else a_hold) @ z
        z[:2] += gamma * u
    np.testing.assert_allclose(theta, traj.theta, rtol=0, atol=1e-12 * np.max(np.abs(traj.theta)))


def test_one_stability_test_with_delays_and_lag():
    """delayed_loop.spectral_radius: closed_loop's where there is neither delay nor lag (the same
    bits), FlightLoop's otherwise, member by member in a batch; NaN past MAX_ORDER."""
    from pitch_sim.core import closed_loop, delayed_loop

    kd = np.array([1.0, 1.0, 2.0, 1.0, 1.0])
    ds, da = np.array([0, 200, 0, 3, 0]), np.array([0, 129, 329, 10, 2000])
    tau = np.array([0.0, 0.0, 0.0, 0.02, 0.0])
    rho = delayed_loop.spectral_radius(1.0, 0.5, 2.0, 0.001, 4.0, kd, sensor_delay=ds, actuator_delay=da,
                                       time_constant=tau)
    assert rho[0] == closed_loop.spectral_radius(1.0, 0.5, 2.0, 0.001, kp=4.0, kd=1.0)
    for j in (1, 2, 3):
        assert rho[j] == pytest.approx(FlightLoop(kd=kd[j], sensor_delay=int(ds[j]), actuator_delay=int(da[j]),
                                                  time_constant=tau[j]).spectral_radius(), rel=1e-12)
    assert rho[1] > 1.0 > rho[3] and np.isnan(rho[4])
    # with a control period and an integral the map over one period (FlightLoop without delays = closed_loop)
    assert FlightLoop(ki=2.0, control_period=50).spectral_radius() == pytest.approx(
        closed_loop.spectral_radius(1.0, 0.5, 2.0, 0.001, kp=4.0, kd=1.0, ki=2.0, control_period=50), rel=1e-12)
    assert delayed_loop.spectral_radius(1.0, 0.5, 2.0, 0.001, 4.0, 1.0, ki=2.0, control_period=50, actuator_delay=1,
                                        time_constant=0.001) < 1.0


@pytest.mark.parametrize("plant, stable", [
    ({"actuator.delay_steps": 328}, True),
    ({"actuator.delay_steps": 329}, False),
    ({"actuator.delay_steps": 400}, False),
    ({"sensor.delay_steps": 200, "actuator.delay_steps": 200}, False),
    ({"sensor.delay_steps": 200, "actuator.delay_steps": 110, "actuator.time_constant": 0.02}, False),  # margin 310
    ({"actuator.delay_steps": 300, "actuator.time_constant": 0.02}, True),
    ({"actuator.delay_steps": 300, "actuator.rate_limit": 0.5}, True),  # (the rate limit: left out, as saturation)
])
def test_the_final_value_is_the_models_only_when_the_delayed_loop_is_stable(plant, stable):
    from pitch_sim.response.evaluation import evaluate
    from pitch_sim.response.final_value import model_final_value

    found, why = model_final_value(pd_scenario(**plant))
    assert (found is not None) == stable, why
    if stable:
        assert found.value == pytest.approx(1.0 / 6.0, rel=1e-12) and "steps of actuator delay" in found.note
    else:
        assert "is not asymptotically stable" in why and "steps of" in why
    if plant == {"actuator.delay_steps": 400}:  # simulate's rule: the last sample, and a note that says why
        m = evaluate(pd_scenario(duration=60.0, **plant), simulate_scenario(pd_scenario(duration=60.0, **plant)))
        assert m.final_value_source == "last_sample" and "(with 400 steps of actuator delay) is not " \
            "asymptotically stable" in m.final_value_note and "θ_final = last sample" in m.final_value_note


def test_past_max_order_the_delayed_loop_has_no_verdict():
    from pitch_sim.response.final_value import model_final_value

    found, why = model_final_value(pd_scenario(**{"actuator.delay_steps": 1500}))
    assert found is None and "is not computed: its augmented state would exceed 1200 states" in why


@pytest.mark.parametrize("bias, limit, expected", [
    (0.5, 0.2, (-0.2 + 1.0) / 2.0),          # saturated: k·θ = −lim + d, the law (−Kd·b inside it) at −lim
    (-0.5, 0.9, (1.0 + 0.5) / 6.0),          # linear: |u| = 0.5 < lim (with the bias outside the law: saturated)
    (0.06, 0.5, (-0.5 + 1.0) / 2.0),         # saturated (with the bias outside the law: θ = 0.22)
    (-2.0, 0.5, (1.0 + 2.0) / 6.0),          # linear at u = 0 (with the bias outside the law: saturated, 1.25)
])
def test_the_saturated_final_value_with_a_gyro_bias_is_the_fixed_point_of_the_saturated_law(bias, limit, expected):
    from pitch_sim.response.final_value import model_final_value
    from pitch_sim.sweep import space
    from pitch_sim.sweep.run import recheck, run_sweep

    p, c = load_params(config_path("pd"))
    sc = Scenario.from_params({**p, "duration": 60.0, "sensor.q_bias": bias}, {**c, "moment_limit": limit})
    found, why = model_final_value(sc)
    assert found is not None, why
    assert found.value == pytest.approx(expected, abs=1e-12)
    assert simulate_scenario(sc).theta[-1] == pytest.approx(expected, abs=1e-6)  # where the run settles
    sweep = run_sweep(replace(sc, duration=10.0), [space.parse_axis("sensor.q_bias", f"{bias},0")], scheduler="sync")
    assert sweep.results["y_final"][0] == pytest.approx(expected, abs=1e-12)
    assert recheck(sweep, 0) < 1e-12


def test_sweep_stability_and_final_values_follow_the_delayed_loop():
    from pitch_sim.sweep import space
    from pitch_sim.sweep.run import run_sweep

    sweep = run_sweep(pd_scenario(duration=20.0), [space.parse_axis("actuator.delay_steps", "328,329,400")],
                      scheduler="sync")
    assert sweep.results["stable"].tolist() == [True, False, False]
    assert sweep.results["final_value_source"].tolist() == ["model", "none", "none"]
    assert sweep.results["final_value_case"].tolist() == ["linear", "unstable", "unstable"]
    assert sweep.results["y_final"][0] == pytest.approx(1.0 / 6.0, rel=1e-12)
    assert np.isnan(sweep.results["y_final"][1:]).all()


def test_sweep_seed_is_the_models_seed_as_in_simulate(tmp_path):
    """sweep --seed N: the models' seed of every member (the same run as simulate --seed N) and the
    draws' seed; --noise-seed sweeps the models' seed instead."""
    from pitch_sim.sweep import space
    from pitch_sim.sweep.run import member_scenario, run_sweep

    out = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "sweep", "pd_noisy", "--seed", "9", "--no-plots",
                          "--scheduler", "sync", "--out", str(tmp_path / "sweep")], capture_output=True, text=True,
                         timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    single = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "simulate", "pd_noisy", "--seed", "9",
                             "--no-plots", "--out", str(tmp_path / "sim")], capture_output=True, text=True,
                            timeout=120, cwd=ROOT)
    assert single.returncode == 0, single.stderr
    import csv
    import json
    with open(tmp_path / "sweep" / "members.csv", newline="") as fh:
        (member,) = list(csv.DictReader(fh))
    metrics = json.loads((tmp_path / "sim" / "metrics.json").read_text())["metrics"]
    for name in ("overshoot", "iae", "effort_max", "y_final"):
        assert float(member[name]) == pytest.approx(metrics[name], rel=1e-12, abs=1e-15), name
    sc = Scenario.from_yaml(config_path("pd_noisy"))
    axes, seed = space.run_seed([space.parse_axis("inertia", "normal:1:0.1")], "9")
    sweep = run_sweep(sc, axes, samples=2, seed=seed, scheduler="sync")
    assert member_scenario(sweep, 1).flight["seed"] == 9
    again = run_sweep(sc, axes, samples=2, seed=seed, scheduler="sync")  # the draws: reproducible from it
    assert np.array_equal(sweep.members["inertia"], again.members["inertia"])
    axes, seed = space.run_seed([space.parse_axis("seed", "1:3:3")], "5")  # --noise-seed 1:3:3 --seed 5
    assert seed == 5 and [a.name for a in axes] == ["seed"] and axes[0].values == (1.0, 2.0, 3.0)
    assert space.run_seed([], None) == ([], 0)  # unset: the scenario's seed, draws from 0


def test_whole_valued_axes_take_distributions_rounded_and_clipped():
    from pitch_sim.sweep import space
    from pitch_sim.sweep.run import base_values, recheck, run_sweep

    base = base_values(pd_scenario())
    axes = [space.parse_axis("actuator.delay_steps", "normal:5:3"), space.parse_axis("seed", "uniform:0:10")]
    members, *_ = space.build(axes, base, samples=4000, seed=3)
    delay, seeds = members["actuator.delay_steps"], members["seed"]
    assert np.array_equal(delay, np.round(delay)) and delay.min() == 0.0 and 4.8 < delay.mean() < 5.4
    assert np.array_equal(seeds, np.round(seeds)) and set(seeds.tolist()) == set(range(11))
    again, *_ = space.build(axes, base, samples=4000, seed=3)
    assert np.array_equal(again["actuator.delay_steps"], delay)
    axes = [space.parse_axis("sensor.delay_steps", "uniform:0:6"), space.parse_axis("seed", "normal:100:30")]
    sweep = run_sweep(Scenario.from_yaml(config_path("pd_noisy")), axes, samples=3, seed=1, scheduler="sync")
    assert max(recheck(sweep, i) for i in range(3)) < 1e-12


@pytest.mark.parametrize("args, message", [
    (["--sensor-q-noise", "-1"], "plant.sensor.q_noise=-1.0 is invalid: must be in [0, 1000] rad/s"),
    (["--actuator-delay-steps", "2.5"], "--actuator-delay-steps='2.5' is invalid: must be a whole number of steps"),
    (["--sensor-delay-steps", "x"], "--sensor-delay-steps='x' is invalid: must be a whole number of steps"),
    (["--sensor-q-noise", "abc"], "--sensor-q-noise='abc' is invalid: must be a number (e.g. 0.5 or 1e-3)"),
    (["--air-airspeed", "0"], "plant.air.airspeed=0.0 is invalid: must be in [0.001, 10000] m/s"),
    (["--seed", "-3"], "plant.seed=-3 is invalid: must be in [0, 9007199254740992]"),
    (["--seed", "9007199254740993"], "plant.seed=9007199254740993 is invalid: must be in [0, 9007199254740992]"),
])
def test_flight_flags_refuse_bad_values_in_one_line(args, message, tmp_path):
    out = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "simulate", "pd", "--no-plots", "--out",
                          str(tmp_path), *args], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip().splitlines() == [f"pitch-sim simulate: error: {message}"], out.stderr


def test_simulate_writes_true_measured_and_commanded_columns(tmp_path):
    out = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "simulate", "pd", "--no-plots", "--out", str(tmp_path),
                          "--sensor-q-noise", "0.05", "--actuator-delay-steps", "20", "--seed", "4"],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    rows = np.genfromtxt(tmp_path / "trajectory.csv", delimiter=",", names=True)
    assert rows.dtype.names == ("t", "theta", "q", "moment", "theta_measured", "q_measured", "command")
    assert np.all(rows["moment"][:20] == 0.0) and rows["command"][0] != 0.0  # 20 steps of actuator delay
    assert np.array_equal(rows["theta_measured"], rows["theta"])  # only q is noisy


def test_the_command_per_state_is_the_nth_answer_or_left_out():
    """run's and analyze's command column: the n-th command answers state n; the last state may
    be unanswered (NaN); with fewer answers (a timeout, control_period > 1) the order says
    nothing and the column is left out."""
    from pitch_sim.sim.trajectory import command_per_state

    np.testing.assert_array_equal(command_per_state([0.5, -1.0, 2.0], 4), [0.5, -1.0, 2.0, np.nan])
    np.testing.assert_array_equal(command_per_state([0.5, -1.0, 2.0, 3.0], 4), [0.5, -1.0, 2.0, 3.0])
    assert command_per_state([0.5, -1.0], 4) is None and command_per_state([], 0) is None


def test_sweep_members_with_every_model_on_equal_single_runs():
    """The kernel steps the flight-like models as PlantSimulation does: members over Kd and the
    models' seed equal pitch-sim simulate of their scenarios, and the seed is a sweep axis."""
    from pitch_sim.sweep import space
    from pitch_sim.sweep.run import recheck, run_sweep

    sc = Scenario.from_yaml(config_path("pd_noisy"))
    sweep = run_sweep(sc, [space.parse_axis("kd", "0.5,1,2"), space.parse_axis("seed", "1:3:3")], scheduler="sync")
    assert sweep.size == 9
    assert max(recheck(sweep, i) for i in range(9)) < 1e-12
    assert len(set(np.round(sweep.results["iae"], 12))) == 9  # every seed and gain its own run
    assert np.all(sweep.results["saturated"] >= 0.0)
    kd = sweep.members["kd"]
    np.testing.assert_allclose(sweep.results["y_final"], (1.0 - kd * 0.0087) / (2.0 + 4.0), rtol=1e-9)


def test_sweep_members_with_different_models_in_one_chunk_equal_single_runs():
    """Members of one chunk that differ in which models are on and in their delays (the
    kernel's per-member path, not the shared-delay one) each equal their own simulate."""
    from pitch_sim.sweep import space
    from pitch_sim.sweep.run import recheck, run_sweep

    sc = Scenario.from_yaml(config_path("pd_noisy"))
    axes = [space.parse_axis("sensor.delay_steps", "0,3"), space.parse_axis("actuator.delay_steps", "0,4,10"),
            space.parse_axis("air.gust_intensity", "0,1.5"), space.parse_axis("sensor.quantization", "0,0.001")]
    sweep = run_sweep(sc, axes, scheduler="sync")
    assert sweep.size == 24
    assert max(recheck(sweep, i) for i in range(24)) < 1e-12
    assert len(set(np.round(sweep.results["iae"], 12))) == 24


@pytest.mark.parametrize("args, message", [
    (["--noise-seed", "normal:-5:1"], "--noise-seed='normal:-5:1' is invalid: needs its MEAN in [0, 9007199254740992]"),
    (["--actuator-delay-steps", "uniform:-2:3"], "needs its LOW and HIGH in [0, 100000] (draws are rounded"),
    (["--seed", "0:9:10"], "--seed='0:9:10' is invalid: must be a whole number in [0, 2^53]"),
    (["--actuator-delay-steps", "0:3:5"], "is invalid: must be whole numbers (first: 0.75)"),
    (["--sensor-q-noise=-1,0"], "1 of 2 members fall outside [0, 1000] rad/s"),
])
def test_sweep_flight_flags_are_checked(args, message, tmp_path):
    out = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "sweep", "pd", "--duration", "3", "--no-plots",
                          "--scheduler", "sync", "--out", str(tmp_path), *args], capture_output=True, text=True,
                         timeout=120, cwd=ROOT)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert message in out.stderr, out.stderr
