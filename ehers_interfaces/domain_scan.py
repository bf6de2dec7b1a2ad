"""What already lives on a ROS domain: the launcher looks before it starts a graph there.

A leased domain should be empty; anything found on it is foreign (another user's ROS, a graph whose lease
was lost, a process started by hand), and a graph started next to it would share its topics: two buses
answering one episode gave a level-OK result with wrong values. :func:`foreign_participants` joins the
domain with a scan node of its own, waits up to ``wait_s`` for discovery (on localhost an existing
participant usually answers within tens of milliseconds, at worst at its next periodic announcement: see
SCAN_WAIT_S; having found something it waits the whole window, so the refusal names all of it) and returns
the nodes and the topics with publishers it sees, its own excluded.
"""
from __future__ import annotations

import os
import time

#: Discovery wait of the scan, s: it returns as soon as something is found. A Fast DDS participant (the ROS 2
#: Jazzy default) answers a newcomer's announcement at once only if it has not just answered another one;
#: otherwise the newcomer hears of it at its next periodic announcement, which Fast DDS sends every 3 s
#: (``leaseDuration_announcementperiod``). Measured here, a scan right after another newcomer (a probe, the
#: previous graph's client) saw an existing participant after 2.8-3.0 s on an idle machine and up to 3.6 s
#: with three busy loops on the two cores (40 scans each); a 3 s wait missed it on CI. The wait is one
#: announcement period plus a 2 s margin for load; every graph start on an empty domain pays it.
SCAN_WAIT_S = 5.0
#: Once something is found, the scan still waits out its whole discovery window (``wait_s``) and at least this
#: long for the rest of it and the node names, s: a participant that has just answered another newcomer is
#: heard only at its next periodic announcement (SCAN_WAIT_S), so one found first is not all there is (a
#: refusal that waited 1 s named a probe and missed the intruder beside it on CI).
NAME_WAIT_S = 1.0
UNKNOWN = "_NODE_NAME_UNKNOWN_"
#: Topics every rclpy node publishes (they name no extra participant by themselves).
_STANDARD_TOPICS = ("/rosout", "/parameter_events")


def foreign_participants(domain_id: int, wait_s: float = SCAN_WAIT_S) -> list[str]:
    """What runs on ``domain_id``, one entry per node: ``node /name (publishes /a, /b)``."""
    import rclpy

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(domain_id))
    name = f"ehers_domain_scan_{os.getpid()}"
    node = rclpy.create_node(name, context=context)
    try:
        deadline = time.monotonic() + wait_s
        while not (found := _participants(node, name)) and time.monotonic() < deadline:
            time.sleep(0.05)
        if found:  # the rest of a graph is discovered over the next moments, names after endpoints
            time.sleep(max(NAME_WAIT_S, deadline - time.monotonic()))
            found = _participants(node, name)
        return found
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


def full_name(namespace: str, name: str) -> str:
    """``/namespace/name`` of a node as the graph shows it (discovery may not have named it yet)."""
    if name == UNKNOWN:
        return "(a participant not yet named)"
    return f"{namespace.rstrip('/')}/{name}"


def _participants(node, own_name: str) -> list[str]:
    published: dict[str, set[str]] = {full_name(namespace, name): set()
                                      for name, namespace in node.get_node_names_and_namespaces() if name != own_name}
    for topic, _types in node.get_topic_names_and_types():
        for info in node.get_publishers_info_by_topic(topic):
            if info.node_name != own_name and topic not in _STANDARD_TOPICS:
                published.setdefault(full_name(info.node_namespace, info.node_name), set()).add(topic)
    return [f"node {name}" + (f" (publishes {', '.join(sorted(topics))})" if topics else "")
            for name, topics in sorted(published.items())]
