"""The flight-like loop around the ideal plant: sensor, actuator and air, built from the plant's
parameters (ROS-free).

``FlightModels.from_params`` gives None when every model is off (the default: the ideal loop,
bit-identical to a run without them), else the parts that are on. One step n of the loop, as
the plant node and the offline engine both run it (``sim.plant.PlantSimulation.step``):

    u_n = actuator(c_n) + input(t_n) + air_n,   x_{n+1} = Φ x_n + Γ u_n,   published: sensor(x_{n+1}).

Seeds: ``seed`` (an integer) makes every random sequence a pure function of (seed, step index)
(``noise``). Units: ``sensor``, ``actuator``, ``air`` module docs.
"""

from dataclasses import dataclass

from . import actuator, air, sensor
from .actuator import Actuator
from .air import Air
from .sensor import Sensor

#: Every plant parameter of the flight-like loop.
NAMES = ("seed",) + tuple(f"sensor.{n}" for n in sensor.NAMES) + tuple(f"actuator.{n}" for n in actuator.NAMES) \
    + tuple(f"air.{n}" for n in air.NAMES)


@dataclass
class FlightModels:
    """The parts that are on (None for an ideal part)."""

    sensor: Sensor | None
    actuator: Actuator | None
    air: Air | None

    @classmethod
    def from_params(cls, values, dt, probe=False):
        """The models of the flat plant parameters ``values`` (missing names: off), or None.
        ``probe``: only say which parts are on (``True`` in place of each part)."""
        if not any(part.wanted(values) for part in (Sensor, Actuator, Air)):
            return None
        full = {**defaults(), **values}
        seed = int(full["seed"])
        make = {Sensor: lambda: Sensor(full, dt, seed), Actuator: lambda: Actuator(full, dt),
                Air: lambda: Air(full, dt, seed)}
        return cls(*((True if probe else make[part]()) if part.wanted(full) else None
                     for part in (Sensor, Actuator, Air)))

    def configure(self, values):
        """Take the live parameters' new values."""
        full = {**defaults(), **values}
        for part in (self.sensor, self.actuator, self.air):
            if part is not None:
                part.configure(full)

    def reset(self):
        """Every part back to step 0."""
        for part in (self.sensor, self.actuator, self.air):
            if part is not None:
                part.reset()


def defaults():
    """{name: default} of the flight-like loop's parameters (from the plant table)."""
    from .parameters import PLANT
    return {p.name: p.default for p in PLANT if p.name in NAMES}


def active(values):
    """{name: value} of the flight parameters in ``values`` that differ from their defaults."""
    base = defaults()
    return {name: values[name] for name in NAMES if name in values and values[name] != base[name]}
