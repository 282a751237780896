"""The Fast DDS profile the loop's processes load (config/fastdds.xml): reliable topics repair
a lost sample within milliseconds (heartbeats every 10 ms) instead of at Fast DDS's default
3 s heartbeat. Fast DDS 2.x (ROS 2 Jazzy) reads it from FASTRTPS_DEFAULT_PROFILES_FILE when a
process creates its first participant; ``apply`` sets that variable (before ``rclpy.init``) to
the shipped file unless the user named another, or 'none' for Fast DDS's own defaults. Other
RMW implementations ignore it. ROS-free."""

import os

from .resources import share_dirs
from .validation import ParameterError

PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
PROFILE_NAME = "fastdds.xml"


def shipped_profile():
    """Path of the shipped profile (config/fastdds.xml), None if not found."""
    for d in share_dirs():
        candidate = d / "config" / PROFILE_NAME
        if candidate.exists():
            return candidate
    return None


def resolve(choice=None, environ=os.environ):
    """The profile to load: ``choice`` (a path; '' or 'none' = Fast DDS's defaults), else
    FASTRTPS_DEFAULT_PROFILES_FILE from ``environ``, else the shipped file. Returns an absolute
    path, or '' for the defaults; a file that does not exist is a ParameterError."""
    if choice is None:
        choice = environ.get(PROFILE_ENV) or shipped_profile() or ""
    if str(choice).strip().lower() in ("", "none"):
        return ""
    if not os.path.isfile(choice):
        raise ParameterError(PROFILE_ENV, str(choice), "must be an existing Fast DDS XML file (or 'none')")
    return os.path.abspath(choice)


def apply(environ=os.environ, choice=None):
    """Put the resolved profile into ``environ`` (removed for the defaults); returns it."""
    profile = resolve(choice, environ)
    if profile:
        environ[PROFILE_ENV] = profile
    else:
        environ.pop(PROFILE_ENV, None)
    return profile
