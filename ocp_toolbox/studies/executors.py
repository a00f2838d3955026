"""Where the tasks of a study run: one small interface, three implementations.

An :class:`Executor` accepts tasks with :meth:`~Executor.submit` (a function and one argument,
both picklable) and hands back finished ones with :meth:`~Executor.wait`, in any order, as
``(key, result)`` pairs; when a task raised, or its worker died, ``result`` is the exception, so
that the runner can record it and go on. Tasks can be submitted while others run (the runner
submits a warm-started case when its source has finished).

* :class:`SerialExecutor` — in this process, one task per :meth:`wait` (``--jobs 1``; easiest
  to debug).
* :class:`LocalProcessExecutor` — a ``concurrent.futures.ProcessPoolExecutor`` with the
  ``spawn`` start method (safe with CasADi and threads; the same on Linux, macOS and Windows).
  Default, with ``--jobs`` workers (default: the number of CPUs).
* :class:`DaskExecutor` — a ``dask.distributed`` cluster at ``--scheduler ADDRESS`` (extra
  ``[distributed]``). The workers must have ``ocp_toolbox`` installed and see the problem files
  at the same paths.

``close(kill=True)`` abandons the tasks in flight: the local worker processes are ended
(SIGTERM, then SIGKILL after a grace period) before the pool is shut down, so that an
interrupted study leaves no process behind; the worker processes ignore SIGINT (a Ctrl-C reaches
the whole process group: the parent decides).
"""
from __future__ import annotations

import multiprocessing
import os
import signal
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Hashable
from typing import Any

from ..errors import InputError


class Executor(ABC):
    """Runs ``fn(arg)`` for submitted tasks; see the module docstring."""

    name = "executor"
    workers = 1

    @abstractmethod
    def submit(self, key: Hashable, fn: Callable[[Any], Any], arg: Any) -> None:
        """Queue ``fn(arg)``; its result comes back from :meth:`wait` under ``key``."""

    @abstractmethod
    def wait(self) -> list[tuple[Hashable, Any]]:
        """Block until at least one submitted task has finished; return the finished ones as
        ``(key, result or exception)``. Returns [] when nothing is pending."""

    @property
    @abstractmethod
    def pending(self) -> int:
        """Tasks submitted and not yet returned by :meth:`wait`."""

    def close(self, kill: bool = False) -> None:
        """Release the workers; ``kill``: abandon the tasks in flight."""

    def kill(self) -> None:
        """End every worker process now (a second Ctrl-C)."""


def check_jobs(jobs) -> None:
    """``--jobs``: None (the number of CPUs) or an integer >= 1."""
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise InputError(f"expected an integer >= 1, got {jobs}", "--jobs")


class SerialExecutor(Executor):
    name = "serial"

    def __init__(self):
        self._queue: deque = deque()

    def submit(self, key, fn, arg):
        self._queue.append((key, fn, arg))

    def wait(self):
        if not self._queue:
            return []
        key, fn, arg = self._queue.popleft()
        try:
            result = fn(arg)
        except Exception as exc:   # noqa: BLE001 - handed to the runner
            result = exc
        return [(key, result)]

    @property
    def pending(self):
        return len(self._queue)


def _init_worker(log_dir: str | None) -> None:
    """Send a worker's C-level stdout/stderr (CVODES and IPOPT print there) to a log file, so
    that they do not garble the progress line; the messages that matter are in the results.
    A Ctrl-C is the parent's to handle: the worker ignores SIGINT."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if not log_dir:
        return
    os.makedirs(log_dir, exist_ok=True)
    fd = os.open(os.path.join(log_dir, f"worker-{os.getpid()}.log"),
                 os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)


class _FutureExecutor(Executor):
    """An executor whose tasks are futures in ``self._futures`` ({future: key})."""

    _futures: dict

    def _wait_first(self, futures):  # pragma: no cover - abstract
        raise NotImplementedError

    def wait(self):
        if not self._futures:
            return []
        out = []
        for fut in self._wait_first(list(self._futures)):
            key = self._futures.pop(fut)
            try:
                out.append((key, fut.result()))
            except Exception as exc:   # noqa: BLE001 - a task's failure is its result
                out.append((key, exc))
        return out

    @property
    def pending(self):
        return len(self._futures)


class LocalProcessExecutor(_FutureExecutor):
    """``ProcessPoolExecutor(max_workers=jobs, mp_context=spawn)``.

    If a worker process dies (e.g. killed for memory), its task and every task still queued get
    the ``BrokenProcessPool`` exception; the runner records them as errors and a rerun retries
    them. Workers' C-level output goes to ``log_dir/worker-PID.log`` when ``log_dir`` is given.
    """

    name = "processes"

    def __init__(self, jobs: int | None = None, log_dir: str | os.PathLike | None = None):
        self.workers = max(1, int(jobs or os.cpu_count() or 1))
        self.log_dir = log_dir
        self._pool = None
        self._futures: dict = {}

    def submit(self, key, fn, arg):
        if self._pool is None:
            from concurrent.futures import ProcessPoolExecutor
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                initializer=_init_worker,
                initargs=(str(self.log_dir) if self.log_dir else None,))
        # a worker spawned now inherits this thread's signal mask: with SIGINT blocked, a
        # Ctrl-C that reaches the process group never interrupts a worker (the parent ends them)
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            fut = self._pool.submit(fn, arg)
        except Exception as exc:   # noqa: BLE001 - a broken pool refuses new work
            from concurrent.futures import Future
            fut = Future()
            fut.set_exception(exc)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        self._futures[fut] = key

    def _wait_first(self, futures):
        from concurrent.futures import FIRST_COMPLETED, wait
        return wait(futures, return_when=FIRST_COMPLETED)[0]

    def _processes(self) -> list:
        """The pool's worker processes (``ProcessPoolExecutor`` keeps them by pid)."""
        procs = getattr(self._pool, "_processes", None) or {}
        return list(procs.values())

    def kill(self) -> None:
        for p in self._processes():
            try:
                p.kill()
            except (OSError, ValueError):
                pass

    def close(self, kill: bool = False) -> None:
        if self._pool is None:
            return
        if kill:
            procs = self._processes()
            for p in procs:
                try:
                    p.terminate()
                except (OSError, ValueError):
                    pass
            deadline = time.monotonic() + 2.0
            for p in procs:
                p.join(max(0.0, deadline - time.monotonic()))
            self.kill()
            for p in procs:
                p.join(1.0)
            self._futures.clear()
        self._pool.shutdown(wait=True, cancel_futures=True)
        self._pool = None


class DaskExecutor(_FutureExecutor):
    """Submit tasks to a ``distributed.Client(address)`` and collect them as they complete."""

    name = "dask"

    def __init__(self, address: str):
        try:
            from distributed import Client
        except ImportError:
            raise InputError("--scheduler needs dask.distributed: pip install "
                             "'ocp-toolbox[distributed]'", "--scheduler") from None
        _probe(address)
        try:
            self.client = Client(address, timeout="10s")
        except Exception as exc:   # noqa: BLE001 - any connection failure is bad input
            raise InputError(f"cannot connect to the dask scheduler at {address!r}: {exc}",
                             "--scheduler") from None
        self.workers = max(1, sum(w.get("nthreads", 1) for w in
                                  self.client.scheduler_info().get("workers", {}).values()))
        self._futures: dict = {}

    def submit(self, key, fn, arg):
        self._futures[self.client.submit(fn, arg, pure=False)] = key

    def _wait_first(self, futures):
        from distributed import wait
        return wait(futures, return_when="FIRST_COMPLETED")[0]

    def close(self, kill: bool = False) -> None:
        if kill and self._futures:
            self.client.cancel(list(self._futures))
            self._futures.clear()
        self.client.close()


def _probe(address: str, timeout: float = 3.0) -> None:
    """A tcp:// scheduler that refuses the connection (or does not answer in ``timeout``
    seconds) is bad input at once; dask itself retries for its whole timeout."""
    import socket
    from urllib.parse import urlsplit
    if "://" in address and not address.startswith("tcp://"):
        return                              # inproc://, ucx://, ...: dask's own check
    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host = port = None
    if not host or not port:
        raise InputError(f"expected a scheduler address tcp://HOST:PORT, got {address!r}",
                         "--scheduler")
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        raise InputError(f"cannot connect to the dask scheduler at {address!r}: "
                         f"{exc.strerror or exc}", "--scheduler") from None


def make_executor(jobs: int | None = None, scheduler: str | None = None,
                  log_dir: str | os.PathLike | None = None) -> Executor:
    """The executor for ``--jobs`` / ``--scheduler``: dask if a scheduler is given, serial for
    ``jobs == 1``, else local processes (their C-level output goes to ``log_dir``)."""
    check_jobs(jobs)
    if scheduler:
        return DaskExecutor(scheduler)
    if jobs == 1:
        return SerialExecutor()
    return LocalProcessExecutor(jobs, log_dir)
