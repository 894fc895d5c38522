"""Every constant of the plant-emulator node in one place."""

from __future__ import annotations

#: Node name in status messages.
NODE_NAME = "emulator"
#: Periods without a command after which the drive goes to its safe state (i_q_ref = 0).
SAFE_AFTER_PERIODS = 2
#: Lockstep: how long (wall clock, s) the emulator waits for the command of a period before it counts
#: the period as missed. Long enough for a loaded machine, short enough that a dead runtime is noticed
#: within SAFE_AFTER_PERIODS of these.
LOCKSTEP_COMMAND_TIMEOUT_S = 5.0
#: Lockstep in the command callback: the main thread looks at the clock at least this often (s), for a
#: command timeout or a stop signal; the runtime's token going wakes it at once.
CLOCK_POLL_S = 0.05
#: At start, how long the emulator waits for the runtime's liveliness token (s).
START_TIMEOUT_S = 60.0
#: After the runtime's token is seen, time for the subscriptions of the other peers (the logger) to
#: reach this one before the first measurement is published (s).
START_SETTLE_S = 0.3
#: Status every this many periods (and at once on every change of state).
STATUS_EVERY_PERIODS = 500
#: Realtime: a period that starts later than this fraction of T_s after its tick is an overrun; the
#: schedule is then re-anchored at the present instead of trying to catch up.
OVERRUN_FRACTION = 0.5
#: Realtime with sleeping: wake up this long before the tick and spin the rest (s), since a sleep
#: overshoots by tens of µs.
SPIN_BEFORE_TICK_S = 100e-6
#: Commands are read from a FIFO channel of this many samples (the "channel" handler).
CHANNEL_CAPACITY = 256
#: After publishing a measurement, spin on the command channel this long (s) — a round trip takes a
#: few hundred µs — before polling it between sleeps of POLL_SLEEP_S.
SPIN_WAIT_S = 2e-3
POLL_SLEEP_S = 1e-4
