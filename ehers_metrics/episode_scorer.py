"""Step 5 of the co-simulation step: an episode's scoring, shared by the in-process engine and the graph.

ARCHITECTURE.md "Co-simulation scheme": ISO 2631-1 values over the scored window, ENG and LTR, computed
as the steps come in (no histories). The metrics node and ``ehers_cosim.engine`` both use
:class:`EpisodeScorer`, so a graph episode scores exactly the numbers of an in-process episode. The other
steps live with their models: the road's (step 1) in ``ehers_road.episode_road``, the units' (step 3) is
``EhersUnits.step``, the bus's exchange (step 4) ``ehers_vehicle.bus.bus_exchange``.

The conditions argument is duck-typed (``ehers_interfaces.conditions.EpisodeConditions`` or anything with
its fields).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ehers_metrics.comfort import ComfortAccumulator
from ehers_metrics.energy import EnergyAccumulator
from ehers_metrics.load_transfer import LoadTransferAccumulator

#: Steps handed to the metric accumulators at once (bounds memory, keeps numpy calls large).
METRIC_CHUNK_STEPS = 1000


@dataclass(frozen=True)
class EpisodeScores:
    """Scores of an episode per batch member (arrays (batch,)), SI: m/s^2, W, J, LTR (-)."""

    a_xw: np.ndarray
    a_yw: np.ndarray
    a_zw: np.ndarray
    a_v: np.ndarray
    eng_w: np.ndarray
    mean_power_w: np.ndarray
    energy_j: np.ndarray
    ltr_peak: np.ndarray

    def member(self, index: int) -> dict[str, float]:
        """One member's scores by name (the names of the graph's result message and the CLI's JSON)."""
        return {
            "a_xw": float(self.a_xw[index]), "a_yw": float(self.a_yw[index]), "a_zw": float(self.a_zw[index]),
            "a_v": float(self.a_v[index]), "ENG": float(self.eng_w[index]),
            "mean_power_w": float(self.mean_power_w[index]), "energy_j": float(self.energy_j[index]),
            "ltr_peak": float(self.ltr_peak[index]),
        }


@dataclass(frozen=True)
class ScoringWindow:
    """The conditions an :class:`EpisodeScorer` reads, where there is no EpisodeConditions (a drive, a bag's
    window): step (s), the scored window [warmup_steps, total_steps) and the comfort k factors."""

    step_s: float
    warmup_steps: int
    total_steps: int
    comfort_k: tuple[float, float, float]


class EpisodeScorer:
    """Step 5: consumes each step's outputs and scores the episode (no histories kept).

    ISO 2631-1 weighting filters run from t = 0 so they have settled when the scored window starts after
    ``warmup_s`` (``ComfortAccumulator.restart_statistics``); ENG (docs/model.md section 3) and LTR count the
    scored window only. Steps are buffered and handed over in chunks of :data:`METRIC_CHUNK_STEPS`, the
    warm-up's last step closing a chunk; a hand-over is the accumulators' compiled kernels
    (``ehers_metrics.score_kernels``) over the members, which threads may split (:meth:`drain_members`).
    """

    def __init__(self, conditions, gravity_mps2: float, batch: int = 1, comfort_only: bool = False) -> None:
        #: Score ISO 2631-1 only (``ehers comfort`` on a bag's IMU): the other inputs of add_step are ignored.
        self.comfort_only = bool(comfort_only)
        self.dt_s = float(conditions.step_s)
        self.warmup_steps = int(conditions.warmup_steps)
        self.total_steps = int(conditions.total_steps)
        self.gravity_mps2 = float(gravity_mps2)
        self.batch = int(batch)
        self._comfort = ComfortAccumulator(1.0 / self.dt_s, k=conditions.comfort_k, batch_shape=(self.batch,))
        self._energy = EnergyAccumulator(self.dt_s, batch_shape=(self.batch,))
        self._load_transfer = LoadTransferAccumulator(self.dt_s, batch_shape=(self.batch,),
                                                      t0_s=self.warmup_steps * self.dt_s)
        self._acceleration = np.empty((3, self.batch, METRIC_CHUNK_STEPS))
        self._current = np.empty((self.batch, METRIC_CHUNK_STEPS, 4))
        self._resistance = np.empty((self.batch, METRIC_CHUNK_STEPS, 4))
        self._tyre_load = np.empty((self.batch, METRIC_CHUNK_STEPS, 4))
        self._count = 0
        self._drained: list[tuple[int, int]] = []  # member ranges drain_members took in this chunk
        self._scored_chunks = 0
        self.steps_done = 0

    def add_step(self, imu_specific_force, current, load_resistance_ohm, tyre_load) -> None:
        """One step's IMU specific force (batch, 3) with gravity (REP-145), generator currents (batch, 4) A,
        load resistances (broadcast to (batch, 4)) ohm and tyre loads (batch, 4) N."""
        if self.steps_done >= self.total_steps:
            raise ValueError(f"step {self.steps_done} is past the episode's {self.total_steps} steps")
        i = self._count
        self._acceleration[:, :, i] = np.asarray(imu_specific_force, dtype=float).T
        self._acceleration[2, :, i] -= self.gravity_mps2  # ISO 2631 scores the motion, not gravity
        self._current[:, i] = current
        self._resistance[:, i] = load_resistance_ohm
        self._tyre_load[:, i] = tyre_load
        self.steps_added(1)

    def room(self) -> int:
        """How many steps may be written into :meth:`buffers` before the next hand-over is due: up to the
        buffer's end, the warm-up's last step or the episode's last step."""
        room = min(METRIC_CHUNK_STEPS - self._count, self.total_steps - self.steps_done)
        if self.steps_done < self.warmup_steps:
            room = min(room, self.warmup_steps - self.steps_done)
        return room

    def buffers(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
        """The step buffers, for a compiled loop that fills several steps at once exactly as :meth:`add_step`
        does (the same operations): acceleration (3, batch, chunk) = specific force with g taken off z,
        current, load resistance, tyre load (batch, chunk, 4); and the first free slot. Then
        :meth:`steps_added` (at most :meth:`room` steps), after :meth:`drain_members` of some member ranges
        when :meth:`hand_over_due`."""
        return self._acceleration, self._current, self._resistance, self._tyre_load, self._count

    def steps_added(self, n: int) -> None:
        """Bookkeeping after ``n`` steps were written into the buffers (:meth:`add_step` or :meth:`buffers`):
        hands the buffer over at the chunk boundaries of :meth:`room` (the members no :meth:`drain_members`
        call took yet)."""
        if n < 1 or n > self.room():
            raise ValueError(f"n = {n} steps is outside the allowed range [1, {self.room()}] (the room left)")
        due = self.hand_over_due(n)
        if self._drained and not due:
            raise RuntimeError(f"members {self._drained} were handed over but {n} steps end no chunk")
        self._count += n
        k = self.steps_done + n - 1
        self.steps_done += n
        if due:
            self._drain(scored=k >= self.warmup_steps)
            if k == self.warmup_steps - 1:
                self._comfort.restart_statistics()

    def hand_over_due(self, n: int) -> bool:
        """Whether :meth:`steps_added` of ``n`` more steps hands the buffer over: it fills the buffer or ends the
        warm-up or the episode."""
        k = self.steps_done + n - 1
        return self._count + n == METRIC_CHUNK_STEPS or k == self.total_steps - 1 or k == self.warmup_steps - 1

    def drain_members(self, lo: int, hi: int, n: int) -> None:
        """The hand-over that ``n`` more steps (written into :meth:`buffers`, not yet :meth:`steps_added`) make
        due, for members lo .. hi - 1 only, in the compiled kernels without the GIL: threads may hand over
        disjoint ranges at once (the engine's two); :meth:`steps_added` (n) then hands over the rest and
        does the bookkeeping. Raises as :meth:`add_step`'s hand-over for a bad input of the range."""
        if not 0 <= lo < hi <= self.batch or n < 1 or n > self.room() or not self.hand_over_due(n):
            raise ValueError(f"members {lo}..{hi - 1}, {n} steps: no hand-over of a batch of {self.batch} is due "
                             f"(room {self.room()})")
        self._drain_range(lo, hi, self._count + n, scored=self.steps_done + n - 1 >= self.warmup_steps)
        self._drained.append((lo, hi))  # (list.append is atomic)

    def _drain(self, scored: bool) -> None:
        """Hands the buffer's steps to the accumulators: the members no drain_members call took, then the
        bookkeeping."""
        n, self._count = self._count, 0
        drained, self._drained = sorted(self._drained), []
        start = 0
        for lo, hi in drained:
            if lo < start:
                raise RuntimeError(f"members {lo}..{hi - 1} were handed over twice in one chunk")
            if lo > start:
                self._drain_range(start, lo, n, scored)
            start = hi
        if start < self.batch:
            self._drain_range(start, self.batch, n, scored)
        self._comfort.samples_added(n)
        if not scored:
            return
        if not self.comfort_only:
            self._energy.samples_added(n)
            self._load_transfer.samples_added(n)
        self._scored_chunks += 1

    def _drain_range(self, lo: int, hi: int, n: int, scored: bool) -> None:
        """Steps 0 .. n - 1 of the buffers of members lo .. hi - 1 to the accumulators (compiled, no GIL): the
        ISO 2631-1 filters always, ENG (P = R I^2 per step, docs/model.md section 3) and LTR in the scored window."""
        self._comfort.update_members(self._acceleration, n, lo, hi)
        if scored and not self.comfort_only:
            self._energy.update_members(self._current, self._resistance, n, lo, hi)
            self._load_transfer.update_members(self._tyre_load, n, lo, hi)

    @property
    def scored_chunks(self) -> int:
        """How many chunks of the scored window have been handed to the accumulators so far."""
        return self._scored_chunks

    def running_scores(self) -> EpisodeScores:
        """The scores over the scored steps handed over so far (live values; needs one scored chunk)."""
        if not self._scored_chunks:
            raise ValueError("no scored chunk yet: live values start one chunk into the scored window")
        return self._scores()

    @property
    def finished(self) -> bool:
        return self.steps_done == self.total_steps

    def result(self) -> EpisodeScores:
        """The scores; only after every step of the episode was added."""
        if not self.finished:
            raise ValueError(f"the episode has {self.steps_done} of its {self.total_steps} steps")
        return self._scores()

    def comfort_result(self):
        """The ISO 2631-1 values (ehers_metrics.comfort.ComfortResult) over the scored window; after every step."""
        if not self.finished:
            raise ValueError(f"the episode has {self.steps_done} of its {self.total_steps} steps")
        return self._comfort.result()

    def _scores(self) -> EpisodeScores:
        comfort, energy, transfer = self._comfort.result(), self._energy.result(), self._load_transfer.result()
        return EpisodeScores(comfort.a_xw, comfort.a_yw, comfort.a_zw, comfort.a_v, energy.eng_w,
                             energy.mean_power_w, energy.energy_j, transfer.peak_ltr)


def load_kernels() -> None:
    """Compile (or load from numba's cache) the hand-over's kernels with the types of a real episode: a
    node calls it while starting, so its first chunk does not stall the episode."""
    scorer = EpisodeScorer(ScoringWindow(step_s=1e-3, warmup_steps=1, total_steps=2, comfort_k=(1.0, 1.0, 1.0)), 9.81)
    for _ in range(2):  # a warm-up chunk (the filters only), then a scored one (all three accumulators)
        scorer.add_step(np.array([[0.0, 0.0, 9.81]]), np.zeros((1, 4)), np.ones((1, 4)), np.ones((1, 4)))


def scoreable_tyre_loads(tyre_load: np.ndarray, status: np.ndarray, axis_steps: bool = False) -> np.ndarray:
    """Tyre loads (batch, 4), or (batch, steps, 4) with ``axis_steps``, with a placeholder of 1 N per wheel for
    every failed member: its frozen state reads 0 N, which the LTR refuses as an airborne bus and would end
    the whole batch, though the member's scores are discarded anyway (engine.without_failed_members)."""
    failed = np.asarray(status) != 0
    if not failed.any():
        return tyre_load
    mask = failed[:, None, None] if axis_steps else failed[:, None]
    return np.where(mask, 1.0, tyre_load)
