"""What a sweep varies: values, ranges (grid axes) and distributions (Monte Carlo) per parameter.

Each sweepable parameter takes one of

    VALUE                    a constant (replaces the scenario's value)
    A,B,C                    a grid axis with these values
    START:STOP:COUNT         a grid axis of COUNT evenly spaced values (numpy.linspace)
    normal:MEAN:STD          a Monte Carlo draw per member (Gaussian)
    uniform:LOW:HIGH         a Monte Carlo draw per member (uniform on [LOW, HIGH))

The members are the Cartesian product of the grid axes (in ``PARAMETERS`` order) times
``samples`` Monte Carlo draws when any parameter has a distribution (numpy's default_rng
seeded with ``seed``, one stream per parameter in ``PARAMETERS`` order). Units are those of
the scenario parameters (``parameters.PLANT``/``CONTROLLER``); every member is checked
against the same ranges. A whole-valued parameter (the delays, the models' seed) takes whole
values; its draws are rounded to the nearest whole value (``numpy.rint``) and clipped to the
parameter's range, whose interior must hold a normal's MEAN and a uniform's LOW and HIGH.

Seeds (``run_seed``): ``--seed N`` is the run's seed, as in ``pitch-sim simulate``: the models'
seed of every member and the seed of the draws; ``--noise-seed`` (the plant's ``seed`` by the
flag rule of the sweep) sweeps the models' seed, and ``--seed`` then seeds the draws only.
"""

import math
from dataclasses import dataclass

import numpy as np

from ..base.validation import ParameterError, shown
from ..core import flight, parameters

#: name -> (flag, node table, parameter name in that table).
PARAMETERS = {
    "inertia": ("inertia", "plant", "inertia"), "damping": ("damping", "plant", "damping"),
    "stiffness": ("stiffness", "plant", "stiffness"), "dt": ("dt", "plant", "dt"),
    "theta0": ("theta0", "plant", "theta0"), "q0": ("q0", "plant", "q0"),
    "magnitude": ("input-magnitude", "plant", "input.magnitude"),
    "kp": ("kp", "controller", "kp"), "kd": ("kd", "controller", "kd"), "ki": ("ki", "controller", "ki"),
    "theta_ref": ("theta-ref", "controller", "theta_ref"),
    "feedforward_stiffness": ("feedforward-stiffness", "controller", "feedforward_stiffness"),
    "moment_limit": ("moment-limit", "controller", "moment_limit"),
    "integral_limit": ("integral-limit", "controller", "integral_limit"),
}
#: The flight-like models' plant parameters by the flag rule (sensor.q_noise -> --sensor-q-noise);
#: the models' seed as an axis is --noise-seed (--seed is the run's seed: ``run_seed``).
PARAMETERS.update({name: ("noise-seed" if name == "seed" else name.replace(".", "-").replace("_", "-"), "plant", name)
                   for name in flight.NAMES})
FORMS = "VALUE, A,B,..., START:STOP:COUNT, normal:MEAN:STD or uniform:LOW:HIGH"
#: Most values of one grid axis (the product of the axes is checked against the memory budget).
MAX_AXIS = 1_000_000
DISTRIBUTIONS = ("normal", "uniform")


@dataclass(frozen=True)
class Axis:
    """One parameter's sweep: ``values`` (grid or constant) or a distribution (kind, a, b)."""

    name: str
    values: tuple = ()
    distribution: str = ""
    a: float = math.nan
    b: float = math.nan

    @property
    def is_grid(self):
        return not self.distribution and len(self.values) > 1

    def describe(self):
        if self.distribution:
            return f"{self.distribution}:{self.a:g}:{self.b:g}"
        return ",".join(f"{v:g}" for v in self.values)


def param(name):
    """The parameters.Param of a sweepable name."""
    _, node, key = PARAMETERS[name]
    table = parameters.PLANT if node == "plant" else parameters.CONTROLLER
    return next(p for p in table if p.name == key)


def parse_axis(name, text):
    """Axis from one flag's text (module doc); ParameterError naming the flag otherwise."""
    flag = "--" + PARAMETERS[name][0]
    text = str(text).strip()
    parts = text.split(":")
    try:
        if parts[0].lower() in DISTRIBUTIONS:
            if len(parts) != 3:
                raise ValueError
            a, b = float(parts[1]), float(parts[2])
            if not (math.isfinite(a) and math.isfinite(b)):
                raise ValueError
            kind = parts[0].lower()
            if kind == "normal" and b < 0 or kind == "uniform" and b < a:
                raise ParameterError(flag, text, "needs STD >= 0 (normal) or HIGH >= LOW (uniform)")
            if name == "dt":
                raise ParameterError(flag, text, "dt takes values or a range, not a distribution "
                                     "(each distinct dt is its own time grid)")
            p = param(name)
            if _whole(p):
                inside = (a,) if kind == "normal" else (a, b)
                if not all(p.low <= v <= p.high for v in inside):
                    raise ParameterError(flag, text, f"needs its {'MEAN' if kind == 'normal' else 'LOW and HIGH'} in "
                                         f"{p.range_text()} (draws are rounded to whole values and clipped "
                                         "to that range)")
            return Axis(name, distribution=kind, a=a, b=b)
        if len(parts) == 3:
            start, stop, count = float(parts[0]), float(parts[1]), parts[2]
            if not count.isdigit() or int(count) < 1:
                raise ParameterError(flag, text, "START:STOP:COUNT needs a whole COUNT >= 1")
            if int(count) > MAX_AXIS:
                raise ParameterError(flag, text, f"COUNT must be at most {MAX_AXIS:,} values per axis")
            if not (math.isfinite(start) and math.isfinite(stop) and math.isfinite(stop - start)):
                raise ParameterError(flag, text, "START:STOP:COUNT needs finite START and STOP, "
                                     "and a finite STOP - START (a range's ends must be finite)")
            values = tuple(float(v) for v in np.linspace(start, stop, int(count)))
        elif len(parts) == 1:
            values = tuple(float(v) for v in text.split(","))
        else:
            raise ValueError
    except ParameterError:
        raise  # (a ValueError too: the specific rule, not the generic forms)
    except ValueError:
        raise ParameterError(flag, text, f"must be {FORMS}") from None
    return Axis(name, values=values)


def count(axes, samples=1):
    """Members of a sweep (the product of the grid axes, times ``samples`` with a distribution),
    computed without allocating them; ParameterError for samples that are not a whole number >= 1."""
    grid = [a for a in axes if a.is_grid]
    random = any(a.distribution for a in axes)
    if random and not (isinstance(samples, int) and samples >= 1):
        raise ParameterError("--samples", samples, "must be a whole number >= 1")
    members = 1
    for a in grid:
        members *= len(a.values)
    return members * (samples if random else 1)


def build(axes, base, samples=1, seed=0):
    """(members {name: flat array}, grid shape, grid axes, random axes) for ``axes`` over ``base``.

    ``base`` gives every name's value where no axis is set; the members' shape is the grid
    shape, plus (samples,) when there is a distribution.
    """
    grid = [a for a in axes if a.is_grid]
    random = [a for a in axes if a.distribution]
    shape = tuple(len(a.values) for a in grid)
    if random:
        if not (isinstance(samples, int) and samples >= 1):
            raise ParameterError("--samples", samples, "must be a whole number >= 1")
        shape += (samples,)
    size = int(np.prod(shape)) if shape else 1
    members = {name: np.full(size, float(base[name])) for name in PARAMETERS}
    for a in axes:
        if not a.is_grid and not a.distribution:
            members[a.name][:] = a.values[0]
    mesh = np.meshgrid(*(np.asarray(a.values) for a in grid), indexing="ij") if grid else []
    for a, values in zip(grid, mesh):
        members[a.name] = np.broadcast_to(values[..., None] if random else values, shape).reshape(-1).copy()
    streams = np.random.SeedSequence(seed).spawn(len(PARAMETERS))
    for a in random:
        rng = np.random.default_rng(streams[list(PARAMETERS).index(a.name)])
        draw = rng.normal(a.a, a.b, size) if a.distribution == "normal" else rng.uniform(a.a, a.b, size)
        p = param(a.name)
        if _whole(p):  # whole-valued: the nearest whole value, clipped to the range (module doc)
            draw = np.clip(np.rint(draw), p.low, p.high)
        members[a.name] = draw
    for a in axes:
        _check_range(a, members[a.name])
    return members, shape, grid, random


def run_seed(axes, text):
    """(axes, the draws' seed) for the sweep's ``--seed`` text (module doc): None keeps the
    scenario's models' seed and draws from 0; N, a whole number in the plant seed's range, becomes
    the models' seed of every member (a constant axis) unless an axis of it (--noise-seed) is given,
    and seeds the draws."""
    axes = list(axes)
    if text is None:
        return axes, 0
    p = param("seed")
    rule = "must be a whole number in [0, 2^53] (the run's seed: the models' and the draws')"
    try:
        seed = int(str(text).strip())
    except ValueError:
        raise ParameterError("--seed", text, f"{rule}; sweep the models' seed with --noise-seed") from None
    if not p.low <= seed <= p.high:
        raise ParameterError("--seed", seed, rule)
    if not any(a.name == "seed" for a in axes):
        axes.append(Axis("seed", values=(float(seed),)))
    return axes, seed


def _whole(p):
    """True for a whole-valued parameter (an int default, not a bool)."""
    return isinstance(p.default, int) and not isinstance(p.default, bool)


def _check_range(axis, values):
    p = param(axis.name)
    flag = "--" + PARAMETERS[axis.name][0]
    bad = ~np.isfinite(values) & ~np.isposinf(values) if p.high == math.inf else ~np.isfinite(values)
    bad |= (values < p.low) | (values > p.high)
    if _whole(p):
        whole = np.isfinite(values) & (values == np.round(values))
        if not whole.all():
            raise ParameterError(flag, axis.describe(), f"must be whole numbers (first: {shown(values[np.argmax(~whole)])})")
    if bad.any():
        raise ParameterError(flag, axis.describe(),
                             f"{int(bad.sum())} of {values.size} members fall outside "
                             f"[{p.low:g}, {p.high:g}] {p.unit} (first: {shown(values[np.argmax(bad)])})")
