"""The graph's client: parameters, episodes and results over the ROS 2 services and topics of the contract.

:class:`EpisodeClient` is the rclpy side (its own Context on the graph's domain): it sets parameters through
the nodes' ``set_parameters`` services, starts episodes with ``/bus_dynamics/start_episode`` and waits for
``/metrics/episode_result`` with the episode's id. ``ehers_bringup.graph.Graph`` (a launched graph) and the
optimizer node use it. It starts an episode only if the domain shows at most one episode server, one
``/episode`` publisher and one result publisher: two graphs on one domain would both answer it.

Ctrl-C / SIGTERM while :meth:`EpisodeClient.run_episode` waits: the wait ends at once (the client spins in
50 ms slices), the bus is reset (the episode aborted) and the exception goes on.
"""
from __future__ import annotations

import dataclasses
import math
import os
import time
from typing import Mapping, Sequence

from ehers_interfaces import topics
from ehers_common.validation import ParameterError
from ehers_suspension.parameters import EhersParameters

class GraphError(RuntimeError):
    """The graph could not start, a node died, or an episode failed: the message says which and why."""


#: Result values that are not numbers.
TEXT_VALUES = ("episode_id", "state", "realtime")
SERVICE_TIMEOUT_S = 10.0
#: An idempotent request without an answer is sent again after this long, s (EpisodeClient.call).
RESEND_AFTER_S = 2.0
#: How long an interrupted episode waits for the bus to confirm its reset, s (then the graph stops anyway).
ABORT_TIMEOUT_S = 2.0


def condition_parameters(conditions) -> dict[str, object]:
    """The ``bus_dynamics`` parameters of an ``ehers_interfaces.conditions.EpisodeConditions``."""
    return {
        "speed_mps": float(conditions.speed_mps), "road_class": conditions.road_class,
        "duration_s": float(conditions.duration_s), "warmup_s": float(conditions.warmup_s),
        "step_s": float(conditions.step_s), "seed": int(conditions.seed), "road_model": conditions.road_model,
        "comfort_k": [float(value) for value in conditions.comfort_k],
    }


def ehers_parameters(ehers: EhersParameters | Mapping[str, float]) -> dict[str, float]:
    """The ``ehers_units`` parameters of one parameter set (all fields), or of a mapping of some fields."""
    if isinstance(ehers, EhersParameters):
        if ehers.batch_shape:
            raise ParameterError(f"ehers has batch shape {ehers.batch_shape}; the graph runs one parameter set "
                                 "per episode (use select(i))")
        return {name: float(value) for name, value in ehers.as_dict().items()}
    unknown = sorted(set(ehers) - set(EhersParameters.field_names()))
    if unknown:
        raise ParameterError(f"{unknown[0]} is not an EHERS-unit parameter; allowed: {', '.join(EhersParameters.field_names())}")
    return {name: float(value) for name, value in ehers.items()}


def single_set_parameters() -> dict[str, list]:
    """The ``ehers_units`` parameters that make it run its scalar parameter set: every ``batch.<field>`` empty."""
    from ehers_interfaces.batch_contract import batch_parameter_name

    return {batch_parameter_name(name): [] for name in EhersParameters.field_names()}


def parse_result(message) -> dict[str, float | str]:
    """Values of a result message: numbers as float (exact: they were written with repr)."""
    values: dict[str, float | str] = {}
    for key, text in topics.values_dict(message.values).items():
        if key in TEXT_VALUES:
            values[key] = text
            continue
        try:
            values[key] = float(text)
        except ValueError:
            values[key] = text
    return values


class EpisodeError(GraphError):
    """An episode ended without scores (a node missing, a timeout, an abort, a bad input, a failed bus model):
    the message says why; ``values``: the ERROR result's values (``fault_*`` name a bad input), if one came."""

    def __init__(self, message: str, values: Mapping[str, object] | None = None) -> None:
        super().__init__(message)
        self.values = dict(values or {})


class EpisodeClient:
    """Talks to a running graph on ``domain_id`` (see the module docstring)."""

    def __init__(self, domain_id: int, name: str = "ehers_client", unique_name: bool = True) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticStatus
        from rclpy.executors import SingleThreadedExecutor
        from std_srvs.srv import Trigger

        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(domain_id))
        self.node = rclpy.create_node(f"{name}_{os.getpid()}_{id(self) % 10000}" if unique_name else name,
                                      context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.results: dict[str, object] = {}
        self.bus_status: dict[str, object] = {}
        self.node.create_subscription(DiagnosticStatus, topics.EPISODE_RESULT, self._on_result,
                                      topics.topic_qos(topics.EPISODE_RESULT))
        self.node.create_subscription(DiagnosticStatus, topics.BUS_STATUS, self._on_bus_status,
                                      topics.topic_qos(topics.BUS_STATUS))
        self._start = self.node.create_client(Trigger, topics.START_EPISODE_SERVICE)
        self._reset = self.node.create_client(Trigger, topics.RESET_SERVICE)
        self._parameter_clients: dict[str, object] = {}

    def _on_result(self, message) -> None:
        self.results[topics.values_dict(message.values).get("episode_id", "")] = message

    def _on_bus_status(self, message) -> None:
        self.bus_status[topics.values_dict(message.values).get("episode_id", "")] = message

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        if self.context.ok():
            rclpy.shutdown(context=self.context)

    # ------------------------------------------------------------------ waiting
    def spin_until(self, predicate, timeout_s: float, describe, watchdog=None) -> None:
        """Spin (``spin_once`` loop, not spin_until_future_complete: docs/ros_notes.md) until ``predicate()``."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if watchdog is not None:
                watchdog()
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                raise GraphError(describe())
            self.executor.spin_once(timeout_sec=min(remaining, 0.05))

    def call(self, client, request, timeout_s: float = SERVICE_TIMEOUT_S, watchdog=None, idempotent: bool = False):
        """The service's answer to ``request``; GraphError if none within ``timeout_s``.

        ``idempotent`` (a request that may be served twice with the same effect: parameter get/set): the
        request is sent again every :data:`RESEND_AFTER_S` until an answer comes. A server answers a new
        client before its response writer has matched the client's reader now and then, and that answer
        is lost (rmw_fastrtps gives the match 100 ms, then drops the response); measured under load: one
        ``set_parameters_atomically`` never answered in 10 s, while the node served everything else.
        """
        self.spin_until(client.service_is_ready, timeout_s, lambda: f"service {client.srv_name} is not available "
                        f"within {timeout_s:g} s (is its node running?)", watchdog)
        deadline = time.monotonic() + timeout_s
        futures = [client.call_async(request)]
        while True:
            wait_s = deadline - time.monotonic()
            if idempotent:
                wait_s = min(wait_s, RESEND_AFTER_S)
            try:
                self.spin_until(lambda: any(future.done() for future in futures), max(wait_s, 0.0),
                                lambda: f"no answer from {client.srv_name} within {timeout_s:g} s", watchdog)
            except GraphError:
                if not idempotent or time.monotonic() >= deadline:
                    raise
                futures.append(client.call_async(request))
                continue
            answered = next(future for future in futures if future.done())
            for future in futures:
                if future is not answered:
                    client.remove_pending_request(future)
            return answered.result()

    def wait_for_graph(self, timeout_s: float, watchdog=None) -> None:
        self.spin_until(self._start.service_is_ready, timeout_s, lambda: (
            f"{topics.START_EPISODE_SERVICE} is not available within {timeout_s:g} s (bus_dynamics not up)"), watchdog)

    # ------------------------------------------------------------------ parameters
    def set_parameters(self, node_name: str, values: Mapping[str, object], watchdog=None) -> None:
        """Set parameters of one node atomically; a refusal raises ParameterError with the node's reason."""
        from rcl_interfaces.srv import SetParametersAtomically
        from rclpy.parameter import Parameter

        if not values:
            return
        client = self._parameter_clients.get(node_name)
        if client is None:
            client = self.node.create_client(SetParametersAtomically, f"/{node_name}/set_parameters_atomically")
            self._parameter_clients[node_name] = client
        request = SetParametersAtomically.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg() for name, value in values.items()])
        result = self.call(client, request, watchdog=watchdog, idempotent=True).result
        if not result.successful:
            raise ParameterError(f"{node_name} refused the parameters: {result.reason}")

    def get_parameters(self, node_name: str, names: Sequence[str], watchdog=None) -> dict[str, object]:
        """The current values of ``names`` on one node (its ``get_parameters`` service), as Python values."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        key = f"get:{node_name}"
        client = self._parameter_clients.get(key)
        if client is None:
            client = self.node.create_client(GetParameters, f"/{node_name}/get_parameters")
            self._parameter_clients[key] = client
        answer = self.call(client, GetParameters.Request(names=list(names)), watchdog=watchdog, idempotent=True)
        if len(answer.values) != len(names):
            raise GraphError(f"{node_name} answered {len(answer.values)} values for {len(names)} parameters")
        return {name: parameter_value_to_python(value) for name, value in zip(names, answer.values)}

    def ran_with(self, watchdog=None, units_in_graph: bool = True) -> dict[str, object]:
        """The ``parameters`` section (ehers_cosim.parameter_record) as the nodes hold it: every
        EhersParameters field from ``ehers_units``, every BusParameters field and the episode conditions from
        ``bus_dynamics``, read back through their ``get_parameters`` services.

        ``units_in_graph=False``: an outside node (a HIL rig) answers the units' topics and serves no
        parameters; the section then has no ``ehers`` part, and ``outside`` says who answered instead."""
        from ehers_interfaces.conditions import EpisodeConditions
        from ehers_vehicle.parameters import BusParameters

        ehers = self.get_parameters(topics.UNITS_NODE, EhersParameters.field_names(), watchdog) if units_in_graph else None
        condition_names = list(condition_parameters(EpisodeConditions()))
        bus_names = list(bus_parameter_values(BusParameters()))
        values = self.get_parameters(topics.BUS_NODE, condition_names + bus_names, watchdog)
        bus: dict[str, object] = {}
        for name in bus_names:
            group, dot, field_name = name.partition(".")
            if dot:
                bus.setdefault(group, {})[field_name] = values[name]
            else:
                bus[name] = values[name]
        conditions = {name: values[name] for name in condition_names}
        conditions["comfort_k"] = [float(value) for value in conditions["comfort_k"]]
        if ehers is None:
            return {"bus": bus, "conditions": conditions,
                    "outside": {topics.UNITS_NODE: "an outside node answered the units' topics; its parameters are its own"}}
        return {"ehers": ehers, "bus": bus, "conditions": conditions}

    # ------------------------------------------------------------------ episodes
    def check_single_graph(self) -> None:
        """EpisodeError if the domain shows more than one episode server, /episode or result publisher."""
        counts = {f"{topics.START_EPISODE_SERVICE} servers": self.node.count_services(topics.START_EPISODE_SERVICE),
                  f"{topics.EPISODE} publishers": self.node.count_publishers(topics.EPISODE),
                  f"{topics.EPISODE_RESULT} publishers": self.node.count_publishers(topics.EPISODE_RESULT)}
        crowded = [f"{count} {what}" for what, count in counts.items() if count > 1]
        if crowded:
            from ehers_interfaces.domain_scan import full_name

            nodes = sorted({full_name(info.node_namespace, info.node_name)
                            for info in self.node.get_publishers_info_by_topic(topics.EPISODE)})
            raise EpisodeError(f"two graphs share ROS_DOMAIN_ID {self.context.get_domain_id()} ({', '.join(crowded)}; "
                               f"/episode from {', '.join(nodes)}): both would answer the episode; refused")

    def start_episode(self, watchdog=None) -> str:
        from std_srvs.srv import Trigger

        self.spin_until(self._start.service_is_ready, SERVICE_TIMEOUT_S, lambda: f"service {self._start.srv_name} "
                        f"is not available within {SERVICE_TIMEOUT_S:g} s (is its node running?)", watchdog)
        self.check_single_graph()
        response = self.call(self._start, Trigger.Request(), watchdog=watchdog)
        if not response.success:
            raise EpisodeError(f"{topics.START_EPISODE_SERVICE} refused: {response.message}")
        return response.message

    def reset(self, timeout_s: float = SERVICE_TIMEOUT_S) -> str:
        from std_srvs.srv import Trigger

        return self.call(self._reset, Trigger.Request(), timeout_s).message

    def wait_result(self, episode_id: str, timeout_s: float, watchdog=None) -> dict[str, float | str]:
        """The scores of episode ``episode_id``; EpisodeError when it failed or nothing came in time."""

        def describe() -> str:
            status = self.bus_status.get(episode_id)
            said = f"; bus_dynamics said: {status.message or 'finished'}" if status is not None else ""
            return f"no {topics.EPISODE_RESULT} for episode {episode_id} within {timeout_s:g} s{said}"

        self.spin_until(lambda: episode_id in self.results, timeout_s, describe, watchdog)
        message = self.results[episode_id]
        values = parse_result(message)
        if not topics.is_ok(message):
            # a fault the metrics node saw first: let the bus end the episode too, so the next start is taken
            deadline = time.monotonic() + SERVICE_TIMEOUT_S
            while episode_id not in self.bus_status and time.monotonic() < deadline:
                if watchdog is not None:
                    watchdog()
                self.executor.spin_once(timeout_sec=0.05)
            raise EpisodeError(f"episode {episode_id} failed: {message.message}", values)
        if values.get("bus_status", 0.0) != 0.0:  # never a score of a failed bus model (metrics says ERROR itself)
            raise EpisodeError(f"episode {episode_id} failed: bus_status {values['bus_status']:g}", values)
        return values

    def run_episode(self, conditions, ehers=None, bus: Mapping[str, object] | None = None, mode: str = "lockstep",
                    timeout_s: float | None = None, watchdog=None) -> dict[str, float | str]:
        """Set the conditions (and EHERS / bus parameters), run one episode, return its result values.

        A single-bus episode (batch 1) at constant speed (route ""; ehers_bringup.route_graph drives routes): with
        ``ehers`` the units' scalar parameters, the per-member arrays of a batch run before
        (ehers_interfaces.batch_contract) cleared. (Without it ``ehers_units`` is not asked anything: an outside
        rig may stand in for it.)"""
        self.set_parameters(topics.BUS_NODE, {**condition_parameters(conditions), "mode": mode, "batch": 1, "route": "",
                                              **(bus or {})}, watchdog)
        if ehers is not None:
            self.set_parameters(topics.UNITS_NODE, {**single_set_parameters(), **ehers_parameters(ehers)}, watchdog)
        episode_id = self.start_episode(watchdog)
        if timeout_s is None:  # generous: the bus's own step timeout ends a stalled episode long before
            timeout_s = 60.0 + 0.05 * conditions.total_steps
        return self.wait_result(episode_id, timeout_s, watchdog)


def bus_parameter_values(bus) -> dict[str, object]:
    """The ``bus_dynamics`` parameters of a BusParameters (tyre fields as ``tyre.<name>``)."""
    values: dict[str, object] = {}
    for item in dataclasses.fields(bus):
        value = getattr(bus, item.name)
        if dataclasses.is_dataclass(value):
            values.update({f"{item.name}.{sub.name}": getattr(value, sub.name) for sub in dataclasses.fields(value)})
        else:
            values[item.name] = value
    return {name: (float(value) if isinstance(value, float) else value) for name, value in values.items()
            if not (isinstance(value, float) and not math.isfinite(value))}
