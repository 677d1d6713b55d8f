"""The sweep's worker pool: a scene's tasks stay on one worker, every task runs once, failures name
their task."""

from __future__ import annotations

import multiprocessing
import os
from collections import deque

import pytest

from fingers_marl.evaluation.scene_pool import SceneTask, _next_task, _Worker, scene_results

FORK = multiprocessing.get_context("fork")


def _started() -> None:
    pass


def _pid_and_arguments(arguments: dict) -> str:
    if arguments.get("raise"):
        raise ValueError("this task is broken")
    if arguments.get("die"):
        os._exit(3)
    return f"{os.getpid()} {arguments['scene']} {arguments['n']}"


def _tasks(counts: dict[str, int]) -> list[SceneTask]:
    return [SceneTask(scene, {"scene": scene, "n": n}, f"{scene}/{n}")
            for scene, count in counts.items() for n in range(count)]


def _worker(scene: str | None, busy: bool) -> _Worker:
    worker = _Worker(process=None, conn=None, scene=scene)
    worker.task = SceneTask(scene, {}, "busy") if busy else None
    return worker


def test_an_idle_worker_keeps_its_scene_then_takes_the_largest_free_one_then_shares():
    left = {"a": deque(_tasks({"a": 1})), "b": deque(_tasks({"b": 2})), "c": deque(_tasks({"c": 3}))}
    me, other = _worker("a", busy=False), _worker("c", busy=True)
    assert _next_task(me, left, [other]).name == "a/0"  # its own scene first
    assert _next_task(me, left, [other]).name == "b/0"  # then the largest no one is on (c has a worker)
    assert me.scene == "b"
    left["b"].clear()
    assert _next_task(me, left, [other]).name == "c/0"  # then it shares the largest left
    left["c"].clear()
    assert _next_task(me, left, [other]) is None


def test_every_task_runs_once_and_one_scene_per_worker_when_scenes_match_workers():
    tasks = _tasks({"a": 4, "b": 4})
    lines = list(scene_results(tasks, workers=2, start=_started, start_args=(), run=_pid_and_arguments,
                               context=FORK))
    done = sorted(line.split(" ", 1)[1] for line in lines)
    assert done == sorted(f"{t.scene} {t.arguments['n']}" for t in tasks)
    first = {scene: pid for pid, scene, n in (line.split() for line in lines) if n == "0"}
    assert first["a"] != first["b"]  # each worker was handed its own scene first


def test_a_task_that_raises_stops_the_pool_naming_it_with_its_traceback():
    tasks = [SceneTask("a", {"raise": True}, "the broken one")]
    with pytest.raises(RuntimeError, match=r"the broken one raised in its worker:(.|\n)*this task is broken"):
        list(scene_results(tasks * 2, workers=2, start=_started, start_args=(), run=_pid_and_arguments,
                           context=FORK))


def test_a_worker_that_dies_is_named_with_its_exit_code_and_task():
    tasks = [SceneTask("a", {"die": True}, "the fatal one"), SceneTask("b", {"scene": "b", "n": 0}, "b/0")]
    with pytest.raises(RuntimeError, match=r"exit code 3, while running the fatal one"):
        list(scene_results(tasks, workers=2, start=_started, start_args=(), run=_pid_and_arguments,
                           context=FORK))
