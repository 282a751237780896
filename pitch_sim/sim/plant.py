"""The plant's state and simulation time, stepped by the core's ``Stepper.step`` (ROS-free).

State n: x_n = [θ_n rad, q_n rad/s] at t_n = t_base + (n − n_base)·Δt [s] (t_n = n·Δt unless Δt
changed during the run: the current time is kept and the grid restarts from it). One step
applies u_n = command_n + input(t_n) [N·m], held over [t_n, t_{n+1}), the engine's convention;
input(t) is evaluated in blocks on that grid. ``last_moment`` is u_{n−1} (0 for n = 0), the
effort a state carries. ``end`` is the index of the run's last state (None: no duration).
The command is recomputed every ``control_period`` steps (control instants n % m == 0) and
held in between.

With the flight-like models on (``core.flight``), the step is u_n = actuator(command_n) +
input(t_n) + air_n and ``measured`` is what the sensor publishes for the current state
((θ_n, q_n) itself when the sensor is ideal); ``last_moment`` is the applied u_{n−1}. The models'
sequences count steps from the run's start (a reset starts them again); a live change of dt,
or one that switches a model on or off, starts that model afresh at the current step.
``ideal_sensor_kept`` is the plant node's rule for the sensor: one that was ideal at start-up
stays ideal (the node then publishes no ``pitch/truth`` beside the measurement).
"""

import numpy as np

from ..base.validation import ParameterError, setting
from ..core import flight
from ..core.integrator import Stepper, check_dt
from ..core.model import PitchPlant
from ..core.parameters import check_pacing
from ..core.scenario import input_from_params
from ..core.sensor import Sensor

PHYSICS = ("inertia", "damping", "stiffness", "allow_unstable", "dt")

#: Steps of input(t) evaluated at once on the time grid.
INPUT_BLOCK = 4096


def ideal_sensor_kept(values, changed):
    """Raise ParameterError when the change ``changed`` (names) of ``values`` turns the sensor
    model on: for a plant that started with an ideal sensor, whose node publishes no
    ``pitch/truth``, so its pitch/state would silently become a measurement that the recorder,
    ``analyze`` and the metrics would take for the true state."""
    if not Sensor.wanted(values):
        return
    name = next((n for n in sorted(changed) if n.startswith("sensor.") and values[n] != 0),
                next(n for n in sorted(values) if n.startswith("sensor.") and values[n] != 0))
    raise ParameterError(name, values[name], "the plant started with an ideal sensor and publishes no pitch/truth; "
                         f"set sensor.* at start-up (e.g. --ros-args {setting(name, values[name])})")


def _parts(models):
    """Which flight models are on: (sensor, actuator, air) as booleans."""
    return (False,) * 3 if models is None else (models.sensor is not None, models.actuator is not None,
                                                models.air is not None)


class PlantSimulation:
    """x_n, t_n and the step function of the plant node (see module doc)."""

    def __init__(self, values):
        self.stepper = None
        self.inputs = None
        self.values = {}
        self.n = self._n_base = 0
        self._t_base = 0.0
        self.steps = 0
        self._block = None
        self.end = None
        self.flight = None
        self.configure(values, set(values))
        self.theta, self.q = float(values["theta0"]), float(values["q0"])
        self.last_moment = 0.0
        self.measured = self._measure()
        self.control_period = int(values.get("control_period", 1))

    def configure(self, values, changed):
        """Validate a full candidate set of plant parameters and switch to it (all or nothing).

        Raises ParameterError (nothing changes) for an invalid plant, an RK4-unstable Δt, a
        bad input profile or moment_limit ≤ 0.
        """
        stepper, inputs = self.stepper, self.inputs
        if stepper is None or changed & set(PHYSICS):
            plant = PitchPlant(values["inertia"], values["damping"], values["stiffness"],
                               values["allow_unstable"])
            try:
                check_dt(plant, values["dt"])
            except ParameterError as exc:
                moved = sorted(changed & set(PHYSICS[:4]))
                if self.stepper is None or "dt" in changed or not moved:
                    raise
                raise ParameterError(moved[0], values[moved[0]], f"with dt={values['dt']:g} s (unchanged) "
                                     f"it makes RK4 unstable: dt {exc.rule}; lower dt first") from None
            stepper = Stepper(plant, values["dt"])
        if inputs is None or any(name.startswith("input.") for name in changed):
            inputs = input_from_params(values)
        if values["moment_limit"] <= 0:
            raise ParameterError("moment_limit", values["moment_limit"], "must be > 0")
        if "real_time_factor" in values:
            check_pacing(values["dt"], values["real_time_factor"])
        if self.stepper is not None and stepper.dt != self.stepper.dt:
            self._t_base, self._n_base = self.t, self.n
        if inputs is not self.inputs or stepper is not self.stepper:
            self._block = None
        models = self.flight
        if (stepper.dt != (self.stepper.dt if self.stepper is not None else None)
                or _parts(models) != _parts(flight.FlightModels.from_params(values, stepper.dt, probe=True))):
            models = flight.FlightModels.from_params(values, stepper.dt)
        elif models is not None and changed & set(flight.NAMES):
            models.configure(values)
        self.stepper, self.inputs, self.values = stepper, inputs, dict(values)
        self.end = self._end_step()
        self.flight = models

    @property
    def dt(self):
        """Δt [s]."""
        return self.stepper.dt

    @property
    def t(self):
        """Simulation time t_n [s] of the current state."""
        return self._t_base + (self.n - self._n_base) * self.stepper.dt

    @property
    def finished(self):
        """True once the state with index ``end`` exists."""
        return self.end is not None and self.n >= self.end

    def control_instant(self):
        """True when the command is recomputed for the current state (n % control_period == 0)."""
        return self.n % self.control_period == 0

    def _end_step(self):
        duration = self.values["duration"]
        if duration <= 0:
            return None
        return self._n_base + int(round((duration - self._t_base) / self.stepper.dt))

    def input_moment(self):
        """input(t_n) [N·m], evaluated in blocks on the grid t_base + k·Δt."""
        k = self.n - self._n_base
        block = self._block
        if block is None or not block[0] <= k < block[0] + len(block[1]):
            ks = np.arange(k, k + INPUT_BLOCK)
            values = np.asarray(self.inputs(self._t_base + ks * self.stepper.dt), dtype=float)
            block = self._block = (k, values.tolist())
        return block[1][k - block[0]]

    def _measure(self):
        models = self.flight
        if models is None or models.sensor is None:
            return self.theta, self.q
        return models.sensor.measure(self.theta, self.q)

    def step(self, command):
        """Integrate one step with u = command + input(t_n) held (through the actuator and with
        the air's moment when those models are on); n → n + 1."""
        models = self.flight
        if models is None:
            u = command + self.input_moment()
        else:
            u = (models.actuator.apply(command) if models.actuator is not None else command) + self.input_moment()
            if models.air is not None:
                u += models.air.moment()
        self.theta, self.q = self.stepper.step(self.theta, self.q, u)
        self.n += 1
        self.last_moment = u
        self.steps += 1
        if models is not None and models.sensor is not None:
            self.measured = models.sensor.measure(self.theta, self.q)
        else:
            self.measured = self.theta, self.q

    def reset(self):
        """Back to θ0, q0 at t = 0 (n = 0)."""
        self.theta, self.q = float(self.values["theta0"]), float(self.values["q0"])
        self.n = self._n_base = 0
        self._t_base = 0.0
        self.last_moment = 0.0
        self._block = None
        self.end = self._end_step()
        if self.flight is not None:
            self.flight.reset()
        self.measured = self._measure()
