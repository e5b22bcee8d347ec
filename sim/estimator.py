"""LPS-like state estimate: the true state plus seeded Gaussian noise and a slowly wandering bias.

Position error = white noise (σ = `noise` m per axis) + a bias following an Ornstein–Uhlenbeck walk (stationary
σ = `noise` / 2, correlation time 5 s); velocity error is white with σ = `noise` m/s. `noise = 0` gives the exact
state. The default σ = 2.2 cm makes a hovering drone's logged estimate deviate from its 10 s centre by AVG ≈
3.6 cm, MSE ≈ 0.0015 m², as the seed's Loco measurements (thesis §5.1: AVG 3.1–4.1 cm, MSE 0.0013–0.0024 m²).
"""

from __future__ import annotations

import numpy as np

DEFAULT_NOISE = 0.022  # m, σ of the white part, calibrated on the seed's hover measurements
BIAS_FRACTION = 0.5
BIAS_CORRELATION_TIME = 5.0  # s


class NoisyEstimator:
    """Noise generator for n drones; one seeded `numpy.random.Generator` drives everything."""

    def __init__(self, n: int, noise: float, rng: np.random.Generator) -> None:
        if noise < 0:
            raise ValueError(f"noise must be ≥ 0 m, got {noise}")
        self.noise = noise
        self.rng = rng
        self.bias = rng.normal(0.0, noise * BIAS_FRACTION, size=(n, 3)) if noise > 0 else np.zeros((n, 3))

    def reset(self, which: np.ndarray) -> None:
        """Forget the bias of the selected drones (kalman.resetEstimation)."""
        self.bias[which] = 0.0

    def estimate(self, dt: float, pos: np.ndarray, vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Estimated position and velocity (n, 3) after a step of `dt` s."""
        if self.noise == 0:
            return pos.copy(), vel.copy()
        decay = np.exp(-dt / BIAS_CORRELATION_TIME)
        sigma_b = self.noise * BIAS_FRACTION
        noise = self.rng.standard_normal((3, *pos.shape))
        self.bias = self.bias * decay + sigma_b * np.sqrt(1.0 - decay**2) * noise[0]
        return pos + self.bias + self.noise * noise[1], vel + self.noise * noise[2]

    @property
    def variance(self) -> float:
        """Position variance (m²) the estimator reports as kalman.varPX/Y/Z."""
        return self.noise**2 * (1.0 + BIAS_FRACTION**2)
