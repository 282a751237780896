"""What a request will cost, checked before anything is allocated or written (ROS-free).

Every command estimates the memory its request needs and the bytes it will write, from the
sizes it was given (steps = duration / Δt, members, samples, a file's size) and the per-item
costs below (measured: ``pitch-sim simulate pd --duration 1000`` peaks at 164 B per step and
writes 74 B per step of trajectory.csv), and refuses up front — one line naming the
parameter, its value, the estimate and the budget — what does not fit:

* memory: ``PITCH_SIM_MEMORY_BUDGET`` (bytes, or with K/M/G/T), else half the memory
  available now (``MemAvailable`` of /proc/meminfo), at most 16 GiB;
* disk: the free space of the folder an output goes to, less 1 %.

``cost_line`` gives the estimate a command prints before it starts a long one.
"""

import os
import re
import shutil
from pathlib import Path

from .validation import ParameterError

ENV = "PITCH_SIM_MEMORY_BUDGET"
#: Largest default memory budget [bytes].
DEFAULT_CAP = 16 << 30
#: Bytes per step of one offline run (engine lists and arrays, then the metrics' temporaries).
SIMULATE_STEP = 200
#: Bytes per row of trajectory.csv / series.csv (17 significant digits, 4–7 columns).
CSV_ROW = 130
#: Bytes per state kept by pitch-sim run's collector (CDR bytes and their list slot) and per
#: state in the plant's and recorder's DDS histories (keep-last ``qos_depth``).
RUN_STATE = 600
#: Bytes per sweep member (parameters, results, the members table).
SWEEP_MEMBER = 700
#: Bytes per step of a sweep's time grid, one grid per Δt (t, the input profile, three metric weights).
SWEEP_STEP = 48
#: Bytes of memory per byte of a log analysed (the mapped file, decoded columns, series.csv rows).
LOG_FACTOR = 3
#: Largest params file read [bytes]: a scenario is a few hundred bytes; a bigger file is not one.
MAX_PARAMS_FILE = 1 << 20
_UNITS = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}


def human(nbytes):
    """'1.5 GB' for a byte count (powers of 1024)."""
    value, unit = float(nbytes), "B"
    for unit in ("B", "KB", "MB", "GB", "TB", "PB"):
        if abs(value) < 1024 or unit == "PB":
            break
        value /= 1024
    return f"{value:.3g} {unit}"


def _available():
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 8 << 30


def memory_budget(environ=os.environ):
    """(budget [bytes], where it comes from)."""
    text = environ.get(ENV, "").strip()
    if text:
        m = re.fullmatch(r"([0-9]+(?:\.[0-9]+)?)\s*([KMGT]?)B?", text, re.IGNORECASE)
        if not m:
            raise ParameterError(ENV, text, "must be a size in bytes, e.g. 4G or 512M")
        return int(float(m.group(1)) * _UNITS[m.group(2).upper()]), f"{ENV}={text}"
    return min(DEFAULT_CAP, _available() // 2), "half the memory available now, at most 16 GB; " \
                                                f"{ENV} sets it"


def check_memory(name, value, need, what):
    """ParameterError naming ``name``=``value`` when ``need`` bytes exceed the memory budget."""
    budget, source = memory_budget()
    if need > budget:
        raise ParameterError(name, value, f"{what} needs about {human(need)} of memory; the budget is "
                                          f"{human(budget)} ({source})")


def free_disk(path):
    """Free bytes where ``path`` (a file or folder, existing or to be made) would be written."""
    try:
        folder = Path(path).resolve()
    except (OSError, RuntimeError):  # a symbolic link loop (RuntimeError before Python 3.13): the
        return None                  # writer's own check names it (base.outputs)
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return None


def check_disk(name, value, path, need, what):
    """ParameterError naming ``name``=``value`` when ``need`` bytes will not fit where ``path`` goes."""
    free = free_disk(path)
    if free is not None and need > 0.99 * free:
        raise ParameterError(name, value, f"{what} would write about {human(need)} to {path}, which has "
                                          f"{human(free)} free")


def cost_line(what, items, per_item, rate=None):
    """'what: N items, about X of memory[, about T s]' for a command's first line."""
    text = f"{what}: {items:,.0f}, about {human(items * per_item)} of memory"
    if rate:
        seconds = items / rate
        text += f", about {seconds:.3g} s" if seconds < 600 else f", about {seconds / 3600:.3g} h"
    return text
