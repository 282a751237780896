"""Where the package's shipped files (config/*.yaml) are, installed or in a source tree."""

import sys
from pathlib import Path

PACKAGE = "pitch_sim"


def share_dirs():
    """Candidate share/pitch_sim folders: ament index, the Python prefix, the source tree."""
    dirs = []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            dirs.append(Path(get_package_share_directory(PACKAGE)))
        except (PackageNotFoundError, OSError):
            pass
    except ImportError:
        pass
    dirs.append(Path(sys.prefix) / "share" / PACKAGE)
    dirs.append(Path(__file__).resolve().parents[2])  # the source tree (pitch_sim/base/resources.py)
    return dirs


def config_path(name):
    """Resolve a scenario: an existing path, or a file name (with or without .yaml) in config/."""
    p = Path(name)
    if p.exists():
        return p
    stem = name if name.endswith(".yaml") else f"{name}.yaml"
    for d in share_dirs():
        candidate = d / "config" / stem
        if candidate.exists():
            return candidate
    return p


def shipped_scenarios():
    """{name: path} of the shipped scenario files (config/*.yaml of the first share folder with any)."""
    for d in share_dirs():
        files = sorted((d / "config").glob("*.yaml"))
        if files:
            return {f.stem: f for f in files}
    return {}
