"""The files the commands write (tables, JSON, CSV, figures): whole or not at all (ROS-free).

Each output is written to a temporary name beside it (``.<name>.partial-<pid>``), flushed and
then renamed over the final name, so a full disk, a kill or an error mid-way never leaves a
truncated file that looks complete: the final name holds the previous complete file or none.
An existing target that is not a regular file (a device such as /dev/null, a FIFO, a socket, a
symbolic link) is refused: the rename would replace the node or the link itself. A command's
outputs in one folder are one set (``batch``): renamed together once all are written, so an
error half-way leaves the earlier set, not new files beside old ones of another run; the
temporary files of a process killed while writing are removed by the next writer of that name.
Every ``OSError`` (ENOSPC, EACCES, EROFS, a file where a folder should be, a folder where a
file should be, /proc) becomes an ``OutputError``: one line naming the path, the error and its
errno name, which the command line prints with exit status 2 (``cli.main``).
"""

import contextvars
import errno
import glob
import os
import threading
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
        raise OutputError(f"cannot write into {path}: {_not_a_folder(path)}") from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:  # (a link loop further up: name it)
            raise OutputError(f"cannot write into {path}: {_not_a_folder(path)}") from None
        raise OutputError(f"cannot make the folder {path}: {reason(exc)}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write into {path}: Permission denied (EACCES)")
    return path


def _not_a_folder(path):
    """Why ``path``, which mkdir found in the way, is no folder: the deepest part of it there is
    (``os.lstat``) is a symbolic link loop, a link to nothing, or a file."""
    import stat

    for part in (path, *path.parents):
        try:
            mode = os.lstat(part).st_mode
        except OSError:  # (not there, or below a link loop: a part further up is in the way)
            continue
        which = "it" if part == path else f"a part of it, {part},"
        if stat.S_ISLNK(mode):
            try:
                os.stat(part)
            except OSError as exc:
                if exc.errno == errno.ELOOP:
                    return f"{which} is a symbolic link loop (ELOOP)"
                if exc.errno == errno.ENOENT:
                    return f"{which} is a symbolic link to {os.readlink(part)}, which does not exist"
                return f"{which} is a symbolic link that cannot be followed: {reason(exc)}"
        if not stat.S_ISDIR(os.stat(part).st_mode):
            return f"{which} is a file, not a folder"
        break
    return "a part of it is a file, not a folder"


def target(path):
    """``path`` checked as an output file before anything is written (``replaced`` checks it again):
    its folder made and writable, no folder and nothing but a regular file at ``path`` (module doc);
    OutputError otherwise."""
    path = Path(path)
    folder(path.parent)
    kind = _kind(path)
    if kind == "folder":
        raise OutputError(f"cannot write {path}: it is a folder")
    if kind is not None:
        raise OutputError(f"cannot write {path}: it is {kind}, not a regular file (an output replaces only "
                          "a regular file or makes a new one)")
    return path


class _Set:
    """The output set being written (``batch``): its folder and the (temporary, final path) pairs
    written so far. A file finished after the set has ended — by a thread of the command still
    writing when an error or a signal ended the set — cannot join it (``stage`` is False) and is
    removed by its writer, so that no temporary file outlives the command."""

    def __init__(self, folder):
        self.folder, self.staged, self.open, self.lock = folder, [], True, threading.Lock()

    def stage(self, tmp, path):
        with self.lock:
            if self.open:
                self.staged[:] = [(t, f) for t, f in self.staged if f != path] + [(tmp, path)]
            return self.open

    def close(self):
        """The pairs staged; none can join after this."""
        with self.lock:
            self.open = False
            return list(self.staged)


_BATCH = contextvars.ContextVar("pitch_sim_output_batch", default=None)


@contextmanager
def batch(folder, names=()):
    """The outputs a command writes into ``folder`` as one set: each file ``replaced`` writes there
    stays under its temporary name until the block ends without an error; then all are renamed
    over their final names, and the set's other ``names`` still there from an earlier run (the
    figures of a run before one with --no-plots) are removed. An error, a full disk or a stop
    half-way leaves the folder's earlier set as it was: never new files beside old ones of
    another run."""
    folder = Path(folder)
    active = _Set(folder.resolve())
    token = _BATCH.set(active)
    try:
        yield folder
    except BaseException:
        for tmp, _ in active.close():
            _remove(tmp)
        raise
    finally:
        _BATCH.reset(token)
    staged = active.close()
    for k, (tmp, final) in enumerate(staged):
        try:
            os.replace(tmp, final)
        except OSError as exc:
            for rest, _ in staged[k:]:
                _remove(rest)
            raise OutputError(f"cannot write {final}: {reason(exc)}") from None
    written = {final.name for _, final in staged}
    for name in names:
        if name not in written and _kind(folder / name) is None and (folder / name).exists():
            _remove(folder / name)


def in_background(fn, *args):
    """``fn(*args)`` started in a thread that writes into the current ``batch`` (the set is
    this context's, which a thread does not inherit by itself); returns its future. Wait for it
    before the batch ends: a file it finishes later is removed, not renamed (``_Set``)."""
    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(1, thread_name_prefix="pitch_sim output")
    future = pool.submit(contextvars.copy_context().run, fn, *args)
    pool.shutdown(wait=False)
    return future


def _clear_stale(path):
    """Remove the temporary files of ``path`` left by a process that no longer runs (killed with
    SIGKILL while writing it): ``.<name>.partial-<pid>``."""
    for leftover in path.parent.glob(f".{glob.escape(path.name)}.partial-*"):
        pid = leftover.name.rsplit("-", 1)[-1]
        if pid.isdigit() and int(pid) != os.getpid() and not _running(int(pid)):
            _remove(leftover)


def _running(pid):
    try:
        os.kill(pid, 0)  # (signal 0: only asks whether the process exists)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


@contextmanager
def replaced(path, mode="wb", newline=None):
    """A file object whose content replaces ``path`` when the block ends without an error
    (module doc); its folder is made first. Inside a ``batch`` of its folder the rename waits for
    the end of the batch."""
    path = target(path)
    _clear_stale(path)
    tmp = path.with_name(f".{path.name}.partial-{os.getpid()}")
    active = _BATCH.get()
    deferred = active is not None and path.parent.resolve() == active.folder
    try:
        with open(tmp, mode, **({"newline": newline} if "b" not in mode else {})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        if deferred:
            if not active.stage(tmp, path):
                raise OutputError(f"cannot write {path}: its output set ended before it was written")
        else:
            os.replace(tmp, path)
    except OSError as exc:
        _remove(tmp)
        if isinstance(exc, OutputError):
            raise
        raise OutputError(f"cannot write {path}: {reason(exc)}") from None
    except BaseException:
        _remove(tmp)
        raise


def _kind(path):
    """None for a regular file or no file at ``path``, else what is there ('folder', 'a symbolic
    link', 'a FIFO', 'a character device', ...): a rename over it would replace it (a device node,
    a FIFO, a link and not its target) instead of writing the file it stands for."""
    import stat

    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {reason(exc)}") from None
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "folder"
    return {stat.S_IFLNK: "a symbolic link", stat.S_IFIFO: "a FIFO", stat.S_IFCHR: "a character device",
            stat.S_IFBLK: "a block device", stat.S_IFSOCK: "a socket"}.get(stat.S_IFMT(mode), "a special file")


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


def save_figure(fig, path, fmt, dpi=120, compress_level=None):
    """A matplotlib figure written to ``path`` in format ``fmt`` (png, svg), whole or not at all;
    ``compress_level``: a PNG's zlib level (0–9; Pillow's default 6 when None)."""
    extra = {} if compress_level is None else {"pil_kwargs": {"compress_level": compress_level}}
    with replaced(path, "wb") as fh:
        fig.savefig(fh, format=fmt, dpi=dpi, **extra)
    return Path(path)
