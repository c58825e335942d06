"""Where the runs of a sweep execute: any :class:`concurrent.futures.Executor`.

A sweep only calls ``executor.submit(fn, *args)`` and waits on the futures with
:func:`concurrent.futures.as_completed`, so anything with that interface works: a
:class:`~concurrent.futures.ProcessPoolExecutor`, a
:class:`~concurrent.futures.ThreadPoolExecutor`, or a Dask cluster through
``Client.get_executor()``. :func:`open_executor` builds the two the command line offers:

- local worker processes (the default), ``--workers N``;
- Dask distributed (``pip install "pmform[dask]"``): ``--dask tcp://host:8786`` connects to a
  running scheduler, ``--dask local`` starts a ``LocalCluster`` of ``--workers`` processes.

The task function travels by reference, so Dask workers need pmform installed. Workers only
compute and send back the files of a run; the sweep process writes every run folder, so the
workers need no access to the output folder.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager
from typing import NoReturn

from ..errors import SweepError


def default_workers() -> int:
    """The number of cores this process may use."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _exit_with_parent(parent: int) -> None:
    """Worker initializer: end the worker once the sweep process is gone (killed), instead
    of finishing its run for nobody."""

    def watch() -> NoReturn:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="pmform-parent-watch", daemon=True).start()


@contextmanager
def open_executor(workers: int | None = None, dask: str | None = None) -> Iterator[Executor]:
    """An executor for the runs of a sweep, shut down on leaving the ``with`` block.

    Parameters
    ----------
    workers : int, optional
        Local worker processes, or the workers of ``dask="local"``; default
        :func:`default_workers`. Ignored for a remote Dask scheduler, whose cluster decides.
    dask : str, optional
        ``None`` for local processes, ``"local"`` for a local Dask cluster, or the address of
        a Dask scheduler (``"tcp://host:8786"``).

    Raises
    ------
    SweepError
        When Dask is asked for but not installed, or the scheduler cannot be reached.
    """
    workers = workers or default_workers()
    if dask is None:
        with ProcessPoolExecutor(max_workers=workers, initializer=_exit_with_parent,
                                 initargs=(os.getpid(),)) as pool:
            yield pool
        return
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise SweepError("command line", "--dask", dask,
                         'the dask extra installed: pip install "pmform[dask]"') from None
    if dask == "local":
        with (LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=None) as cluster, Client(cluster) as client):
            yield client.get_executor()
        return
    try:
        client = Client(dask, timeout=10)
    except OSError as exc:
        raise SweepError("command line", "--dask", dask,
                         f'"local" or the address of a reachable Dask scheduler ({exc})'
                         ) from None
    with client:
        yield client.get_executor()
