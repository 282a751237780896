"""What a recording is missing: one accounting for the recorder (live) and for any log (ROS-free).

The mechanism is the publisher's sequence number s of every message (1, 2, 3, … per writer;
rmw_fastrtps fills ``publication_sequence_number``, the recorder stores it in each MCAP
message's ``sequence`` field, 32 bits). Per topic:

* **before first**: the first message received has s = s₁, so s₁ − 1 messages that writer
  sent earlier were not recorded (recorder started or subscribed late);
* **gaps**: a jump from s to s' > s + 1 means s' − s − 1 messages lost in between (a
  keep-last writer or reader history overwrote them, or a link dropped them for good);
* **per publisher**: rclpy gives no publisher id, so each writer's messages are told apart by
  their sequence: a message continues the segment whose last number is s − 1 (the most
  recently active one on a tie), else it is a gap of the segment with the largest last number
  below s, else (s is at or below every segment's last) it comes from a new writer — a
  restarted plant, or a second publisher: a new segment with its own "before first". With
  ``publishers`` (the matched publisher count, when the caller knows it) at most that many
  segments are open: a new writer then replaces the least recently active one (a restart),
  so two pd_controllers on one topic, or two vehicles' plants on /diagnostics, are two
  segments, not a sequence restarting every message.

**Per loop on /diagnostics**: the topic is global, so a recorder in ``/uav1`` also receives the
plant of ``/uav2`` (and any other node's diagnostics). Each message names its publisher (a
pitch_sim plant's status is ``"/uav2/plant: pitch plant"``, hardware_id ``pitch_sim``), so
``source_of`` tells this loop's plant from the others: only its own messages count toward the
recording's completeness (one writer at a time: a restarted plant replaces it); each other
publisher is accounted apart (``others``), reported as another loop's, never as missing.

For ``pitch/state`` the same events are also labelled by simulation step: the stamp is
t_n = n·Δt, so n = round(t/Δt) with the scenario's Δt (else the smallest positive stamp
difference of the first two states). The step accounting finds what sequence numbers cannot: the first step
recorded (a late recorder says "from step n"), steps missing inside (stamp jumps, also when an
RMW gives no sequence numbers), a reset (stamp back to 0 under the same writer) as a new run,
a state received again with the previous one's stamp (a lockstep plant re-sends its first
state while the answer is overdue) counted once (``repeated``), and, given the plant's final ``t`` from its /diagnostics (mode ``finished``), a missing tail.
Missing = before first + gaps (+ tail), never silently zero.
"""

from dataclasses import dataclass, field

#: Missing ranges kept per topic (the counts stay exact beyond).
MAX_RANGES = 20
#: How a pitch_sim plant names itself in /diagnostics (``nodes.plant_diagnostics``): hardware_id,
#: and the status name ``<node>: pitch plant``.
PLANT_HARDWARE_ID = "pitch_sim"
PLANT_STATUS = ": pitch plant"
#: ``source_of`` for /diagnostics messages that name no pitch_sim plant.
FOREIGN = "other nodes (no pitch_sim plant)"


def diagnostics_plants(cdr):
    """The plant nodes (fully qualified names) whose pitch_sim status a serialized
    diagnostic_msgs/DiagnosticArray holds ([] for none), or None when the bytes do not parse as
    one. Reads the CDR directly (header, then per status: level, name, message, hardware_id,
    key/values), bounds-checked: no ROS needed, as for a log."""
    if len(cdr) < 4 or cdr[1] not in (0, 1):
        return None
    order = "little" if cdr[1] == 1 else "big"
    data, pos = memoryview(cdr)[4:], 0

    def u32():
        nonlocal pos
        pos = (pos + 3) & ~3
        if pos + 4 > len(data):
            raise ValueError
        pos += 4
        return int.from_bytes(data[pos - 4:pos], order)

    def string():
        nonlocal pos
        n = u32()
        if n > len(data) - pos:
            raise ValueError
        pos += n
        return bytes(data[pos - n:pos - 1 if n else pos]).decode("utf-8", "replace")

    try:
        u32(), u32(), string()  # header: stamp sec, nanosec, frame_id
        plants = []
        for _ in range(u32()):
            if pos >= len(data):
                raise ValueError
            pos += 1  # level
            name, _, hardware_id = string(), string(), string()
            for _ in range(u32()):
                string(), string()
            if hardware_id == PLANT_HARDWARE_ID and name.endswith(PLANT_STATUS):
                plants.append(name[:-len(PLANT_STATUS)])
        return plants
    except ValueError:
        return None


def state_stamp(cdr):
    """header.stamp [ns] of a serialized JointState (CDR: 4-byte encapsulation, then sec, nanosec),
    None when too short."""
    if len(cdr) < 12:
        return None
    return int.from_bytes(cdr[4:8], "little", signed=True) * 1_000_000_000 + int.from_bytes(cdr[8:12], "little")


@dataclass
class TopicAccount:
    """Sequence-number accounting of one topic, per publisher (module doc)."""

    topic: str
    received: int = 0
    before_first: int = 0
    gaps: int = 0
    segments: int = 0  # writers seen (one after the other, or at once)
    unnumbered: int = 0  # messages without a sequence number (RMW does not fill it)
    concurrent: int = 0  # most segments open at once
    open: list = field(default_factory=list)  # [last sequence, last message index] per open segment
    ranges: list = field(default_factory=list)  # (first missing s, last missing s) of each gap

    @property
    def last(self):
        """The last sequence number of the most recently active segment (None before the first)."""
        return max(self.open, key=lambda seg: seg[1])[0] if self.open else None

    def add(self, sequence, publishers=None):
        """Count one message with publisher sequence number ``sequence`` (None/0: unknown);
        ``publishers``: the matched publishers now, if known.

        Returns (event, missing): event ``"first"``, ``"restart"`` (a new writer in place of one
        that went away, or of unknown count), ``"another"`` (a new writer while fewer segments
        are open than ``publishers``), ``"gap"`` or None, and the number of messages found
        missing just before this one."""
        self.received += 1
        if not sequence:
            self.unnumbered += 1
            return None, 0
        index = self.received
        follows = [seg for seg in self.open if seg[0] == sequence - 1]
        if follows:
            seg = max(follows, key=lambda seg: seg[1])
            seg[0], seg[1] = sequence, index
            return None, 0
        below = [seg for seg in self.open if seg[0] < sequence]
        if below:
            seg = max(below, key=lambda seg: seg[0])
            missing = sequence - seg[0] - 1
            self.gaps += missing
            if len(self.ranges) < MAX_RANGES:
                self.ranges.append((seg[0] + 1, sequence - 1))
            seg[0], seg[1] = sequence, index
            return "gap", missing
        event = "first" if not self.open else "restart"
        if publishers is not None and self.open and len(self.open) >= max(1, publishers):
            self.open.remove(min(self.open, key=lambda seg: seg[1]))  # the writer that went away
        elif publishers is not None and self.open:
            event = "another"  # one more writer beside those open (plant and controller on /pitch/parameters)
        self.open.append([sequence, index])
        self.segments += 1
        self.concurrent = max(self.concurrent, len(self.open))
        missing = sequence - 1
        self.before_first += missing
        return event, missing

    @property
    def missing(self):
        return self.before_first + self.gaps

    def summary(self):
        return {"received": self.received, "missing": self.missing, "before_first": self.before_first,
                "gaps": self.gaps, "publishers": self.segments, "concurrent_publishers": self.concurrent,
                "unnumbered": self.unnumbered}


@dataclass
class StepAccount:
    """Step accounting of ``pitch/state`` from stamps t_n = n·Δt (module doc). ``dt`` [s] or None."""

    dt: float = None
    runs: list = field(default_factory=list)  # [first step, last step, missing inside] per run
    ranges: list = field(default_factory=list)  # (run, first missing step, last missing step)
    final_t: float = None  # the plant's t at "finished" (from /diagnostics)
    repeated: int = 0  # states with the previous one's stamp (a lockstep plant's re-sent first state)
    off_grid: int = 0  # states whose stamp is not n·Δt (not a pitch_sim plant's): not step-accounted
    _last_ns: int = None  # stamp of the previous state [ns]
    _pending: list = field(default_factory=list)  # stamps before Δt is known

    def step(self, t_ns):
        return round(t_ns * 1e-9 / self.dt)

    def add(self, t_ns, new_publisher=False):
        """Count one state with stamp ``t_ns`` [ns]; returns the steps found missing before it."""
        if self.dt is None:
            self._pending.append((t_ns, new_publisher))
            if len(self._pending) < 2 or t_ns <= self._pending[-2][0]:
                return 0
            self.dt = (t_ns - self._pending[-2][0]) * 1e-9
            pending, self._pending = self._pending, []
            return sum(self._add(t, new) for t, new in pending)
        return self._add(t_ns, new_publisher)

    #: |t/Δt − n| above this: the stamp is not on the Δt grid.
    GRID_TOLERANCE = 1e-3

    def _add(self, t_ns, new_publisher):
        x = t_ns * 1e-9 / self.dt
        n = round(x)
        if abs(x - n) > self.GRID_TOLERANCE:
            self.off_grid += 1
            return 0
        repeated, self._last_ns = self.runs and not new_publisher and t_ns == self._last_ns, t_ns
        if repeated:
            self.repeated += 1  # the same state again, counted once
            return 0
        if not self.runs or new_publisher or n < self.runs[-1][1]:
            self.runs.append([n, n, 0])
            return 0
        run = self.runs[-1]
        missing = n - run[1] - 1
        if missing > 0:
            run[2] += missing
            if len(self.ranges) < MAX_RANGES:
                self.ranges.append((len(self.runs) - 1, run[1] + 1, n - 1))
        run[1] = n
        return missing

    def tail(self):
        """Steps missing after the last state recorded, per the plant's final t (None: unknown)."""
        if self.final_t is None or not self.runs:
            return None
        return max(0, round(self.final_t / self.dt) - self.runs[-1][1])

    def summary(self):
        if not self.runs:
            return {"dt": self.dt, "runs": []}
        return {"dt": self.dt, "runs": [{"first_step": a, "last_step": b, "missing_inside": m}
                                        for a, b, m in self.runs], "repeated": self.repeated,
                "off_grid": self.off_grid,
                "missing_ranges": [{"run": r, "from_step": a, "to_step": b} for r, a, b in self.ranges],
                "missing_tail": self.tail()}


class Completeness:
    """Accounting of a whole recording: one TopicAccount per topic, steps of ``state_topic``;
    on ``diagnostics_topic`` only this loop's plant counts, the other publishers are in ``others``."""

    def __init__(self, state_topic="/pitch/state", dt=None, diagnostics_topic="/diagnostics"):
        self.state_topic = state_topic
        self.topics = {}
        self.others = {}  # "topic from publisher" -> TopicAccount: another loop's messages (never missing)
        self.steps = StepAccount(dt)
        self.diagnostics_topic = diagnostics_topic
        suffix = "/pitch/state"
        self.plant = state_topic[:-len(suffix)] + "/plant" if state_topic.endswith(suffix) else None

    def source_of(self, topic, data):
        """Whose message ``data`` (CDR) on ``topic`` is: '' this loop's plant, else the other
        publisher (another loop's plant ``/uav2/plant``, or FOREIGN); None on the topics whose
        messages are not told apart (all but /diagnostics)."""
        if topic != self.diagnostics_topic or self.plant is None:
            return None
        plants = diagnostics_plants(data)
        if not plants:
            return FOREIGN
        return "" if self.plant in plants else plants[0]

    def add(self, topic, sequence, stamp_ns=None, publishers=None, source=None):
        """One message; ``stamp_ns`` is the state's header stamp for ``state_topic``, ``publishers``
        the topic's matched publishers if known, ``source`` what ``source_of`` said (another
        publisher's message is accounted apart, in ``others``). Returns (event, messages missing
        before it by sequence, steps missing before it by stamp); event as ``TopicAccount.add``
        (``"gap"`` also for a stamp jump without a sequence gap)."""
        if source:
            key = f"{topic} from {source}"
            other = self.others.get(key)
            if other is None:
                other = self.others[key] = TopicAccount(key)
            event, missing = other.add(sequence, None if source == FOREIGN else 1)
            return event, missing, 0
        if source == "":
            publishers = 1  # this loop's plant: one writer at a time (a restarted one replaces it)
        account = self.topics.get(topic)
        if account is None:
            account = self.topics[topic] = TopicAccount(topic)
        event, missing = account.add(sequence, publishers)
        steps = 0
        if topic == self.state_topic and stamp_ns is not None:
            steps = self.steps.add(stamp_ns, new_publisher=event in ("restart", "another"))
            if steps and event is None:
                event = "gap"
        return event, missing, steps

    def missing(self):
        """Messages known to be missing, all topics (sequence numbers, plus the state tail)."""
        tail = self.steps.tail() or 0
        return sum(a.missing for a in self.topics.values()) + tail

    def report(self):
        """JSON-ready dict: per topic counts and the state steps."""
        out = {"topics": {t: a.summary() for t, a in self.topics.items()}, "state_steps": self.steps.summary(),
               "missing": self.missing()}
        if self.others:
            out["other_publishers"] = {k: a.summary() for k, a in self.others.items()}
        return out

    def lines(self):
        """Human summary lines (what the recorder prints on exit)."""
        out = []
        for topic, a in self.topics.items():
            text = (f"{topic}: missing {a.missing} (before the first {a.before_first}, gaps {a.gaps})")
            if a.segments > 1:
                text += (f", {a.segments} publishers seen ({a.concurrent} at once at most; a restarted plant is a "
                         "new one), each accounted on its own")
            if a.unnumbered:
                text += f", {a.unnumbered} without sequence numbers"
            out.append(text)
        for key, a in self.others.items():
            whose = "not this loop's" if key.endswith(FOREIGN) else "another loop's"
            out.append(f"{key}: {whose}, {a.received} message(s); recorded, not counted toward this loop's "
                       "completeness")
        s = self.steps
        for i, (first, last, inside) in enumerate(s.runs):
            text = (f"{self.state_topic} run {i + 1}: steps {first}..{last} (t = {first * s.dt:.6g} .. "
                    f"{last * s.dt:.6g} s), {inside} missing inside")
            if i == 0 and first > 0:
                text += f"; recording starts at step {first}, steps 0..{first - 1} were not recorded"
            out.append(text)
        if s.off_grid:
            out.append(f"{self.state_topic}: {s.off_grid} state(s) with stamps off the Δt = {s.dt:g} s grid (not "
                       "t_n = n·Δt: not a pitch_sim plant's?); not accounted by step")
        if s.repeated:
            out.append(f"{self.state_topic}: {s.repeated} state(s) with the previous one's stamp again "
                       "(re-sent), counted once")
        tail = s.tail()
        if tail:
            out.append(f"{self.state_topic}: {tail} steps after the last recorded one are missing "
                       f"(the plant finished at t = {s.final_t:.6g} s)")
        return out


def account_file(path, dt=None, state_topic="/pitch/state"):
    """The same accounting over a recorded MCAP log, in the order its messages were written
    (= received): the recorder's live report can be checked against the file alone."""
    from mcap.reader import make_reader

    accounting = Completeness(state_topic, dt)
    with open(path, "rb") as fh:
        for _, channel, message in make_reader(fh).iter_messages(log_time_order=False):
            stamp = state_stamp(message.data) if channel.topic == state_topic else None
            accounting.add(channel.topic, message.sequence, stamp,
                           source=accounting.source_of(channel.topic, message.data))
    return accounting
