"""Slowly varying disturbances: the EKF's GNSS position error and wind gusts (first-order Gauss-Markov).

Why not white noise: a real GNSS/EKF position error drifts. Consecutive positions agree to
centimetres while the error itself wanders by a metre or two over tens of seconds (multipath,
satellite geometry, the EKF's filtering). White noise per sample (the simulator's old model) made
neighbouring reports disagree by metres, which no real autopilot does. A first-order Gauss-Markov
process ``x' = -x / tau + w`` has exactly this shape: stationary standard deviation ``sigma``,
correlation time ``tau``. Gusts are the same process, faster, on top of the mean wind.

>>> import random
>>> drift = GaussMarkov(sigma=1.0, tau_s=30.0, rng=random.Random(1))
>>> a = drift.step(0.1); b = drift.step(0.1)
>>> abs(a - b) < 0.2      # consecutive samples agree closely ...
True
>>> GaussMarkov(sigma=0.0, tau_s=30.0, rng=random.Random(1)).step(0.1)   # ... and no noise is no noise
0.0
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

__all__ = [
    "BOB_SIGMA_M_S",
    "BOB_TAU_S",
    "GNSS_TAU_S",
    "GUST_FRACTION",
    "GUST_TAU_S",
    "VERTICAL_FRACTION",
    "GaussMarkov",
    "GnssDrift",
    "Gusts",
]

GNSS_TAU_S = 60.0  # correlation time of the EKF's horizontal position error (simulated seconds)
VERTICAL_FRACTION = 0.4  # height error relative to the horizontal one (PX4 SITL: +-1.2 m at captures)
GUST_TAU_S = 4.0  # gust correlation time
GUST_FRACTION = 0.3  # gust standard deviation relative to the mean wind speed
# PX4 SITL's SIH vehicle does not hold its height still while it flies a survey: on the box survey its
# estimated height was 0.23 m (median) and up to 0.7 m off the setpoint at the wall photos, moving at up
# to 0.36 m/s (tlog, LOCAL_POSITION_NED vs POSITION_TARGET_LOCAL_NED). Modelled as a vertical velocity
# disturbance the height loop (1.2/s) works against: sd 0.45 m/s over 2 s gives a ~0.3 m height error.
BOB_SIGMA_M_S = 0.45
BOB_TAU_S = 2.0


@dataclass
class GaussMarkov:
    """One scalar first-order Gauss-Markov process, started in its stationary distribution."""

    sigma: float
    tau_s: float
    rng: random.Random
    value: float = field(default=0.0)

    def __post_init__(self) -> None:
        self.value = self.rng.gauss(0.0, self.sigma) if self.sigma > 0 else 0.0

    def step(self, dt_s: float) -> float:
        """Advance ``dt_s`` and return the new value (exact discretisation, any step size)."""
        if self.sigma <= 0:
            return 0.0
        decay = math.exp(-dt_s / self.tau_s)
        self.value = self.value * decay + self.sigma * math.sqrt(1.0 - decay * decay) * self.rng.gauss(0, 1)
        return self.value


class GnssDrift:
    """The estimator's position error (north, east, up), metres; ``sigma_m`` is the horizontal RMS."""

    def __init__(self, sigma_m: float, rng: random.Random) -> None:
        per_axis = sigma_m / math.sqrt(2.0)
        self.north = GaussMarkov(per_axis, GNSS_TAU_S, rng)
        self.east = GaussMarkov(per_axis, GNSS_TAU_S, rng)
        self.up = GaussMarkov(sigma_m * VERTICAL_FRACTION, GNSS_TAU_S, rng)

    def step(self, dt_s: float) -> tuple[float, float, float]:
        """Advance and return the error (north, east, up)."""
        return self.north.step(dt_s), self.east.step(dt_s), self.up.step(dt_s)

    @property
    def value(self) -> tuple[float, float, float]:
        """The error now."""
        return self.north.value, self.east.value, self.up.value


class Gusts:
    """Wind gusts (north, east, m/s) around a mean wind; none without wind."""

    def __init__(self, mean_ne: tuple[float, float], rng: random.Random) -> None:
        sigma = GUST_FRACTION * math.hypot(*mean_ne)
        self.north = GaussMarkov(sigma, GUST_TAU_S, rng)
        self.east = GaussMarkov(sigma, GUST_TAU_S, rng)

    def step(self, dt_s: float) -> tuple[float, float]:
        """Advance and return the gust (north, east)."""
        return self.north.step(dt_s), self.east.step(dt_s)
