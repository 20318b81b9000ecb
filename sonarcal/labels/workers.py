"""Running one task per recording in worker processes or on a Dask cluster, results in input order.

A *recording* is a run of consecutive inputs that belong together (:func:`recordings`, from each
input's :func:`probe`, read where the logs are by :meth:`Runner.each`); a task is a
picklable top-level function ``task(paths, progress) -> T`` (``functools.partial`` of one). The
runners return one :class:`Outcome` per recording, in the order given, whatever order the workers
finish in, so the caller's output is the same for any number of workers:

- :class:`LocalRunner` with ``jobs == 1`` runs in this process (progress within each recording);
  with more, in a pool of ``jobs`` processes (progress as recordings complete). The pool's workers
  come from a fork server (a fresh interpreter importing sonarcal: ~0.5 s before the first task),
  or, inside ``LocalRunner.started()`` on Linux, are forked from this process at once, before the
  caller starts any thread (the progress bar's: forking a process with threads can deadlock the
  child), and cost nothing to start. A worker that dies
  breaks the pool: the recordings it left unfinished are then run again one per fresh process, so
  only the one that kills its worker again is reported failed.
- :class:`DaskRunner` submits the same tasks to a Dask distributed scheduler (``sonarcal[dask]``),
  the probes too, so the client need not see the logs;
  a recording whose worker died (Dask's ``KilledWorker``, after its own retries) is reported failed.

A :class:`~sonarcal.errors.SonarcalError` raised by a task (an unreadable log, damage under
``--strict``) is that recording's failure, never the run's; any other exception is a bug and
propagates.
"""

from __future__ import annotations

import functools
import hashlib
import multiprocessing
import os
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import AbstractContextManager, contextmanager, nullcontext
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Generic, Protocol, TypeVar

from ..core.progress import ProgressFn, no_progress
from ..errors import InputError, LogError, SonarcalError
from ..logs.rosio import topic_names
from ..logs.stream import input_size
from ..logs.topics import TF_STATIC_TOPIC

T = TypeVar("T")
U = TypeVar("U")
Task = Callable[[list[Path], ProgressFn], T]


@dataclass(frozen=True)
class Outcome(Generic[T]):
    """What one recording's task gave: its value, or the one-line reason it failed."""

    paths: tuple[Path, ...]
    value: T | None = None
    error: str | None = None


@dataclass(frozen=True)
class Probe:
    """What grouping needs of one input, read where the logs are (:func:`probe`), and the
    :func:`build` of sonarcal that read it."""

    starts: bool | None  # it has a /tf_static topic; None: it cannot be opened
    size: float  # bytes (of every file of a rosbag2 folder)
    build: str = ""  # "" from a worker whose sonarcal predates the field


def probe(path: Path) -> Probe:
    """Whether ``path`` starts a recording (it has ``/tf_static``), and its bytes."""
    try:
        starts: bool | None = TF_STATIC_TOPIC in topic_names(path)
    except SonarcalError:
        starts = None
    return Probe(starts, input_size(path), build())


@functools.cache
def build() -> str:
    """The digest of this sonarcal's source files (16 hex digits): the same version number can
    hide different code, and a worker of another build returns results this one misreads."""
    package = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        digest.update(path.relative_to(package).as_posix().encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()[:16]


def require_build(probes: Sequence[Probe]) -> None:
    """Raises InputError unless every input was probed by this build of sonarcal."""
    other = sorted({p.build for p in probes} - {build()})
    if other:
        found = ", ".join(b or "an older one" for b in other)
        raise InputError(
            f"the workers run another build of sonarcal ({found}) than this one ({build()}): "
            "install the same sonarcal on the client and every worker"
        )


@dataclass(frozen=True)
class Recording:
    """Consecutive inputs that belong together, and their bytes (for progress)."""

    paths: tuple[Path, ...]
    size: float = 0.0


def recordings(paths: Sequence[Path], probes: Sequence[Probe]) -> list[Recording]:
    """Consecutive inputs grouped into recordings, by their :func:`probe` (run where the logs
    are: :meth:`Runner.each`).

    An input with a ``/tf_static`` topic starts a recording; one without continues the one before
    (a split recording whose later files rely on the first file's static transforms); one that
    cannot be opened stands alone (it fails by itself). Inputs of
    one recording share their transform tree and run in order on one worker; recordings are
    independent.
    """
    groups: list[Recording] = []
    alone = True  # the group before stands alone: there is none, or its input cannot be opened
    for path, found in zip(paths, probes, strict=True):
        if found.starts is False and not alone:
            groups[-1] = Recording((*groups[-1].paths, path), groups[-1].size + found.size)
        else:
            groups.append(Recording((path,), found.size))
        alone = found.starts is None
    return groups


class Runner(Protocol):
    """Runs ``task`` once per recording; outcomes in the order of ``groups``; ``each`` maps a
    cheap per-input function where the logs are read; ``started()`` readies its workers before
    the caller starts threads (a context manager)."""

    def each(self, fn: Callable[[Path], U], paths: Sequence[Path]) -> list[U]: ...

    def run(
        self, task: Task[T], groups: Sequence[Recording], progress: ProgressFn
    ) -> list[Outcome[T]]: ...

    def started(self) -> AbstractContextManager[Runner]: ...


def default_jobs() -> int:
    """The machine's cores (the ones this process may use)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _run_here(task: Task[T], paths: Sequence[Path], progress: ProgressFn) -> Outcome[T]:
    try:
        return Outcome(tuple(paths), value=task(list(paths), progress))
    except SonarcalError as err:
        return Outcome(tuple(paths), error=str(err))


class _Bytes:
    """Progress over every recording's bytes: offsets within one, or whole recordings done."""

    def __init__(self, groups: Sequence[Recording], progress: ProgressFn) -> None:
        self.sizes = [group.size for group in groups]
        self.total = float(sum(self.sizes))
        self.done = 0.0
        self.progress = progress

    def within(self, index: int) -> ProgressFn:
        base = float(sum(self.sizes[:index]))

        def report(done: float, _total: float, status: str = "") -> None:
            self.progress(base + done, self.total, status)

        return report

    def finished(self, index: int) -> None:
        self.done += self.sizes[index]
        self.progress(self.done, self.total, "")


@dataclass(frozen=True)
class LocalRunner:
    """Recordings in this process (``jobs == 1``) or a pool of ``jobs`` worker processes
    (``pool``: one already started, see :meth:`started`)."""

    jobs: int = 1
    pool: ProcessPoolExecutor | None = None

    def __post_init__(self) -> None:
        if self.jobs < 1:
            raise InputError(f"--jobs must be at least 1, got {self.jobs}")

    @contextmanager
    def started(self) -> Iterator[LocalRunner]:
        """This runner with its workers forked now (Linux, no other thread yet: module
        docstring), shut down on leaving; as it is otherwise."""
        forkable = sys.platform.startswith("linux") and threading.active_count() == 1
        if self.jobs == 1 or self.pool is not None or not forkable:
            yield self
            return
        context = multiprocessing.get_context("fork")
        with ProcessPoolExecutor(max_workers=self.jobs, mp_context=context) as pool:
            pool.submit(int).result()  # a fork pool starts all its workers at the first task
            yield replace(self, pool=pool)

    def each(self, fn: Callable[[Path], U], paths: Sequence[Path]) -> list[U]:
        """``fn`` of each input, in this process (its workers see the same files)."""
        return [fn(path) for path in paths]

    def run(
        self, task: Task[T], groups: Sequence[Recording], progress: ProgressFn
    ) -> list[Outcome[T]]:
        meter = _Bytes(groups, progress)
        if self.jobs == 1 or len(groups) == 1:
            return [_run_here(task, g.paths, meter.within(i)) for i, g in enumerate(groups)]
        outcomes: dict[int, Outcome[T]] = {}
        running: AbstractContextManager[ProcessPoolExecutor] = (
            nullcontext(self.pool) if self.pool is not None else _pool(min(self.jobs, len(groups)))
        )
        with running as pool:
            futures = {
                pool.submit(_run_here, task, g.paths, no_progress): i for i, g in enumerate(groups)
            }
            _collect(futures, outcomes, meter)
        for index in sorted(set(range(len(groups))) - set(outcomes)):  # a worker died
            outcomes[index] = _isolated(task, groups[index].paths)
            meter.finished(index)
        return [outcomes[i] for i in range(len(groups))]


def _pool(workers: int) -> ProcessPoolExecutor:
    """Worker processes forked from a clean server (forking this process, with the progress
    bar's thread, could deadlock), sonarcal imported once there."""
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["sonarcal.labels.extract"])
    return ProcessPoolExecutor(max_workers=workers, mp_context=context)


def _collect(
    futures: dict[Future[Outcome[T]], int], outcomes: dict[int, Outcome[T]], meter: _Bytes
) -> None:
    """Outcomes of the futures that finish before the pool breaks (if it does)."""
    try:
        for future in as_completed(futures):
            index = futures[future]
            outcomes[index] = future.result()
            meter.finished(index)
    except BrokenProcessPool:
        for future, index in futures.items():
            if future.done() and future.exception() is None:
                outcomes.setdefault(index, future.result())


def _isolated(task: Task[T], paths: Sequence[Path]) -> Outcome[T]:
    """One recording in a process of its own: reported failed if that process dies too."""
    with _pool(1) as pool:
        try:
            return pool.submit(_run_here, task, paths, no_progress).result()
        except BrokenProcessPool:
            return Outcome(tuple(paths), error="its worker process died (killed or out of memory)")


@dataclass(frozen=True)
class DaskRunner:
    """Recordings as tasks on the Dask distributed scheduler at ``address`` (``tcp://host:port``),
    through ``client`` (connected by :meth:`started`, else for each call).

    The paths must name the logs where the workers run (a shared file system or URLs they see):
    the workers also read whether each input starts a recording (:meth:`each`), so the client
    need not see the logs at all.
    """

    address: str
    timeout_s: float = 30.0
    client: Any = None

    @contextmanager
    def started(self) -> Iterator[DaskRunner]:
        """This runner connected to its scheduler until leaving."""
        with self._connected() as client:
            yield replace(self, client=client)

    @contextmanager
    def _connected(self) -> Iterator[Any]:
        if self.client is not None:
            yield self.client
            return
        distributed = _distributed()
        try:
            client = distributed.Client(self.address, timeout=self.timeout_s)
        except (OSError, TimeoutError, ValueError) as err:
            raise InputError(f"cannot reach the Dask scheduler at {self.address}: {err}") from err
        with client:
            yield client

    def each(self, fn: Callable[[Path], U], paths: Sequence[Path]) -> list[U]:
        """``fn`` of each input on the workers, in order (raises what ``fn`` raises).

        Raises:
            LogError: a worker died (``fn`` is meant to be cheap: a worker dying on it is the
                cluster's failure, not one log's).
        """
        distributed = _distributed()
        with self._connected() as client:
            futures = client.map(fn, list(paths), pure=False)
            try:
                return [future.result() for future in futures]
            except distributed.KilledWorker as err:
                raise LogError(
                    f"a Dask worker died reading the logs' topics or hashes: {err}"
                ) from err

    def run(
        self, task: Task[T], groups: Sequence[Recording], progress: ProgressFn
    ) -> list[Outcome[T]]:
        distributed = _distributed()
        meter = _Bytes(groups, progress)
        with self._connected() as client:
            futures = [
                client.submit(_run_here, task, g.paths, no_progress, pure=False) for g in groups
            ]
            outcomes: dict[int, Outcome[T]] = {}
            index_of = {f.key: i for i, f in enumerate(futures)}
            for future in distributed.as_completed(futures):
                index = index_of[future.key]
                outcomes[index] = _dask_outcome(future, groups[index].paths, distributed)
                meter.finished(index)
        return [outcomes[i] for i in range(len(groups))]


def _distributed() -> Any:
    try:
        import distributed  # noqa: PLC0415  (the optional extra, imported only when asked for)
    except ImportError as err:
        raise InputError(
            "--scheduler needs Dask distributed: pip install 'sonarcal[dask]'"
        ) from err
    return distributed


_RELATIVE = (
    " (relative paths are read in the Dask workers' own folder: give paths the workers see, "
    "e.g. absolute ones on a shared file system)"
)


def _dask_outcome(future: Any, paths: Sequence[Path], distributed: Any) -> Outcome[Any]:
    try:
        outcome: Outcome[Any] = future.result()
    except distributed.KilledWorker:
        return Outcome(tuple(paths), error="its Dask worker died (killed or out of memory)")
    missing = [p for p in paths if f"{p} does not exist" in (outcome.error or "")]
    if any(not Path(p).is_absolute() for p in missing):
        return replace(outcome, error=f"{outcome.error}{_RELATIVE}")
    return outcome
