"""Progress bars for long work: tqdm's, without its monitor thread.

tqdm starts a monitor thread with its first bar (disabled bars included) that outlives the bar. A
sweep forks its workers only while its process runs no other thread (a fork copies the calling
thread alone), so every bar of the project is a :class:`ProgressBar`, which never starts one. The
monitor only tunes how often a bar with a very uneven rate redraws.
"""

from __future__ import annotations

from tqdm.auto import tqdm


class ProgressBar(tqdm):
    """``tqdm.auto.tqdm`` with ``monitor_interval = 0`` (no monitor thread)."""

    monitor_interval = 0
