"""The pitch loops a log holds, whatever their namespace, and each loop's topic names.

A loop is a ``pitch/state`` channel of type sensor_msgs/msg/JointState under some namespace:
``/pitch/state`` is the root loop (namespace ``/``), ``/uav1/pitch/state`` the loop of
``/uav1``. Its other topics are the same relative names under that namespace (``pitch/moment``,
``pitch/reference``, ``pitch/parameters``, ``pitch/truth`` when the plant's sensor model is on);
``/clock`` and ``/diagnostics`` are global, and the plant's status in ``/diagnostics`` names
its node (``/uav1/plant: pitch plant``).
"""

import re
from dataclasses import dataclass

from ..base.validation import LogError
from .cdr_layouts import JOINT_STATE

SUFFIX = "/pitch/state"


@dataclass(frozen=True)
class Loop:
    """One loop of a log: ``namespace`` ('/' or '/uav1') and its topic names."""

    namespace: str

    def topic(self, relative):
        """The absolute name of a relative topic of this loop (``pitch/moment`` → ``/uav1/pitch/moment``)."""
        prefix = "" if self.namespace == "/" else self.namespace
        return f"{prefix}/{relative}"

    @property
    def state(self):
        return self.topic("pitch/state")

    @property
    def truth(self):
        return self.topic("pitch/truth")

    @property
    def moment(self):
        return self.topic("pitch/moment")

    @property
    def reference(self):
        return self.topic("pitch/reference")

    @property
    def parameters(self):
        return self.topic("pitch/parameters")

    def plant_node(self):
        """Fully qualified name of the loop's plant node."""
        return self.topic("plant")

    def controller_node(self):
        return self.topic("pd_controller")


def normalize(namespace):
    """'/uav1' for 'uav1', '/uav1/', '/uav1'; '/' for '', '/'."""
    parts = [p for p in str(namespace).split("/") if p]
    return "/" + "/".join(parts)


#: One name of a ROS namespace (rcl: letters, digits and _, not starting with a digit).
NAME_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def checked_namespace(text, option="--namespace"):
    """``normalize(text)`` after checking that every name in it is a ROS name (ParameterError
    naming ``option`` otherwise: a layout for '!!' would name topics no node can have)."""
    from ..base.validation import ParameterError

    bad = [p for p in str(text).split("/") if p and not NAME_TOKEN.fullmatch(p)]
    if bad or "//" in str(text).strip("/"):
        raise ParameterError(option, text, "is no ROS namespace: names of letters, digits and _ (not starting "
                                           "with a digit) separated by single /, e.g. /uav1 or / (the root)")
    return normalize(text)


def find_loops(log):
    """Every Loop of a log (channels ``…/pitch/state`` of type JointState), sorted by namespace."""
    found = set()
    for info in log.channels.values():
        if info.topic.endswith(SUFFIX) and info.schema_name == JOINT_STATE:
            found.add(normalize(info.topic[:-len(SUFFIX)]))
    return [Loop(ns) for ns in sorted(found)]


def select(log, namespace=None):
    """The loops to analyse: the one of ``namespace``, or every loop of the log when None.
    LogError naming the log, what it has and the option when there is none (or not that one)."""
    loops = find_loops(log)
    present = ", ".join(f"{k} [{v[0]}]" for k, v in sorted(log.topics().items())) or "none"
    if not loops:
        wrong = sorted((i.topic, i.schema_name, i.message_encoding) for i in log.channels.values()
                       if i.topic.endswith(SUFFIX))
        if wrong:
            topic, schema, encoding = wrong[0]
            raise LogError(f"{log.path}: {topic} has type {schema} ({encoding}), expected {JOINT_STATE} (cdr)"
                           + log.condition())
        raise LogError(f"{log.path}: no pitch/state ({JOINT_STATE}) channel in the log, in any namespace; "
                       f"topics present: {present}" + log.condition())
    if namespace is None:
        return loops
    wanted = normalize(namespace)
    for loop in loops:
        if loop.namespace == wanted:
            return [loop]
    raise LogError(f"{log.path}: no loop in namespace {wanted}; the log has "
                   + ", ".join(loop.namespace for loop in loops) + " (--namespace NS)")
