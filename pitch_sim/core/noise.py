"""Seeded standard normal sequences, each a pure function of (seed, stream, step index).

e(seed, stream, n) ~ N(0, 1) is the n-th value of stream ``stream`` under ``seed``. Values come
in blocks of ``BLOCK`` steps from numpy's counter-based Philox generator keyed by (seed,
stream) with its counter at the block index, so a step's value needs none of the steps before
it: a reset repeats a run, the plant node and the offline engine see the same numbers, and a
sweep member's seed is one more number. Streams are named in ``STREAMS``.
"""

import numpy as np

#: Steps per generated block.
BLOCK = 4096
#: The random sequences of the flight-like loop, one stream each.
STREAMS = {"sensor.theta": 0, "sensor.q": 1, "sensor.q_bias_walk": 2, "air.gust_0": 3, "air.gust_1": 4,
           "air.moment": 5}
#: Seeds are integers in [0, SEED_MAX] (a ROS integer parameter, a YAML number, a sweep value).
SEED_MAX = 2 ** 53


def normal_block(seed, stream, block):
    """The ``block``-th block of BLOCK standard normals of (seed, stream) (float64 array)."""
    key = np.array([int(seed), int(stream)], dtype=np.uint64)
    return np.random.Generator(np.random.Philox(key=key, counter=int(block) << 128)).standard_normal(BLOCK)


class NormalStream:
    """e(seed, stream, n) for any n ≥ 0, one cached block at a time (``at(n)``)."""

    def __init__(self, seed, stream):
        self.seed, self.stream = int(seed), STREAMS[stream] if isinstance(stream, str) else int(stream)
        self._block, self._values = -1, None

    def at(self, n):
        """e(seed, stream, n) as a Python float."""
        block, i = divmod(int(n), BLOCK)
        if block != self._block:
            self._block, self._values = block, normal_block(self.seed, self.stream, block).tolist()
        return self._values[i]

    def values(self, start, count):
        """e(seed, stream, n) for n = start … start + count − 1 (array)."""
        first, last = start // BLOCK, (start + count - 1) // BLOCK
        joined = np.concatenate([normal_block(self.seed, self.stream, b) for b in range(first, last + 1)])
        return joined[start - first * BLOCK:start - first * BLOCK + count]
