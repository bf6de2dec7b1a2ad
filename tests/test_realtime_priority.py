"""ehers_interfaces.realtime_priority: SCHED_FIFO on every thread of the process for a block, then put back.

Whether the machine grants SCHED_FIFO depends on its rights (root or CAP_SYS_NICE), so both outcomes are
checked for what they must be: granted, every thread is SCHED_FIFO inside and back to its policy after;
refused, nothing changed and the refusal names the priority.
"""
from __future__ import annotations

import os
import threading

import pytest

from ehers_interfaces.realtime_priority import fifo_priority

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_getscheduler"), reason="Linux scheduling calls")


def _policies() -> dict[int, tuple[int, int]]:
    policies = {}
    for name in os.listdir("/proc/self/task"):
        try:
            policies[int(name)] = (os.sched_getscheduler(int(name)), os.sched_getparam(int(name)).sched_priority)
        except ProcessLookupError:
            pass
    return policies


def test_every_thread_gets_sched_fifo_in_the_block_and_its_policy_back_after():
    stop = threading.Event()
    helper = threading.Thread(target=stop.wait)  # a second thread, as the DDS threads of a node
    helper.start()
    try:
        before = _policies()
        with fifo_priority(3) as applied:
            inside = _policies()
        after = _policies()
    finally:
        stop.set()
        helper.join()
    assert after == before
    if applied.priority:
        assert applied.priority == 3 and applied.refusal == ""
        assert len(inside) >= 2 and all(policy == (os.SCHED_FIFO, 3) for policy in inside.values())
    else:
        assert "SCHED_FIFO priority 3 refused" in applied.refusal and inside == before


def test_priority_zero_changes_nothing_and_a_priority_beyond_99_is_refused():
    before = _policies()
    with fifo_priority(0) as applied:
        assert _policies() == before
    assert (applied.priority, applied.refusal) == (0, "")
    with fifo_priority(100) as applied:  # beyond sched_get_priority_max(SCHED_FIFO) = 99: EINVAL (or EPERM)
        assert _policies() == before
    assert applied.priority == 0 and "SCHED_FIFO priority 100 refused" in applied.refusal
    assert _policies() == before
