"""Worker processes that keep the scenes they build: each task goes to a worker already on its scene.

A stabilisation trial's first episode of a scene (hand, fingers, object, start grip) closes the grasp,
seconds of work; a worker's later trials of that scene restore it from its scene cache in
milliseconds. A pool that hands the tasks out in order (``ProcessPoolExecutor``) has every worker
build every scene, so two workers spend as long building as one process does, and the builds bound
the speedup. Here an idle worker gets the next task of the scene it is on; when that scene has none
left, the scene with the most tasks left that no other worker is on; only when every scene left has
a worker, the one with the most tasks left (shared, to keep the cores busy to the end).

Each worker has its own pipe; a task goes in as JSON bytes, its result comes back as a string:
nothing crossing the process boundary is unpickled. A task that raises (a bug: expected errors are
the task's result) or a worker that dies stops the pool with an error naming the task, after the
results that came back before it were handed on.
"""

from __future__ import annotations

import json
import multiprocessing
import traceback
from collections import deque
from collections.abc import Callable, Hashable, Iterator, Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from typing import Any

from fingers_marl.workers import take_worker_signals

#: how long a worker that was told to stop may take to end before it is terminated, s
STOP_TIMEOUT_S = 5.0
#: a worker's first byte of a reply: a result, or the traceback of the task that raised
_RESULT, _FAILED = b"r", b"f"


@dataclass(frozen=True)
class SceneTask:
    """One unit of work: its scene (tasks of one scene go to one worker when they can) and its
    arguments as a JSON-able dict (what the worker's ``run`` gets)."""

    scene: Hashable
    arguments: dict[str, Any]
    name: str  # for errors


@dataclass
class _Worker:
    process: Any
    conn: Connection
    scene: Hashable | None = None
    task: SceneTask | None = field(default=None)


def _serve(conn: Connection, start: Callable[..., None], start_args: tuple,
           run: Callable[[dict[str, Any]], str]) -> None:
    """A worker: ``start(*start_args)`` once, then ``run`` each task it is sent until an empty message
    (its signals :func:`~fingers_marl.workers.take_worker_signals`'s)."""
    take_worker_signals()
    start(*start_args)
    while True:
        message = conn.recv_bytes()
        if not message:
            return
        try:
            reply = _RESULT + run(json.loads(message)).encode()
        except BaseException:  # noqa: BLE001 - reported to the parent, which stops the pool
            conn.send_bytes(_FAILED + traceback.format_exc().encode())
            return
        conn.send_bytes(reply)


def _next_task(worker: _Worker, left: dict[Hashable, deque[SceneTask]],
               others: Sequence[_Worker]) -> SceneTask | None:
    """The task ``worker`` takes next (the module docstring's rule), or None when none is left."""
    if worker.scene in left and left[worker.scene]:
        return left[worker.scene].popleft()
    waiting = [scene for scene, queue in left.items() if queue]
    if not waiting:
        return None
    taken = {other.scene for other in others if other.task is not None}
    free = [scene for scene in waiting if scene not in taken]
    worker.scene = max(free or waiting, key=lambda scene: len(left[scene]))
    return left[worker.scene].popleft()


def scene_results(tasks: Sequence[SceneTask], *, workers: int, start: Callable[..., None], start_args: tuple,
                  run: Callable[[dict[str, Any]], str],
                  context: multiprocessing.context.BaseContext) -> Iterator[str]:
    """``run(task.arguments)`` of every task, on ``workers`` processes of ``context``, as each ends.
    The workers start (and get their first tasks) before this returns; ``start``, ``start_args`` and
    ``run`` must be importable by a spawned worker (module level)."""
    left: dict[Hashable, deque[SceneTask]] = {}
    for task in tasks:
        left.setdefault(task.scene, deque()).append(task)
    pool: list[_Worker] = []
    try:
        for _ in range(min(workers, len(tasks))):
            parent_end, child_end = context.Pipe()
            process = context.Process(target=_serve, args=(child_end, start, start_args, run), daemon=True)
            process.start()
            child_end.close()
            pool.append(_Worker(process, parent_end))
        for worker in pool:
            _hand_out(worker, left, pool)
    except BaseException:
        _stop(pool)
        raise
    return _results(pool, left)


def _results(pool: list[_Worker], left: dict[Hashable, deque[SceneTask]]) -> Iterator[str]:
    try:
        while any(worker.task is not None for worker in pool):
            busy = [worker for worker in pool if worker.task is not None]
            ready = wait([w.conn for w in busy] + [w.process.sentinel for w in busy])
            for worker in busy:
                if worker.conn in ready or worker.conn.poll():
                    yield _reply(worker)
                    _hand_out(worker, left, pool)
                elif worker.process.sentinel in ready:
                    raise _ended(worker)
    finally:
        _stop(pool)


def _hand_out(worker: _Worker, left: dict[Hashable, deque[SceneTask]], pool: list[_Worker]) -> None:
    worker.task = _next_task(worker, left, [other for other in pool if other is not worker])
    if worker.task is not None:
        worker.conn.send_bytes(json.dumps(worker.task.arguments).encode())


def _reply(worker: _Worker) -> str:
    try:
        message = worker.conn.recv_bytes()
    except EOFError:  # it died: its end of the pipe closed
        raise _ended(worker) from None
    if message[:1] == _FAILED:
        raise RuntimeError(f"{worker.task.name} raised in its worker:\n{message[1:].decode()}")
    return message[1:].decode()


def _ended(worker: _Worker) -> RuntimeError:
    worker.process.join(STOP_TIMEOUT_S)
    return RuntimeError(f"a worker (pid {worker.process.pid}) ended, exit code {worker.process.exitcode}, "
                        f"while running {worker.task.name}")


def _stop(pool: list[_Worker]) -> None:
    """Tell each worker to end, wait a little, then terminate the ones still running."""
    for worker in pool:
        try:
            worker.conn.send_bytes(b"")
        except OSError:  # its end of the pipe is gone: it has ended
            pass
    for worker in pool:
        worker.process.join(STOP_TIMEOUT_S)
        if worker.process.is_alive():
            worker.process.terminate()
            worker.process.join()
        worker.conn.close()
