"""rosbag2-compatible MCAP channel and schema contents, built without rclpy.

A ROS 2 MCAP log (profile ``ros2``) holds one schema per message type, named
``pkg/msg/Type`` with encoding ``ros2msg``; its data is the type's full definition in the
layout of rosbag2_storage_mcap's ``MessageDefinitionCache::get_full_text``: the type's
``.msg`` text, then for each dependency not yet written (sorted, depth first) a newline,
a line of 80 ``=``, a line ``MSG: pkg/Type`` and that type's ``.msg`` text. Definitions are
read from ``share/<pkg>/msg/<Type>.msg`` of the installed packages (AMENT_PREFIX_PATH,
then this Python prefix).

Channels carry ``offered_qos_profiles`` (rosbag2's YAML list of QoS profiles, Jazzy form
with policy names as strings) and ``topic_type_hash`` (``RIHS01_<hex>``, empty if unknown).
"""

import os
import re
import sys
from pathlib import Path

#: Field types of a .msg line (same pattern as rosbag2_storage_mcap's MSG_FIELD_TYPE_REGEX).
FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
TYPE_NAME = re.compile(r"^([a-zA-Z][a-zA-Z0-9_]*)/((?:msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)$")
PRIMITIVES = frozenset(("bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                        "uint16", "int32", "uint32", "int64", "uint64", "string"))
SEPARATOR = "=" * 80 + "\n"
#: rmw's RMW_DURATION_INFINITE as rosbag2 writes it.
INFINITE = {"sec": 9223372036, "nsec": 854775807}


class DefinitionNotFound(LookupError):
    """No ``.msg`` file for a type in any share/ folder searched."""


def share_roots():
    """share/ folders searched for message definitions, in order."""
    roots = [Path(p) / "share" for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    roots.append(Path(sys.prefix) / "share")
    return roots


def msg_text(type_name):
    """Text of the .msg file of ``pkg/Type`` or ``pkg/msg/Type``."""
    match = TYPE_NAME.match(type_name)
    if not match:
        raise DefinitionNotFound(f"type name {type_name!r} is not of the form pkg/msg/Type")
    package, kind, name = match.group(1), (match.group(2) or "msg/").rstrip("/"), match.group(3)
    for root in share_roots():
        path = root / package / kind / f"{name}.msg"
        if path.is_file():
            return path.read_text()
    raise DefinitionNotFound(f"no {package}/{kind}/{name}.msg under {', '.join(map(str, share_roots()))}")


def dependencies(text, package):
    """Sorted non-primitive field types of a .msg text, as ``pkg/Type``."""
    deps = set()
    for field_type in FIELD_TYPE.findall(text):
        if field_type in PRIMITIVES:
            continue
        deps.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return sorted(deps)


def full_definition(type_name):
    """rosbag2's ``ros2msg`` full text of ``type_name`` (see module doc)."""
    seen = set()

    def append(name, depth):
        if depth <= 0:
            raise DefinitionNotFound(f"definition of {type_name} nests deeper than 50 levels")
        text = msg_text(name)
        out = text
        for dep in dependencies(text, name.split("/")[0]):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + SEPARATOR + f"MSG: {dep}\n" + append(dep, depth - 1)
        return out

    return append(type_name, 50)


def _duration(value_ns):
    if value_ns is None or value_ns >= 2 ** 63 - 1:
        return dict(INFINITE)
    return {"sec": int(value_ns // 1_000_000_000), "nsec": int(value_ns % 1_000_000_000)}


def qos_dict(history="keep_last", depth=10, reliability="reliable", durability="volatile",
             deadline_ns=None, lifespan_ns=None, liveliness="automatic",
             liveliness_lease_duration_ns=None, avoid_ros_namespace_conventions=False):
    """One offered QoS profile in rosbag2's Jazzy (metadata version 9) key order and form."""
    return {"history": history, "depth": int(depth), "reliability": reliability,
            "durability": durability, "deadline": _duration(deadline_ns),
            "lifespan": _duration(lifespan_ns), "liveliness": liveliness,
            "liveliness_lease_duration": _duration(liveliness_lease_duration_ns),
            "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions)}


def qos_yaml(profiles):
    """YAML text of a list of ``qos_dict`` profiles, like rosbag2's serialize_rclcpp_qos_vector."""
    if not profiles:
        return ""
    lines = []
    for p in profiles:
        first = True
        for key, value in p.items():
            lead = "- " if first else "  "
            first = False
            if isinstance(value, dict):
                lines.append(f"{lead}{key}:")
                lines += [f"    {k}: {v}" for k, v in value.items()]
            elif isinstance(value, bool):
                lines.append(f"{lead}{key}: {'true' if value else 'false'}")
            else:
                lines.append(f"{lead}{key}: {value}")
    return "\n".join(lines)


def qos_from_rclpy(profile):
    """``qos_dict`` of an rclpy QoSProfile (e.g. TopicEndpointInfo.qos_profile)."""
    def name(policy):
        return policy.name.lower() if hasattr(policy, "name") else str(policy)
    return qos_dict(name(profile.history), profile.depth, name(profile.reliability),
                    name(profile.durability), profile.deadline.nanoseconds,
                    profile.lifespan.nanoseconds, name(profile.liveliness),
                    profile.liveliness_lease_duration.nanoseconds,
                    profile.avoid_ros_namespace_conventions)


def type_hash_text(type_hash):
    """``RIHS01_<64 hex>`` of an rclpy TypeHash; '' when unset (version < 1)."""
    if type_hash is None or getattr(type_hash, "version", -1) < 1:
        return ""
    return f"RIHS{type_hash.version:02d}_{bytes(type_hash.value).hex()}"


def channel_metadata(qos_profiles, type_hash=""):
    """Channel metadata mapping of the ros2 profile."""
    return {"offered_qos_profiles": qos_yaml(qos_profiles), "topic_type_hash": type_hash}
