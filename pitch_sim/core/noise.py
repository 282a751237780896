"""Seeded standard normal sequences, each a pure function of (seed, stream, step index).

e(seed, stream, n) ~ N(0, 1) is the n-th value of stream ``stream`` under ``seed``, from a
counter-based generator: the stream's key k = mix(seed·γ + stream + 1); for the pair m = ⌊n/2⌋
two 64-bit words h₁ = mix(k + (2m + 1)·γ) and h₂ = mix(k + (2m + 2)·γ) (SplitMix64's output
function ``mix`` at those counters, γ = 0x9E3779B97F4A7C15, arithmetic mod 2⁶⁴), two uniforms
u₁ = (⌊h₁/2¹¹⌋ + 1)·2⁻⁵³ ∈ (0, 1] and u₂ = ⌊h₂/2¹¹⌋·2⁻⁵³ ∈ [0, 1), and Box–Muller's two
independent normals: e(2m) = √(−2 ln u₁)·cos(2π u₂), e(2m + 1) = √(−2 ln u₁)·sin(2π u₂).
A step's value needs none of the steps before it: a reset repeats a run, the plant node, the
offline engine and the sweep kernel (``sweep.flight_kernel``, the same operations compiled) see
the same numbers, and a sweep member's seed is one more number. Streams are named in ``STREAMS``.
"""

import math

import numpy as np

#: Steps per generated block (the scalar ``NormalStream.at`` computes a block at a time).
BLOCK = 4096
#: The random sequences of the flight-like loop, one stream each.
STREAMS = {"sensor.theta": 0, "sensor.q": 1, "sensor.q_bias_walk": 2, "air.gust_0": 3, "air.gust_1": 4,
           "air.moment": 5}
#: Seeds are integers in [0, SEED_MAX] (a ROS integer parameter, a YAML number, a sweep value).
SEED_MAX = 2 ** 53
GAMMA = 0x9E3779B97F4A7C15
MIX_1, MIX_2 = 0xBF58476D1CE4E5B9, 0x94D049BB133111EB
MASK = (1 << 64) - 1


def _mix_int(z):
    """SplitMix64's output function on a Python int (mod 2⁶⁴)."""
    z = ((z ^ (z >> 30)) * MIX_1) & MASK
    z = ((z ^ (z >> 27)) * MIX_2) & MASK
    return z ^ (z >> 31)


def stream_key(seed, stream):
    """k = mix(seed·γ + stream + 1) (module doc)."""
    stream = STREAMS[stream] if isinstance(stream, str) else int(stream)
    return _mix_int((int(seed) * GAMMA + stream + 1) & MASK)


def _mix(z):
    z = (z ^ (z >> np.uint64(30))) * np.uint64(MIX_1)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(MIX_2)
    return z ^ (z >> np.uint64(31))


def normals(key, start, count):
    """e(seed, stream, n) for n = start … start + count − 1 of the stream with ``key`` (array)."""
    first = start // 2
    m = np.arange(first, (start + count + 1) // 2, dtype=np.uint64)
    k, g = np.uint64(key), np.uint64(GAMMA)
    h1 = _mix(k + (np.uint64(2) * m + np.uint64(1)) * g)
    h2 = _mix(k + (np.uint64(2) * m + np.uint64(2)) * g)
    u1 = ((h1 >> np.uint64(11)).astype(np.float64) + 1.0) * 2.0 ** -53
    u2 = (h2 >> np.uint64(11)).astype(np.float64) * 2.0 ** -53
    radius, angle = np.sqrt(-2.0 * np.log(u1)), 2.0 * math.pi * u2
    pairs = np.stack((radius * np.cos(angle), radius * np.sin(angle)), axis=1).ravel()
    return pairs[start - 2 * first:start - 2 * first + count]


class NormalStream:
    """e(seed, stream, n) for any n ≥ 0, one cached block at a time (``at(n)``)."""

    def __init__(self, seed, stream):
        self.key = stream_key(seed, stream)
        self._block, self._values = -1, None

    def at(self, n):
        """e(seed, stream, n) as a Python float."""
        block, i = divmod(int(n), BLOCK)
        if block != self._block:
            self._block, self._values = block, normals(self.key, block * BLOCK, BLOCK).tolist()
        return self._values[i]

    def values(self, start, count):
        """e(seed, stream, n) for n = start … start + count − 1 (array)."""
        return normals(self.key, start, count)
