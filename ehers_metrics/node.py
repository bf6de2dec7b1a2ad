"""``metrics`` node: ISO 2631-1 weighted values, ENG and LTR per episode (ehers_metrics model, no physics here).

It collects, per step t_k, ``/bus_dynamics/imu`` (specific force), ``/bus_dynamics/tyre_load`` and
``/ehers_units/generator`` (current, load resistance) and hands them to
:class:`ehers_metrics.episode_scorer.EpisodeScorer` (the in-process engine's scoring). When all steps are in and
``/bus_dynamics/episode_status`` says the bus finished, it publishes ``/metrics/episode_result``
(diagnostic_msgs/DiagnosticStatus): level OK, values episode_id, a_xw, a_yw, a_zw, a_v (m/s^2), ENG (W),
mean_power_w (W), energy_j (J), ltr_peak and the bus's status values (steps, late_steps, jitter, ...);
floats as ``repr`` (exact float64). A failed or aborted episode, or steps still missing
``result_timeout_s`` after the bus finished, give level ERROR with the reason (naming the topic). So
does a bus status other than 0 (the bus model failed), and a bad input: a generator current, voltage or
load resistance that is not finite or beyond ``topics.INPUT_BOUNDS``, a malformed message, a stamp that
matches no step, a second message for one step. The result then names topic, field, corner, value and step
(message and ``fault_*`` values), and the node reports the fault on ``/episode/fault`` (the bus stops).
Nothing an input carries makes this node fail: any error while scoring ends the episode the same way.

A batch episode (``/episode`` batch B > 1, ehers_interfaces.batch_contract) is scored member by member in one
EpisodeScorer of batch B: the IMU comes on ``/bus_dynamics/imu_batch`` with each member's bus status, the
per-corner topics carry 4 B entries. A member whose bus model failed is scored with the engine's placeholder
tyre loads (engine.run_episode's rule) and its scores are left out of the result, which carries ``batch``,
``<m>/bus_status`` and, for every member that finished normally, ``<m>/<score>``.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from ehers_interfaces import batch_contract, wire
from ehers_metrics import episode_scorer
from ehers_metrics.comfort import SEAT_WEIGHTINGS
from ehers_metrics.weighting_digital import settling_time_s
from ehers_interfaces import topics
from ehers_metrics.episode_scorer import scoreable_tyre_loads
from ehers_interfaces.ros_node import EpisodeParticipant, StepLoop, bench_node_class, float_descriptor, main_for
from ehers_common.validation import ParameterError

#: The node is off the lockstep's critical path: it takes its inputs in batches this far apart, s.
BATCH_PERIOD_S = 0.02
#: How often missing steps are looked for once the bus has finished, s.
OVERDUE_CHECK_S = 0.2
#: The per-step inputs, by topic (a batch episode takes IMU_BATCH in place of IMU).
INPUT_TOPICS = (topics.IMU, topics.TYRE_LOAD, topics.GENERATOR)
BATCH_INPUT_TOPICS = (topics.IMU_BATCH, topics.TYRE_LOAD, topics.GENERATOR)


class MetricsNode(bench_node_class()):
    def __init__(self) -> None:
        super().__init__(topics.METRICS_NODE)
        from diagnostic_msgs.msg import DiagnosticStatus
        from sensor_msgs.msg import Imu, JointState

        self.declare_parameter("result_timeout_s", 10.0, float_descriptor(
            "longest wait for missing steps after the bus finished, s", 0.1, 3600.0))
        self._result = self.create_publisher(DiagnosticStatus, topics.EPISODE_RESULT, topics.topic_qos(topics.EPISODE_RESULT))
        self._live = self.create_publisher(DiagnosticStatus, topics.METRICS_LIVE, topics.topic_qos(topics.METRICS_LIVE))
        self._fault = self.create_publisher(DiagnosticStatus, topics.EPISODE_FAULT, topics.topic_qos(topics.EPISODE_FAULT))
        self._inputs: dict[str, dict[int, object]] = {topic: {} for topic in INPUT_TOPICS}
        readers = {topic: wire.JointStateReader().decode for topic in (topics.TYRE_LOAD, topics.GENERATOR, topics.IMU_BATCH)}
        self._decoders = {topics.IMU: wire.decode_imu, **readers}  # CDR bytes -> views (ehers_interfaces.wire)
        self._input_topics = INPUT_TOPICS
        self._batch = 1
        self._steps = StepLoop(self, batch_period_s=BATCH_PERIOD_S)
        inputs = [self._steps.subscribe(message_type, topic, lambda data, topic=topic: self._on_input(topic, data),
                                        topics.topic_qos(topic), raw=True)
                  for message_type, topic in ((Imu, topics.IMU), (JointState, topics.TYRE_LOAD), (JointState, topics.GENERATOR),
                                              (JointState, topics.IMU_BATCH))]
        self.create_subscription(DiagnosticStatus, topics.BUS_STATUS, self._on_bus_status, topics.topic_qos(topics.BUS_STATUS))
        # checks for missing steps only once the bus has finished (a timer ticking through an episode made the
        # executor build its wait set over every entity every 0.2 s: ~1.4 ms, a real-time step in one process)
        self._overdue_timer = None
        self._scorer: episode_scorer.EpisodeScorer | None = None
        episode_scorer.load_kernels()  # (compiled or loaded now, not at an episode's first chunk)
        self._episode_id: str | None = None
        self._bus_status = None
        self._bus_finished_at = 0.0
        self._published = True
        # (not IMU_BATCH: an outside bus of one member need not offer it)
        self._episode = EpisodeParticipant(self, self._prepare, subscriptions=inputs[:3])

    def _prepare(self, announcement: topics.EpisodeAnnouncement) -> None:
        # the weightings' settling times (a step response each, ~0.3 s of CPU the first time, then cached) are
        # needed by the first live values: computed before step 0, not one chunk into the scored window, where
        # (in one process, on the stepping thread) it stalled a real-time episode by 0.3-0.6 s
        for name in SEAT_WEIGHTINGS:
            settling_time_s(name)
        self._batch = announcement.batch
        self._scorer = episode_scorer.EpisodeScorer(announcement.conditions, announcement.gravity_mps2, batch=self._batch)
        self._step_ns = announcement.step_ns
        self._episode_id = announcement.episode_id
        self._input_topics = INPUT_TOPICS if self._batch == 1 else BATCH_INPUT_TOPICS
        self._inputs = {topic: {} for topic in self._input_topics}
        self._bus_status = None
        self._published = False

    def _on_input(self, topic: str, data: bytes) -> None:
        if self._scorer is None or self._published or topic not in self._inputs:  # (not this episode's topic)
            return
        try:
            try:
                message = self._decoders[topic](data)
            except wire.WireError as error:
                step = self._scorer.steps_done
                raise topics.InputFault(f"{error} (step {step})", topic, "", "", "malformed", step) from None
            self._take(topic, message)
        except topics.InputFault as fault:
            self._fail(fault)
        except Exception as error:  # noqa: BLE001 - whatever an input does, the episode ends with a named error
            step = self._scorer.steps_done
            self._fail(topics.InputFault(f"{topic}: {type(error).__name__}: {error} (step {step})", topic, "", "",
                                         "", step))

    def _fail(self, fault: topics.InputFault) -> None:
        """A bad input: an ERROR result naming it, and the fault on ``/episode/fault`` (the bus stops)."""
        self._fault.publish(topics.fault_message(self.get_name(), self._episode_id, fault))
        values = {} if self._bus_status is None else topics.values_dict(self._bus_status.values)
        self._publish(False, f"episode {self._episode_id}: {fault}", {**values, **fault.values})

    def _take(self, topic: str, message) -> None:
        """Store one input by step (its stamp checked), then score every step whose three inputs are in."""
        scorer = self._scorer
        time_ns = message.stamp_ns
        k = topics.step_of_stamp(topic, time_ns, self._step_ns, scorer.total_steps)
        store = self._inputs[topic]
        if time_ns in store or k < scorer.steps_done:
            other = None if time_ns not in store else _differs(store[time_ns], message)
            raise topics.duplicate_fault(self, topic, k, other)
        store[time_ns] = message
        imu, tyre, generator = (self._inputs[topic] for topic in self._input_topics)
        chunks = scorer.scored_chunks
        while not scorer.finished:
            k = scorer.steps_done
            time_ns = k * self._step_ns
            if time_ns not in imu or time_ns not in tyre or time_ns not in generator:
                break
            imu_message, tyre_message, generator_message = imu[time_ns], tyre[time_ns], generator[time_ns]
            if self._batch > 1:
                self._add_batch_step(k, imu_message, tyre_message, generator_message)
                del imu[time_ns], tyre[time_ns], generator[time_ns]
                continue
            current = topics.input_corner_values(generator_message, "position", topics.GENERATOR, k)
            resistance = topics.input_corner_values(generator_message, "effort", topics.GENERATOR, k)
            topics.input_corner_values(generator_message, "velocity", topics.GENERATOR, k)
            del imu[time_ns], tyre[time_ns], generator[time_ns]
            scorer.add_step(imu_message.linear_acceleration[None], current[None], resistance[None],
                            topics.corner_values(tyre_message, "effort", topics.TYRE_LOAD)[None])
        if scorer.scored_chunks > chunks and not scorer.finished:
            try:
                running = scorer.running_scores()
                scores = (running.member(0) if self._batch == 1 else
                          {f"{m}/{name}": value for m in range(self._batch) for name, value in running.member(m).items()})
            except ParameterError:  # the weightings have not settled yet (short warm-up): no live values
                pass
            else:
                live = {"episode_id": self._episode_id, "t_s": (scorer.steps_done - 1) * self._step_ns * 1e-9, **scores}
                self._live.publish(topics.status_message(topics.METRICS_NODE, "", live))
        self._maybe_publish()

    def _add_batch_step(self, k: int, imu_message, tyre_message, generator_message) -> None:
        """Step k of a batch (B > 1): every member's inputs, checked, into the scorer; a failed member's tyre
        loads replaced as engine.run_episode does (its scores are discarded)."""
        batch = self._batch
        force, status = batch_contract.imu_batch_values(imu_message, batch)
        current = batch_contract.input_member_values(generator_message, "position", batch, topics.GENERATOR, k)
        resistance = batch_contract.input_member_values(generator_message, "effort", batch, topics.GENERATOR, k)
        batch_contract.input_member_values(generator_message, "velocity", batch, topics.GENERATOR, k)
        tyre = batch_contract.member_values(tyre_message, "effort", batch, topics.TYRE_LOAD)
        self._scorer.add_step(force, current, resistance, scoreable_tyre_loads(tyre, status))

    def _on_bus_status(self, message) -> None:
        values = topics.values_dict(message.values)
        if self._published or values.get("episode_id") != self._episode_id:
            return
        self._bus_status = message
        self._bus_finished_at = time.monotonic()
        if self._overdue_timer is None:
            self._overdue_timer = self.create_timer(OVERDUE_CHECK_S, self._check_overdue)
        else:
            self._overdue_timer.reset()
        if values.get("state") != "finished":
            self._publish(False, f"bus_dynamics: {message.message}", values)
            return
        if values.get("bus_status", "0") != "0":  # the bus fails such an episode itself; checked here too
            self._publish(False, f"bus_dynamics: episode {self._episode_id} finished with bus_status "
                                 f"{values.get('bus_status')} (the bus model failed): no valid scores", values)
            return
        self._maybe_publish()

    def _maybe_publish(self) -> None:
        if self._published or self._bus_status is None or not self._scorer.finished:
            return
        values = topics.values_dict(self._bus_status.values)
        try:
            if self._batch == 1:
                scores = self._scorer.result().member(0)
            else:  # every member's scores, none for a member whose bus failed (batch_contract)
                status = np.array([int(values.get(f"{m}/bus_status", "-1")) for m in range(self._batch)])
                if (status < 0).any():
                    raise ParameterError(f"{topics.BUS_STATUS} lacks the bus status of member "
                                         f"{int(np.flatnonzero(status < 0)[0])} of the batch of {self._batch}")
                scores = batch_contract.member_result_values(self._scorer.result(), status, self._batch)
        except ParameterError as error:  # e.g. an episode too short for the ISO 2631 weightings to settle
            self._publish(False, f"episode {self._episode_id}: {error}", values)
            return
        self._publish(True, "", {**values, **scores})

    def _check_overdue(self) -> None:
        if self._published or self._bus_status is None:
            return
        timeout = self.get_parameter("result_timeout_s").value
        if time.monotonic() - self._bus_finished_at < timeout:
            return
        expected = self._scorer.total_steps
        done = self._scorer.steps_done
        short = [f"{topic} ({done + len(store)} of {expected} steps)" for topic, store in self._inputs.items()
                 if done + len(store) < expected]
        self._publish(False, f"episode {self._episode_id}: {timeout:g} s after the bus finished, steps are missing "
                             f"on {', '.join(short) or 'the inputs (out of order)'}", topics.values_dict(self._bus_status.values))

    def _publish(self, ok: bool, message: str, values: dict) -> None:
        values = {**values, "episode_id": self._episode_id}
        self._result.publish(topics.status_message(topics.METRICS_NODE, message, values, ok=ok))
        self._published = True
        if self._overdue_timer is not None:
            self._overdue_timer.cancel()
        if not ok:
            self.get_logger().error(message)

    def run(self, executor) -> None:
        self._steps.spin(executor)


def _differs(first, second) -> bool:
    """Whether two received messages of one step (``wire.JointStateView`` or ``wire.ImuView``) carry different values."""
    return any(not np.array_equal(getattr(first, name), getattr(second, name)) for name in first._fields
               if name != "stamp_ns")


def main(argv=None) -> int:
    import os

    if hasattr(os, "SCHED_BATCH"):  # Linux: same CPU share, but its wake-ups do not preempt the lockstep's nodes
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))  # (before rclpy: the DDS threads inherit it)
    return main_for(MetricsNode, argv)


if __name__ == "__main__":
    sys.exit(main())
