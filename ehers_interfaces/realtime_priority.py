"""SCHED_FIFO for a real-time episode: every thread of this process above the machine's ordinary programs.

On a machine that other programs load, the Linux scheduler (CFS) makes a waiting real-time loop wait for
their time slices: measured (BENCHMARKS.md, "Real time at 1 kHz"), the bus's step starts then fall up to
milliseconds behind even though a step needs ~0.5 ms of CPU. A thread under SCHED_FIFO (POSIX real-time
policy, ``sched(7)``) runs as soon as it is runnable, ahead of every SCHED_OTHER thread; the kernel's
real-time throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 0.95 s of each 1 s by default) still
leaves the others some CPU. The policy is set on every thread of the process (``/proc/self/task``): the
stepping thread and the DDS threads that receive the answers; it needs the right to (root or
CAP_SYS_NICE), and each thread's policy is put back afterwards.
"""
from __future__ import annotations

import contextlib
import dataclasses
import os
from typing import Iterator

#: The SCHED_FIFO priorities Linux allows (sched(7)); 0 = normal scheduling.
MAX_PRIORITY = 99


@dataclasses.dataclass
class Applied:
    """What :func:`fifo_priority` did: the priority in force (0: none) and, if refused, why."""

    priority: int = 0
    refusal: str = ""


def _threads() -> list[int]:
    return [int(name) for name in os.listdir("/proc/self/task")]


@contextlib.contextmanager
def fifo_priority(priority: int) -> Iterator[Applied]:
    """Every thread of this process under SCHED_FIFO ``priority`` inside the block (0: nothing changes). If
    the system refuses (no permission, not Linux), nothing changes and ``Applied.refusal`` says why."""
    applied = Applied()
    previous: list[tuple[int, int, int]] = []  # (thread id, policy, priority) to put back
    if priority > 0:
        try:
            for thread in _threads():
                try:
                    policy, old = os.sched_getscheduler(thread), os.sched_getparam(thread).sched_priority
                    os.sched_setscheduler(thread, os.SCHED_FIFO, os.sched_param(priority))
                except ProcessLookupError:  # the thread ended meanwhile
                    continue
                previous.append((thread, policy, old))
            applied.priority = priority
        except (OSError, AttributeError) as error:  # PermissionError without the right; no sched_* off Linux
            applied.refusal = f"SCHED_FIFO priority {priority} refused: {error}"
            _restore(previous)
            previous = []
    try:
        yield applied
    finally:
        _restore(previous)


def _restore(previous: list[tuple[int, int, int]]) -> None:
    for thread, policy, old in previous:
        with contextlib.suppress(ProcessLookupError):
            os.sched_setscheduler(thread, policy, os.sched_param(old))
