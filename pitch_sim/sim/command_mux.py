"""The plant's command inputs: topics arbitrated by priority and timeout, the way twist_mux
arbitrates ``cmd_vel`` sources, and the lockstep rule that tells which state a command answers.

``command_inputs`` lists the input topics, highest priority first; an entry ``TOPIC@TIMEOUT``
gives that input its own timeout [s] (else ``command_timeout``). An input is

* *blocked* while a publisher not named in ``allowed_controllers`` is on its topic (graph
  query; its commands are refused and counted as ``blocked``);
* *present* while it has a matched publisher and is not blocked;
* *live* while its newest command is younger than its timeout (wall time) and not blocked.

Lockstep waits for the *awaited* input: the highest-priority present one (for at most its
timeout); real time holds the command of the highest-priority live input. Commands from other
inputs are counted (``overridden``) and not used.

Which state a lockstep command answers (std_msgs/Float64 carries no sequence number): DDS
delivers reliable samples of one writer in order, once each, and a lockstep controller answers
every state it receives, once. So the k-th answer of a writer answers the k-th state it was
sent; the plant counts ``owed`` answers (control-instant states published, not yet answered,
at most ``depth``: older states are gone from the writer's keep-last history). An answer that
arrives while more than one is owed is the late answer to an older state (e.g. after a link
cut outlasted the timeout): it is *stale*, counted, and not used. A new writer (the
publication sequence number goes back: a restarted controller) owes at most the current state,
and for that wait an answer sent before the current state was published (source timestamp;
same clock) is stale too. A jump in the publication sequence number means answers DDS lost for
good (overwritten in the writer's history, or written before the writer matched us): they are
no longer owed, nor is a run's first answer after its (long) wait timed out. If the count is
still wrong (a controller that skips states), answers are discarded and the wait times out;
after two such timeouts in a row the count restarts.
ROS-free: the node passes sequence numbers, timestamps and wall times.
"""

import collections
import math

from ..base.validation import ParameterError

#: The contract's command topic, the single input by default.
DEFAULT_INPUT = "pitch/moment"


def parse_inputs(entries):
    """[(topic, timeout [s] or None)] from ``command_inputs`` entries ``TOPIC`` or
    ``TOPIC@TIMEOUT`` (None: the default timeout).

    Raises ParameterError naming the entry for an empty topic, a timeout that is not a number
    > 0, or a topic listed twice."""
    inputs = []
    for i, entry in enumerate(entries):
        topic, sep, timeout = str(entry).strip().partition("@")
        name = f"command_inputs[{i}]"
        if not topic or any(c.isspace() for c in topic):
            raise ParameterError(name, entry, "must be TOPIC or TOPIC@TIMEOUT_S (a topic name, no spaces)")
        if sep:
            try:
                seconds = float(timeout)
            except ValueError:
                seconds = math.nan
            if not (seconds > 0 and math.isfinite(seconds)):
                raise ParameterError(name, entry, "timeout after '@' must be a number > 0 [s]")
        else:
            seconds = None
        if topic in (t for t, _ in inputs):
            raise ParameterError(name, entry, f"topic {topic} is listed twice")
        inputs.append((topic, seconds))
    if not inputs:
        raise ParameterError("command_inputs", list(entries), "must list at least one topic")
    return inputs


class CommandInput:
    """One input topic: priority (0 = highest), timeout, graph state, newest command, answers."""

    def __init__(self, topic, timeout, priority, depth, explicit_timeout=False):
        self.topic, self.timeout, self.priority, self.depth = topic, timeout, priority, depth
        self.explicit_timeout = explicit_timeout
        self.blocked = ""  # names of publishers outside allowed_controllers ('' = none)
        self.publishers = 0
        self.last_value = None  # real time: (moment, valid) of the newest command
        self.last_mono = None  # wall time [s, time.monotonic] of the newest command
        self.fresh = False  # real time: a command came since the last step used one
        self.owed = 0
        self.last_seq = None
        self.check_source = False
        self._suspect_timeouts = 0
        self._discarded = False

    def present(self):
        return self.publishers > 0 and not self.blocked

    def live(self, now_mono):
        return (not self.blocked and self.last_mono is not None
                and now_mono - self.last_mono <= self.timeout)

    # lockstep answers ---------------------------------------------------------------------
    def expect(self):
        """A control-instant state went out to this input's controller: one more answer owed."""
        self.owed = min(self.owed + 1, self.depth)
        self._discarded = False

    def answer(self, seq, source_ns, published_ns):
        """Classify one command: 'answer' (to the newest state), 'stale' or 'unexpected'.

        seq: the command's publication sequence number (None if unknown); source_ns: its source
        timestamp; published_ns: when the newest state was published (same clock)."""
        if seq is not None:
            if self.last_seq is not None and seq <= self.last_seq:  # a new writer
                self.owed = min(self.owed, 1)
                self.check_source = True
            elif self.last_seq is not None and seq > self.last_seq + 1:  # answers DDS lost for good
                self.owed = max(min(self.owed, 1), self.owed - (seq - self.last_seq - 1))
            self.last_seq = seq
        if self.owed == 0:
            return "unexpected"
        if self.owed > 1 or (self.check_source and source_ns < published_ns):
            self.owed = max(1, self.owed - 1)
            self._discarded = True
            return "stale"
        self.owed = 0
        self.check_source = False
        self._suspect_timeouts = 0
        return "answer"

    def timed_out(self, first=False):
        """The awaited answer did not come: the late one stays owed — except for a run's first
        answer (``first``: awaited until start_timeout, so it is not coming); a count that made
        the plant discard answers for two timeouts in a row restarts (module doc)."""
        self.check_source = False
        if first:
            self.owed = 0
        self._suspect_timeouts = self._suspect_timeouts + 1 if self._discarded else 0
        if self._suspect_timeouts >= 2:
            self.owed = 0
            self._suspect_timeouts = 0

    def adopt(self):
        """Lockstep starts awaiting this input: nothing owed yet, and for this wait an answer
        sent before the newest state was published is stale (a peer's leftover)."""
        self.owed = 0
        self.check_source = True
        self._suspect_timeouts = 0
        self._discarded = False


class CommandMux:
    """The inputs in priority order and their selection (module doc)."""

    def __init__(self, entries=(DEFAULT_INPUT,), default_timeout=1.0, depth=10):
        self.inputs = [CommandInput(topic, default_timeout if timeout is None else timeout, i, depth,
                                    explicit_timeout=timeout is not None)
                       for i, (topic, timeout) in enumerate(parse_inputs(entries))]
        self.counts = collections.Counter()

    def configure(self, default_timeout):
        """A new ``command_timeout``: the inputs without their own timeout take it."""
        for source in self.inputs:
            if not source.explicit_timeout:
                source.timeout = float(default_timeout)

    def __iter__(self):
        return iter(self.inputs)

    def awaited(self):
        """Lockstep: the highest-priority present input, else None."""
        return next((i for i in self.inputs if i.present()), None)

    def selected(self, now_mono):
        """Real time: the highest-priority live input, else None (the timeout policy applies)."""
        return next((i for i in self.inputs if i.live(now_mono)), None)

    @staticmethod
    def set_graph(source, publishers, names, allowed):
        """The graph of one input: its publisher count and their node names. Returns the new
        ``blocked`` text ('' = none) when it changed, else None."""
        source.publishers = publishers
        blocked = ", ".join(sorted(set(names) - set(allowed))) if allowed and names else ""
        if blocked == source.blocked:
            return None
        source.blocked = blocked
        return blocked

    def blocked(self):
        """'topic: names; ...' of the blocked inputs ('' when none)."""
        return "; ".join(f"{i.topic}: {i.blocked}" for i in self.inputs if i.blocked)
