"""The estimator's error: what PX4's EKF2 reports is the truth plus this (north, east, up; metres).

Two parts, added:

* the GNSS drift of ``--gps-noise-m`` (:class:`simulator.disturbances.GnssDrift`): a real receiver's
  slowly wandering error, metres over minutes (realistic conditions; SIH has none);
* with ``sih=True`` what PX4 SITL's SIH estimate shows. SIH's simulated GPS (``SensorGpsSim.cpp``) adds
  white noise of 0.2 m horizontally and 0.5 m vertically at 8 Hz; EKF2 smooths it: at rest the
  reported local position jitters by 0.03-0.06 m per axis with a ~1.4 s correlation time (recorded
  ``run1_pre``: sd 0.034 / 0.058 m). Vertically the estimate wanders much more slowly and further:
  against SIH's range finder over its flat ground the estimated height was off by -1.0..+1.8 m, sd
  0.63 m, +1.0..+1.6 m for the whole of one flight (box survey on PX4 SITL, 2026-12-23): PX4's
  vertical photo errors of 1.3-1.7 m (``relative_alt`` is the range finder's height) came from there.

Each part is a first-order Gauss-Markov process (the exact discretisation of a low-passed white
noise), so the vehicle, which flies its estimate as PX4 flies EKF2's, moves smoothly.
"""

from __future__ import annotations

import math
import random

from simulator.disturbances import GaussMarkov, GnssDrift

__all__ = ["SIH_H_SIGMA_M", "SIH_H_TAU_S", "SIH_V_SIGMA_M", "SIH_V_TAU_S", "Estimator"]

SIH_H_SIGMA_M = 0.05  # per axis, EKF2-smoothed SIH GPS noise at rest (run1_pre: 0.034 / 0.058 m)
SIH_H_TAU_S = 1.4  # its correlation time (run1_pre: 1.41 s)
SIH_V_SIGMA_M = 0.75  # estimated minus range-finder height on the box survey: mean 0.38, sd 0.63, RMS 0.74 m
SIH_V_TAU_S = 120.0  # it stayed +1.0..+1.6 m through a 4-minute flight


class Estimator:
    """The estimator's error now (``value``) and its evolution (``step``)."""

    def __init__(self, gps_noise_m: float, rng: random.Random, *, sih: bool = False) -> None:
        self.gnss = GnssDrift(gps_noise_m, rng)
        self.sih = sih
        h_sigma, v_sigma = (SIH_H_SIGMA_M, SIH_V_SIGMA_M) if sih else (0.0, 0.0)
        self.ekf_north = GaussMarkov(h_sigma, SIH_H_TAU_S, rng)
        self.ekf_east = GaussMarkov(h_sigma, SIH_H_TAU_S, rng)
        self.ekf_up = GaussMarkov(v_sigma, SIH_V_TAU_S, rng)

    def step(self, dt_s: float) -> tuple[float, float, float]:
        """Advance ``dt_s`` simulated seconds; the error (north, east, up)."""
        self.gnss.step(dt_s)
        self.ekf_north.step(dt_s)
        self.ekf_east.step(dt_s)
        self.ekf_up.step(dt_s)
        return self.value

    @property
    def value(self) -> tuple[float, float, float]:
        """The error now (north, east, up)."""
        n, e, u = self.gnss.value
        return n + self.ekf_north.value, e + self.ekf_east.value, u + self.ekf_up.value

    @property
    def horizontal_sigma_m(self) -> float:
        """The stationary horizontal RMS of the whole error (for docs and tests)."""
        return math.hypot(
            self.gnss.north.sigma, self.gnss.east.sigma, self.ekf_north.sigma, self.ekf_east.sigma
        )
