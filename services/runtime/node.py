"""The runtime node: closes paper A's speed loop over Zenoh with a controller built from an artefact.

Per measurement (Zenoh's callback thread, or a worker thread reading a FIFO channel):

1. decode it with the bus codec; count losses and duplicates by its sequence number (a duplicate
   or an older message is ignored, so the observer never sees a period twice);
2. reject NaN, inf and out-of-range values: a safe command (i_q_ref = 0) goes out instead;
3. the controller: PDOB update, σ, tree look-up, i_q_ref (σ outside the box is projected, flagged);
4. publish the command, answering the measurement's ``seq``.

The main thread publishes the status (period, latency, misses, version, counters). A liveliness token
``empc/drives/<drive>/alive/runtime`` tells the emulator the runtime is there. A query on
``empc/drives/<drive>/runtime/swap`` with ``controller=NAME@VERSION`` loads, verifies and builds
that version aside, then swaps it in between two measurements, handing over the observer (bumpless).
"""

from __future__ import annotations

import json
import math
import random
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import zenoh

from services.bus import (
    Channel,
    Command,
    DecodeError,
    Measurement,
    SequenceTracker,
    Status,
    declare_loop_publisher,
    decode,
    drive_key,
    encode,
    liveliness_key,
    loop_callback,
)
from services.bus.sequence import Arrival
from services.control.simulation import RAD_S_PER_RPM
from services.runtime._settings import NODE_NAME, STATUS_PERIOD_S, SWAP_SUFFIX
from services.runtime.artefacts import ControllerRef
from services.runtime.controller import RuntimeController
from services.runtime.process import LatencyHistogram, process_usage

#: Capacity of the FIFO channel of the "channel" handler (measurements waiting for the worker).
CHANNEL_CAPACITY = 256
#: Name under which the measurement sequence is tracked.
_MEASUREMENTS = "measurement"


def swap_key(drive: str) -> str:
    """Key of the hot-swap queryable of a drive's runtime."""
    return drive_key(drive, Channel.MEASUREMENT).rsplit("/", 1)[0] + "/" + SWAP_SUFFIX


@dataclass(frozen=True)
class SpeedReference:
    """Paper A's reference: a step from 0 to ``speed_rpm`` at ``t_step`` (s of drive time)."""

    speed_rpm: float
    t_step: float = 0.0

    def __call__(self, t: float) -> float:
        """ω_ref (rad/s) at drive time t."""
        return self.speed_rpm * RAD_S_PER_RPM if t >= self.t_step else 0.0


@dataclass
class RuntimeOptions:
    """How the node runs (the benchmark compares these)."""

    handler: str = "callback"  # "callback", "direct" (on Zenoh's receiving thread) or "channel"
    express: bool = False
    inject_loss: float = 0.0  # fraction of measurements dropped on arrival (fault injection)
    loss_seed: int = 0
    status_period: float = STATUS_PERIOD_S
    cpu_latency_held: bool = False  # whether the process holds a CPU-latency request (its status says)


@dataclass
class _Counters:
    measurements: int = 0
    commands: int = 0
    rejected: int = 0
    saturated: int = 0
    uncovered: int = 0
    undecodable: int = 0
    injected_drops: int = 0
    swaps: int = 0
    latencies: LatencyHistogram = field(default_factory=LatencyHistogram)


class RuntimeNode:
    """One runtime for one drive; :meth:`run` until ``stop`` is set."""

    def __init__(
        self,
        session: zenoh.Session,
        drive: str,
        controller: RuntimeController,
        reference: SpeedReference,
        load: Callable[[ControllerRef], RuntimeController],
        options: RuntimeOptions | None = None,
        report: Callable[[str], None] = print,
    ) -> None:
        self.session = session
        self.drive = drive
        self.active = controller
        self.reference = reference
        self.load = load
        self.options = options or RuntimeOptions()
        self.report = report
        self.sequences = SequenceTracker()
        self.counts = _Counters()
        self._lock = threading.Lock()  # held for one period's computation, and for a swap
        self._wake = threading.Event()
        self._rng = random.Random(self.options.loss_seed)
        self._command_seq = 0
        self._status_seq = 0
        self._state = "starting"
        self._reason = ""
        self._first_problem = ""  # the first problem since the last status, and how many followed
        self._more_problems = 0
        self._usage_at_ready = (0.0, 0)  # process_usage() when the node declared itself ready

    # ----------------------------------------------------------------- per measurement
    def handle(self, data: bytes) -> None:
        """Answer one measurement payload (see the module docstring)."""
        started = time.perf_counter_ns()
        try:
            m = decode(data, Measurement)
        except DecodeError as error:
            self.counts.undecodable += 1
            self._flag(f"undecodable measurement: {str(error)[:200]}")
            return
        if self.options.inject_loss and self._rng.random() < self.options.inject_loss:
            self.counts.injected_drops += 1  # as if lost on the way: the tracker will see the gap
            return
        with self._lock:
            arrival = self.sequences.observe(_MEASUREMENTS, m.seq)
            if arrival is Arrival.DUPLICATE:
                return
            if arrival is Arrival.RESTART:
                # The emulator started again from standstill: the observer's history is not this drive's.
                self.active.controller.reset()
            self.counts.measurements += 1
            ctl = self.active
            omega_ref = self.reference(m.t)
            answer = ctl.answer(m, omega_ref)
            if answer.safe:
                self.counts.rejected += 1
            elif ctl.controller.saturated:
                self.counts.saturated += 1
            elif ctl.controller.uncovered:
                self.counts.uncovered += 1
            command = Command(
                seq=self._command_seq,
                t=m.t,
                measurement_seq=m.seq,
                i_q_ref=answer.i_q_ref,
                omega_ref=omega_ref,
                controller=ctl.label,
                saturated=answer.saturated,
                safe=answer.safe,
            )
            self._command_seq += 1
            self._command_pub.put(encode(command))
            self.counts.commands += 1
            self.counts.latencies.add(time.perf_counter_ns() - started)
        if answer.reason:
            self._flag(
                f"measurement {m.seq}: {answer.reason}" + ("; sent a safe command" if answer.safe else "")
            )

    def _flag(self, problem: str) -> None:
        """Note a problem for the next status, which goes out at once."""
        if self._first_problem:
            self._more_problems += 1
            return
        self._first_problem = problem
        self._wake.set()

    # ----------------------------------------------------------------- hot swap
    def swap(self, ref: ControllerRef) -> dict:
        """Load ``ref`` aside, then swap it in between two periods; returns what happened."""
        started = time.perf_counter()
        candidate = self.load(ref)
        with self._lock:
            bumpless = candidate.adopt_state(self.active)
            previous, self.active = self.active.label, candidate
            self.counts.swaps += 1
        self.report(f"runtime: swapped {previous} -> {candidate.label} (bumpless: {bumpless})")
        self._wake.set()
        return {
            "previous": previous,
            "controller": candidate.label,
            "bumpless": bumpless,
            "seconds": time.perf_counter() - started,
        }

    def _on_swap_query(self, query: zenoh.Query) -> None:
        # Loading and verifying take far longer than a period: do it on a thread of its own, so no
        # Zenoh thread is held up, and answer from there.
        threading.Thread(target=self._answer_swap, args=(query,), daemon=True).start()

    def _answer_swap(self, query: zenoh.Query) -> None:
        text = str(query.parameters.get("controller") or "")
        if not text and query.payload is not None:
            text = query.payload.to_string()
        try:
            answer = self.swap(ControllerRef.parse(text.strip()))
        except Exception as error:  # the query gets the reason; the node keeps its controller
            query.reply_err(f"swap to {text!r} refused: {error}")
        else:
            query.reply(query.key_expr, json.dumps(answer))
        finally:
            query.drop()

    # ----------------------------------------------------------------- status
    def status(self) -> Status:
        """The node's status now."""
        # outside the lock, which the periods take: a racing latency only shifts a count by one
        p50, p99 = self.counts.latencies.percentiles()
        with self._lock:
            seq = self.sequences.summary().get(_MEASUREMENTS, {})
            c = self.counts
            counters = {
                "measurements": c.measurements,
                "commands": c.commands,
                "lost": seq.get("missing", 0),
                "gaps": seq.get("gaps", 0),
                "duplicates": seq.get("duplicates", 0),
                "restarts": seq.get("restarts", 0),
                "rejected": c.rejected,
                "saturated": c.saturated,
                "uncovered": c.uncovered,
                "undecodable": c.undecodable,
                "injected_drops": c.injected_drops,
                "swaps": c.swaps,
                "cpu_latency_held": int(self.options.cpu_latency_held),
            }
            label = self.active.label
            period = self.active.params.T_s
        # since ready: the loop's cost, loading and start-up left out
        cpu_s, switches = process_usage()
        counters["cpu_s"] = cpu_s - self._usage_at_ready[0]
        counters["context_switches"] = switches - self._usage_at_ready[1]
        problem, more = self._first_problem, self._more_problems
        self._first_problem, self._more_problems = "", 0
        if more:
            problem += f" (and {more} more problems since the last status)"
        if self._state != "stopped":
            self._state = "degraded" if problem else "ok"
            self._reason = problem
        return Status(
            seq=self._status_seq,
            node=NODE_NAME,
            state=self._state,
            reason=self._reason,
            controller=label,
            period=period,
            latency_p50=p50,
            latency_p99=p99,
            misses=int(counters["lost"]),
            counters=counters,
        )

    def _publish_status(self) -> Status:
        status = self.status()
        self._status_seq += 1
        self._status_pub.put(encode(status))
        return status

    # ----------------------------------------------------------------- lifetime
    def run(self, stop: threading.Event) -> None:
        """Declare everything, serve until ``stop`` is set, then publish a last status."""
        self._command_pub = declare_loop_publisher(
            self.session, drive_key(self.drive, Channel.COMMAND), self.options.express
        )
        self._status_pub = self.session.declare_publisher(drive_key(self.drive, Channel.STATUS))
        key = drive_key(self.drive, Channel.MEASUREMENT)
        worker = None
        if self.options.handler == "channel":
            subscriber = self.session.declare_subscriber(key, zenoh.handlers.FifoChannel(CHANNEL_CAPACITY))
            worker = threading.Thread(target=self._drain, args=(subscriber, stop), daemon=True)
            worker.start()
        else:
            def on_measurement(sample: zenoh.Sample) -> None:
                self.handle(sample.payload.to_bytes())

            subscriber = self.session.declare_subscriber(
                key, loop_callback(on_measurement, self.options.handler)
            )
        queryable = self.session.declare_queryable(swap_key(self.drive), self._on_swap_query)
        token = self.session.liveliness().declare_token(liveliness_key(self.drive, NODE_NAME))
        self._usage_at_ready = process_usage()
        status = self._publish_status()
        self.report(
            f"runtime: ready on drive {self.drive} with {status.controller} "
            f"(handler {self.options.handler}, express {self.options.express}, "
            f"CPU-latency request {'held' if self.options.cpu_latency_held else 'not held'})"
        )
        try:
            while not stop.is_set():
                self._wake.wait(self.options.status_period)
                self._wake.clear()
                self._publish_status()
        finally:
            token.undeclare()
            queryable.undeclare()
            if worker is None:
                subscriber.undeclare()
            # else the worker is blocked in recv(), which holds the subscriber (undeclaring it raises
            # "Already borrowed"): it is a daemon thread, and closing the session ends it
            self._state, self._reason = "stopped", "stopped by signal"
            final = self._publish_status()
            self.report(
                "runtime: stopped " + json.dumps(final.counters) + f" latency p99 {_us(final.latency_p99)} µs"
            )

    def _drain(self, subscriber: zenoh.Subscriber, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                sample = subscriber.recv()
            except Exception:  # the subscriber was undeclared: the node is stopping
                return
            self.handle(sample.payload.to_bytes())


def _us(seconds: float | None) -> str:
    return "n/a" if seconds is None or not math.isfinite(seconds) else f"{seconds * 1e6:.0f}"
