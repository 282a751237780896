"""ROS 2 params files read the way the nodes read them (rcl_yaml_param_parser), or refused.

PyYAML resolves plain scalars by YAML 1.1, rcl by its own rules, and the two differ: ``1:30`` is
90 for PyYAML (sexagesimal) and a string for rcl, ``1_000`` 1000 and a string, ``1e-3`` a
string and a double, a quoted ``"0.001"`` a string for both (which a double parameter then
refuses at start-up). So one file would mean two things. Here the YAML is composed (libyaml's
events, no construction) and every scalar resolved as rcl does (``parse.c: get_value``):

* quoted → a string (``Quoted``, which remembers its line: a number parameter refuses it);
* plain ``y Y yes Yes YES true True TRUE on On ON`` → true, the ``n … off`` words → false;
* plain integer as C ``strtol(s, 0)`` reads it whole (decimal, ``0x`` hex) → int, except
  a leading-zero integer such as ``010``, which rcl reads as octal 8 where a person means ten:
  refused with its line;
* plain float as ``strtod`` reads it whole (``1e-3``, ``.5``, ``.inf``/``.nan`` and their
  spellings) → float;
* anything else plain → a string — but a plain scalar PyYAML would read as a number and rcl as
  text (``1:30``, ``1_000``, ``0b101``) is refused with its line, and so is an empty value.

Mappings with a key twice are refused with both lines; every explicit tag is refused with its
line (no ``!!python``; and rcl reads ``!!str 4`` as the text '4' where YAML reads the number 4:
the plant and pd_controller nodes check their ``--params-file`` with this loader too, so the file
is refused by both, ``nodes.ros_params.check_params_files``); at most MAX_NODES nodes are visited
(an alias bomb is refused, not expanded).
"""

import re

import yaml

from ..base.validation import ParameterError

#: Most YAML nodes visited in one params file (aliases count each time they are used).
MAX_NODES = 20000

TRUE = {"Y", "y", "yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON"}
FALSE = {"N", "n", "no", "No", "NO", "false", "False", "FALSE", "off", "Off", "OFF"}
SPECIAL_FLOATS = {".nan", ".NaN", ".NAN", ".inf", ".Inf", ".INF", "+.inf", "+.Inf", "+.INF",
                  "-.inf", "-.Inf", "-.INF"}
_INT = re.compile(r"[ \t\n]*[-+]?(?:0[xX][0-9a-fA-F]+|[1-9][0-9]*|0)")
_OCTAL = re.compile(r"[ \t\n]*[-+]?0[0-7]+")
_FLOAT = re.compile(r"[ \t\n]*[-+]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?|inf(?:inity)?|nan)",
                    re.IGNORECASE)
#: Plain scalars YAML 1.1 (PyYAML) reads as numbers that rcl reads as text.
_YAML11_NUMBER = re.compile(r"[-+]?(?:[0-9][0-9_]*(?::[0-5]?[0-9])+(?:\.[0-9_]*)?|[0-9][0-9_]*_[0-9_]*(?:\.[0-9_]*)?"
                            r"|0b[01_]+|\.[0-9_]+_[0-9_]*)")
#: Tags a scalar may carry (the implicit ones of a plain or quoted scalar); collections: map, seq.
SCALAR_TAGS = {"tag:yaml.org,2002:" + t for t in ("str", "int", "float", "bool", "null", "timestamp", "value")}
COLLECTION_TAGS = {"tag:yaml.org,2002:map", "tag:yaml.org,2002:seq"}


class Quoted(str):
    """A quoted scalar: a string for rcl whatever it spells; ``line`` is where it stands (1-based)."""

    line = 0


def _refuse(source, mark, what):
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    raise ParameterError("scenario", source, f"{where}{what}")


def scalar(node, source):
    """The value rcl gives a scalar node (module doc), or a ParameterError naming its line."""
    text, mark = node.value, node.start_mark
    if node.tag not in SCALAR_TAGS:
        _refuse(source, mark, f"the tag {node.tag!r} may not be used in a params file")
    if node.style in ("'", '"'):
        quoted = Quoted(text)
        quoted.line = mark.line + 1
        return quoted
    if text == "":
        _refuse(source, mark, "the value is empty (rcl: 'No value')")
    if text in TRUE:
        return True
    if text in FALSE:
        return False
    if _OCTAL.fullmatch(text):
        _refuse(source, mark, f"{text!r}: a leading 0 makes an integer octal for ROS ({int(text.strip(), 8)}); "
                              "write it without the leading 0, or as a float")
    if _INT.fullmatch(text):
        return int(text.strip(), 0)
    if text in SPECIAL_FLOATS:
        return float(text.replace(".", "", 1))
    if _FLOAT.fullmatch(text):
        return float(text)
    if _YAML11_NUMBER.fullmatch(text):
        _refuse(source, mark, f"{text!r} is a number for YAML 1.1 (PyYAML) but text for ROS; write a plain "
                              "decimal number")
    return text


class _Walk:
    def __init__(self, source):
        self.source, self.count = source, 0

    def value(self, node, depth=0):
        self.count += 1
        if self.count > MAX_NODES:
            _refuse(self.source, node.start_mark, f"has more than {MAX_NODES} YAML nodes (aliases included)")
        if depth > 100:
            _refuse(self.source, node.start_mark, "is nested too deeply")
        if isinstance(node, yaml.ScalarNode):
            return scalar(node, self.source)
        if node.tag not in COLLECTION_TAGS:
            _refuse(self.source, node.start_mark, f"the tag {node.tag!r} may not be used in a params file")
        if isinstance(node, yaml.SequenceNode):
            return [self.value(item, depth + 1) for item in node.value]
        out, lines = {}, {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                _refuse(self.source, key_node.start_mark, "a key that is not a plain name")
            key = key_node.value
            if key == "<<":
                _refuse(self.source, key_node.start_mark, "a YAML merge key '<<', which ROS does not read")
            if key in out:
                _refuse(self.source, key_node.start_mark, f"the key {key!r} appears twice (first at line "
                                                         f"{lines[key]}): one of them would be dropped silently")
            lines[key] = key_node.start_mark.line + 1
            out[key] = self.value(value_node, depth + 1)
        return out


class _Composer(yaml.SafeLoader):
    """PyYAML's composer, refusing an explicit tag where it stands (its event still tells an
    explicit tag from a resolved one; the composed node no longer does)."""

    source = ""

    def _explicit(self):
        event = self.peek_event()
        if event.tag not in (None, "!"):
            shown = event.tag.replace("tag:yaml.org,2002:", "!!")
            _refuse(self.source, event.start_mark, f"the explicit tag {shown!r} may not be used in a params file "
                                                   "(ROS reads '!!str 4' as the text '4' where YAML reads 4: one file "
                                                   "would mean two things); write the value plainly, or quoted for "
                                                   "text")

    def compose_scalar_node(self, anchor):
        self._explicit()
        return super().compose_scalar_node(anchor)

    def compose_sequence_node(self, anchor):
        self._explicit()
        return super().compose_sequence_node(anchor)

    def compose_mapping_node(self, anchor):
        self._explicit()
        return super().compose_mapping_node(anchor)


def compose(text, source):
    """The YAML node tree of ``text`` (explicit tags refused with their line: ``_Composer``)."""
    loader = _Composer(text)
    loader.source = source
    try:
        return loader.get_single_node()
    finally:
        loader.dispose()


def load(text, source):
    """The params file's content as nested dicts, lists and scalars as rcl reads them (module
    doc); ``source`` names the file in a ParameterError."""
    try:
        node = compose(text, source)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        what = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ParameterError("scenario", source, f"is not valid YAML{where}: {what}") from None
    except RecursionError:
        raise ParameterError("scenario", source, "is not valid YAML: nested too deeply") from None
    if node is None:
        return {}
    return _Walk(source).value(node)
