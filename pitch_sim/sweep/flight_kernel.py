"""The flight-like loop in the sweep kernel: the seeded normals of ``core.noise`` and one step of
``sim.plant.PlantSimulation`` with its sensor, actuator and air (``core.sensor``, ``actuator``,
``air``) for every member of a chunk, compiled (numba, ``nogil``).

The operations are the Python models' in the same order, so a member equals ``pitch-sim
simulate`` of its scenario to rounding: the normals of a step are ``sweep.normals``' for all
members of the chunk at once (``fill_normals``). Member parameters come in the rows of ``fpar``
(``FPARAMS``) and the six stream keys in the rows of ``keys`` (uint64, ``noise.stream_key``
order of ``noise.STREAMS``); the state of the delay lines is kept in rings of ``sensor_ring``
and ``actuator_ring`` slots.
"""

import math

import numpy as np
from numba import njit

from . import normals

#: Rows of the flight parameter array, one column per member.
FPARAMS = ("sensor_on", "theta_noise", "q_noise", "q_bias", "walk_sd", "quantization", "sensor_delay",
           "actuator_on", "actuator_delay", "alpha", "max_change", "air_on", "gust_intensity",
           "phi00", "phi01", "phi10", "phi11", "lq00", "lq10", "lq11", "lp00", "lp10", "lp11", "c0", "c1",
           "gust_moment", "moment_noise")
F = {name: i for i, name in enumerate(FPARAMS)}


@njit(nogil=True, cache=True, error_model="numpy")
def streams_on(fpar):
    """Which of the six streams some member of the chunk draws from (``noise.STREAMS`` order)."""
    on = np.zeros(6, np.bool_)
    for r in range(fpar.shape[1]):
        sensor, air_on = fpar[0, r] != 0.0, fpar[11, r] != 0.0
        on[0] |= sensor and fpar[1, r] != 0.0
        on[1] |= sensor and fpar[2, r] != 0.0
        on[2] |= sensor and fpar[4, r] != 0.0
        on[3] |= air_on and fpar[12, r] > 0.0
        on[4] |= air_on and fpar[12, r] > 0.0
        on[5] |= air_on and fpar[26, r] != 0.0
    return on


@njit(nogil=True, cache=True, error_model="numpy")
def fill_normals(keys, on, n, e, fa, ia, fb, ib):
    """Row s of ``e``: stream s's value of step n for every member (n + 1 for the gust filter's
    inputs, streams 3 and 4), for the streams ``on``."""
    for stream in range(6):
        if on[stream]:
            normals.fill(keys[stream], n + 1 if stream == 3 or stream == 4 else n, e[stream], fa, ia, fb, ib)


@njit(nogil=True, cache=True, error_model="numpy")
def start(fpar, keys, bias, gx0, gx1):
    """The models' state at step 0: the bias b_0 and the gust filter's stationary start."""
    for r in range(bias.size):
        bias[r] = fpar[3, r]
        if fpar[11, r] != 0.0 and fpar[12, r] > 0.0:
            e0, e1 = normals.normal(keys[3, r], 0), normals.normal(keys[4, r], 0)
            gx0[r] = fpar[20, r] * e0
            gx1[r] = fpar[21, r] * e0 + fpar[22, r] * e1


@njit(nogil=True, cache=True, error_model="numpy")
def _quantized(x, d):
    return d * np.rint(x / d) if d > 0.0 else x


@njit(nogil=True, cache=True, error_model="numpy")
def measure(fpar, e, n, th, q, bias, ring_th, ring_q, seen_th, seen_q):
    """The sensor's published state of step n for every member (``Sensor.measure``); ``e``: the
    step's normals (``fill_normals``)."""
    size = ring_th.shape[0]
    slot = n % size  # (once a step: the members' ring positions follow by a conditional add)
    for r in range(th.size):
        if fpar[0, r] == 0.0:
            seen_th[r], seen_q[r] = th[r], q[r]
            continue
        y = th[r]
        if fpar[1, r] != 0.0:
            y = y + fpar[1, r] * e[0, r]
        rate = q[r] + bias[r]
        if fpar[2, r] != 0.0:
            rate += fpar[2, r] * e[1, r]
        if fpar[4, r] != 0.0:
            bias[r] += fpar[4, r] * e[2, r]
        ring_th[slot, r] = _quantized(y, fpar[5, r])
        ring_q[slot, r] = _quantized(rate, fpar[5, r])
        d = int(fpar[6, r])
        back = 0 if n < d else (slot - d if slot >= d else slot - d + size)
        seen_th[r], seen_q[r] = ring_th[back, r], ring_q[back, r]


@njit(nogil=True, cache=True, error_model="numpy")
def actuate(fpar, n, command, ring, out):
    """The moment a_n each member's actuator applies for its command c_n (``Actuator.apply``);
    ``out`` holds a_{n−1} and becomes a_n."""
    size = ring.shape[0]
    slot = n % size
    applied = np.empty(command.size)
    for r in range(command.size):
        if fpar[7, r] == 0.0:
            applied[r] = command[r]
            continue
        c = command[r]
        d = int(fpar[8, r])
        if d:
            ring[slot, r] = c
            c = 0.0 if n < d else ring[slot - d if slot >= d else slot - d + size, r]
        alpha = fpar[9, r]
        y = alpha * out[r] + (1.0 - alpha) * c if alpha != 0.0 else c
        limit = fpar[10, r]
        if limit != np.inf:
            change = y - out[r]
            change = -limit if -limit > change else change
            change = limit if limit < change else change
            y = out[r] + change
        out[r] = y
        applied[r] = y
    return applied


@njit(nogil=True, cache=True, error_model="numpy")
def air(fpar, e, gx0, gx1):
    """The air's moment d_n of every member, then its gust filter advanced (``Air.moment``); ``e``:
    the step's normals (``fill_normals``)."""
    d = np.zeros(gx0.size)
    for r in range(gx0.size):
        if fpar[11, r] == 0.0:
            continue
        gust = fpar[12, r] > 0.0
        value = fpar[25, r] * (fpar[12, r] * (fpar[23, r] * gx0[r] + fpar[24, r] * gx1[r])) if gust else 0.0
        if fpar[26, r] != 0.0:
            value += fpar[26, r] * e[5, r]
        if gust:
            e0, e1 = e[3, r], e[4, r]
            x0, x1 = gx0[r], gx1[r]
            gx0[r] = fpar[13, r] * x0 + fpar[14, r] * x1 + fpar[17, r] * e0
            gx1[r] = fpar[15, r] * x0 + fpar[16, r] * x1 + fpar[18, r] * e0 + fpar[19, r] * e1
        d[r] = value
    return d


def pack_flight(members, index, dt):
    """(fpar, keys, sensor ring slots, actuator ring slots) of the members at ``index`` on Δt ``dt``."""
    from ..core import noise
    from ..core.air import sampled_dryden
    from ..core.flight import NAMES, defaults

    base = defaults()
    m = {name: np.asarray(members.get(name, np.full(index.size, base[name])))[index] if name in members
         else np.full(index.size, float(base[name])) for name in NAMES}
    b = index.size
    fpar = np.zeros((len(FPARAMS), b))
    keys = np.zeros((len(noise.STREAMS), b), dtype=np.uint64)
    sensor_on = np.zeros(b, bool)
    for name in ("theta_noise", "q_noise", "q_bias", "q_bias_walk", "quantization", "delay_steps"):
        sensor_on |= m[f"sensor.{name}"] != 0
    fpar[F["sensor_on"]] = sensor_on
    fpar[F["theta_noise"]], fpar[F["q_noise"]] = m["sensor.theta_noise"], m["sensor.q_noise"]
    fpar[F["q_bias"]], fpar[F["quantization"]] = m["sensor.q_bias"], m["sensor.quantization"]
    fpar[F["walk_sd"]] = m["sensor.q_bias_walk"] * math.sqrt(dt)
    fpar[F["sensor_delay"]] = m["sensor.delay_steps"]
    fpar[F["actuator_on"]] = ((m["actuator.delay_steps"] != 0) | (m["actuator.time_constant"] != 0)
                              | (m["actuator.rate_limit"] != np.inf))
    fpar[F["actuator_delay"]] = m["actuator.delay_steps"]
    tau = m["actuator.time_constant"]
    fpar[F["alpha"]] = np.array([math.exp(-dt / x) if x > 0 else 0.0 for x in tau])
    fpar[F["max_change"]] = m["actuator.rate_limit"] * dt
    fpar[F["air_on"]] = (m["air.gust_intensity"] != 0) | (m["air.moment_noise"] != 0)
    fpar[F["gust_intensity"]] = m["air.gust_intensity"]
    fpar[F["gust_moment"]], fpar[F["moment_noise"]] = m["air.gust_moment"], m["air.moment_noise"]
    filters = {}
    for r in range(b):
        sigma = float(m["air.gust_intensity"][r])
        if sigma > 0:
            spec = (sigma, float(m["air.gust_length"][r]), float(m["air.airspeed"][r]))
            if spec not in filters:
                phi, lq, lp, c = sampled_dryden(*spec, dt)
                filters[spec] = (phi.tolist(), lq.tolist(), lp.tolist(), (c / sigma).ravel().tolist())
            (p00, p01), (p10, p11) = filters[spec][0]
            (l00, _), (l10, l11) = filters[spec][1]
            (s00, _), (s10, s11) = filters[spec][2]
            c0, c1 = filters[spec][3]
            for name, value in zip(("phi00", "phi01", "phi10", "phi11", "lq00", "lq10", "lq11", "lp00", "lp10", "lp11",
                                    "c0", "c1"), (p00, p01, p10, p11, l00, l10, l11, s00, s10, s11, c0, c1)):
                fpar[F[name], r] = value
        seed = int(m["seed"][r])
        for stream, row in noise.STREAMS.items():
            keys[row, r] = noise.stream_key(seed, stream)
    sensor_ring = int(np.max(m["sensor.delay_steps"], initial=0)) + 1
    actuator_ring = int(np.max(m["actuator.delay_steps"], initial=0)) + 1
    return fpar, keys, sensor_ring, actuator_ring
