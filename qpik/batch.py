"""Many IK problems at once: :func:`ik_batch` on every local core, or on a Ray cluster.

Each worker (a process of this machine, or a Ray actor) builds one :class:`qpik.IKSolver`
— one compiled model — and solves chunks of the targets; the results come back in the
targets' order. Target k uses the restart seed ``seed + k`` (seed None: 0), so a batch
gives the answers of ``qpik.ik(robot, targets[k], seed=seed + k)`` however it is split,
as long as no time budget runs out (a budget cuts the restarts at a time-dependent
point).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import socket
import sys
from collections.abc import Sequence
from typing import Any

from .errors import QpikError
from .position_ik import IKResult, IKSolver, as_target, check_seed
from .robot import Robot

_OPTIONS = ("q0", "tasks", "tol_position", "tol_orientation", "time_budget", "seed",
            "max_iterations")
#: Chunks per worker: small enough to balance the load, large enough that a chunk's
#: transfer costs little beside its solves.
CHUNKS_PER_WORKER = 8


class ClusterError(QpikError):
    """Ray is missing or its cluster cannot be reached (says which and what to do)."""


def ik_batch(robot: Robot, targets: Sequence[Any], processes: int | None = None,
             address: str | None = None, **ik_options: Any) -> list[IKResult]:
    """:func:`qpik.ik` of ``robot`` for every one of ``targets`` (pin.SE3 or 4x4
    matrices), in order; returns their :class:`IKResult` list.

    ``processes``: worker processes on this machine (None: every core; 1: this process).
    ``address``: run on a Ray cluster instead ("auto", or a Ray address such as
    "ray://host:10001"; the optional extra ``qpik[cluster]`` installs Ray), with
    ``processes`` actors (None: one per CPU of the cluster); an already initialised Ray is
    used as it is. ``ik_options`` are those of :func:`qpik.ik`; ``tasks`` must then be a
    task file's path or name, which every worker loads.
    """
    if not isinstance(robot, Robot):
        raise TypeError(f"robot must be a qpik.Robot (qpik.load_robot(...)), got "
                        f"{type(robot).__name__}")
    unknown = sorted(set(ik_options) - set(_OPTIONS))
    if unknown:
        raise TypeError(f"ik_batch() got unknown options {unknown}; it takes {list(_OPTIONS)}")
    checked = [as_target(T, f"targets[{k}]") for k, T in enumerate(targets)]
    seed = ik_options.pop("seed", None)
    check_seed(seed)
    base = 0 if seed is None else seed
    if processes is not None and (isinstance(processes, bool) or int(processes) != processes
                                  or processes < 1):
        raise ValueError(f"processes must be a positive integer or None, got {processes!r}")
    tasks = ik_options.get("tasks")
    if tasks is not None and not isinstance(tasks, (str, os.PathLike)) and (
            address is not None or (processes or os.cpu_count() or 1) > 1):
        raise TypeError("ik_batch: with worker processes or Ray, tasks must be a task "
                        "file's path or name (task objects stay in this process)")
    problems = [(k, T.rotation, T.translation, int(base) + k) for k, T in enumerate(checked)]
    if not problems:
        return []
    if address is not None:
        rows = _on_ray(robot, problems, ik_options, address, processes)
    else:
        n = min(processes or os.cpu_count() or 1, len(problems))
        rows = _local(robot, problems, ik_options, n)
    return [IKResult(row[0], row[1], row[2], row[3], row[4], row[5], row[6], T, row[7], robot,
                     row[8], row[9])
            for row, T in zip(rows, checked, strict=True)]


def _chunks(problems: list, workers: int) -> list[list]:
    size = max(1, -(-len(problems) // (workers * CHUNKS_PER_WORKER)))
    return [problems[i:i + size] for i in range(0, len(problems), size)]


# -- the worker's side ------------------------------------------------------------------
_solver: IKSolver | None = None
_options: dict[str, Any] = {}


def _init(robot: Robot, options: dict[str, Any]) -> None:
    global _solver, _options
    _options = {k: v for k, v in options.items() if k != "tasks"}
    _solver = IKSolver(robot, options.get("tasks"))


def _solve_chunk(chunk: list) -> list[tuple]:
    """(q, status, errors, iterations, restarts, time, engine, task errors, budget) per
    problem: the result without its robot and target, which the caller has."""
    import pinocchio as pin

    out = []
    for _, R, p, seed in chunk:
        r = _solver.solve(pin.SE3(R, p), seed=seed, **_options)
        out.append((r.q, r.status, r.position_error, r.orientation_error, r.iterations,
                    r.restarts, r.time, r.engine, r.task_errors, r.budget))
    return out


def _local(robot: Robot, problems: list, options: dict[str, Any], n: int) -> list[tuple]:
    """The problems on n processes of this machine, each given every n-th chunk.

    Not multiprocessing.Pool: at Ctrl-C its terminate() first takes the task queue's
    lock, which a worker waiting for its next task holds, and hung there (1 interrupt
    in 16 of ``qpik reach tiago --processes 2``). Here a worker's chunks are its own and
    its answers come back on a pipe of its own; an interrupt kills the workers."""
    if n == 1:
        _init(robot, options)
        return _solve_chunk(problems)
    # fork where there is one: the workers inherit the imported modules instead of
    # importing Pinocchio again; each builds its own solver from the robot.
    ctx = multiprocessing.get_context("fork" if sys.platform.startswith("linux") else "spawn")
    chunks = _chunks(problems, n)
    workers, pipes = [], []
    try:
        for i in range(n):
            mine, theirs = ctx.Pipe(duplex=False)
            w = ctx.Process(target=_work, args=(robot, options, chunks[i::n], theirs),
                            daemon=True)
            w.start()
            theirs.close()  # (the worker's end: its death ends our recv)
            workers.append(w)
            pipes.append(mine)
        parts: list[list] = [[] for _ in chunks]
        for i, pipe in enumerate(pipes):
            try:
                answer = pipe.recv()
            except EOFError:
                raise RuntimeError(f"ik_batch: worker process {i} died (exit code "
                                   f"{workers[i].exitcode}) before it answered") from None
            if isinstance(answer, BaseException):
                raise answer
            parts[i::n] = answer
    finally:
        for w in workers:
            if w.is_alive():
                w.kill()
            w.join()
    return [row for part in parts for row in part]


def _work(robot: Robot, options: dict[str, Any], chunks: list[list], pipe: Any) -> None:
    """A worker process: its chunks' answers, or the exception that stopped them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # (Ctrl-C is the parent's: it kills us)
    try:
        _init(robot, options)
        answer: Any = [_solve_chunk(chunk) for chunk in chunks]
    except Exception as exc:
        answer = exc
    pipe.send(answer)
    pipe.close()


def _on_ray(robot: Robot, problems: list, options: dict[str, Any], address: str,
            processes: int | None) -> list[tuple]:
    try:
        import ray
    except ImportError:
        raise ClusterError("ik_batch(address=...) runs on Ray, which is not installed: "
                           "pip install 'qpik[cluster]'") from None
    if not ray.is_initialized():
        _check_reachable(address)
        try:
            ray.init(address=address, log_to_driver=False, include_dashboard=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise ClusterError(f"ik_batch: no Ray cluster at address={address!r}: {exc}"
                               ) from None
    n = processes or max(1, int(ray.cluster_resources().get("CPU", 1)))
    n = min(n, len(problems))
    worker = ray.remote(num_cpus=1)(_RayWorker)
    blob = ray.put((robot, options))
    actors = [worker.remote(blob) for _ in range(n)]
    try:
        futures = [actors[k % n].solve.remote(chunk)
                   for k, chunk in enumerate(_chunks(problems, n))]
        parts = ray.get(futures)
    finally:
        for a in actors:
            ray.kill(a)
    return [row for part in parts for row in part]


def _check_reachable(address: str) -> None:
    """A "host:port" address that nothing listens on fails here at once (Ray itself
    retries for minutes)."""
    host, sep, port = address.rpartition(":")
    if not sep or "://" in address or not port.isdigit():
        return
    try:
        socket.create_connection((host, int(port)), timeout=2.0).close()
    except OSError as exc:
        raise ClusterError(f"ik_batch: no Ray cluster at address={address!r}: {exc}"
                           ) from None


class _RayWorker:
    """A Ray actor: one solver, built once from the robot the driver put."""

    def __init__(self, blob: tuple[Robot, dict[str, Any]]) -> None:
        _init(*blob)

    def solve(self, chunk: list) -> list[tuple]:
        return _solve_chunk(chunk)
