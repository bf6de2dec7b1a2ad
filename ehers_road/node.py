"""``road_profile`` node: the four wheels' road input for each lockstep step (ehers_road model, no physics here).

On ``/episode`` it opens the episode's road as :class:`ehers_road.episode_road.EpisodeRoad` (the stream the
in-process engine reads, numbers bit for bit those of ``episode_road``) and reads it window by window as the
steps come, so its memory stays flat in the episode's length; on each ``/clock`` t_k it publishes
``/road_profile/road`` stamped t_k: position = elevation q_k (m), velocity = segment rate (q_{k+1} - q_k)/dt
(m/s), corners LF, LR, RF, RR. A ``/clock`` that matches no step of the episode, or a step already passed
(the bus steps in order), is reported on ``/episode/fault`` (the bus stops).
Run: ``python -m ehers_road.node --ros-args --params-file ehers_bringup/config/road_profile.yaml``.
"""
from __future__ import annotations

import sys

from ehers_road import episode_road
from ehers_interfaces import wire
from ehers_interfaces.route import episode_drive
from ehers_road.varying_speed import drive_road
from ehers_interfaces import topics
from ehers_interfaces.ros_node import EpisodeParticipant, StepLoop, bench_node_class, main_for

#: Steps of road read at a time.
WINDOW_STEPS = 1000


class RoadProfileNode(bench_node_class()):
    def __init__(self) -> None:
        super().__init__(topics.ROAD_NODE)
        from diagnostic_msgs.msg import DiagnosticStatus
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState

        self._publisher = self.create_publisher(JointState, topics.ROAD, topics.topic_qos(topics.ROAD))
        self._fault = self.create_publisher(DiagnosticStatus, topics.EPISODE_FAULT, topics.topic_qos(topics.EPISODE_FAULT))
        self._steps = StepLoop(self)
        clock = self._steps.subscribe(Clock, topics.CLOCK, self._on_clock, topics.topic_qos(topics.CLOCK), raw=True)
        self._writer = wire.JointStateWriter(topics.CORNERS, ("position", "velocity"))  # CDR, filled again each step
        self._send = self._publisher.handle.publish_raw  # the CDR bytes as they are (no rclpy message)
        self._road: episode_road.EpisodeRoad | None = None
        self._elevations = self._rates = None  # the current window: steps _first .. _first + len(_rates) - 1
        self._first = 0
        self._step_ns = 0
        self._episode = EpisodeParticipant(self, self._prepare, subscriptions=[clock], publishers=[self._publisher])

    def _prepare(self, announcement: topics.EpisodeAnnouncement) -> None:
        c = announcement.conditions
        self._road = self._elevations = self._rates = None
        drive = episode_drive(announcement)  # a route: the road follows the drive (docs/graph.md)
        road = (episode_road.EpisodeRoad(c, announcement.wheelbase_m, announcement.track_m, c.seed) if drive is None
                else drive_road(drive, announcement.wheelbase_m, announcement.track_m, c.road_model))
        self._elevations, self._rates = road.next_window(WINDOW_STEPS)
        self._road, self._first = road, 0
        self._step_ns = announcement.step_ns

    def _on_clock(self, data: bytes) -> None:
        if self._road is None:
            return
        try:
            try:
                time_ns = wire.stamp_ns(data)
            except wire.WireError as error:
                raise topics.InputFault(f"{topics.CLOCK}: {error}", topics.CLOCK, "clock", "", "malformed") from None
            k = topics.step_of_stamp(topics.CLOCK, time_ns, self._step_ns, self._road.total_steps)
            if k < self._first:
                raise topics.InputFault(f"{topics.CLOCK}: step {k} (t = {time_ns} ns) comes after step {self._first}: "
                                        "the steps of an episode come in order", topics.CLOCK, "clock", "", time_ns, k)
        except topics.InputFault as fault:
            self.get_logger().error(str(fault))
            self._fault.publish(topics.fault_message(self.get_name(), self._episode.current.episode_id, fault))
            return
        while k >= self._first + self._rates.shape[0]:  # steps come in order: read the road on
            self._first += self._rates.shape[0]
            self._elevations, self._rates = self._road.next_window(WINDOW_STEPS)
        row = k - self._first
        self._send(self._writer.encode(time_ns, position=self._elevations[row], velocity=self._rates[row]))

    def run(self, executor) -> None:
        self._steps.spin(executor)


def main(argv=None) -> int:
    return main_for(RoadProfileNode, argv)


if __name__ == "__main__":
    sys.exit(main())
