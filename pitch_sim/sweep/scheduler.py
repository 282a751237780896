"""Where a sweep's blocks run: Dask's threaded scheduler, one thread, or a dask.distributed cluster.

Each block is one call of the compiled kernel (``kernel.run_block``, which releases the GIL),
so blocks run in parallel on threads; ``scheduler`` is ``"threads"`` (default, ``workers``
threads), ``"sync"``/``"synchronous"`` (one thread), ``"processes"``, a dask.distributed
address ``tcp://host:port``, or a ``distributed.Client``. Progress: a tqdm bar that appears
once the sweep runs longer than a second, or a callable(done, total).
"""

from ..base.validation import ParameterError
from . import kernel


def _block(par, grid_args):
    """One kernel call: ``par`` is (the member parameters, the flight arguments)."""
    members, models = par
    return kernel.run_block(members, *grid_args, *models)


#: Local Dask schedulers (names as dask.compute takes them).
LOCAL_SCHEDULERS = ("threads", "sync", "synchronous", "processes")


def compute_blocks(blocks, scheduler="threads", workers=None, progress=False):
    """Kernel outputs of ``blocks`` [(index, par, grid args)] in order, on Dask."""
    import dask

    if not _is_distributed(scheduler) and scheduler not in LOCAL_SCHEDULERS:
        raise ParameterError("--scheduler", scheduler, f"must be one of {', '.join(LOCAL_SCHEDULERS)} "
                             "or a dask.distributed address tcp://HOST:PORT")
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise ParameterError("--workers", workers, "must be a whole number >= 1")

    bar = _progress_bar(len(blocks), progress)
    try:
        if _is_distributed(scheduler):
            return _on_cluster(blocks, scheduler, bar)
        from dask.callbacks import Callback

        tasks = [dask.delayed(_block, pure=False)(par, args) for _, par, args in blocks]

        class Ticks(Callback):
            def _posttask(self, key, result, dsk, state, worker_id):
                if bar is not None and str(key).startswith("_block"):
                    bar.update(1)

        with Ticks():
            # (the scheduler's get function, not its name: a name makes dask import dask.distributed,
            # 0.4 s, to look for a Client the local schedulers never use)
            return list(dask.compute(*tasks, scheduler=_local_get(scheduler), num_workers=workers))
    finally:
        if bar is not None:
            bar.close()


def _local_get(name):
    """The get function of a local Dask scheduler."""
    if name == "threads":
        from dask.threaded import get
    elif name == "processes":
        from dask.multiprocessing import get
    else:
        from dask.local import get_sync as get
    return get


def _is_distributed(scheduler):
    return not isinstance(scheduler, str) or scheduler.startswith(("tcp://", "tls://", "inproc://"))


def _reachable(address, timeout=10.0):
    """OSError at once when nothing listens at a tcp:// or tls:// address (a refused connection),
    instead of the Client's retries until its timeout; Dask's default port is 8786."""
    import socket
    from urllib.parse import urlsplit

    if not address.startswith(("tcp://", "tls://")):
        return
    parts = urlsplit(address)
    try:
        host, port = parts.hostname, parts.port or 8786
    except ValueError as exc:  # a port that is not a number in 0..65535
        raise OSError(str(exc)) from None
    if not host:
        raise OSError("the address names no host")
    with socket.create_connection((host, port), timeout=timeout):
        pass


def _on_cluster(blocks, scheduler, bar):
    """One submitted task per block (its parameters travel with it, no large graph)."""
    from distributed import Client, as_completed

    try:
        if isinstance(scheduler, str):
            _reachable(scheduler)
        client = scheduler if not isinstance(scheduler, str) else Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise ParameterError("--scheduler", scheduler, f"no dask scheduler answered ({exc})") from None
    try:
        futures = [client.submit(_block, par, args, pure=False) for _, par, args in blocks]
        if bar is not None:
            for _ in as_completed(futures):
                bar.update(1)
        return client.gather(futures)
    finally:
        if client is not scheduler:
            client.close()


class _Callback:
    """``progress(done, total)`` called per finished block, behind tqdm's update/close."""

    def __init__(self, fn, total):
        self.fn, self.total, self.done = fn, total, 0

    def update(self, n):
        self.done += n
        self.fn(self.done, self.total)

    def close(self):
        pass


def _progress_bar(total, progress):
    """``progress``: False, True (a tqdm bar, shown once the sweep takes more than a second)
    or a callable(done, total)."""
    if not progress:
        return None
    if callable(progress):
        return _Callback(progress, total)
    from tqdm import tqdm

    return tqdm(total=total, unit="block", delay=1.0, leave=False)
