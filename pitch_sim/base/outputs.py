"""The files the commands write (tables, JSON, CSV, figures): whole or not at all (ROS-free).

Each output is written to a temporary name beside it (``.<name>.partial-<pid>``), flushed and
then renamed over the final name, so a full disk, a kill or an error mid-way never leaves a
truncated file that looks complete: the final name holds the previous complete file or none.
Every ``OSError`` (ENOSPC, EACCES, EROFS, a file where a folder should be, a folder where a
file should be, /proc) becomes an ``OutputError``: one line naming the path, the error and its
errno name, which the command line prints with exit status 2 (``cli.main``).
"""

import errno
import os
from contextlib import contextmanager
from pathlib import Path


class OutputError(OSError):
    """An output that cannot be written; the text names the path and the reason."""


def reason(exc):
    """'No space left on device (ENOSPC)' for an OSError."""
    name = errno.errorcode.get(exc.errno, "") if exc.errno else ""
    text = exc.strerror or str(exc) or type(exc).__name__
    return f"{text} ({name})" if name else text


def folder(path):
    """``path`` as an existing folder (made with its parents); OutputError when it cannot be one."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"cannot write into {path}: it is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(f"cannot write into {path}: a part of it is a file, not a folder") from None
    except OSError as exc:
        raise OutputError(f"cannot make the folder {path}: {reason(exc)}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write into {path}: Permission denied (EACCES)")
    return path


@contextmanager
def replaced(path, mode="wb", newline=None):
    """A file object whose content replaces ``path`` when the block ends without an error
    (module doc); its folder is made first."""
    path = Path(path)
    folder(path.parent)
    if path.is_dir():
        raise OutputError(f"cannot write {path}: it is a folder")
    tmp = path.with_name(f".{path.name}.partial-{os.getpid()}")
    try:
        with open(tmp, mode, **({"newline": newline} if "b" not in mode else {})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        _remove(tmp)
        if isinstance(exc, OutputError):
            raise
        raise OutputError(f"cannot write {path}: {reason(exc)}") from None
    except BaseException:
        _remove(tmp)
        raise


def _remove(tmp):
    try:
        os.unlink(tmp)
    except OSError:
        pass


def write_text(path, text):
    """``path`` replaced by ``text`` (UTF-8); returns the path."""
    with replaced(path, "w") as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path, data):
    """``path`` replaced by ``data``; returns the path."""
    with replaced(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def save_figure(fig, path, fmt, dpi=120):
    """A matplotlib figure written to ``path`` in format ``fmt`` (png, svg), whole or not at all."""
    with replaced(path, "wb") as fh:
        fig.savefig(fh, format=fmt, dpi=dpi)
    return Path(path)
