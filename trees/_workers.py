"""Independent jobs over Ray workers (``--workers N``, ``--ray-address ADDR``), results as each job ends.

A procedure whose work splits into independent jobs (evaluation trials, collection shards) hands a *factory*
and the jobs to :func:`open_pool`. Each worker calls the factory once (it loads the policies, say) and then runs
jobs one at a time, each on a cell of its own, so that a job's result depends on the job alone: the same with 1
worker or 64. ``--workers 1`` (the default) runs the jobs in this process, without Ray, in their order.

With more workers the jobs run as tasks of Ray actors (one CPU each): on this machine in a local Ray instance
started for the run and stopped after it, or with ``--ray-address`` on a running Ray cluster (``auto``: the one
``ray start`` made on this machine), where every machine must have the project installed at the same path with
the ``[scale]`` extra, and the checkpoints and cell state the run names. The pool starts in the background as it
is made (Ray's start and each worker's factory: seconds), so a caller that makes it first gets ready meanwhile; a
job then carries what depends on the run's setup. A worker that dies (a killed process, a lost machine) is
restarted once and its job run again; Ctrl-C or SIGTERM in the caller kills every worker, and the caller keeps
the jobs that had ended.
"""
from __future__ import annotations

import argparse
import logging
import signal
import threading
from typing import Callable, Iterable, Iterator, List, Optional, Tuple

from trees import cli

#: The install command of the optional Ray extra (pyproject.toml's [scale]).
INSTALL_SCALE = "pip install -e '.[scale]'"
#: How long Ray's start may take before the run gives up on it (s): a local start takes seconds; a cluster
#: address that does not answer would otherwise keep Ray retrying for ever.
START_TIMEOUT_S = 120.0


class PoolStartError(RuntimeError):
    """Ray could not start, or not in time (a cluster address that cannot be reached)."""


def add_worker_args(parser: argparse.ArgumentParser, jobs: str) -> None:
    """--workers N and --ray-address ADDR; ``jobs`` says what is split (e.g. 'trials')."""
    group = parser.add_argument_group("scale-out (Ray, the [scale] extra)")
    group.add_argument("--workers", type=cli.positive_int, default=1, metavar="N",
                       help=f"run the {jobs} on N Ray workers, each with its own simulated cell (default 1: in this "
                            f"process, without Ray); needs the [scale] extra: {INSTALL_SCALE}")
    group.add_argument("--ray-address", default=None, metavar="ADDR",
                       help="the Ray cluster to run the workers on ('auto': the one `ray start --head` made on this "
                            "machine; default: a local Ray instance for this run only)")


def workers_problem(args: argparse.Namespace) -> Optional[str]:
    """Why ``--workers``/``--ray-address`` cannot run as given (checked before anything runs), or None."""
    if args.ray_address is not None and args.workers < 2:
        return f"--ray-address {args.ray_address}: give --workers N (N >= 2) too"
    if args.workers < 2:
        return None
    if getattr(args, "gui", False):
        return f"--gui shows one cell: it does not run with --workers {args.workers}"
    try:
        import ray  # noqa: F401
    except ImportError:
        return f"--workers {args.workers} runs on Ray, which is not installed: {INSTALL_SCALE}"
    return None


class InProcess:
    """The jobs in this process, in their order (``--workers 1``).

    A job is ``in_flight`` from its start until the caller asks for the next result: one interrupted while the
    caller stores its result is listed, so the caller lists what is in flight less what it kept."""

    def __init__(self, factory: Callable[[], Callable]):
        self._run = factory()
        self.in_flight: List = []

    def map(self, jobs: Iterable) -> Iterator[Tuple[object, object]]:
        """(job, result) for each job, in order."""
        for job in jobs:
            self.in_flight = [job]
            yield job, self._run(job)
        self.in_flight = []

    def wait_started(self) -> None:
        """Nothing starts: the jobs run in this process."""

    def close(self, wait: bool = True) -> None:
        self.in_flight = []


class RayPool:
    """``n`` Ray actors, each running the factory's callable on one job at a time; ``in_flight`` as in
    :class:`InProcess`. Ray and the actors start in a thread of their own, which lives until :meth:`close` (the
    processes a local Ray instance starts end with the thread that started them): :meth:`map` waits for the start,
    and a failed start (a cluster that cannot be reached) raises there."""

    def __init__(self, factory: Callable[[], Callable], n: int, address: Optional[str] = None):
        import ray

        self._ray, self._address = ray, address
        self._owns_ray = not ray.is_initialized()
        self._actors: List = []
        self._start_error: Optional[BaseException] = None
        self._on_sigterm = signal.getsignal(signal.SIGTERM)
        self._up, self._stop = threading.Event(), threading.Event()
        self._thread = threading.Thread(target=self._serve, args=(factory, n, address), name="ray-pool", daemon=True)
        self._thread.start()
        self.in_flight: List = []

    def _serve(self, factory: Callable[[], Callable], n: int, address: Optional[str]) -> None:
        """Start Ray (when this pool owns it) and the actors, then keep Ray up until :meth:`close` asks."""
        ray = self._ray
        try:
            if self._owns_ray:
                logging.getLogger("ray._private.worker").addFilter(_not_the_thread_sigterm_note)
                ray.init(address=address, num_cpus=n if address is None else None, include_dashboard=False,
                         log_to_driver=False, logging_level=logging.WARNING)
            actor = ray.remote(num_cpus=1, max_restarts=1, max_task_retries=1)(_Worker)
            self._actors = [actor.remote(factory) for _ in range(n)]
        except BaseException as e:  # raised again in the caller's thread, by wait_started
            self._start_error = e
        self._up.set()
        self._stop.wait()
        if self._owns_ray:
            if ray.is_initialized():
                ray.shutdown()  # (its workers with it)
        else:
            for a in self._actors:
                ray.kill(a)

    def wait_started(self) -> None:
        """Wait for Ray and the actors' creation (not for their factories); :class:`PoolStartError` when Ray could
        not start, or not within ``START_TIMEOUT_S``."""
        at = f" at --ray-address {self._address}" if self._address is not None else ""
        if not self._up.wait(START_TIMEOUT_S):
            raise PoolStartError(f"Ray did not start{at} within {START_TIMEOUT_S:.0f} s: is the cluster up "
                                 "(`ray status` on its head machine)?")
        # Ray's core installs a crash handler for SIGTERM; the procedure's own (stop and keep) comes first
        signal.signal(signal.SIGTERM, self._on_sigterm)
        if self._start_error is not None:
            raise PoolStartError(f"Ray could not start{at}: {self._start_error}") from self._start_error

    def map(self, jobs: Iterable) -> Iterator[Tuple[object, object]]:
        """(job, result) as each job ends; every worker is kept busy with one job."""
        self.wait_started()
        ray, pending, running = self._ray, iter(jobs), {}

        def submit(actor) -> None:
            for job in pending:
                running[actor.run.remote(job)] = (actor, job)
                return

        for a in self._actors:
            submit(a)
        while running:
            self.in_flight = [job for _, job in running.values()]
            [done], _ = ray.wait(list(running), num_returns=1)
            result = ray.get(done)
            actor, job = running.pop(done)
            submit(actor)
            self.in_flight = [job] + [j for _, j in running.values()]
            yield job, result
        self.in_flight = []

    def close(self, wait: bool = True) -> None:
        """Kill every worker (a job in flight ends with its process) and stop the Ray instance this pool started;
        ``wait=False`` returns at once (the caller writes its results meanwhile) and a later ``close()`` waits.
        A start still under way is left to end with this process (Ray's start cannot be cancelled)."""
        if not self._up.is_set():
            return
        self._stop.set()
        if wait:
            self._thread.join()
            signal.signal(signal.SIGTERM, self._on_sigterm)


def _not_the_thread_sigterm_note(record: logging.LogRecord) -> bool:
    """Drops Ray's note that a start outside the main thread sets no SIGTERM handler: the procedure keeps its own."""
    return not record.getMessage().startswith("SIGTERM handler is not set")


class _Worker:
    """A Ray actor's state: the callable its factory made."""

    def __init__(self, factory: Callable[[], Callable]):
        self._run = factory()

    def run(self, job):
        return self._run(job)


def open_pool(factory: Callable[[], Callable], args: argparse.Namespace):
    """The pool ``--workers`` asks for: :class:`InProcess` for 1, :class:`RayPool` otherwise. ``factory`` must
    pickle (a module-level function or a functools.partial of one) when it runs on Ray."""
    if args.workers < 2:
        return InProcess(factory)
    return RayPool(factory, args.workers, args.ray_address)
