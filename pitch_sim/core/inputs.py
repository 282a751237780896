"""Input moment profiles u(t) [N·m], evaluated at the start of each step and held over it.

Each profile is a callable on a float or a numpy array of times [s]. ``make_input``
builds one from a mapping such as ``{"type": "step", "time": 2.0, "magnitude": 1.0}``.
``final_moment()`` is the constant the profile ends at (step: magnitude; pulse, doublet,
chirp, zero: 0; sine: None, it never ends constant) and ``constant_from()`` the time [s] from
which it holds that value (None for a sine); the final value of a run is built on them.
"""

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from ..base.validation import ParameterError, finite, non_negative, positive

#: Times within this of a switching instant count as at or after it [s].
TIME_EPS = 1e-9


def _on(t, start):
    return np.asarray(t) >= start - TIME_EPS


def _scalar_or_array(t, value):
    return float(value) if np.ndim(t) == 0 else np.asarray(value, dtype=float)


@dataclass(frozen=True)
class Zero:
    """u(t) = 0."""

    def __call__(self, t):
        return _scalar_or_array(t, np.zeros_like(np.asarray(t, dtype=float)))

    def final_moment(self):
        return 0.0

    def constant_from(self):
        return -math.inf


@dataclass(frozen=True)
class _Timed:
    """Base of the profiles that start at ``time`` [s] with amplitude ``magnitude`` [N·m]."""

    time: float = 2.0
    magnitude: float = 1.0

    def __post_init__(self):
        finite("input.time", self.time)
        finite("input.magnitude", self.magnitude)


@dataclass(frozen=True)
class Step(_Timed):
    """u = magnitude for t ≥ time, else 0 (study: time = 2 s, magnitude = 1 N·m)."""

    def __call__(self, t):
        return _scalar_or_array(t, np.where(_on(t, self.time), self.magnitude, 0.0))

    def final_moment(self):
        return float(self.magnitude)

    def constant_from(self):
        return float(self.time)


@dataclass(frozen=True)
class _Windowed(_Timed):
    width: float = 0.5

    def __post_init__(self):
        super().__post_init__()
        positive("input.width", self.width)


@dataclass(frozen=True)
class Pulse(_Windowed):
    """u = magnitude for time ≤ t < time + width, else 0."""

    def __call__(self, t):
        inside = _on(t, self.time) & ~_on(t, self.time + self.width)
        return _scalar_or_array(t, np.where(inside, self.magnitude, 0.0))

    def final_moment(self):
        return 0.0

    def constant_from(self):
        return float(self.time + self.width)


@dataclass(frozen=True)
class Doublet(_Windowed):
    """u = +magnitude on [time, time + width), −magnitude on [time + width, time + 2·width)."""

    def __call__(self, t):
        first = _on(t, self.time) & ~_on(t, self.time + self.width)
        second = _on(t, self.time + self.width) & ~_on(t, self.time + 2 * self.width)
        return _scalar_or_array(t, np.where(first, self.magnitude, np.where(second, -self.magnitude, 0.0)))

    def final_moment(self):
        return 0.0

    def constant_from(self):
        return float(self.time + 2 * self.width)


@dataclass(frozen=True)
class Sine(_Timed):
    """u = magnitude·sin(2π·frequency·(t − time)) for t ≥ time, else 0 (frequency in Hz)."""

    time: float = 0.0
    frequency: float = 1.0

    def __post_init__(self):
        super().__post_init__()
        non_negative("input.frequency", self.frequency)

    def __call__(self, t):
        tau = np.asarray(t, dtype=float) - self.time
        value = self.magnitude * np.sin(2 * math.pi * self.frequency * tau)
        return _scalar_or_array(t, np.where(_on(t, self.time), value, 0.0))

    def final_moment(self):
        """None: a sine never ends constant (0 only if its magnitude or frequency is 0)."""
        return 0.0 if self.magnitude == 0.0 or self.frequency == 0.0 else None

    def constant_from(self):
        return -math.inf if self.final_moment() is not None else None


@dataclass(frozen=True)
class Chirp(_Timed):
    """Linear chirp from frequency to frequency_end [Hz] over duration [s] starting at time."""

    time: float = 0.0
    frequency: float = 0.1
    frequency_end: float = 2.0
    duration: float = 10.0

    def __post_init__(self):
        super().__post_init__()
        non_negative("input.frequency", self.frequency)
        non_negative("input.frequency_end", self.frequency_end)
        positive("input.duration", self.duration)

    def __call__(self, t):
        tau = np.asarray(t, dtype=float) - self.time
        rate = (self.frequency_end - self.frequency) / self.duration
        phase = 2 * math.pi * (self.frequency * tau + 0.5 * rate * tau * tau)
        inside = _on(t, self.time) & ~_on(t, self.time + self.duration)
        return _scalar_or_array(t, np.where(inside, self.magnitude * np.sin(phase), 0.0))

    def final_moment(self):
        return 0.0

    def constant_from(self):
        return float(self.time + self.duration)


PROFILES = {"none": Zero, "zero": Zero, "step": Step, "pulse": Pulse,
            "doublet": Doublet, "sine": Sine, "chirp": Chirp}


def make_input(spec):
    """Build a profile from ``{"type": name, **fields}``; unknown names or fields are errors."""
    spec = dict(spec or {})
    kind = str(spec.pop("type", "none")).lower()
    if kind not in PROFILES:
        raise ParameterError("input.type", kind, f"must be one of {', '.join(sorted(PROFILES))}")
    cls = PROFILES[kind]
    allowed = {f.name for f in fields(cls)}
    unknown = set(spec) - allowed
    if unknown:
        raise ParameterError(f"input.{sorted(unknown)[0]}", spec[sorted(unknown)[0]],
                             f"is not a field of the '{kind}' input (fields: {', '.join(sorted(allowed)) or 'none'})")
    return cls(**{k: finite(f"input.{k}", v) for k, v in spec.items()})


def describe_input(profile):
    """Inverse of ``make_input``: a plain mapping with the profile's type and fields."""
    name = next(k for k, v in PROFILES.items() if v is type(profile) and k != "zero")
    return {"type": name, **asdict(profile)}


def step_time(profile):
    """Time of the first change of the input [s], or None for the zero input."""
    return None if isinstance(profile, Zero) else float(profile.time)
