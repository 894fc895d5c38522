"""The interface every speed controller of paper A implements."""

from __future__ import annotations

from typing import NamedTuple, Protocol


class SpeedSample(NamedTuple):
    """What the drive reports once per speed-loop period T_s (the `measurement` bus message).

    A NamedTuple: the drive makes one every period, five times faster than a frozen dataclass.

    Attributes
    ----------
    t: time (s).
    theta_e: electrical rotor angle from the encoder (rad).
    omega_m: measured mechanical speed, the FOAW estimate (rad/s).
    i_d, i_q: measured d-q currents (A).
    """

    t: float
    theta_e: float
    omega_m: float
    i_d: float
    i_q: float


class SpeedController(Protocol):
    """A speed-loop controller run every T_s seconds; it returns the q-axis current reference."""

    T_s: float

    def reset(self) -> None:
        """Return to the initial state (observer states, integrators, previous inputs)."""

    def update(self, sample: SpeedSample, omega_ref: float) -> float:
        """One period: consume the measurement and the speed reference (rad/s), return i_q_ref (A)."""
