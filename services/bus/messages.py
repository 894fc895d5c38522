"""The bus messages (shared/DESIGN.md, "Bus and logs"), one pydantic model per channel.

Every message carries ``seq`` (a per-publisher counter, so receivers can count losses and
duplicates), ``stamp`` (the sender's wall clock at publication, ns since the Unix epoch) and
``schema_version``. Quantities are SI: s, rad, rad/s, A, Nm.
"""

from __future__ import annotations

import time
from typing import Literal, Self

from pydantic import BaseModel, ConfigDict, Field, NonNegativeInt, model_validator

from services.bus._settings import NAME_PATTERN, SCHEMA_VERSION
from services.bus.keys import Channel


class BusMessage(BaseModel):
    """Fields common to every message on the bus."""

    # NaN and inf travel as the JSON constants NaN/Infinity rather than null: the runtime must see
    # a corrupt measurement as such to reject it (issue 5, "Bad input").
    # The exported schemas describe what is on the wire, where defaults are always written out.
    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        ser_json_inf_nan="constants",
        json_schema_serialization_defaults_required=True,
    )

    schema_version: Literal[SCHEMA_VERSION] = SCHEMA_VERSION
    seq: NonNegativeInt = Field(description="Per-publisher sequence number, +1 per message.")
    stamp: NonNegativeInt = Field(
        default_factory=time.time_ns,
        description="Sender's wall clock at publication (ns since the Unix epoch).",
    )


class Measurement(BusMessage):
    """What the PMSM drive reports once per speed-loop period T_s."""

    t: float = Field(description="Drive time (s).")
    theta_e: float = Field(description="Electrical rotor angle from the encoder (rad).")
    omega_m: float = Field(description="Measured mechanical speed, the FOAW estimate (rad/s).")
    i_dq: tuple[float, float] = Field(description="Measured d-q currents [i_d, i_q] (A).")


class Command(BusMessage):
    """The runtime's answer to one measurement."""

    t: float = Field(description="Drive time of the measurement answered (s).")
    measurement_seq: NonNegativeInt = Field(description="`seq` of the measurement answered.")
    i_q_ref: float = Field(description="q-axis current reference (A).")
    omega_ref: float = Field(
        description="Speed reference the law tracked (rad/s): with it, replay can re-run a controller."
    )
    controller: str = Field(description="Controller that computed it, as NAME@VERSION.")
    saturated: bool = Field(
        default=False, description="σ lay outside the partition; the nearest feasible law was applied."
    )
    safe: bool = Field(default=False, description="A safe command (i_q_ref = 0) sent instead of the law.")


class Status(BusMessage):
    """Health of one node, published periodically and whenever its state changes."""

    node: str = Field(pattern=NAME_PATTERN, description="Publishing node: runtime, emulator, logger, ...")
    state: Literal["starting", "ok", "degraded", "safe", "stopped"]
    reason: str = Field(default="", description="Why the node is in this state, for a person.")
    controller: str | None = Field(default=None, description="Controller in use, as NAME@VERSION.")
    period: float | None = Field(default=None, description="Control period T_s (s).")
    latency_p50: float | None = Field(default=None, description="Median measurement-to-command latency (s).")
    latency_p99: float | None = Field(default=None, description="99th percentile of that latency (s).")
    misses: NonNegativeInt = Field(default=0, description="Deadline misses since start.")
    counters: dict[str, float] = Field(
        default_factory=dict, description="Further named counters (lost, duplicated, gaps, ...)."
    )


class Truth(BusMessage):
    """The PMSM emulator's internal signals, one array entry per internal step, once per control period."""

    t: list[float] = Field(description="Drive time (s).")
    theta_e: list[float] = Field(description="Electrical rotor angle (rad).")
    omega_m: list[float] = Field(description="True mechanical speed (rad/s).")
    tau_m: list[float] = Field(description="Generated torque, ripple included (Nm).")
    i_abc: list[tuple[float, float, float]] = Field(description="True phase currents [i_a, i_b, i_c] (A).")
    i_dq: list[tuple[float, float]] = Field(description="True d-q currents [i_d, i_q] (A).")

    @model_validator(mode="after")
    def _same_length(self) -> Self:
        lengths = {len(self.t), len(self.theta_e), len(self.omega_m), len(self.tau_m), len(self.i_abc),
                   len(self.i_dq)}
        if len(lengths) != 1:
            raise ValueError(f"truth arrays differ in length: {sorted(lengths)}")
        return self


#: The model carried by each channel.
MESSAGE_TYPES: dict[Channel, type[BusMessage]] = {
    Channel.MEASUREMENT: Measurement,
    Channel.COMMAND: Command,
    Channel.STATUS: Status,
    Channel.TRUTH: Truth,
}
