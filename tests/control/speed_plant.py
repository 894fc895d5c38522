"""A minimal speed plant for the controller tests: paper A's mechanics (2) with a torque ripple.

J ω̇ = K_t i_q − F ω − T_L + Σ_n k_n^s sin(nθ_e) + k_n^c cos(nθ_e),   θ̇_e = p ω,

with an ideal current loop (i_q = i_q_ref held over T_s, and reported as the measured i_q) and exact
speed measurement. An observer on this plant takes the end-of-period sample as the period's current
(w = 0 of services.control.pdob (24')). Integrated by RK4
at T_s / SUBSTEPS, or, with ``euler=True``, stepped exactly by the forward-Euler model (24)
x(k+1) = A x(k) + B u(k) + T_s φ(k)ᵀρ that the PDOB is derived for.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from services.control.base import SpeedSample
from services.control.params import PAPER_A, PaperAParameters

SUBSTEPS = 20
#: Paper A's parameters with the ideal current loop of this plant: no delay, infinite bandwidth, so the
#: observers' carried-current weight w of (24') is 0.
IDEAL_LOOP = dataclasses.replace(PAPER_A, T_s_current=0.0, current_bandwidth_hz=math.inf)


@dataclass
class SpeedPlant:
    params: PaperAParameters = PAPER_A
    load: float = 0.0
    #: electrical order n -> (k_n^s, k_n^c) in Nm
    ripple: dict[int, tuple[float, float]] = field(default_factory=dict)
    euler: bool = False
    omega: float = 0.0
    theta_e: float = 0.0
    t: float = 0.0
    i_q: float = 0.0

    def disturbance_torque(self, theta_e: float) -> float:
        return -self.load + sum(ks * np.sin(n * theta_e) + kc * np.cos(n * theta_e)
                                for n, (ks, kc) in self.ripple.items())

    def _rates(self, omega: float, theta_e: float, i_q: float) -> tuple[float, float]:
        p = self.params
        return (p.K_t * i_q - p.F * omega + self.disturbance_torque(theta_e)) / p.J, p.p * omega

    def sample(self) -> SpeedSample:
        return SpeedSample(t=self.t, theta_e=self.theta_e, omega_m=self.omega, i_d=0.0, i_q=self.i_q)

    def step(self, i_q: float) -> SpeedSample:
        p = self.params
        if self.euler:
            d = self.disturbance_torque(self.theta_e) / p.J
            self.omega, self.theta_e = (
                p.A * self.omega + p.B * i_q + p.T_s * d,
                self.theta_e + p.T_s * p.p * self.omega,
            )
        else:
            h = p.T_s / SUBSTEPS
            w, th = self.omega, self.theta_e
            for _ in range(SUBSTEPS):
                k1 = self._rates(w, th, i_q)
                k2 = self._rates(w + h / 2 * k1[0], th + h / 2 * k1[1], i_q)
                k3 = self._rates(w + h / 2 * k2[0], th + h / 2 * k2[1], i_q)
                k4 = self._rates(w + h * k3[0], th + h * k3[1], i_q)
                w += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
                th += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            self.omega, self.theta_e = w, th
        self.t += p.T_s
        self.i_q = i_q
        return self.sample()


def run(controller, plant: SpeedPlant, omega_ref: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Close the loop for n periods; returns the speed after each period and the commands."""
    controller.reset()
    sample = plant.sample()
    omega, command = np.empty(n), np.empty(n)
    for k in range(n):
        command[k] = controller.update(sample, omega_ref)
        sample = plant.step(command[k])
        omega[k] = sample.omega_m
    return omega, command
