"""The processes a long job may spread over: how many, and how they start.

The sweep (:mod:`fingers_marl.evaluation.sweep`) and the predictor evaluation
(:mod:`fingers_marl.evaluation.predictor_eval`) both run their work on every core by default.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading


def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def worker_context() -> multiprocessing.context.BaseContext:
    """``fork`` where it is safe, POSIX with no other thread in this process (a fork copies only the
    calling thread, and a lock another thread held stays locked in the child): the workers start in
    milliseconds with this process's imports, where ``spawn`` costs each one a second or more of
    imports (scipy, PettingZoo). ``spawn`` otherwise."""
    if "fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1:
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("spawn")


def take_worker_signals() -> None:
    """A worker's signals, set first thing in it: SIGTERM ends it at once (a pool's ``terminate``
    must, whatever handler the parent had when it forked: one that does not end the process left
    a worker blocked on its queue's lock, and the pool's join hung), and Ctrl-C is the parent's
    to handle (it stops the workers), so SIGINT is ignored."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
