"""Where independent, picklable tasks run: local worker processes or a Dask cluster.

An engine maps one top-level function over a list of picklable arguments and yields
``(index, result)`` as the tasks finish. What a task computes never depends on the
engine, on the number of workers, or on what ran before it in the same worker process
(tested for the runs of :mod:`modular_vtol_sim.loop.sweep`), so workers are reused
across tasks.

* :func:`local_engine`: ``workers`` processes of a
  :class:`concurrent.futures.ProcessPoolExecutor` on this machine, forked from a clean
  forkserver; :class:`ExecutorEngine` wraps it, and any other object with ``submit``
  whose futures have ``result()``.
* :func:`dask_engine`: a ``dask.distributed`` client, connected to a running scheduler
  (a real cluster: ``dask scheduler`` and ``dask worker tcp://HOST:8786`` on each
  machine) or to a ``LocalCluster`` it starts on the loopback interface. Every task is
  one future, submitted with :data:`DASK_RETRIES` retries; results are collected with
  ``distributed.as_completed`` and released once collected. A worker lost mid-run
  (killed, out of memory, its machine gone) loses no task: the scheduler runs the tasks
  it held (running, or finished and not yet collected) again on the remaining or
  restarted workers.

>>> with local_engine(1) as engine:
...     sorted(engine.results(abs, [-3, 1, -2]))
[(0, 3), (1, 1), (2, 2)]
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager, ExitStack, contextmanager
from typing import TYPE_CHECKING, Any, Protocol, TypeVar, runtime_checkable

if TYPE_CHECKING:
    from distributed import Client

#: The engines by name, as ``modular-vtol sweep --engine`` takes them.
LOCAL_ENGINE = 'local'
DASK_ENGINE = 'dask'
ENGINES = (LOCAL_ENGINE, DASK_ENGINE)

#: Times Dask runs a task again after it raised. A lost worker is not counted here: the
#: scheduler reschedules its tasks by itself (``distributed.scheduler.allowed-failures``
#: workers may die while running one task before it is given up).
DASK_RETRIES = 2

#: Seconds to wait for a Dask scheduler to answer before giving up.
DEFAULT_CONNECT_TIMEOUT = 10.0

#: The only interface a LocalCluster binds: scheduler, workers, nannies, their HTTP
#: endpoints.
LOOPBACK = '127.0.0.1'

Argument = TypeVar('Argument')
Result = TypeVar('Result')


class Executor(Protocol):
    """``submit(fn, arg)`` returning a future with ``result()``: a
    ``concurrent.futures`` executor, Dask's ``Client.get_executor()``, a Ray wrapper."""

    def submit(self, fn: Callable[..., Any], /, *args: Any) -> Any: ...


@runtime_checkable
class Engine(Protocol):
    """Runs ``fn`` on every argument; yields ``(index of the argument, result)`` as tasks
    finish, each index once."""

    def results(self, fn: Callable[[Argument], Result], arguments: Sequence[Argument]) -> Iterator[tuple[int, Result]]:
        """``(i, fn(arguments[i]))`` in completion order; a task's exception is raised here."""
        ...


class ExecutorEngine:
    """An :class:`Engine` over an :class:`Executor`: completion order for
    ``concurrent.futures`` futures, submission order for any other kind; ``workers``
    the executor's processes if known (None: not known)."""

    def __init__(self, executor: Executor, workers: int | None = None) -> None:
        self.executor = executor
        self.workers = workers

    def results(self, fn: Callable[[Argument], Result], arguments: Sequence[Argument]) -> Iterator[tuple[int, Result]]:
        futures = {self.executor.submit(fn, argument): index for index, argument in enumerate(arguments)}
        standard = all(isinstance(future, concurrent.futures.Future) for future in futures)
        for future in concurrent.futures.as_completed(futures) if standard else futures:
            yield futures[future], future.result()


class DaskEngine:
    """An :class:`Engine` over a ``distributed.Client``: one future per task, pure=False
    (every submission runs), :data:`DASK_RETRIES` retries, collected with
    ``distributed.as_completed`` together with their results and released once collected."""

    def __init__(self, client: Client, retries: int = DASK_RETRIES) -> None:
        self.client = client
        self.retries = retries

    @property
    def workers(self) -> int:
        """Workers connected to the scheduler now."""
        return len(self.client.scheduler_info()['workers'])

    def results(self, fn: Callable[[Argument], Result], arguments: Sequence[Argument]) -> Iterator[tuple[int, Result]]:
        from distributed import as_completed

        futures = {
            self.client.submit(fn, argument, retries=self.retries, pure=False): index
            for index, argument in enumerate(arguments)
        }
        for future, result in as_completed(futures, loop=self.client.loop, with_results=True):
            future.release()  # collected: a worker lost later need not compute it again
            yield futures[future], result


def local_pool(workers: int) -> concurrent.futures.ProcessPoolExecutor:
    """``workers`` local processes, forked from a clean forkserver and reused across tasks."""
    context = multiprocessing.get_context('forkserver')
    return concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=context)


@contextmanager
def local_engine(workers: int) -> Iterator[ExecutorEngine]:
    """An :class:`ExecutorEngine` over :func:`local_pool`; the processes end with the block."""
    with local_pool(workers) as pool:
        yield ExecutorEngine(pool, workers)


def check_scheduler_address(address: str) -> None:
    """Raise ``ConnectionError`` naming ``address`` unless it is a Dask address with a port
    (``tcp://HOST:PORT``, ``HOST:PORT``, ``tls://...``)."""
    from distributed.comm.addressing import get_address_host_port

    try:
        get_address_host_port(address)
    except (ValueError, NotImplementedError) as error:
        raise ConnectionError(f'bad Dask scheduler address {address!r}: {error}') from None


@contextmanager
def dask_engine(
    workers: int = 1, scheduler: str | None = None, connect_timeout: float = DEFAULT_CONNECT_TIMEOUT
) -> Iterator[DaskEngine]:
    """A :class:`DaskEngine` on the scheduler at ``scheduler``, or on a ``LocalCluster`` of
    ``workers`` processes with one thread each, bound to :data:`LOOPBACK` (its HTTP
    endpoint, without the dashboard, on a free port), closed with the block.

    Raises:
        ConnectionError: a malformed address, or no scheduler answered within
            ``connect_timeout`` seconds.
    """
    from distributed import Client, LocalCluster

    with ExitStack() as stack:
        if scheduler is None:
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host=LOOPBACK,
                dashboard_address=None,
                scheduler_kwargs={'dashboard_address': f'{LOOPBACK}:0'},
            )
            stack.enter_context(cluster)
            client = stack.enter_context(Client(cluster, set_as_default=False))
        else:
            check_scheduler_address(scheduler)  # a malformed one would leave a half-made Client behind
            try:
                client = Client(scheduler, timeout=connect_timeout, set_as_default=False)
            except OSError as error:
                raise ConnectionError(f'no Dask scheduler at {scheduler}: {error}') from None
            stack.enter_context(client)
        yield DaskEngine(client)


def open_engine(
    name: str, workers: int, scheduler: str | None = None, connect_timeout: float = DEFAULT_CONNECT_TIMEOUT
) -> AbstractContextManager[ExecutorEngine | DaskEngine]:
    """The engine called ``name`` (one of :data:`ENGINES`) as a context manager; ``scheduler``
    and ``connect_timeout`` are Dask's only."""
    if name == LOCAL_ENGINE:
        return local_engine(workers)
    if name == DASK_ENGINE:
        return dask_engine(workers, scheduler, connect_timeout)
    raise ValueError(f'unknown engine {name!r}, expected one of {", ".join(ENGINES)}')


def as_engine(executor: Engine | Executor) -> Engine:
    """``executor`` itself if it is an :class:`Engine`, else an :class:`ExecutorEngine` over it."""
    return executor if isinstance(executor, Engine) else ExecutorEngine(executor)


__all__ = [
    'DASK_ENGINE',
    'DASK_RETRIES',
    'DEFAULT_CONNECT_TIMEOUT',
    'ENGINES',
    'LOCAL_ENGINE',
    'LOOPBACK',
    'DaskEngine',
    'Engine',
    'Executor',
    'ExecutorEngine',
    'as_engine',
    'check_scheduler_address',
    'dask_engine',
    'local_engine',
    'local_pool',
    'open_engine',
]
