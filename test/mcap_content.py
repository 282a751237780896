"""MCAP *content* for the fuzz families (test_input_families.py, bench/fuzz_inputs.py): logs written
with the mcap and mcap_ros2 writer libraries (no rclpy) from the offline engine's trajectory of a
scenario, then mutated in what they say rather than in their bytes (bench/fuzz.py damages the
bytes): joint names, order and duplicates, header stamps, values, array lengths, schema names,
extra channels, namespaces, the scenario in the metadata record.

``Base(scenario)`` holds the states as the plant publishes them (state n carries θ_n, q_n and the
applied moment u_{n−1}; command n on pitch/moment; stamps n·Δt, log times 1 s + 2n ns and + 1 ns)
and their CDR encodings; ``write(path, base, mutation)`` writes one log, re-encoding only the
messages a mutation touched. Each entry of ``MUTATIONS`` is ``(apply, rule)``: ``apply(log, rng)``
edits a ``Log`` (lists of message dicts, topics, schema names, metadata), and ``rule`` says what a
reader must make of the result:

* ``same``: the log says what the intact one says (extra joints, another joint order, extra
  channels, another chunking or compression, one namespace for the whole loop): analyze's metrics
  and identify's estimates equal the intact log's, exit 0 and no note needed;
* ``refuse_or_note``: the content is wrong (no or a duplicate ``pitch`` joint, arrays of the
  wrong length, NaN/inf/1e308, time going backwards or standing still, a gap, nanosecond
  spacing, swapped schema names, a scenario the log was not flown with): a reader refuses it in
  one line or says what it found; exit 0 with the intact log's answer and no note is a silent
  wrong result;
* ``same_or_refuse``: arrays longer than the names (or names longer than the arrays, pitch's
  own entries present), stamps on an epoch-like clock: the intact answer (times to 1 µs), a
  refusal, or a note;
* ``any``: no oracle beyond the common rules (analyze on jittered stamps);
* ``two_loops``: two loops in one file: analyze gives one row (and folder) per loop, identify
  and the replay's relative topics need a namespace.
"""

import copy
import math

import numpy as np

JOINT_STATE = "sensor_msgs/msg/JointState"
FLOAT64 = "std_msgs/msg/Float64"
STRING = "std_msgs/msg/String"


def definition(type_name):
    from pitch_sim.logs import rosbag_schema
    return rosbag_schema.full_definition(type_name)


_ENCODERS = {}


def encoder(schema_name, text):
    """mcap_ros2's CDR encoder of the type ``schema_name`` defined by ``text``."""
    key = (schema_name, text)
    if key not in _ENCODERS:
        from mcap_ros2._dynamic import serialize_dynamic
        _ENCODERS[key] = serialize_dynamic(schema_name, text)[schema_name]
    return _ENCODERS[key]


def state_msg(stamp_ns, names, pos, vel, eff):
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return {"header": {"stamp": {"sec": sec, "nanosec": nsec}, "frame_id": ""}, "name": list(names),
            "position": list(pos), "velocity": list(vel), "effort": list(eff)}


class Base:
    """The intact log's messages (dicts and CDR bytes) for ``scenario`` (module doc)."""

    def __init__(self, scenario):
        from pitch_sim.sim.engine import simulate_scenario

        self.scenario = scenario
        tr = simulate_scenario(scenario)
        self.t, self.theta, self.q = tr.t, tr.theta, tr.q
        self.applied = tr.moment
        self.command = tr.moment - np.asarray(scenario.inputs(tr.t), float)
        self.dt_ns = int(round(scenario.dt * 1e9))
        n = tr.t.size
        self.states = [state_msg(k * self.dt_ns, ["pitch"], [float(self.theta[k])], [float(self.q[k])],
                                 [float(self.applied[k - 1]) if k else 0.0]) for k in range(n)]
        self.moments = [{"data": float(self.command[k])} for k in range(n)]
        js, f64 = encoder(JOINT_STATE, definition(JOINT_STATE)), encoder(FLOAT64, definition(FLOAT64))
        self.state_bytes = [js(m) for m in self.states]
        self.moment_bytes = [f64(m) for m in self.moments]
        self.yaml = scenario.to_yaml()


class Log:
    """What one log will hold; ``states``/``moments`` are None where the intact message is kept."""

    def __init__(self, base):
        self.base = base
        n = len(base.states)
        self.states = [None] * n          # dict replacing state k, or None (the intact bytes)
        self.moments = [None] * n
        self.drop_states, self.drop_moments = set(), set()
        self.order = None                 # a permutation of the state indexes (write order), or None
        self.namespace = ""
        self.state_schema = (JOINT_STATE, JOINT_STATE)   # (schema name, the type whose definition it carries)
        self.moment_schema = (FLOAT64, FLOAT64)
        self.extra = []                   # [(topic, schema name, definition type, [(log_time, dict)])]
        self.metadata = {"scenario_yaml": base.yaml, "scenario_file": f"{base.scenario.name}.yaml"}
        self.chunk_size, self.compression = 16384, "zstd"
        self.second_loop = None           # namespace of a copy of the loop, or None
        self.log_time = None              # f(k) -> log time of state k (ns), or None

    def state(self, k):
        """A copy of state k's dict to edit (kept as the replacement)."""
        if self.states[k] is None:
            self.states[k] = copy.deepcopy(self.base.states[k])
        return self.states[k]

    def every_state(self):
        return (self.state(k) for k in range(len(self.base.states)))


def write(path, base, log):
    """Write ``log`` (a Log of ``base``) to ``path`` with the mcap writer and mcap_ros2 encoders;
    returns {topic: [(log_time, CDR bytes)]} of what was written."""
    from mcap.writer import CompressionType, Writer

    compression = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=log.chunk_size, compression=compression[log.compression])
        w.start(profile="ros2", library="pitch_sim fuzz (mcap + mcap_ros2)")
        if log.metadata is not None:
            w.add_metadata("pitch_sim", log.metadata)
        schemas, written, topics = {}, {}, {}

        def add(cid, at, data):
            written.setdefault(topics[cid], []).append((at, data))
            w.add_message(cid, log_time=at, data=data, publish_time=at)

        def channel(topic, schema_name, def_type):
            key = (schema_name, def_type)
            if key not in schemas:
                schemas[key] = w.register_schema(schema_name, "ros2msg", definition(def_type).encode())
            cid = w.register_channel(topic, "cdr", schemas[key], {})
            topics[cid] = topic
            return cid

        loops = [log.namespace] + ([log.second_loop] if log.second_loop is not None else [])
        ids = [(channel(f"{ns}/pitch/state", *log.state_schema), channel(f"{ns}/pitch/moment", *log.moment_schema))
               for ns in loops]
        enc_state = encoder(log.state_schema[0], definition(log.state_schema[1]))
        enc_moment = encoder(log.moment_schema[0], definition(log.moment_schema[1]))
        intact_state = log.state_schema == (JOINT_STATE, JOINT_STATE)
        intact_moment = log.moment_schema == (FLOAT64, FLOAT64)
        order = log.order if log.order is not None else range(len(base.states))
        for i, k in enumerate(order):
            at = log.log_time(i) if log.log_time else 10**9 + 2 * len(loops) * i
            for j, (sid, mid) in enumerate(ids):
                if k not in log.drop_states:
                    m = log.states[k]
                    data = (base.state_bytes[k] if m is None and intact_state
                            else enc_state(m if m is not None else base.states[k]))
                    add(sid, at + 2 * j, data)
                if k not in log.drop_moments:
                    m = log.moments[k]
                    data = (base.moment_bytes[k] if m is None and intact_moment
                            else enc_moment(m if m is not None else base.moments[k]))
                    add(mid, at + 2 * j + 1, data)
        for topic, schema_name, def_type, messages in log.extra:
            cid = channel(topic, schema_name, def_type)
            enc = encoder(schema_name, definition(def_type))
            for at, m in messages:
                add(cid, at, enc(m))
        w.finish()
    return written


# --- mutations -------------------------------------------------------------------------------

def _some(rng, n, most=5):
    """A few state indexes past the first ten (the step is at 2 s: most fall in the response)."""
    return sorted(rng.sample(range(10, n), rng.randint(1, most)))


def extra_joints_before(log, rng):
    """Other joints before and after pitch in every state (pitch found by name)."""
    names = rng.choice([["roll"], ["roll", "yaw"], ["elevator_servo"]])
    after = rng.random() < 0.5
    for m in log.every_state():
        extra = [(n, 99.0 + i, -5.0, 7.0) for i, n in enumerate(names)]
        rows = [(m["name"][0], m["position"][0], m["velocity"][0], m["effort"][0])]
        rows = rows + extra if after else extra + rows
        m["name"], m["position"], m["velocity"], m["effort"] = (list(c) for c in zip(*rows))


def joint_order_varies(log, rng):
    """Two joints, pitch first in some states and second in others."""
    for k, m in enumerate(log.every_state()):
        rows = [(m["name"][0], m["position"][0], m["velocity"][0], m["effort"][0]), ("roll", -3.0, 1.0, 2.0)]
        if (k // rng.randint(1, 50)) % 2:
            rows.reverse()
        m["name"], m["position"], m["velocity"], m["effort"] = (list(c) for c in zip(*rows))


def extra_channels(log, rng):
    """Channels of other topics and types beside the loop's (chatter, a second state of another joint)."""
    n = len(log.base.states)
    kinds = rng.sample([("/chatter", STRING, STRING, lambda k: {"data": f"hello {k}"}),
                        ("/pitch/other_state", JOINT_STATE, JOINT_STATE,
                         lambda k: state_msg(k * log.base.dt_ns, ["roll"], [1.0], [0.0], [0.0])),
                        ("/debug/moment", FLOAT64, FLOAT64, lambda k: {"data": 1e300})], rng.randint(1, 3))
    step = rng.choice([1, 10, 500])
    for topic, schema, def_type, make in kinds:
        log.extra.append((topic, schema, def_type, [(10**9 + 2 * k, make(k)) for k in range(0, n, step)]))


def chunking(log, rng):
    """Another chunk size and compression (the bytes differ, the messages are the same)."""
    log.chunk_size = rng.choice([1024, 4096, 1 << 20])
    log.compression = rng.choice(["none", "lz4", "zstd"])


def namespaced(log, rng):
    """The whole loop under one namespace (/uav1, /fleet/a)."""
    log.namespace = rng.choice(["/uav1", "/fleet/a", "/x_9"])


def log_times_interleaved(log, rng):
    """Log times spaced 1 ms apart (the recorder's real spacing) instead of 2 ns."""
    log.log_time = lambda i: 10**9 + 1_000_000 * i


def stamps_epoch(log, rng):
    """Every stamp shifted by an epoch-like offset (a real clock, 2024-2038)."""
    offset = rng.choice([1_700_000_000, 2_100_000_000]) * 10**9 + rng.randrange(10**9)
    for m in log.every_state():
        sec, nsec = divmod(m["header"]["stamp"]["sec"] * 10**9 + m["header"]["stamp"]["nanosec"] + offset, 10**9)
        m["header"]["stamp"] = {"sec": sec, "nanosec": nsec}


SAME = [extra_joints_before, joint_order_varies, extra_channels, chunking, namespaced, log_times_interleaved]


def no_pitch_joint(log, rng):
    """The joint is not called pitch (roll, Pitch, ' pitch', empty)."""
    name = rng.choice(["roll", "Pitch", " pitch", "pitch ", "", "pitch/x"])
    for m in log.every_state():
        m["name"] = [name]


def some_states_other_joint(log, rng):
    """A few states name another joint only."""
    for k in _some(rng, len(log.base.states)):
        log.state(k)["name"] = ["roll"]


def duplicate_pitch(log, rng):
    """pitch twice in every state (or in a few), the first copy 99."""
    ks = range(len(log.base.states)) if rng.random() < 0.5 else _some(rng, len(log.base.states))
    for k in ks:
        m = log.state(k)
        m["name"] = ["pitch", "pitch"]
        m["position"], m["velocity"], m["effort"] = ([99.0, v[0]] for v in (m["position"], m["velocity"], m["effort"]))


def array_lengths(log, rng):
    """position, velocity or effort longer than name, or name longer than them (pitch's own entries
    still there), in every state or a few."""
    ks = range(len(log.base.states)) if rng.random() < 0.5 else _some(rng, len(log.base.states))
    field = rng.choice(["position", "velocity", "effort"])
    names_longer = rng.random() < 0.5
    for k in ks:
        m = log.state(k)
        if names_longer:
            m["name"] = m["name"] + ["roll"]
        else:
            m[field] = m[field] + [5.0]


def array_empty(log, rng):
    """velocity or effort (or position) empty in every state or a few: pitch has no such value."""
    ks = range(len(log.base.states)) if rng.random() < 0.5 else _some(rng, len(log.base.states))
    field = rng.choice(["position", "velocity", "effort"])
    for k in ks:
        log.state(k)[field] = []


def bad_values(log, rng):
    """NaN, ±inf or ±1e308 in θ, q or the effort of a few states."""
    field = rng.choice(["position", "velocity", "effort"])
    value = rng.choice([math.nan, math.inf, -math.inf, 1e308, -1e308, 1e101])
    for k in _some(rng, len(log.base.states)):
        log.state(k)[field] = [value]


def bad_moments(log, rng):
    """NaN, ±inf or 1e308 on pitch/moment in a few commands."""
    value = rng.choice([math.nan, math.inf, -math.inf, 1e308])
    for k in _some(rng, len(log.base.states)):
        log.moments[k] = {"data": value}


def stamps_backwards(log, rng):
    """A stretch of states with their stamps in reverse order."""
    n = len(log.base.states)
    a = rng.randrange(10, n - 20)
    b = min(n - 1, a + rng.randint(2, 200))
    stamps = [copy.deepcopy(log.base.states[k]["header"]["stamp"]) for k in range(a, b)]
    for k, stamp in zip(range(a, b), reversed(stamps)):
        log.state(k)["header"]["stamp"] = stamp


def stamps_equal(log, rng):
    """A few states carry the stamp of the state before them."""
    for k in _some(rng, len(log.base.states)):
        log.state(k)["header"]["stamp"] = copy.deepcopy(log.base.states[k - 1]["header"]["stamp"])


def stamps_gap(log, rng):
    """From one state on, the stamps jump by a huge gap (1000 s, 2e6 s, 60 years)."""
    gap = rng.choice([1000, 2_000_000, 2_000_000_000]) * 10**9
    start = rng.randrange(10, len(log.base.states))
    for k in range(start, len(log.base.states)):
        m = log.state(k)
        sec, nsec = divmod(m["header"]["stamp"]["sec"] * 10**9 + m["header"]["stamp"]["nanosec"] + gap, 10**9)
        m["header"]["stamp"] = {"sec": min(sec, 2**31 - 1), "nanosec": nsec}


def stamps_nanoseconds(log, rng):
    """States 1, 10 or 100 ns apart (a clock that ticks in ns, or none at all: all 0)."""
    spacing = rng.choice([0, 1, 10, 100])
    for k, m in enumerate(log.every_state()):
        m["header"]["stamp"] = {"sec": 0, "nanosec": min(k * spacing, 999_999_999)}


def stamps_jitter(log, rng):
    """Stamps jittered by up to 40 % of Δt (non-uniform sampling)."""
    dt = log.base.dt_ns
    for k, m in enumerate(log.every_state()):
        t = k * dt + (int(rng.uniform(-0.4, 0.4) * dt) if k else 0)
        m["header"]["stamp"] = {"sec": t // 10**9, "nanosec": t % 10**9}


def schema_names_swapped(log, rng):
    """The state channel's schema named Float64 and the moment's JointState (definitions kept or swapped)."""
    if rng.random() < 0.5:
        log.state_schema, log.moment_schema = (FLOAT64, JOINT_STATE), (JOINT_STATE, FLOAT64)
    else:
        log.state_schema = (rng.choice(["sensor_msgs/msg/JointStat", "sensor_msgs/msg/Joy", STRING]), JOINT_STATE)


def scenario_mismatch(log, rng):
    """The metadata record holds a scenario the log was not flown with (k = 5, Kp = 4.5 or I = 2)."""
    yaml_text = log.base.yaml
    edits = [("stiffness: 2.0", "stiffness: 5.0"), ("kp: 4.0", "kp: 4.5"), ("inertia: 1.0", "inertia: 2.0")]
    old, new = rng.choice(edits)
    log.metadata = {"scenario_yaml": yaml_text.replace(old, new), "scenario_file": "pd.yaml"}


def states_dropped(log, rng):
    """A block of states missing (the stamps jump over them), the commands kept."""
    n = len(log.base.states)
    a = rng.randrange(10, n - 10)
    log.drop_states.update(range(a, min(n - 1, a + rng.randint(1, 300))))


REFUSE_OR_NOTE = [no_pitch_joint, some_states_other_joint, duplicate_pitch, array_empty, bad_values, bad_moments,
                  stamps_backwards, stamps_equal, stamps_gap, stamps_nanoseconds, stamps_jitter, schema_names_swapped,
                  scenario_mismatch, states_dropped]


def two_loops(log, rng):
    """A second copy of the loop in another namespace."""
    log.namespace = rng.choice(["", "/uav1"])
    log.second_loop = "/uav2"


#: name -> (mutation, {tool: rule}); tools: analyze, identify, replay (the replay's reading: every
#: message written is replayed byte for byte unless its type is not installed or its schema's
#: definition is not the installed one, which must be refused or noted).
SAME_ALL = {"analyze": "same", "identify": "same", "replay": "same"}
MUTATIONS = {f.__name__: (f, SAME_ALL) for f in SAME}
MUTATIONS.update({f.__name__: (f, {"analyze": "refuse_or_note", "identify": "refuse_or_note", "replay": "same"})
                  for f in REFUSE_OR_NOTE})
MUTATIONS["scenario_mismatch"] = (scenario_mismatch, {"analyze": "refuse_or_note", "identify": "same", "replay": "same"})
MUTATIONS["stamps_jitter"] = (stamps_jitter, {"analyze": "any", "identify": "refuse_or_note", "replay": "same"})
MUTATIONS["schema_names_swapped"] = (schema_names_swapped, {"analyze": "refuse_or_note", "identify": "refuse_or_note",
                                                            "replay": "refuse_or_note"})
MUTATIONS["bad_moments"] = (bad_moments, {"analyze": "refuse_or_note", "identify": "refuse_or_note", "replay": "same"})
MUTATIONS["array_lengths"] = (array_lengths, {"analyze": "same_or_refuse", "identify": "same_or_refuse",
                                              "replay": "same"})
MUTATIONS["two_loops"] = (two_loops, {"analyze": "two_loops", "identify": "refuse", "replay": "same"})
MUTATIONS["stamps_epoch"] = (stamps_epoch, {"analyze": "same_or_refuse", "identify": "same_or_refuse", "replay": "same"})
