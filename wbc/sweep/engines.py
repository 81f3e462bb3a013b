"""Where a sweep's runs execute: a process pool on this machine, or Ray tasks on a local instance or a cluster.

Both engines take the same :class:`~wbc.sweep.runs.RunSpec`\\ s, call the same
:func:`~wbc.sweep.runs.run_one` in a worker process, and hand back the :class:`~wbc.sweep.runs.Outcome`\\ s
as the runs finish (not in run order). Each keeps about two runs per worker in flight, so that a worker
never waits for the next run.

- ``local``: a :class:`concurrent.futures.ProcessPoolExecutor` of ``workers`` processes (default: the
  machine's cores), each a fresh interpreter (``spawn``) that ignores Ctrl-C, which only the driver
  handles, and exits with the driver, even one killed outright. A worker that dies (a crash in
  native code) breaks the pool: the pool is made anew and the runs that were in flight are run again
  one at a time, so that the run that crashes it is found; that run becomes a ``crashed`` row.
- ``ray``: one Ray task (``num_cpus=1``) per run. Without ``address``, a local Ray instance with
  ``workers`` CPUs (default: the machine's cores) is started and stopped with the sweep; with ``address``
  (``auto``, or ``HOST:6379`` of a cluster started with ``ray start --head``), the sweep joins that
  cluster and leaves it running, and ``workers`` (default: the cluster's CPUs) bounds the runs in flight.
  If Ray is already initialised in this process, the sweep uses it as it is. A task that fails
  (its worker died, after Ray's own retries) becomes a ``crashed`` row. Every node needs wbc installed
  (``pip install 'wbc[ray]'``, the same version); the runs carry their stack, so the sweep and stack
  files need not be on the nodes (a robot file other than the shipped ones must be, at the same path).
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import os
import signal
import threading
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

from wbc.errors import BackendNotInstalled, ConfigurationError
from wbc.sweep.runs import Outcome, RunSpec, lost, run_one

ENGINE_NAMES = ("local", "ray")
IN_FLIGHT = 2
"""runs in flight per worker"""


class Engine(Protocol):
    """What the sweep driver needs from an engine."""

    name: str
    workers: int
    """how many runs execute at once"""

    def results(self, specs: Sequence[RunSpec]) -> Iterator[Outcome]:
        """Run every spec; yield each outcome as its run finishes."""
        ...

    def close(self) -> None:
        """Stop: cancel what has not run, end the workers (idempotent)."""
        ...


def make_engine(name: str, workers: int | None = None, address: str | None = None) -> Engine:
    """The engine ``name`` (``local`` or ``ray``); ``address`` only for ``ray``."""
    if workers is not None and workers < 1:
        raise ConfigurationError(f"workers must be >= 1, got {workers}")
    if name == "local":
        if address is not None:
            raise ConfigurationError("an address is for the ray engine (a Ray cluster); the local engine has none")
        return LocalEngine(workers or os.cpu_count() or 1)
    if name == "ray":
        return RayEngine(workers, address)
    raise ConfigurationError(f"unknown engine {name!r}; valid engines are: {', '.join(ENGINE_NAMES)}")


def _start_worker() -> None:
    """A pool worker ignores Ctrl-C (the driver handles it) and exits when the driver does, even when the
    driver is killed outright (it would otherwise wait for runs forever)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = multiprocessing.parent_process()
    if parent is not None:
        def watch() -> None:
            multiprocessing.connection.wait([parent.sentinel])
            os._exit(1)

        threading.Thread(target=watch, name="wbc-sweep-parent-watch", daemon=True).start()


class LocalEngine:
    """A process pool on this machine (see the module docstring)."""

    name = "local"

    def __init__(self, workers: int, function: Callable[[RunSpec], Outcome] = run_one) -> None:
        self.workers = workers
        self.function = function
        """what a worker calls with each spec (a module-level function: it is pickled by name)"""
        self._pool: ProcessPoolExecutor | None = None

    def _new_pool(self) -> ProcessPoolExecutor:
        self.close()
        self._pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_start_worker)
        return self._pool

    def results(self, specs: Sequence[RunSpec]) -> Iterator[Outcome]:
        todo, suspects = deque(specs), deque[RunSpec]()
        running: dict[Future[Outcome], RunSpec] = {}
        solo = False  # the one run in flight is a suspect of a crash, run alone
        pool = self._new_pool()
        while todo or suspects or running:
            if not running and suspects:
                spec, solo = suspects.popleft(), True
                running[pool.submit(self.function, spec)] = spec
            elif not running:
                solo = False
            while not solo and todo and len(running) < IN_FLIGHT * self.workers:
                spec = todo.popleft()
                running[pool.submit(self.function, spec)] = spec
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            crashed: list[RunSpec] = []
            for future in done:
                spec = running.pop(future)
                try:
                    outcome = future.result()
                except BrokenProcessPool:
                    crashed.append(spec)
                    continue
                except Exception as exc:  # the outcome could not come back (pickling, ...)
                    outcome = lost(spec, f"the worker could not return the run: {type(exc).__name__}: {exc}")
                yield outcome
            if crashed:  # every run in flight died with the pool: find the one that crashed it
                crashed += running.values()
                running.clear()
                pool = self._new_pool()
                if solo:
                    yield lost(crashed[0], "the worker process died running it (a crash in native code, or killed)")
                else:
                    suspects.extend(crashed)
        self._pool = None
        pool.shutdown(wait=True)

    def close(self) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        processes = list((getattr(pool, "_processes", None) or {}).values())  # runs in flight end now
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            if process.is_alive():
                process.terminate()


class RayEngine:
    """Ray tasks (see the module docstring)."""

    name = "ray"

    def __init__(self, workers: int | None, address: str | None) -> None:
        try:
            import ray
        except ImportError:
            raise BackendNotInstalled("the ray engine needs Ray: pip install 'wbc[ray]'") from None
        self._ray = ray
        self._started = not ray.is_initialized()
        if self._started:
            if address is None:
                ray.init(num_cpus=workers or os.cpu_count() or 1, include_dashboard=False)
            else:
                try:
                    ray.init(address=address)
                except ConnectionError as exc:
                    raise ConfigurationError(f"cannot join the Ray cluster at {address!r}: {exc}") from None
        self.workers = workers or int(ray.cluster_resources().get("CPU", 1))
        self._task = ray.remote(num_cpus=1)(run_one)
        self._pending: list[Any] = []

    def results(self, specs: Sequence[RunSpec]) -> Iterator[Outcome]:
        ray = self._ray
        todo: deque[RunSpec] = deque(specs)
        running: dict[Any, RunSpec] = {}
        while todo or running:
            while todo and len(running) < IN_FLIGHT * self.workers:
                spec = todo.popleft()
                running[self._task.remote(spec)] = spec
            self._pending = list(running)
            ready, _ = ray.wait(self._pending, num_returns=1)
            for ref in ready:
                spec = running.pop(ref)
                try:
                    outcome = ray.get(ref)
                except ray.exceptions.RayError as exc:  # the worker died, the node was lost, the task cancelled
                    outcome = lost(spec, f"the Ray task failed: {type(exc).__name__}: {str(exc).splitlines()[0]}")
                yield outcome
        self._pending = []

    def close(self) -> None:
        for ref in self._pending:
            self._ray.cancel(ref, force=True)
        self._pending = []
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
        self._started = False
