"""A long job's worker processes: a pool's terminate ends them whatever the parent's signal handlers."""

from __future__ import annotations

import multiprocessing
import signal

from fingers_marl.workers import take_worker_signals


def _wait_forever(queue) -> None:
    take_worker_signals()
    queue.get()  # nothing ever comes: only a signal ends this worker


def test_a_worker_ends_on_sigterm_though_the_parent_took_it_for_itself():
    """A parent whose SIGTERM handler does not end the process (a command's stop flag, an app's
    own handler) forks its workers with it; a worker that kept it would outlive its pool's
    terminate(), and the pool's join would never return."""
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: None)
    try:
        context = multiprocessing.get_context("fork")  # a spawned worker would not inherit the handler
        queue = context.SimpleQueue()
        worker = context.Process(target=_wait_forever, args=(queue,), daemon=True)
        worker.start()
        worker.join(timeout=1.0)  # it waits on the queue
        worker.terminate()
        worker.join(timeout=30.0)
        alive = worker.is_alive()
        if alive:
            worker.kill()
            worker.join()
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert not alive and worker.exitcode == -signal.SIGTERM
