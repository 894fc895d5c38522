"""Every constant of the runtime node in one place."""

from __future__ import annotations

import math

#: Node name: in status messages and in the liveliness key ``empc/drives/<drive>/alive/runtime``.
NODE_NAME = "runtime"
#: Default speed reference of paper A's scenario (rpm); the step is applied at t = 0.
DEFAULT_SPEED_RPM = 2000.0
#: How often the node publishes its status when nothing changes (s of wall clock).
STATUS_PERIOD_S = 0.25
#: Latency histograms (services.runtime.process.LatencyHistogram, both nodes): 2 µs bins up to 20 ms,
#: and the quantiles the statuses report (p50, p99). Reading the percentiles costs ~35 µs with 10⁴
#: bins and ~300 µs with 5·10⁴, a pause a status must not put into the loop.
LATENCY_BIN_NS = 2000
LATENCY_BINS = 10_000
LATENCY_QUANTILES = (0.5, 0.99)
#: Linux PM QoS: while a loop node runs it asks that no CPU take longer than this (µs) to wake up,
#: through the device below (what cyclictest does). 0 keeps idle CPUs polling instead of halting: on
#: a VM whose cpuidle driver is haltpoll, each Zenoh hop otherwise pays a VM exit and re-entry
#: (README, "The loop over Zenoh").
CPU_LATENCY_TARGET_US = 0
CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
#: How long the main thread sleeps between status checks (s).
TICK_S = 0.05

#: A measurement is rejected (safe command, status "degraded") when a speed exceeds this multiple of
#: the law's speed range, a current this multiple of the current limit, or the angle leaves
#: [−THETA_LIMIT, THETA_LIMIT]: such values are sensor faults, not operating points.
SPEED_LIMIT_FACTOR = 1.5
CURRENT_LIMIT_FACTOR = 3.0
THETA_LIMIT = 4.0 * math.pi
#: The index of x (the measured speed) in σ, paper A (40), whose box range sets the speed limit.
SIGMA_X_INDEX = 2

#: Suffix of the queryable that swaps the controller: ``empc/drives/<drive>/runtime/swap``.
SWAP_SUFFIX = "runtime/swap"
#: Longest time a hot-swap request may take, loading and verifying included (s).
SWAP_TIMEOUT_S = 60.0
#: Timeout of an artefact fetched over HTTP or Zenoh (s).
FETCH_TIMEOUT_S = 30.0
#: Longest time the node waits for its session to start before giving up (s).
START_TIMEOUT_S = 30.0
