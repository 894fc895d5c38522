"""The plant-emulator node: the PMSM drive of services.plants behind the bus.

Each control period k it publishes the measurement of the drive at t_k, obtains the command for it,
advances the drive one period with it (services.plants.PMSMDrive.step) and publishes the truth batch
of that period: in realtime at once, since the period then waits for its tick; in lockstep right
after the next measurement, so that encoding it overlaps the runtime's work instead of delaying the
loop. The ordering is services.control.simulation.run_scenario's, so a lockstep session reproduces
an offline run of the same controller.

- **lockstep**: the period waits for the command answering measurement k (up to a timeout), so the
  run is deterministic and goes as fast as the loop allows. With a callback handler the period runs
  in the command's callback itself: apply the command, step the drive, publish measurement k+1 and
  the truth of period k, with no hand-off to another thread (each costs a thread wake-up, tens of µs).
  The main thread only watches the clock: a period whose command does not come within the timeout
  (or at once when the runtime's token goes) it runs itself without one. A lock lets one of the two
  threads at a time touch the drive and the counters;
- **realtime**: periods start on a wall-clock grid of T_s; the command must arrive within one period
  of the measurement, or the period is a deadline miss and the previous command is held. A period the
  emulator itself starts late (its physics or the OS) is an overrun, counted apart.

Safety: after SAFE_AFTER_PERIODS periods without a command, or as soon as the runtime's liveliness
token goes, the drive is driven with i_q_ref = 0 and the status says why; the first command to
arrive afterwards (from a runtime whose token is back) resumes the loop.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from services.bus import (
    Channel,
    Command,
    DecodeError,
    Measurement,
    Status,
    Truth,
    declare_loop_publisher,
    decode,
    drive_key,
    encode,
    liveliness_key,
    loop_callback,
)
from services.control.base import SpeedSample
from services.emulator._settings import (
    CHANNEL_CAPACITY,
    CLOCK_POLL_S,
    LOCKSTEP_COMMAND_TIMEOUT_S,
    NODE_NAME,
    OVERRUN_FRACTION,
    POLL_SLEEP_S,
    SAFE_AFTER_PERIODS,
    SPIN_BEFORE_TICK_S,
    SPIN_WAIT_S,
    START_SETTLE_S,
    START_TIMEOUT_S,
    STATUS_EVERY_PERIODS,
)
from services.plants import PMSMDrive, TruthBatch
from services.runtime.process import LatencyHistogram, process_usage

#: Why a lockstep emulator gives up at start.
NO_RUNTIME = "no runtime came within the start timeout"
#: Put into the command queue when the runtime's token goes, to cut a lockstep wait short.
_TOKEN_GONE = object()


@dataclass
class EmulatorOptions:
    """How the emulator runs."""

    mode: str = "lockstep"  # or "realtime"
    duration: float | None = None  # simulated seconds; None: until stopped
    safe_after: int = SAFE_AFTER_PERIODS
    command_timeout: float = LOCKSTEP_COMMAND_TIMEOUT_S
    start_timeout: float = START_TIMEOUT_S
    express: bool = False
    busy_wait: bool = False
    # how commands are received: "callback" (on zenoh-python's callback thread), "direct" (a callback on
    # Zenoh's receiving thread, one thread hand-off less) or "channel" (FIFO, polled)
    handler: str = "callback"
    truth: bool = True
    status_every: int = STATUS_EVERY_PERIODS
    cpu_latency_held: bool = False  # whether the process holds a CPU-latency request (its status says)


def truth_message(seq: int, batch: TruthBatch) -> Truth:
    """The bus message of one period's truth batch."""
    # nested lists validate as the tuples of the model; building the tuples here would cost a pass more
    return Truth(
        seq=seq,
        t=batch.t.tolist(),
        theta_e=batch.theta_e.tolist(),
        omega_m=batch.omega_m.tolist(),
        tau_m=batch.tau_m.tolist(),
        i_abc=batch.i_abc.tolist(),
        i_dq=batch.i_dq.tolist(),
    )


class EmulatorNode:
    """One emulated drive on the bus; :meth:`run` until the duration is over or ``stop`` is set."""

    def __init__(
        self,
        session: zenoh.Session,
        drive_id: str,
        drive: PMSMDrive,
        options: EmulatorOptions,
        report: Callable[[str], None] = print,
    ) -> None:
        self.session = session
        self.drive_id = drive_id
        self.drive = drive
        self.options = options
        self.report = report
        self._commands: queue.SimpleQueue = queue.SimpleQueue()
        self._runtime_alive = threading.Event()
        # lockstep in the command callback (module docstring): the lock guards the drive and the
        # counters; the main thread waits on _wake for a timeout or the runtime's token going
        self._in_callback = options.mode == "lockstep" and options.handler != "channel"
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._accepting = False  # a measurement is out and its period not yet run
        self._periods: int | None = None  # periods of the run, None: until stopped
        self._held = 0.0
        self._status_seq = 0
        self._loop_started = 0.0
        self._usage_at_start = (0.0, 0)  # process_usage() when the loop started
        self._wait_ns = self._physics_ns = 0
        self.state = "starting"
        self.reason = ""
        self.period = 0
        self.last_command_period = -1
        self.safe_since = -1  # period the current safe state began, −1 when not safe
        self.consecutive_misses = 0
        self._published_at = 0  # perf_counter_ns of the current measurement's publication
        self.latencies = LatencyHistogram()
        self.counts = {
            "commands": 0,
            "misses": 0,
            "late": 0,
            "duplicates": 0,
            "safe_commands": 0,
            "saturated_commands": 0,
            "safe_entries": 0,
            "safe_periods": 0,
            "overruns": 0,
            "undecodable": 0,
        }

    # ----------------------------------------------------------------- bus callbacks
    def _on_command(self, sample: zenoh.Sample) -> None:
        received = time.perf_counter_ns()
        try:
            command = decode(sample.payload.to_bytes(), Command)
        except DecodeError:
            self.counts["undecodable"] += 1
            return
        if not self._in_callback:
            self._commands.put((received, command))
            return
        with self._lock:
            if self._accepting and self._answers(self.period, received, command):
                self._lockstep_period(command)

    def _on_token(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._runtime_alive.set()
        else:
            self._runtime_alive.clear()
            if self._in_callback:
                self._wake.set()
            else:
                self._commands.put(_TOKEN_GONE)

    # ----------------------------------------------------------------- one period
    def _await_command(self, k: int, deadline: float) -> Command | None:
        """The command answering measurement k, if it arrives before ``deadline`` (perf_counter s)."""
        if self.options.handler == "channel":
            return self._poll_channel(k, deadline)
        while True:
            remaining = deadline - time.perf_counter()
            try:
                item = self._commands.get(timeout=remaining) if remaining > 0 else self._commands.get_nowait()
            except queue.Empty:
                return None
            if item is _TOKEN_GONE:
                if not self._runtime_alive.is_set():
                    return None
                continue
            received, command = item
            if self._answers(k, received, command):
                return command

    def _poll_channel(self, k: int, deadline: float) -> Command | None:
        """Like :meth:`_await_command`, reading the subscriber's FIFO channel.

        The samples queue up in Zenoh's own threads, without Python's GIL; this thread spins on the
        channel for up to SPIN_WAIT_S (the usual round trip), then polls it between short sleeps
        (or spins to the deadline with busy-wait), so it neither waits for a GIL hand-over nor burns
        a core through a long lockstep timeout.
        """
        try_recv = self._command_sub.try_recv
        spin_until = deadline if self.options.busy_wait else time.perf_counter() + SPIN_WAIT_S
        while True:
            sample = try_recv()
            if sample is None:
                now = time.perf_counter()
                if now >= deadline or not self._runtime_alive.is_set():
                    return None
                if now > spin_until:
                    time.sleep(POLL_SLEEP_S)
                continue
            received = time.perf_counter_ns()
            try:
                command = decode(sample.payload.to_bytes(), Command)
            except DecodeError:
                self.counts["undecodable"] += 1
                continue
            if self._answers(k, received, command):
                return command

    def _answers(self, k: int, received: int, command: Command) -> bool:
        """Whether ``command`` answers measurement k; counts the ones that do not."""
        if command.measurement_seq == k:
            self.latencies.add(received - self._published_at)
            return True
        if command.measurement_seq < k:
            self.counts["late"] += 1  # answered a period that is over: ignored, as the spec says
        else:
            self.counts["duplicates"] += 1  # cannot answer a measurement not yet sent: not ours
        return False

    def _publish_measurement(self, k: int, sample: SpeedSample) -> None:
        """Publish measurement k of ``sample``; the round trip is timed from here."""
        data = encode(
            Measurement(
                seq=k,
                t=sample.t,
                theta_e=sample.theta_e,
                omega_m=sample.omega_m,
                i_dq=(sample.i_d, sample.i_q),
            )
        )
        self._published_at = time.perf_counter_ns()
        self._measurement_pub.put(data)

    def _lockstep_period(self, command: Command | None) -> None:
        """Run the awaited period k with ``command`` (None: none came), then publish what follows it.

        Measurement k+1 goes out before the truth of period k, whose encoding then overlaps the
        runtime's work. The caller holds the lock.
        """
        started = time.perf_counter_ns()
        self._held = self._choose_command(command, self._held)
        sample, batch = self.drive.step(self._held)
        done = time.perf_counter_ns()
        self._wait_ns += started - self._published_at
        self._physics_ns += done - started
        k = self.period + 1
        self.period = k
        if k == self._periods:
            self._accepting = False
            self._wake.set()
        else:
            self._publish_measurement(k, sample)
        if self.options.truth:
            self._truth_pub.put(encode(truth_message(k - 1, batch)))
        if k % self.options.status_every == 0:
            self._publish_status()

    def _run_lockstep_in_callback(self, stop: threading.Event) -> None:
        """Publish measurement 0, then keep the clock while the command callbacks run the periods."""
        command_timeout, T_s = self.options.command_timeout, self.drive.T_s
        if self._periods == 0:
            return
        with self._lock:
            self._publish_measurement(0, self.drive.sample)
            self._accepting = True
        while not stop.is_set():
            # cleared before the state is read, so a token lost from here on still wakes the wait
            self._wake.clear()
            with self._lock:
                if not self._accepting:
                    return
                # without a runtime the drive moves at about its own pace (safe state) until one is back
                timeout = command_timeout if self._runtime_alive.is_set() else T_s
                remaining = self._published_at * 1e-9 + timeout - time.perf_counter()
                if remaining <= 0:
                    self._lockstep_period(None)
                    continue
            self._wake.wait(min(remaining, CLOCK_POLL_S))
        with self._lock:
            self._accepting = False

    def _enter_safe(self, reason: str) -> None:
        if self.state != "safe":
            self.state, self.reason = "safe", reason
            self.safe_since = self.period
            self.counts["safe_entries"] += 1
            self.report(f"emulator: SAFE at period {self.period}: {reason}")
            self._publish_status()

    def _resume(self) -> None:
        self.state, self.reason = "ok", "runtime commands arriving"
        self.safe_since = -1
        self.report(f"emulator: resumed at period {self.period}")
        self._publish_status()

    def _choose_command(self, command: Command | None, held: float) -> float:
        """i_q_ref for this period, with the safety rules of the module docstring."""
        if command is not None:
            self.counts["commands"] += 1
            self.counts["safe_commands"] += int(command.safe)
            self.counts["saturated_commands"] += int(command.saturated)
            self.last_command_period = self.period
            self.consecutive_misses = 0
            if self.state != "ok" and self._runtime_alive.is_set():
                self._resume()
        else:
            self.counts["misses"] += 1
            self.consecutive_misses += 1
            if self.consecutive_misses >= self.options.safe_after:
                self._enter_safe(f"no command for {self.consecutive_misses} periods")
        if not self._runtime_alive.is_set():
            self._enter_safe("runtime liveliness token gone")
        if self.state == "safe":
            self.counts["safe_periods"] += 1
            return 0.0
        return command.i_q_ref if command is not None else held

    # ----------------------------------------------------------------- status
    def status(self) -> Status:
        p50, p99 = self.latencies.percentiles()
        counters = {
            **{k: float(v) for k, v in self.counts.items()},
            "period": float(self.period),
            "last_command_period": float(self.last_command_period),
            "safe_since_period": float(self.safe_since),
            "consecutive_misses": float(self.consecutive_misses),
            "sim_time": float(self.drive.sample.t),
            # wall-clock time of the loop so far: periods / wall_s is the loop's rate
            "wall_s": time.perf_counter() - self._loop_started if self._loop_started else 0.0,
            "wait_s": self._wait_ns * 1e-9,
            "physics_s": self._physics_ns * 1e-9,
            "cpu_latency_held": float(self.options.cpu_latency_held),
        }
        if self._loop_started:
            cpu_s, switches = process_usage()
            counters["cpu_s"] = cpu_s - self._usage_at_start[0]
            counters["context_switches"] = float(switches - self._usage_at_start[1])
        return Status(
            seq=self._status_seq,
            node=NODE_NAME,
            state=self.state,
            reason=self.reason,
            period=self.drive.T_s,
            latency_p50=p50,
            latency_p99=p99,
            misses=self.counts["misses"],
            counters=counters,
        )

    def _publish_status(self) -> Status:
        status = self.status()
        self._status_seq += 1
        self._status_pub.put(encode(status))
        return status

    # ----------------------------------------------------------------- lifetime
    def _declare(self) -> None:
        o = self.options
        self._measurement_pub = declare_loop_publisher(
            self.session, drive_key(self.drive_id, Channel.MEASUREMENT), o.express
        )
        self._truth_pub = self.session.declare_publisher(
            drive_key(self.drive_id, Channel.TRUTH), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._status_pub = self.session.declare_publisher(drive_key(self.drive_id, Channel.STATUS))
        if o.handler == "channel":
            handler = zenoh.handlers.FifoChannel(CHANNEL_CAPACITY)
        else:
            handler = loop_callback(self._on_command, o.handler)
        self._command_sub = self.session.declare_subscriber(
            drive_key(self.drive_id, Channel.COMMAND), handler
        )
        self._token_sub = self.session.liveliness().declare_subscriber(
            liveliness_key(self.drive_id, "runtime"), self._on_token, history=True
        )

    def _wait_for_runtime(self, stop: threading.Event) -> bool:
        deadline = time.monotonic() + self.options.start_timeout
        while not self._runtime_alive.wait(0.05):
            if stop.is_set() or time.monotonic() > deadline:
                return False
        # the token came; give the other peers' subscriptions (the logger's) time to arrive too
        time.sleep(START_SETTLE_S)
        return True

    def run(self, stop: threading.Event) -> dict:
        """Run the loop; returns the final counters (also published as the last status)."""
        self._declare()
        o = self.options
        T_s = self.drive.T_s
        n = None if o.duration is None else int(round(o.duration / T_s))
        self._publish_status()
        if not self._wait_for_runtime(stop):
            self.state, self.reason = "safe", "no runtime liveliness token at start"
            self._publish_status()
            if o.mode == "lockstep":
                return self._finish(NO_RUNTIME)
        else:
            self.state, self.reason = "ok", ""
        self.report(
            f"emulator: running drive {self.drive_id} in {o.mode} mode"
            + (f" for {n} periods" if n is not None else "")
            + f", CPU-latency request {'held' if o.cpu_latency_held else 'not held'}"
        )
        self._usage_at_start = process_usage()
        started = self._loop_started = time.perf_counter()
        if self._in_callback:
            self._periods = n
            self._run_lockstep_in_callback(stop)
            elapsed = time.perf_counter() - started
            # no callback runs a period any more (_accepting is off), and _finish must not hold the
            # lock: undeclaring the subscriber waits for a callback that may be waiting for it
            reason = "duration reached" if n is not None and self.period >= n else "stopped by signal"
            return self._finish(reason, elapsed)
        tick = started
        sample = self.drive.sample
        held = 0.0
        truth_pub = self._truth_pub.put
        await_command, step = self._await_command, self.drive.step
        realtime = o.mode == "realtime"
        truth = None  # the last period's batch, published once the next measurement is out
        k = 0
        while (n is None or k < n) and not stop.is_set():
            self.period = k
            if realtime:
                tick = self._pace(tick, T_s)
            self._publish_measurement(k, sample)
            published = self._published_at
            if truth is not None:
                # lockstep: while the runtime computes, off the loop's critical path
                truth_pub(encode(truth_message(k - 1, truth)))
                truth = None
            if realtime or not self._runtime_alive.is_set():
                # realtime: one period; lockstep without a runtime: keep the drive moving at about
                # its own pace (safe state) until a runtime comes back
                deadline = published * 1e-9 + T_s
            else:
                deadline = published * 1e-9 + o.command_timeout
            command = await_command(k, deadline)
            waited = time.perf_counter_ns()
            held = self._choose_command(command, held)
            sample, batch = step(held)
            if o.truth and realtime:
                # the period waits for its tick now: nothing waits for the truth
                truth_pub(encode(truth_message(k, batch)))
            elif o.truth:
                truth = batch
            # where the wall clock goes: waiting for the loop (bus + runtime, the truth of the last
            # period included) or simulating the drive
            self._wait_ns += waited - published
            self._physics_ns += time.perf_counter_ns() - waited
            k += 1
            if k % o.status_every == 0:
                self._publish_status()
        if truth is not None:
            truth_pub(encode(truth_message(k - 1, truth)))
        self.period = k
        elapsed = time.perf_counter() - started
        return self._finish("duration reached" if n is not None and k >= n else "stopped by signal", elapsed)

    def _pace(self, tick: float, T_s: float) -> float:
        """Wait for the next tick of the wall-clock grid; returns the tick of this period."""
        now = time.perf_counter()
        if now - tick > OVERRUN_FRACTION * T_s:
            self.counts["overruns"] += 1
            return now + T_s  # re-anchor: this period starts now, the next one T_s later
        if not self.options.busy_wait and tick - now > SPIN_BEFORE_TICK_S:
            time.sleep(tick - now - SPIN_BEFORE_TICK_S)
        while time.perf_counter() < tick:
            pass
        return tick + T_s

    def _finish(self, why: str, elapsed: float = 0.0) -> dict:
        self.state, self.reason = "stopped", why
        final = self._publish_status()
        summary = {
            "reason": why,
            **final.counters,
            "latency_p50": final.latency_p50,
            "latency_p99": final.latency_p99,
            "wall_s": elapsed,
            "periods_per_s": self.period / elapsed if elapsed > 0 else None,
        }
        self._token_sub.undeclare()
        self._command_sub.undeclare()
        self.report("emulator: done " + json.dumps(summary))
        return summary
