"""Where a campaign's chunks run: in this process, in local processes, or on Dask.

Every executor runs the same pure task (:func:`smamuscle.campaign.run_chunk`) and yields
``(task, result)`` as tasks finish, in any order; the caller writes each result. A run's
numbers depend only on the campaign, the cell and the run index, so they are the same
on every executor and worker count. Workers build their own scenario, and so compile
their own MuJoCo model, from the cell's parameters: no simulation state is pickled.

- :class:`InProcess`: one task after another (one worker, or one task).
- :class:`Processes`: a process per core; processes × physics threads never exceed the
  cores (each worker's ``n_threads`` is cores // workers). Workers ignore Ctrl-C: the
  parent stops them, so an interrupt prints one line, not a traceback per worker. They
  die with the parent, even a SIGKILLed one (Linux: ``PR_SET_PDEATHSIG``; elsewhere a
  thread that watches the parent), so nothing outlives the command.
- :class:`Dask`: ``dask.distributed`` (the ``dask`` extra), on a new ``LocalCluster``
  or an existing scheduler; one thread per worker. A LocalCluster's workers exit with
  the parent too (Dask's own watch of its parent); a scheduler's workers are not ours.
"""
from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool

DASK_EXTRA = "Dask is an optional extra: pip install '.[dask]' (or 'smamuscle[dask]')"


class WorkerLost(RuntimeError):
    """A worker died (killed, out of memory) and took its task with it."""


def cores() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:               # not Linux
        return os.cpu_count() or 1


class InProcess:
    name = "in-process"
    workers = 1
    threads = None                       # the scenario's own n_threads

    def results(self, function, tasks):
        for task in tasks:
            yield task, function(task, self.threads)

    def close(self) -> None:
        pass


PR_SET_PDEATHSIG = 1                     # <linux/prctl.h>


def _start_worker(parent: int) -> None:
    """A worker's initializer: ignore Ctrl-C (the parent stops it) and die with the parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    else:
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    if os.getppid() != parent:           # the parent died before the signal was asked for
        os._exit(1)


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(1)


class Processes:
    """Local worker processes (spawned: no state inherited from the parent)."""

    name = "local processes"

    def __init__(self, workers: int):
        self.workers = workers
        self.threads = max(1, cores() // workers)
        self.pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                        initializer=_start_worker, initargs=(os.getpid(),))

    def results(self, function, tasks):
        futures = {self.pool.submit(function, task, self.threads): task for task in tasks}
        try:
            for future in as_completed(futures):
                yield futures[future], future.result()
        except BrokenProcessPool:
            raise WorkerLost("a worker process died (killed, out of memory, or unable to start: a script that "
                             "starts worker processes needs `if __name__ == \"__main__\":` around it)") from None

    def close(self) -> None:
        """Stop at once (again: a no-op): the chunks in flight are lost; resume runs them again."""
        for process in list((getattr(self.pool, "_processes", None) or {}).values()):
            if process.is_alive():
                process.terminate()
        self.pool.shutdown(wait=True, cancel_futures=True)


class Dask:
    """``dask.distributed``: a LocalCluster of ``workers`` processes, or ``scheduler``'s cluster."""

    name = "dask"
    threads = 1

    def __init__(self, workers: int | None = None, scheduler: str | None = None):
        # the workers' warnings about tasks cancelled by an interrupt are noise: errors only
        os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "error")
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise ImportError(DASK_EXTRA) from None
        if scheduler:
            self.cluster, self.client = None, Client(scheduler, timeout="10s")
        else:
            # workers started while SIGINT is ignored keep ignoring it (Python installs its
            # handler only where the signal is not ignored), so Ctrl-C reaches the parent alone
            previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
            try:
                # no dashboard, and the scheduler's HTTP server on a free port (8787 may be taken)
                self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                            dashboard_address=None,
                                            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
            finally:
                signal.signal(signal.SIGINT, previous)
            self.client = Client(self.cluster)
        self.workers = max(1, len(self.client.nthreads()))     # a scheduler's, as it joins: at least one

    def results(self, function, tasks):
        from dask.distributed import as_completed as dask_completed
        futures = [self.client.submit(function, task, self.threads, pure=False) for task in tasks]
        index = {future.key: task for future, task in zip(futures, tasks)}
        try:
            for future, result in dask_completed(futures, with_results=True):
                yield index[future.key], result
        finally:
            self.client.cancel(futures)

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()
