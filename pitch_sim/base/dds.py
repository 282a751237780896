"""The Fast DDS profile the loop's processes load (config/fastdds.xml): reliable topics repair
a lost sample within milliseconds (heartbeats every 10 ms) instead of at Fast DDS's default
3 s heartbeat. Fast DDS 2.x (ROS 2 Jazzy) reads it from FASTRTPS_DEFAULT_PROFILES_FILE when a
process creates its first participant; ``apply`` sets that variable (before ``rclpy.init``).

Which profile: PITCH_SIM_DDS_PROFILE (a path, or 'none' for Fast DDS's own defaults), else the
XML FASTRTPS_DEFAULT_PROFILES_FILE already names (the user's own), else the shipped file.
``apply`` also records the choice in PITCH_SIM_DDS_PROFILE, so child processes make the same
one. Other RMW implementations ignore both variables. ROS-free.
"""

import os

from .resources import share_dirs
from .validation import ParameterError

PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
CHOICE_ENV = "PITCH_SIM_DDS_PROFILE"
PROFILE_NAME = "fastdds.xml"


def shipped_profile():
    """Path of the shipped profile (config/fastdds.xml), None if not found."""
    for d in share_dirs():
        candidate = d / "config" / PROFILE_NAME
        if candidate.exists():
            return candidate
    return None


def resolve(choice=None, environ=os.environ):
    """The profile to load (module doc): an absolute path, or '' for Fast DDS's defaults.
    ``choice`` overrides the environment; a file that does not exist is a ParameterError."""
    if choice is None:
        choice = environ.get(CHOICE_ENV)
    if choice is None:
        choice = environ.get(PROFILE_ENV) or shipped_profile() or ""
    if str(choice).strip().lower() in ("", "none"):
        return ""
    if not os.path.isfile(choice):
        raise ParameterError(CHOICE_ENV, str(choice), "must be an existing Fast DDS XML file (or 'none')")
    return os.path.abspath(choice)


def apply(environ=os.environ, choice=None):
    """Put the resolved profile into ``environ`` for Fast DDS and for child processes;
    returns it ('' = Fast DDS's defaults: FASTRTPS_DEFAULT_PROFILES_FILE removed)."""
    profile = resolve(choice, environ)
    environ[CHOICE_ENV] = profile or "none"
    if profile:
        environ[PROFILE_ENV] = profile
    else:
        environ.pop(PROFILE_ENV, None)
    return profile
