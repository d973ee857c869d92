"""Discrete Butterworth low-pass filters (first or second order), batch-first.

Designed by the bilinear transform with frequency pre-warping, so the -3 dB
point sits exactly at the cutoff. The paper sets the cutoff from the sampling
rate; we take ``cutoff = ratio * sample_rate`` (default ratio 0.05: 25 Hz at
the IMU's 500 Hz).
"""
from __future__ import annotations

import numpy as np


class LowPass:
    def __init__(self, cutoff_hz: float, sample_hz: float, order: int = 2, shape=(1,)):
        if order not in (1, 2):
            raise ValueError(f"filter order must be 1 or 2, got {order}")
        if not 0 < cutoff_hz < sample_hz / 2:
            raise ValueError(f"filter cutoff must be in (0, {sample_hz / 2:g}) Hz (below Nyquist), "
                             f"got {cutoff_hz:g}")
        self.cutoff_hz, self.sample_hz, self.order = cutoff_hz, sample_hz, order
        w = np.tan(np.pi * cutoff_hz / sample_hz)
        if order == 1:
            b0 = w / (1 + w)
            self.b, self.a = (b0, b0, 0.0), ((w - 1) / (w + 1), 0.0)
        else:
            norm = 1.0 / (1 + np.sqrt(2) * w + w * w)
            b0 = w * w * norm
            self.b = (b0, 2 * b0, b0)
            self.a = (2 * (w * w - 1) * norm, (1 - np.sqrt(2) * w + w * w) * norm)
        self.z1 = np.zeros(shape)
        self.z2 = np.zeros(shape)
        self.primed = False

    def reset(self, value) -> None:
        """Start at steady state on ``value`` (no start-up transient)."""
        value = np.asarray(value, float)
        b0, b1, b2 = self.b
        a1, a2 = self.a
        self.z1 = np.broadcast_to((1 - b0) * value, self.z1.shape).copy()
        self.z2 = np.broadcast_to((b2 - a2) * value, self.z2.shape).copy()
        self.primed = True

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if not self.primed:
            self.reset(x)
        b0, b1, b2 = self.b
        a1, a2 = self.a
        y = b0 * x + self.z1
        self.z1 = b1 * x - a1 * y + self.z2
        self.z2 = b2 * x - a2 * y
        return y

    def gain(self, freq_hz: float) -> float:
        """Magnitude of the frequency response at ``freq_hz``."""
        z = np.exp(-2j * np.pi * freq_hz / self.sample_hz)
        b0, b1, b2 = self.b
        a1, a2 = self.a
        return float(abs((b0 + b1 * z + b2 * z * z) / (1 + a1 * z + a2 * z * z)))
