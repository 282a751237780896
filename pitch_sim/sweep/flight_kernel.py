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
from collections import namedtuple

import numpy as np
from numba import njit

from . import normals
from .running import HELD, PAD, Q, THETA, rows

#: Rows of the flight parameter array, one column per member.
FPARAMS = ("sensor_on", "theta_noise", "q_noise", "q_bias", "walk_sd", "quantization", "sensor_delay",
           "actuator_on", "actuator_delay", "alpha", "max_change", "air_on", "gust_intensity",
           "phi00", "phi01", "phi10", "phi11", "lq00", "lq10", "lq11", "lp00", "lp10", "lp11", "c0", "c1",
           "gust_moment", "moment_noise")
F = {name: i for i, name in enumerate(FPARAMS)}
#: Rows of the models' per-member state (one 2-D array: one base pointer for the compiler): the
#: gyro bias b_n, the state the controller sees, the actuator's output a_{n−1} → a_n, the moment
#: applied, the air's moment d_n and the gust filter's state.
ROWS = ("bias", "seen_th", "seen_q", "a_out", "applied", "d", "gx0", "gx1")
BIAS, SEEN_TH, SEEN_Q, A_OUT, APPLIED, D, GX0, GX1 = range(8)
#: A chunk's model state: ``rows`` (ROWS), the delay lines' rings (slot, member), the streams in
#: use, the step's normals ``e`` (stream, member), the pairs made (``fill_normals``), scratch
#: arrays with their uint64 views, and ``chunk_plan``.
FlightState = namedtuple("FlightState", "rows ring_th ring_q ring_a on pairs paired fa ia fb ib fc plan")


@njit(nogil=True, cache=True, error_model="numpy")
def new_state(fpar, keys, sensor_ring, actuator_ring):
    """The models' state of a chunk at step 0 (``start``)."""
    b = fpar.shape[1]
    fa, fb = np.zeros(b), np.zeros(b)
    fs = FlightState(rows(len(ROWS), b), rows(sensor_ring, b), rows(sensor_ring, b), rows(actuator_ring, b),
                     streams_on(fpar), np.zeros((2, 6, b + PAD)),
                     np.full(6, -1), fa, fa.view(np.uint64), fb, fb.view(np.uint64), np.zeros(b), chunk_plan(fpar))
    start(fpar, keys, fs.rows)
    return fs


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
def fill_normals(keys, n, fs):
    """Row s of ``e``: stream s's value of step n for every member (n + 1 for the gust filter's
    inputs, streams 3 and 4), for the streams ``on``. A pair's two values are made at once
    (``normals.fill_pair``) and kept in ``pairs[0 or 1, s]``; ``paired[s]``: the pair there."""
    on, pairs, paired, fa, ia, fb, ib, fc = fs.on, fs.pairs, fs.paired, fs.fa, fs.ia, fs.fb, fs.ib, fs.fc
    for stream in range(6):
        if on[stream]:
            i = n + 1 if stream == 3 or stream == 4 else n
            if paired[stream] != i >> 1:
                normals.fill_pair(keys[stream], i >> 1, pairs[0, stream], pairs[1, stream], fa, ia, fb, ib, fc)
                paired[stream] = i >> 1


@njit(nogil=True, cache=True, error_model="numpy")
def start(fpar, keys, rows):
    """The models' state at step 0: the bias b_0 and the gust filter's stationary start."""
    for r in range(fpar.shape[1]):
        rows[BIAS, r] = fpar[3, r]
        if fpar[11, r] != 0.0 and fpar[12, r] > 0.0:
            e0, e1 = normals.normal(keys[3, r], 0), normals.normal(keys[4, r], 0)
            rows[GX0, r] = fpar[20, r] * e0
            rows[GX1, r] = fpar[21, r] * e0 + fpar[22, r] * e1


@njit(nogil=True, cache=True, error_model="numpy")
def chunk_plan(fpar):
    """What the chunk's members share, so that a step's loops need no per-member branch and
    vectorise: [0] the delay of every sensing member (−1: they differ), [1] the actuator delay
    of every member (0 without an actuator; −1: they differ), [2] 1 when some member quantizes."""
    plan = np.zeros(3, np.int64)
    sensor_delay, actuator_delay = -2, -2
    for r in range(fpar.shape[1]):
        if fpar[0, r] != 0.0:
            d = int(fpar[6, r])
            sensor_delay = d if (sensor_delay == -2 or sensor_delay == d) else -1
            if fpar[5, r] > 0.0:
                plan[2] = 1
        d = int(fpar[8, r]) if fpar[7, r] != 0.0 else 0
        actuator_delay = d if (actuator_delay == -2 or actuator_delay == d) else -1
    plan[0] = 0 if sensor_delay == -2 else sensor_delay
    plan[1] = 0 if actuator_delay == -2 else actuator_delay
    return plan


@njit(inline="always", nogil=True, cache=True, error_model="numpy")
def _back(n, slot, d, size):
    """The ring slot of step n − d (of step 0 while n < d)."""
    return 0 if n < d else (slot - d if slot >= d else slot - d + size)


@njit(inline="always", nogil=True, cache=True, error_model="numpy")
def _quantized(v, step):
    """step·rint(v/step) (Sensor._quantized); v itself without a step, or where v/step is not
    finite (a step below v's float resolution: 4.9e-324)."""
    if step > 0.0:
        k = v / step
        if np.isfinite(k):
            return step * np.rint(k)
    return v


@njit(nogil=True, cache=True, error_model="numpy")
def measure(fpar, n, m, fs):
    """The sensor's published state of step n for every member (``Sensor.measure``) in rows
    SEEN_TH, SEEN_Q; the true state is rows THETA, Q of the kernel's ``m``; the step's normals
    are ``fs.e`` (``fill_normals``). A member without sensor sees the true state."""
    e, x, ring_th, ring_q, plan = fs.pairs[n & 1], fs.rows, fs.ring_th, fs.ring_q, fs.plan
    size = ring_th.shape[0]
    slot = n % size  # (once a step: the members' ring positions follow by a conditional add)
    for r in range(fpar.shape[1]):  # (selects, not branches: one SIMD loop)
        th = m[THETA, r]
        sd = fpar[1, r]
        y = th + sd * e[0, r] if sd != 0.0 else th
        rate = m[Q, r] + x[BIAS, r]
        sd = fpar[2, r]
        rate = rate + sd * e[1, r] if sd != 0.0 else rate
        sd = fpar[4, r]
        x[BIAS, r] = x[BIAS, r] + sd * e[2, r] if sd != 0.0 else x[BIAS, r]
        ring_th[slot, r] = y
        ring_q[slot, r] = rate
    if plan[2]:
        for r in range(fpar.shape[1]):
            step = fpar[5, r]
            ring_th[slot, r] = _quantized(ring_th[slot, r], step)
            ring_q[slot, r] = _quantized(ring_q[slot, r], step)
    if plan[0] >= 0:
        back = _back(n, slot, plan[0], size)
        for r in range(fpar.shape[1]):
            sensing = fpar[0, r] != 0.0
            x[SEEN_TH, r] = ring_th[back, r] if sensing else m[THETA, r]
            x[SEEN_Q, r] = ring_q[back, r] if sensing else m[Q, r]
    else:
        for r in range(fpar.shape[1]):
            back = _back(n, slot, int(fpar[6, r]), size)
            sensing = fpar[0, r] != 0.0
            x[SEEN_TH, r] = ring_th[back, r] if sensing else m[THETA, r]
            x[SEEN_Q, r] = ring_q[back, r] if sensing else m[Q, r]


@njit(nogil=True, cache=True, error_model="numpy")
def actuate(fpar, n, m, fs):
    """Row APPLIED: the moment a_n each member's actuator applies for its command c_n (row HELD
    of the kernel's ``m``; ``Actuator.apply``); row A_OUT holds a_{n−1} and becomes a_n. A
    member without actuator has no delay, α = 0 and an infinite rate limit: a_n = c_n."""
    x, ring, plan = fs.rows, fs.ring_a, fs.plan
    size = ring.shape[0]
    slot = n % size
    d = plan[1]
    if d > 0:
        back = slot - d if slot >= d else slot - d + size
        for r in range(fpar.shape[1]):
            ring[slot, r] = m[HELD, r]
            x[APPLIED, r] = 0.0 if n < d else ring[back, r]
    elif d == 0:
        for r in range(fpar.shape[1]):
            x[APPLIED, r] = m[HELD, r]
    else:
        for r in range(fpar.shape[1]):
            dr = int(fpar[8, r]) if fpar[7, r] != 0.0 else 0
            ring[slot, r] = m[HELD, r]
            x[APPLIED, r] = m[HELD, r] if dr == 0 else (0.0 if n < dr else ring[slot - dr if slot >= dr else
                                                                                slot - dr + size, r])
    for r in range(fpar.shape[1]):
        c = x[APPLIED, r]
        alpha = fpar[9, r]
        y = alpha * x[A_OUT, r] + (1.0 - alpha) * c if alpha != 0.0 else c
        limit = fpar[10, r]
        change = y - x[A_OUT, r]
        change = -limit if -limit > change else change
        change = limit if limit < change else change
        y = x[A_OUT, r] + change if limit != np.inf else y
        x[A_OUT, r] = y
        x[APPLIED, r] = y


@njit(nogil=True, cache=True, error_model="numpy")
def air(fpar, n, fs):
    """Row D: the air's moment d_n of every member, then its gust filter advanced
    (``Air.moment``); the step's normals are ``fs.e`` (``fill_normals``)."""
    e, ahead, x = fs.pairs[n & 1], fs.pairs[(n + 1) & 1], fs.rows
    for r in range(fpar.shape[1]):
        gust = fpar[12, r] > 0.0
        x0, x1 = x[GX0, r], x[GX1, r]
        value = fpar[25, r] * (fpar[12, r] * (fpar[23, r] * x0 + fpar[24, r] * x1)) if gust else 0.0
        noise = fpar[26, r]
        value = value + noise * e[5, r] if noise != 0.0 else value
        e0, e1 = ahead[3, r], ahead[4, r]
        n0 = fpar[13, r] * x0 + fpar[14, r] * x1 + fpar[17, r] * e0
        n1 = fpar[15, r] * x0 + fpar[16, r] * x1 + fpar[18, r] * e0 + fpar[19, r] * e1
        x[GX0, r] = n0 if gust else x0
        x[GX1, r] = n1 if gust else x1
        x[D, r] = value if fpar[11, r] != 0.0 else 0.0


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
