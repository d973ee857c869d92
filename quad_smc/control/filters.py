"""Discrete Butterworth low-pass filters (first or second order), batch-first.

Designed by the bilinear transform with frequency pre-warping, so the -3 dB
point sits exactly at the cutoff. The paper sets the cutoff from the sampling
rate; we take ``cutoff = ratio * sample_rate`` (default ratio 0.05: 25 Hz at
the IMU's 500 Hz).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def filter_step(x, z1, z2, i, b0, b1, b2, a1, a2, prime):
    """One sample ``x`` through element ``i`` of the state (transposed direct form II); the output.

    ``prime`` first sets that state to the steady state on ``x`` (no start-up transient).
    """
    if prime:
        z1[i] = (1.0 - b0) * x
        z2[i] = (b2 - a2) * x
    y = b0 * x + z1[i]
    z1[i] = b1 * x - a1 * y + z2[i]
    z2[i] = b2 * x - a2 * y
    return y


@njit(cache=True)
def biquad(x, y, z1, z2, b0, b1, b2, a1, a2, prime):
    """One sample of the filter on flat arrays, in place."""
    for i in range(x.shape[0]):
        y[i] = filter_step(x[i], z1, z2, i, b0, b1, b2, a1, a2, prime)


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
            self.b, self.a = (float(b0), float(b0), 0.0), (float((w - 1) / (w + 1)), 0.0)
        else:
            norm = 1.0 / (1 + np.sqrt(2) * w + w * w)
            b0 = w * w * norm
            self.b = (float(b0), float(2 * b0), float(b0))
            self.a = (float(2 * (w * w - 1) * norm), float((1 - np.sqrt(2) * w + w * w) * norm))
        self.z1 = np.zeros(shape)     # state, updated in place (contiguous)
        self.z2 = np.zeros(shape)
        self.primed = False

    def reset(self, value) -> None:
        """Start at steady state on ``value`` (no start-up transient)."""
        value = np.asarray(value, float)
        b0, b1, b2 = self.b
        a1, a2 = self.a
        self.z1[...] = (1 - b0) * value
        self.z2[...] = (b2 - a2) * value
        self.primed = True

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=float)
        if x.shape != self.z1.shape:
            x = np.broadcast_to(x, self.z1.shape).copy()
        y = np.empty_like(x)
        biquad(x.reshape(-1), y.reshape(-1), self.z1.reshape(-1), self.z2.reshape(-1), *self.b, *self.a,
               not self.primed)
        self.primed = True
        return y

    def row_state(self) -> list[np.ndarray]:
        """The filter's state, one row per vehicle when it filters a batch."""
        return [self.z1, self.z2]

    def gain(self, freq_hz: float) -> float:
        """Magnitude of the frequency response at ``freq_hz``."""
        z = np.exp(-2j * np.pi * freq_hz / self.sample_hz)
        b0, b1, b2 = self.b
        a1, a2 = self.a
        return float(abs((b0 + b1 * z + b2 * z * z) / (1 + a1 * z + a2 * z * z)))
