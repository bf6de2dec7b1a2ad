"""``ehers graph``: drive a running graph (``ehers launch``) from the shell, no ``ros2`` command needed.

    ehers graph --domain-id 7 episode --duration-s 20 --seed 3 --set load_resistance=20 --json run.json
    ehers graph --domain-id 7 live                      # running scores of the episode under way
    ehers graph --domain-id 7 echo /clock --count 3
    ehers graph --domain-id 7 param get ehers_units load_resistance
    ehers graph --domain-id 7 param set ehers_units load_resistance=20
    ehers graph --domain-id 7 nodes
    ehers graph --domain-id 7 topics

Every subcommand talks through :class:`ehers_cosim.graph_client.EpisodeClient` (its own rclpy context on
the domain). Exit codes: 0 done; 1 the episode failed (its message is printed) or a wait ran out; 2 bad input,
a parameter refused by its node (the node's reason is printed) or no graph on the domain within ``--wait-s``;
130 Ctrl-C (during ``episode`` it aborts the episode it started through ``/bus_dynamics/reset``).
``episode`` sets only the conditions and parameters it is given: the others keep what the nodes hold (the
first line printed and the JSON's ``parameters`` say what the episode ran with).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from typing import Mapping, Sequence

from ehers_interfaces import topics
from ehers_bringup.launch import DEFAULT_NODES, DOMAIN_IDS
from ehers_cosim.graph_client import GraphError
from ehers_interfaces.ros_node import conditions_summary
from ehers_common.validation import ParameterError

KMH = 3.6
EXIT_FAILED = 1
EXIT_NO_GRAPH = 2
#: Units of the result values (``/metrics/episode_result``) printed in the table and written in the JSON.
RESULT_UNITS: dict[str, str] = {
    "a_xw": "m/s^2", "a_yw": "m/s^2", "a_zw": "m/s^2", "a_v": "m/s^2", "ENG": "W", "mean_power_w": "W",
    "energy_j": "J", "ltr_peak": "1", "steps": "1", "late_steps": "1", "jitter_p99_s": "s", "jitter_max_s": "s",
    "jitter_mean_s": "s", "real_time_factor": "1", "wall_time_s": "s", "steps_per_s": "1/s", "t_s": "s",
}
#: Result values that count something (printed as integers).
COUNT_VALUES = ("steps", "bus_status", "late_steps")
#: The live values printed per ``/metrics/live`` message, in this order.
LIVE_VALUES = ("a_xw", "a_yw", "a_zw", "a_v", "ENG", "mean_power_w", "energy_j", "ltr_peak")
#: After the first node of the graph is seen, how long ``nodes`` / ``topics`` let discovery settle, s.
DISCOVERY_SETTLE_S = 1.0


# ------------------------------------------------------------------------------------------- parsing
def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "graph", help="drive a running graph (ehers launch): episode, live, echo, param, nodes, topics",
        description="Talk to a graph started by `ehers launch` on ROS_DOMAIN_ID --domain-id: run an episode and "
                    "print its result, watch its live scores, echo a topic, get and set parameters, list nodes "
                    "and topics. No graph on the domain within --wait-s: one line and exit code 2.")
    environment_id = os.environ.get("ROS_DOMAIN_ID")
    parser.add_argument("--domain-id", type=int, default=int(environment_id) if environment_id and environment_id.isdigit() else None,
                        help="ROS_DOMAIN_ID of the graph, as `ehers launch` printed it (default: $ROS_DOMAIN_ID)")
    parser.add_argument("--wait-s", type=float, default=10.0,
                        help="longest wait for the graph to be discovered, s (default 10)")
    sub = parser.add_subparsers(dest="graph_command", metavar="SUBCOMMAND", required=True)

    episode = sub.add_parser("episode", help="set the conditions, run one episode, print its result",
                             description="Set the given conditions and parameters through the nodes' parameter "
                                         "services (the rest keep the values the nodes hold), start an episode, "
                                         "wait for its result and print it (an ERROR result: its message, exit 1).")
    episode.add_argument("--speed-kmh", type=float, default=None, help="forward speed, km/h (default: what the node holds now)")
    episode.add_argument("--road-class", default=None, help="ISO 8608 class A..H (default: what the node holds now)")
    episode.add_argument("--duration-s", type=float, default=None, help="scored duration, s (default: what the node holds now)")
    episode.add_argument("--warmup-s", type=float, default=None, help="unscored settling time before, s (default: what the node holds now)")
    episode.add_argument("--step-s", type=float, default=None, help="communication step, s (default: what the node holds now)")
    episode.add_argument("--seed", type=int, default=None, help="road seed (default: what the node holds now)")
    episode.add_argument("--road-model", default=None, help="filtered_noise or spatial (default: what the node holds now)")
    episode.add_argument("--k", default=None, help="axis factors kx,ky,kz (default: what the node holds now)")
    episode.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                         help="an EHERS-unit (ehers_units) or bus (bus_dynamics) parameter in SI, repeatable")
    episode.add_argument("--live", action="store_true", help="also print the running scores while it runs")
    episode.add_argument("--timeout-s", type=float, default=None,
                         help="longest wait for the result, s (default 60 s + 0.05 s per step)")
    episode.add_argument("--json", default=None, help="also write the result and what the nodes ran with here")
    episode.add_argument("--units-outside", action="store_true",
                         help="the units' topics are answered by a node outside the graph (a HIL rig, "
                              "examples/external_rig.py) that serves no EHERS parameters: the result records "
                              "none, and --set of an EHERS-unit parameter is refused")
    episode.set_defaults(graph_handler=_episode, graph_check=_check_episode)

    live = sub.add_parser("live", help="watch /metrics/live of the running (or next) episode until its result")
    live.add_argument("--timeout-s", type=float, default=3600.0,
                      help="longest wait for an episode and its result, s (default 3600)")
    live.set_defaults(graph_handler=_live)

    echo = sub.add_parser("echo", help="print the messages of one topic of the contract",
                          description=f"Print messages of a topic of the contract: {', '.join(topics.TOPIC_BY_NAME)}.")
    echo.add_argument("topic", help="topic name, e.g. /clock")
    echo.add_argument("--count", type=int, default=None, help="stop after this many messages (default: no limit, until --timeout-s or Ctrl-C)")
    echo.add_argument("--timeout-s", type=float, default=None,
                      help="stop after this long, s; with --count, fewer messages by then is exit code 1 (default: no limit)")
    echo.add_argument("--json", action="store_true", help="one JSON object per line instead of YAML-style blocks")
    echo.set_defaults(graph_handler=_echo, graph_check=_check_echo)

    param = sub.add_parser("param", help="get or set parameters of a node")
    param_sub = param.add_subparsers(dest="param_command", metavar="ACTION", required=True)
    get = param_sub.add_parser("get", help="print parameters of a node (all without names)")
    get.add_argument("node", help=f"node name, e.g. {topics.UNITS_NODE}")
    get.add_argument("names", nargs="*", help="parameter names (default: every declared one)")
    get.set_defaults(graph_handler=_param_get)
    put = param_sub.add_parser("set", help="set parameters of a node at once (a refusal: the node's reason, exit 2)")
    put.add_argument("node", help=f"node name, e.g. {topics.UNITS_NODE}")
    put.add_argument("assignments", nargs="+", metavar="NAME=VALUE",
                     help="values in YAML syntax, as ROS takes them: 20, 0.05, true, B, [1.4, 1.4, 1.0]")
    put.set_defaults(graph_handler=_param_set, graph_check=_check_param_set)

    sub.add_parser("nodes", help="list the nodes on the domain").set_defaults(graph_handler=_nodes)
    sub.add_parser("topics", help="list the topics: type, publishers, subscribers").set_defaults(graph_handler=_topics)
    parser.set_defaults(handler=_graph)


def _graph(arguments: argparse.Namespace) -> int:
    from ehers_cosim.graph_client import EpisodeClient

    if arguments.domain_id is None:
        raise ParameterError("--domain-id is required (ROS_DOMAIN_ID is not set): the id `ehers launch` printed")
    if arguments.domain_id not in DOMAIN_IDS:
        raise ParameterError(f"--domain-id = {arguments.domain_id!r} is outside the allowed range "
                             f"[{DOMAIN_IDS[0]}, {DOMAIN_IDS[-1]}] (the ids `ehers launch` leases)")
    if not (math.isfinite(arguments.wait_s) and arguments.wait_s > 0):
        raise ParameterError(f"--wait-s = {arguments.wait_s!r} s is outside the allowed range (0, inf) s")
    check = getattr(arguments, "graph_check", None)
    if check is not None:  # bad input is refused before any waiting for the graph
        check(arguments)
    client = EpisodeClient(arguments.domain_id, name="ehers_graph_cli")
    try:
        try:
            _wait_for_any_node(client, arguments.wait_s)
        except GraphError as error:
            print(f"ehers graph: error: no EHERS graph on ROS_DOMAIN_ID {arguments.domain_id}: {error} "
                  f"(start one with `ehers launch`)", file=sys.stderr)
            return EXIT_NO_GRAPH
        try:
            return int(arguments.graph_handler(client, arguments) or 0)
        except GraphError as error:  # an episode that failed or a wait that ran out (EpisodeError is one too)
            print(f"ehers graph {arguments.graph_command}: {error}", file=sys.stderr)
            return EXIT_FAILED
        except KeyboardInterrupt:
            return 130
        except BrokenPipeError:  # the reader of stdout went away (| head): stop quietly
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0
    finally:
        client.close()


def _wait_for_any_node(client, timeout_s: float) -> None:
    """Spin until one node of the graph (:data:`launch.DEFAULT_NODES`) is discovered on the domain."""
    client.spin_until(lambda: bool(_graph_nodes(client) & set(DEFAULT_NODES)), timeout_s,
                      lambda: f"none of the nodes {', '.join(DEFAULT_NODES)} was discovered within {timeout_s:g} s")


def _graph_nodes(client) -> set[str]:
    own = client.node.get_name()
    return {name for name, _ in client.node.get_node_names_and_namespaces() if name != own}


def _wait_for_service(client, arguments: argparse.Namespace) -> None:
    client.wait_for_graph(arguments.wait_s)


# ------------------------------------------------------------------------------------------- episode
def condition_values(arguments: argparse.Namespace) -> dict[str, object]:
    """The ``bus_dynamics`` condition parameters given on the command line (the others are left as they are)."""
    from ehers_common.validation import check_positive
    from ehers_bringup.comfort_cli import parse_k

    values: dict[str, object] = {}
    if arguments.speed_kmh is not None:
        values["speed_mps"] = float(check_positive("--speed-kmh", arguments.speed_kmh, "km/h")) / KMH
    for name in ("road_class", "road_model"):
        if getattr(arguments, name) is not None:
            values[name] = str(getattr(arguments, name))
    for name in ("duration_s", "warmup_s", "step_s"):
        if getattr(arguments, name) is not None:
            values[name] = float(getattr(arguments, name))
    if arguments.seed is not None:
        values["seed"] = int(arguments.seed)
    if arguments.k is not None:
        values["comfort_k"] = [float(value) for value in parse_k(arguments.k)]
    return values


def split_assignments(assignments: Sequence[str]) -> tuple[dict[str, float], dict[str, object]]:
    """``--set`` values as (ehers_units values, bus_dynamics values); an unknown name is refused naming the
    allowed ones; an integer bus field takes an integer."""
    from ehers_cosim.graph_client import bus_parameter_values
    from ehers_common.assignments import parse_assignments
    from ehers_suspension.parameters import EhersParameters
    from ehers_vehicle.parameters import BusParameters

    values = parse_assignments(assignments)
    unit_names = set(EhersParameters.field_names())
    bus_defaults = bus_parameter_values(BusParameters())
    unknown = sorted(set(values) - unit_names - set(bus_defaults))
    if unknown:
        raise ParameterError(f"--set {unknown[0]}: unknown parameter; allowed: EHERS-unit {', '.join(sorted(unit_names))}; "
                             f"bus {', '.join(sorted(bus_defaults))}")
    units = {name: value for name, value in values.items() if name in unit_names}
    bus: dict[str, object] = {}
    for name, value in values.items():
        if name in bus_defaults:
            default = bus_defaults[name]
            if isinstance(default, int) and not isinstance(default, bool):
                if value != int(value):
                    raise ParameterError(f"--set {name}={value!r}: {name} takes an integer")
                value = int(value)
            bus[name] = value
    return units, bus


def _check_episode(arguments: argparse.Namespace) -> None:
    from ehers_common.atomic_output import check_output_file

    check_output_file("--json", arguments.json)
    if arguments.timeout_s is not None and not (math.isfinite(arguments.timeout_s) and arguments.timeout_s > 0):
        raise ParameterError(f"--timeout-s = {arguments.timeout_s!r} s is outside the allowed range (0, inf) s")
    arguments.condition_values = condition_values(arguments)
    arguments.unit_values, arguments.bus_values = split_assignments(arguments.set)
    if arguments.units_outside and arguments.unit_values:
        raise ParameterError(f"--set {next(iter(arguments.unit_values))}: an EHERS-unit parameter, but "
                             "--units-outside says an outside node answers the units' topics (set it there)")


def _episode(client, arguments: argparse.Namespace) -> int:
    from ehers_interfaces.conditions import EpisodeConditions
    from ehers_cosim.graph_client import EpisodeError
    from ehers_common.atomic_output import write_json_atomic

    conditions_given, units, bus = arguments.condition_values, arguments.unit_values, arguments.bus_values
    _wait_for_service(client, arguments)
    client.set_parameters(topics.BUS_NODE, {**conditions_given, **bus})
    client.set_parameters(topics.UNITS_NODE, units)  # (none with --units-outside: refused in _check_episode)
    # what the nodes hold as the episode starts (nothing else should change it now)
    try:
        ran_with = client.ran_with(units_in_graph=not arguments.units_outside)
    except GraphError as error:
        if topics.UNITS_NODE in str(error) and not arguments.units_outside:
            raise GraphError(f"{error}; if an outside node (a HIL rig) answers the units' topics, "
                             "pass --units-outside") from error
        raise
    held = ran_with["conditions"]
    conditions = EpisodeConditions(**{**held, "comfort_k": tuple(held["comfort_k"])})
    printer = LivePrinter(client) if arguments.live else None
    if printer is not None:
        printer.wait_matched(client, arguments.wait_s)
    timeout_s = arguments.timeout_s if arguments.timeout_s is not None else 60.0 + 0.05 * conditions.total_steps
    episode_id = client.start_episode()
    try:
        print(f"episode {episode_id} started: {conditions_summary(conditions)}", flush=True)
        if printer is not None:
            printer.follow(episode_id)
        values = client.wait_result(episode_id, timeout_s)
    except KeyboardInterrupt:  # Ctrl-C: the episode this command started ends with it (none left running)
        print(f"ehers graph episode: interrupted; {_abort(client, episode_id)}", file=sys.stderr)
        return 130
    except EpisodeError as error:
        print(f"ehers graph episode: {error}", file=sys.stderr)
        for key, value in error.values.items():
            if key.startswith("fault_") and value != "":
                print(f"  {key}: {value}", file=sys.stderr)
        return EXIT_FAILED
    print(result_table(values))
    if arguments.json is not None:
        write_json_atomic(arguments.json, {**values, "parameters": ran_with, "engine": "graph",
                                           "domain_id": arguments.domain_id,
                                           "units": {key: RESULT_UNITS[key] for key in values if key in RESULT_UNITS}})
    return 0


def _abort(client, episode_id: str) -> str:
    """Abort episode ``episode_id`` through ``/bus_dynamics/reset`` (after a Ctrl-C); what the bus answered."""
    try:
        return client.reset()
    except Exception as error:  # noqa: BLE001 - the interrupt is reported either way
        return f"episode {episode_id} may still run: {topics.RESET_SERVICE} failed ({type(error).__name__}: {error})"


def result_table(values: Mapping[str, object]) -> str:
    """The result values as a table: name, value (numbers with repr: the exact float), unit."""
    order = [key for key in LIVE_VALUES if key in values] + [key for key in values if key not in LIVE_VALUES]

    def text(key: str) -> str:
        value = values[key]
        if key in COUNT_VALUES and isinstance(value, float) and value.is_integer():
            return str(int(value))
        return repr(value) if isinstance(value, float) else str(value)

    rows = [(key, text(key), RESULT_UNITS.get(key, "")) for key in order]
    width = max(len(key) for key, _, _ in rows)
    value_width = max(len(text) for _, text, _ in rows)
    return "\n".join(f"{key:<{width}}  {text:>{value_width}}  {unit}".rstrip() for key, text, unit in rows)


def live_line(values: Mapping[str, str]) -> str:
    """One ``/metrics/live`` message as a line: sim time, then the running scores with units."""
    def number(key: str) -> str:
        return f"{float(values[key]):.4f}" if key in values else "-"

    parts = [f"episode {values.get('episode_id', '?')}", f"t {number('t_s')} s"]
    parts += [f"{key} {number(key)} {RESULT_UNITS[key]}" for key in LIVE_VALUES]
    return "  ".join(parts)


class LivePrinter:
    """Prints the ``/metrics/live`` messages of one episode as lines (while the client spins); the messages
    that come before :meth:`follow` names the episode are kept by episode id and printed then."""

    def __init__(self, client) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus

        self.episode_id: str | None = None
        self._early: dict[str, list[dict[str, str]]] = {}
        self._subscription = client.node.create_subscription(DiagnosticStatus, topics.METRICS_LIVE, self._on_live,
                                                             _reader_qos(topics.METRICS_LIVE))

    def wait_matched(self, client, timeout_s: float) -> None:
        """Spin until the metrics node's publisher is matched (``/metrics/live`` is volatile: a message sent
        before the match is not delivered); GraphError after ``timeout_s``."""
        client.spin_until(lambda: self._subscription.get_publisher_count() > 0, timeout_s,
                          lambda: f"no publisher on {topics.METRICS_LIVE} matched within {timeout_s:g} s (metrics not up)")

    def _on_live(self, message) -> None:
        values = topics.values_dict(message.values)
        episode_id = values.get("episode_id", "")
        if self.episode_id is None:
            self._early.setdefault(episode_id, []).append(values)
        elif episode_id == self.episode_id:
            print(live_line(values), flush=True)

    def follow(self, episode_id: str) -> None:
        self.episode_id = episode_id
        for values in self._early.pop(episode_id, []):
            print(live_line(values), flush=True)
        self._early.clear()


def _live(client, arguments: argparse.Namespace) -> int:
    """Wait for an episode without a result (the running one, else the next), print its live scores, then its
    result (exit 1 if it failed)."""
    from diagnostic_msgs.msg import DiagnosticStatus

    from ehers_cosim.graph_client import EpisodeError
    from ehers_metrics.episode_scorer import METRIC_CHUNK_STEPS

    printer = LivePrinter(client)
    announced: list[str] = []
    subscription = client.node.create_subscription(
        DiagnosticStatus, topics.EPISODE, lambda message: announced.append(message.message), topics.topic_qos(topics.EPISODE))
    _wait_for_service(client, arguments)
    # the latched announcements and results come right after the match: let them in before choosing
    client.spin_until(lambda: subscription.get_publisher_count() > 0, arguments.wait_s,
                      lambda: f"no publisher on {topics.EPISODE} within {arguments.wait_s:g} s")
    printer.wait_matched(client, arguments.wait_s)
    settle_until = time.monotonic() + DISCOVERY_SETTLE_S
    client.spin_until(lambda: time.monotonic() > settle_until, DISCOVERY_SETTLE_S + 1.0, lambda: "")
    deadline = time.monotonic() + arguments.timeout_s

    def open_episode() -> str | None:
        waiting = [episode_id for episode_id in announced if episode_id not in client.results]
        return waiting[-1] if waiting else None

    client.spin_until(lambda: open_episode() is not None, arguments.timeout_s,
                      lambda: f"no episode started within {arguments.timeout_s:g} s")
    episode_id = open_episode()
    print(f"episode {episode_id}: live scores every {METRIC_CHUNK_STEPS} scored steps", flush=True)
    printer.follow(episode_id)
    try:
        values = client.wait_result(episode_id, max(deadline - time.monotonic(), 0.1))
    except EpisodeError as error:
        print(f"ehers graph live: {error}", file=sys.stderr)
        return EXIT_FAILED
    print(result_table(values))
    return 0


# ---------------------------------------------------------------------------------------------- echo
def message_to_plain(message, field_type: str = "") -> object:
    """A ROS message (or field value) as plain Python: dicts, lists, numbers (float64 exact), strings."""
    if hasattr(message, "get_fields_and_field_types"):
        return {name: message_to_plain(getattr(message, name), kind)
                for name, kind in message.get_fields_and_field_types().items()}
    if isinstance(message, (bytes, bytearray)):  # a byte / octet field (e.g. DiagnosticStatus.level)
        values = list(message)
        return values[0] if field_type in ("octet", "byte", "char", "uint8") and len(values) == 1 else values
    if isinstance(message, (list, tuple)) or hasattr(message, "tolist") or type(message).__name__ == "array":
        inner = field_type.partition("<")[2].rstrip(">") if "<" in field_type else ""
        return [message_to_plain(item, inner) for item in (message.tolist() if hasattr(message, "tolist") else message)]
    return message


def yaml_lines(value: object, indent: int = 0) -> list[str]:
    """YAML-style lines of a plain value (floats with repr: the exact float64)."""
    pad = "  " * indent
    lines: list[str] = []
    if isinstance(value, dict):
        for key, item in value.items():
            if isinstance(item, dict) or (isinstance(item, list) and item and isinstance(item[0], dict)):
                lines.append(f"{pad}{key}:")
                lines += yaml_lines(item, indent + 1)
            else:
                lines.append(f"{pad}{key}: {_scalar(item)}")
        return lines
    if isinstance(value, list):
        for item in value:
            inner = yaml_lines(item, indent + 1)
            lines.append(f"{pad}- {inner[0].strip()}" if inner else f"{pad}-")
            lines += inner[1:]
        return lines
    return [f"{pad}{_scalar(value)}"]


def _scalar(value: object) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(_scalar(item) for item in value) + "]"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    return str(value)


def _reader_qos(name: str):
    """The contract's QoS of ``name`` (reliable; latched topics transient local) with a reader depth the
    default Fast DDS resource limits hold (depth does not enter QoS matching)."""
    qos = topics.topic_qos(name)
    qos.depth = min(qos.depth, topics.LATCHED_QOS_DEPTH * 10)
    return qos


def _check_echo(arguments: argparse.Namespace) -> None:
    if arguments.topic not in topics.TOPIC_BY_NAME:
        raise ParameterError(f"topic {arguments.topic!r} is not a topic of the contract; allowed: "
                             f"{', '.join(topics.TOPIC_BY_NAME)}")
    if arguments.count is not None and arguments.count < 1:
        raise ParameterError(f"--count = {arguments.count!r} is outside the allowed range [1, inf)")
    if arguments.timeout_s is not None and not (math.isfinite(arguments.timeout_s) and arguments.timeout_s > 0):
        raise ParameterError(f"--timeout-s = {arguments.timeout_s!r} s is outside the allowed range (0, inf) s")


def _echo(client, arguments: argparse.Namespace) -> int:
    spec = topics.TOPIC_BY_NAME[arguments.topic]
    received = [0]

    def on_message(message) -> None:
        if arguments.count is not None and received[0] >= arguments.count:
            return
        received[0] += 1
        plain = message_to_plain(message)
        if arguments.json:
            print(json.dumps(plain), flush=True)
        else:
            print("\n".join([*yaml_lines(plain), "---"]), flush=True)

    client.node.create_subscription(topics.message_class(spec.type_name), spec.name, on_message, _reader_qos(spec.name))
    done = lambda: arguments.count is not None and received[0] >= arguments.count  # noqa: E731
    if arguments.timeout_s is None:
        client.spin_until(done, math.inf, lambda: "")
        return 0
    try:
        client.spin_until(done, arguments.timeout_s, lambda: f"{received[0]} of {arguments.count} messages on "
                          f"{spec.name} within {arguments.timeout_s:g} s")
    except GraphError:
        if arguments.count is None:
            return 0  # no count: the timeout is how long to listen
        raise
    return 0


# --------------------------------------------------------------------------------------------- param
def parse_parameter_assignments(assignments: Sequence[str]) -> dict[str, object]:
    """``NAME=VALUE`` with VALUE in YAML syntax (as ``--ros-args -p`` takes it): int, float, bool, string, list."""
    import yaml

    values: dict[str, object] = {}
    for item in assignments:
        name, separator, text = item.partition("=")
        name = name.strip()
        if not separator or not name or not text.strip():
            raise ParameterError(f"param set {item!r} is not of the form NAME=VALUE")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            value = text
        if value is None or isinstance(value, dict):
            raise ParameterError(f"param set {item!r}: {text!r} is not a number, bool, string or list")
        values[name] = value
    return values


def _list_parameter_names(client, node_name: str) -> list[str]:
    from rcl_interfaces.srv import ListParameters

    service = client.node.create_client(ListParameters, f"/{node_name}/list_parameters")
    return sorted(client.call(service, ListParameters.Request()).result.names)


def _check_node(client, node_name: str, wait_s: float) -> None:
    """Wait (at most ``wait_s``) for ``node_name`` to be discovered; else ParameterError naming the nodes seen."""
    try:
        client.spin_until(lambda: node_name in _graph_nodes(client), wait_s, lambda: "")
    except GraphError:
        raise ParameterError(f"node {node_name!r} is not on the graph (not discovered within {wait_s:g} s); nodes: "
                             f"{', '.join(sorted(_graph_nodes(client)))}") from None


def _param_get(client, arguments: argparse.Namespace) -> int:
    _check_node(client, arguments.node, arguments.wait_s)
    declared = _list_parameter_names(client, arguments.node)
    names = list(arguments.names) or declared
    missing = [name for name in names if name not in declared]
    if missing:
        raise ParameterError(f"{', '.join(missing)} {'is not a parameter' if len(missing) == 1 else 'are not parameters'} "
                             f"of node {arguments.node}; `ehers graph param get {arguments.node}` lists them")
    values = client.get_parameters(arguments.node, names)
    for name, value in values.items():
        print(f"{name}: {_scalar(list(value) if isinstance(value, (list, tuple)) or hasattr(value, 'tolist') else value)}")
    return 0


def _check_param_set(arguments: argparse.Namespace) -> None:
    arguments.values = parse_parameter_assignments(arguments.assignments)


def _param_set(client, arguments: argparse.Namespace) -> int:
    values = arguments.values
    _check_node(client, arguments.node, arguments.wait_s)
    client.set_parameters(arguments.node, values)  # a refusal: ParameterError with the node's reason, exit 2
    print(f"set {', '.join(values)} on {arguments.node}")
    return 0


# ------------------------------------------------------------------------------------- nodes, topics
def _settle_discovery(client, wait_s: float) -> None:
    """Spin until every node of the default graph is discovered (then :data:`DISCOVERY_SETTLE_S` more, for the
    others and their topics), at most ``wait_s``; the nodes not seen by then are named on stderr."""
    try:
        client.spin_until(lambda: set(DEFAULT_NODES) <= _graph_nodes(client), wait_s, lambda: "")
    except GraphError:
        missing = sorted(set(DEFAULT_NODES) - _graph_nodes(client))
        print(f"ehers graph: not discovered within {wait_s:g} s: {', '.join(missing)}", file=sys.stderr)
        return
    settle_until = time.monotonic() + DISCOVERY_SETTLE_S
    client.spin_until(lambda: time.monotonic() >= settle_until, DISCOVERY_SETTLE_S + 1.0, lambda: "")


def _nodes(client, arguments: argparse.Namespace) -> int:
    _settle_discovery(client, arguments.wait_s)
    for name in sorted(_graph_nodes(client)):
        print(name)
    return 0


def _topics(client, arguments: argparse.Namespace) -> int:
    """Each topic: name, type, publisher and subscriber counts (this command's own endpoints left out)."""
    _settle_discovery(client, arguments.wait_s)
    own = client.node.get_name()
    rows = []
    for name, types in sorted(client.node.get_topic_names_and_types()):
        publishers = [info for info in client.node.get_publishers_info_by_topic(name) if info.node_name != own]
        subscribers = [info for info in client.node.get_subscriptions_info_by_topic(name) if info.node_name != own]
        if publishers or subscribers:
            rows.append((name, ", ".join(types), str(len(publishers)), str(len(subscribers))))
    header = ("topic", "type", "publishers", "subscribers")
    widths = [max(len(row[column]) for row in [header, *rows]) for column in range(4)]
    for row in [header, *rows]:
        print("  ".join(text.ljust(width) for text, width in zip(row, widths)).rstrip())
    return 0
