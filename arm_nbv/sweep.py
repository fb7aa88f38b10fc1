"""Sweeps of many missions through one executor interface: a local process pool or Ray.

A sweep is a list of :class:`MissionSpec` values (object, robot, planner, seed, budget
and the settings that change the outcome), each with a stable :attr:`MissionSpec.id`.
:func:`run_sweep` hands the specs that are not yet done to an :class:`Executor`, which
runs a picklable, module-level function ``fn(spec) -> dict`` on each, wherever its
workers are, and yields the outcomes as they finish. The *driver* writes every outcome
at once, atomically, as ``<results_dir>/<id>.json``: ``{"status": "ok", "result": ...}``
or ``{"status": "failed", "error": ..., "traceback": ...}``. The files are therefore the
same whichever executor ran the missions, and a sweep that is stopped and started again
skips every mission whose file says ``ok`` (failed ones are tried again unless
``retry_failed=False``).

Executors:

- :class:`LocalExecutor` (``processes=1`` runs inline in this process, which is what
  tests and debugging want; more uses a ``spawn`` process pool, one thread per worker);
- :class:`RayExecutor` (``address=None`` or ``"local"`` starts a private local Ray
  instance; otherwise ``ray.init(address=...)`` joins a running cluster, e.g.
  ``"auto"`` or ``"ray://head:10001"``). Ray is an optional extra:
  ``pip install "arm-nbv[ray]"``.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import json
import logging
import multiprocessing
import os
import re
import signal
import socket
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from .errors import ArmNbvError
from .recorder import atomic_write_text

log = logging.getLogger(__name__)

__all__ = [
    "MissionSpec",
    "Outcome",
    "Executor",
    "LocalExecutor",
    "RayExecutor",
    "SweepReport",
    "run_sweep",
    "make_executor",
    "load_results",
    "result_path",
]

STATUS_OK = "ok"
STATUS_FAILED = "failed"


def _freeze(settings: Mapping[str, Any] | Sequence[tuple[str, Any]]) -> tuple[tuple[str, Any], ...]:
    items = settings.items() if isinstance(settings, Mapping) else settings
    out = []
    for k, v in sorted(items):
        if isinstance(v, list):
            v = tuple(v)
        json.dumps(v)  # settings must be plain JSON values (part of the id)
        out.append((str(k), v))
    return tuple(out)


def _slug(text: str, limit: int = 40) -> str:
    """A file-name-safe short form of ``text`` (paths keep their stem)."""
    if "/" in text or "\\" in text:
        text = Path(text).stem
    text = re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-.")
    return text[:limit] or "x"


@dataclass(frozen=True)
class MissionSpec:
    """One mission of a sweep; a hashable, picklable, JSON-able value."""

    object: str
    """Object preset name (``car``, ``random:017``) or a mesh / URDF path."""
    robot: str
    """Robot preset name (``ur5``) or a robot YAML path."""
    planner: str
    """NBV planner name (``uncertainty``, ``max-view-distance``, ``random``)."""
    seed: int
    """Seed of every random choice of the mission and of its evaluation."""
    budget: int
    """Number of images the mission collects, its 2 initial ones included."""
    settings: tuple[tuple[str, Any], ...] = field(default=())
    """Further settings that change the outcome (sorted ``(key, JSON value)`` pairs);
    they are part of the id, so a sweep with other settings does not reuse results."""

    def __post_init__(self):
        object.__setattr__(self, "settings", _freeze(self.settings))
        if self.budget < 1:
            raise ValueError(f"budget must be at least 1 image, got {self.budget}")

    @property
    def settings_dict(self) -> dict[str, Any]:
        return dict(self.settings)

    def to_dict(self) -> dict[str, Any]:
        return {"object": self.object, "robot": self.robot, "planner": self.planner, "seed": self.seed,
                "budget": self.budget, "settings": self.settings_dict}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "MissionSpec":
        return cls(data["object"], data["robot"], data["planner"], int(data["seed"]), int(data["budget"]),
                   _freeze(data.get("settings", {})))

    @property
    def id(self) -> str:
        """Stable id: readable fields, then a hash of the whole spec (same spec → same id,
        in any process, on any machine)."""
        digest = hashlib.sha1(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:10]
        return f"{_slug(self.object)}__{_slug(self.robot)}__{_slug(self.planner)}__s{self.seed}__b{self.budget}__{digest}"


@dataclass(frozen=True)
class Outcome:
    """What one mission of a sweep came to (as the driver records it)."""

    spec: MissionSpec
    ok: bool
    result: dict | None = None
    """The mission function's return value (``ok``)."""
    error: str = ""
    """``Type: message`` of the exception (failed)."""
    traceback: str = ""
    worker: str = ""
    """Where it ran (host:pid)."""

    def to_record(self) -> dict[str, Any]:
        record = {"id": self.spec.id, "spec": self.spec.to_dict(), "status": STATUS_OK if self.ok else STATUS_FAILED,
                  "worker": self.worker}
        if self.ok:
            record["result"] = self.result
        else:
            record["error"] = self.error
            record["traceback"] = self.traceback
        return record


def _where() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _call(fn: Callable[[MissionSpec], dict], spec: MissionSpec) -> dict[str, Any]:
    """Run ``fn(spec)`` and turn an exception into a plain record (exceptions of native
    libraries may not pickle; a string always travels)."""
    global _in_mission, _unwinding
    _in_mission, _unwinding = True, False
    try:
        result = fn(spec)
        json.dumps(result)  # a result that cannot be written is a failure of the mission
        return {"ok": True, "result": result, "worker": _where()}
    except (Exception, _MissionTerminated) as exc:  # noqa: BLE001 - a failed (or terminated) mission is recorded
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(),
                "worker": _where()}
    finally:
        _in_mission = False


def _to_outcome(spec: MissionSpec, raw: Mapping[str, Any]) -> Outcome:
    if raw.get("ok"):
        return Outcome(spec, True, result=raw["result"], worker=raw.get("worker", ""))
    return Outcome(spec, False, error=raw.get("error", ""), traceback=raw.get("traceback", ""),
                   worker=raw.get("worker", ""))


class Executor(Protocol):
    """Runs ``fn`` on every spec, yielding one :class:`Outcome` per spec as each finishes
    (in any order). A mission that raises, or whose worker dies, yields a failed outcome;
    the executor itself raises only when it cannot run anything at all."""

    def run(self, fn: Callable[[MissionSpec], dict], specs: Sequence[MissionSpec]) -> Iterator[Outcome]: ...

    def close(self) -> None: ...


class _MissionTerminated(SystemExit):
    """SIGTERM in a pool worker's mission (see :func:`_worker_init`)."""


_in_mission = False  # this pool worker runs a mission (inside _call)
_unwinding = False  # ... and SIGTERM is ending it


def _exit_on_sigterm(signum, frame) -> None:  # noqa: ARG001 - a signal handler's signature
    global _unwinding
    if not _in_mission:  # idle: nothing to clean up
        raise SystemExit(128 + signal.SIGTERM)
    if _unwinding:  # a second SIGTERM while the first one's clean-up runs: let it finish
        return
    _unwinding = True
    raise _MissionTerminated(128 + signal.SIGTERM)


def _end_with_parent(parent: int, period_s: float = 1.0) -> None:
    """A pool worker whose driver died (even by SIGKILL) would wait for work forever: it
    SIGTERMs itself instead, once a period, until it has ended its mission and exited."""
    while True:
        time.sleep(period_s)
        if os.getppid() != parent:
            os.kill(os.getpid(), signal.SIGTERM)


def _worker_init(threads: int) -> None:
    # SIGTERM (``timeout``, a scheduler, ``kill`` of the process group) exits through the
    # mission's ``finally`` blocks, so that its temporary folder is removed; the mission is
    # recorded as failed and runs again in the next sweep.
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    threading.Thread(target=_end_with_parent, args=(os.getppid(),), daemon=True, name="arm-nbv-parent-watch").start()
    os.environ["OMP_NUM_THREADS"] = str(threads)
    os.environ["MKL_NUM_THREADS"] = str(threads)
    try:
        import torch  # a worker's threads; the sweep itself needs no torch

        torch.set_num_threads(threads)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


def _stop_workers(pool: cf.ProcessPoolExecutor, grace_s: float = 30.0) -> None:
    """Start no new mission and end the running ones through their clean-up: SIGTERM to
    every live worker (see :func:`_worker_init`), again each second, since a worker may
    take up a mission the pool had queued ahead; a worker still alive after ``grace_s``, or
    when a second interrupt comes, is killed."""
    workers = list((getattr(pool, "_processes", None) or {}).values())  # shutdown() forgets them
    pool.shutdown(wait=False, cancel_futures=True)
    deadline = time.monotonic() + grace_s
    try:
        while time.monotonic() < deadline:
            alive = [w for w in workers if w.is_alive()]
            if not alive:
                return
            for w in alive:
                w.terminate()
            for w in alive:
                w.join(timeout=max(0.0, min(1.0, deadline - time.monotonic())) / len(alive))
    finally:
        for w in workers:
            if w.is_alive():
                w.kill()


class LocalExecutor:
    """This machine: inline (``processes=1``) or a ``spawn`` process pool."""

    def __init__(self, processes: int = 1, threads_per_process: int = 1):
        if processes < 1:
            raise ValueError(f"processes must be at least 1, got {processes}")
        self.processes = processes
        self.threads_per_process = threads_per_process

    def run(self, fn: Callable[[MissionSpec], dict], specs: Sequence[MissionSpec]) -> Iterator[Outcome]:
        if self.processes == 1:
            for spec in specs:
                yield _to_outcome(spec, _call(fn, spec))
            return
        context = multiprocessing.get_context("spawn")
        with cf.ProcessPoolExecutor(self.processes, mp_context=context, initializer=_worker_init,
                                    initargs=(self.threads_per_process,)) as pool:
            futures = {pool.submit(_call, fn, spec): spec for spec in specs}
            try:
                for future in cf.as_completed(futures):
                    spec = futures[future]
                    try:
                        yield _to_outcome(spec, future.result())
                    except Exception as exc:  # noqa: BLE001 - a worker that died (BrokenProcessPool...)
                        yield Outcome(spec, False, error=f"{type(exc).__name__}: {exc}", worker="process pool")
            except BaseException:  # Ctrl-C or SIGTERM on the driver, or the caller stopped early
                _stop_workers(pool)
                raise

    def close(self) -> None:
        pass


class RayExecutor:
    """A Ray cluster (or a private local Ray instance); one task per mission."""

    def __init__(self, address: str | None = None, num_cpus: int | None = None, cpus_per_task: float = 1.0,
                 threads_per_task: int = 1):
        try:
            import ray  # optional: only for a Ray cluster
        except ImportError:
            raise ArmNbvError(
                "running a sweep on Ray needs the ray package: pip install \"arm-nbv[ray]\" (or \"ray[default]>=2.9\")"
            ) from None
        self._ray = ray
        self.cpus_per_task = cpus_per_task
        self.threads_per_task = threads_per_task
        self._owns = False
        local = address in (None, "", "local")
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            # Local workers must import this checkout even when it is not installed.
            package_parent = str(Path(__file__).resolve().parent.parent)
            pythonpath = os.pathsep.join(p for p in (package_parent, os.environ.get("PYTHONPATH", "")) if p)
            kwargs["runtime_env"] = {"env_vars": {"PYTHONPATH": pythonpath, "OMP_NUM_THREADS": str(threads_per_task)}}
            if local:
                kwargs["num_cpus"] = num_cpus
            else:
                kwargs["address"] = address
                kwargs.pop("include_dashboard")
                kwargs["runtime_env"] = {"env_vars": {"OMP_NUM_THREADS": str(threads_per_task)}}
            on_sigterm = signal.getsignal(signal.SIGTERM)
            try:
                ray.init(**kwargs)
            except Exception as exc:  # noqa: BLE001 - connection errors of every kind
                raise ArmNbvError(f"cannot start or join the Ray cluster at {address or 'local'}: {exc}") from None
            if on_sigterm is not signal.getsignal(signal.SIGTERM) and callable(on_sigterm) \
                    and threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGTERM, on_sigterm)  # ray.init sets its own; the caller's (the CLI's) stays
            self._owns = True
        self._task = ray.remote(num_cpus=cpus_per_task, max_retries=0)(_call)

    def run(self, fn: Callable[[MissionSpec], dict], specs: Sequence[MissionSpec]) -> Iterator[Outcome]:
        ray = self._ray
        fn_ref = ray.put(fn)
        pending = {self._task.remote(fn_ref, spec): spec for spec in specs}
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    spec = pending.pop(ref)
                    try:
                        yield _to_outcome(spec, ray.get(ref))
                    except Exception as exc:  # noqa: BLE001 - a worker that crashed or was lost
                        yield Outcome(spec, False, error=f"{type(exc).__name__}: {exc}", worker="ray")
        except BaseException:  # Ctrl-C or SIGTERM on the driver, or the caller stopped early
            for ref in pending:  # queued tasks never start; running ones get KeyboardInterrupt
                ray.cancel(ref)
            raise

    def close(self) -> None:
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()
            self._owns = False


def make_executor(ray_address: str | None = None, processes: int = 1) -> Executor:
    """The executor the CLI options ask for: Ray when ``ray_address`` is given, else local."""
    if ray_address:
        return RayExecutor(ray_address)
    return LocalExecutor(processes)


def result_path(results_dir: str | os.PathLike, spec: MissionSpec) -> Path:
    return Path(results_dir) / f"{spec.id}.json"


def _write_atomically(path: Path, record: Mapping[str, Any]) -> None:
    atomic_write_text(path, json.dumps(record, indent=1, sort_keys=True))


def _read_record(path: Path) -> dict[str, Any] | None:
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, json.JSONDecodeError):
        return None


@dataclass(frozen=True)
class SweepReport:
    """What :func:`run_sweep` did."""

    total: int
    skipped: int
    """Missions already done before this call (their files were kept as they were)."""
    succeeded: int
    failed: int
    failures: tuple[tuple[str, str], ...] = ()
    """``(id, error)`` of the missions that failed in this call."""

    def summary(self) -> str:
        return (f"{self.total} missions: {self.skipped} already done, {self.succeeded} ran, "
                f"{self.failed} failed" + "".join(f"\n  {i}: {e}" for i, e in self.failures))


def run_sweep(specs: Iterable[MissionSpec], fn: Callable[[MissionSpec], dict], results_dir: str | os.PathLike,
              executor: Executor | None = None, retry_failed: bool = True,
              on_outcome: Callable[[Outcome], None] | None = None) -> SweepReport:
    """Run ``fn`` on every spec not yet done and write each outcome to ``results_dir``.

    Args:
        specs: The missions (duplicates are run once).
        fn: A module-level (picklable) function ``spec -> dict`` of JSON values.
        results_dir: Folder of the per-mission files ``<id>.json``.
        executor: Where to run; inline in this process when omitted.
        retry_failed: Run again the missions whose file records a failure.
        on_outcome: Called on the driver after each outcome is written (progress).
    """
    unique: dict[str, MissionSpec] = {}
    for spec in specs:
        unique.setdefault(spec.id, spec)
    todo = []
    for mission_id, spec in unique.items():
        record = _read_record(result_path(results_dir, spec))
        if record is not None and (record.get("status") == STATUS_OK or (record.get("status") == STATUS_FAILED and not retry_failed)):
            continue
        todo.append(spec)
    skipped = len(unique) - len(todo)
    log.info("sweep: %d missions, %d already done, %d to run", len(unique), skipped, len(todo))
    executor = executor or LocalExecutor(1)
    succeeded, failures = 0, []
    for outcome in executor.run(fn, todo):
        _write_atomically(result_path(results_dir, outcome.spec), outcome.to_record())
        if outcome.ok:
            succeeded += 1
        else:
            failures.append((outcome.spec.id, outcome.error))
            log.warning("mission %s failed: %s", outcome.spec.id, outcome.error)
        if on_outcome is not None:
            on_outcome(outcome)
    return SweepReport(len(unique), skipped, succeeded, len(failures), tuple(failures))


def load_results(results_dir: str | os.PathLike, specs: Iterable[MissionSpec] | None = None) -> list[dict[str, Any]]:
    """The records of ``specs`` (all files of ``results_dir`` when omitted); missing ones are left out."""
    results_dir = Path(results_dir)
    if specs is None:
        paths = sorted(results_dir.glob("*.json"))
    else:
        paths = [result_path(results_dir, s) for s in specs]
    records = [_read_record(p) for p in paths]
    return [r for r in records if r is not None]
