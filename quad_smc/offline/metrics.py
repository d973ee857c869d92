"""Flight metrics, accumulated sample by sample so a batch of 1000 needs no trace.

Errors are ``reference - true value`` of roll, pitch, yaw [deg] and altitude
[m], taken over the steady window (``steady_from`` to the end), as is the share
of control steps in which the mixer saturated a rotor. Chattering is
the mean absolute change of the rotor-speed commands per control step [rad/s]
over the same window. Settling time is when the altitude last left a band of
5 % of the altitude step (at least 2 cm) around its setpoint. A run is stable
when no roll or pitch exceeded ``max_angle_deg`` and nothing became non-finite.
"""
from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np
from numba import njit

from quad_sim.rotation import quat_to_euler_into

KEYS = ("roll", "pitch", "yaw", "alt")


@njit(cache=True)
def _update_from_state(t, steady, chatter, state, reference, command, saturated, max_angle, band, stable,
                       last_outside, total, total_sq, saturated_n, chatter_sum, prev_cmd, euler, e):
    """A step of :class:`FlightMetrics`, per vehicle: stability, settling, and from ``steady`` on the error's
    sums, saturation and (``chatter``: a last command exists) the command's change; ``euler`` (N, 3) and ``e``
    (4,) are work space. The numbers of numpy's expressions, its row mean's order included. 1 when the step
    counts (steady)."""
    quat_to_euler_into(state[:, 6:10], euler)
    for n in range(state.shape[0]):
        e[0], e[1] = reference[n, 0] - euler[n, 0], reference[n, 1] - euler[n, 1]
        e[2] = (reference[n, 2] - euler[n, 2] + np.pi) % (2 * np.pi) - np.pi
        e[3] = reference[n, 3] - state[n, 2]
        ok = abs(e[0]) <= max_angle and abs(e[1]) <= max_angle
        for j in range(4):
            ok = ok and math.isfinite(e[j])
        stable[n] = stable[n] and ok
        if abs(e[3]) > band[n]:
            last_outside[n] = t
        if steady:
            for j in range(4):
                total[n, j] += e[j]
                total_sq[n, j] += e[j] * e[j]
            saturated_n[n] += saturated[n]
            if chatter:
                row = 0.0                                 # numpy's mean of a row of four: a sum from 0, then / 4
                for j in range(4):
                    row += abs(command[n, j] - prev_cmd[n, j])
                chatter_sum[n] += row / 4.0
        for j in range(4):
            prev_cmd[n, j] = command[n, j]
    return 1 if steady else 0


class FlightMetrics:
    def __init__(self, batch: int, steady_from: float = 5.0, max_angle_deg: float = 30.0,
                 settle_band: np.ndarray | float = 0.02):
        self.steady_from, self.max_angle = steady_from, np.radians(max_angle_deg)
        self.n = 0
        self.sum = np.zeros((batch, 4))
        self.sum_sq = np.zeros((batch, 4))
        self.chatter_sum = np.zeros(batch)
        self.chatter_n = 0
        self.prev_cmd = np.zeros((batch, 4))          # the last step's command, once there was one (_stepped)
        self._stepped = False
        self.stable = np.ones(batch, dtype=bool)
        self.settle_band = np.broadcast_to(np.asarray(settle_band, float), (batch,))
        self.last_outside = np.zeros(batch)
        self.saturated_n = np.zeros(batch, dtype=np.int64)
        self._euler, self._e = np.zeros((batch, 3)), np.zeros(4)      # update_from_state's work space

    def update_from_state(self, t: float, state: np.ndarray, reference: np.ndarray, command: np.ndarray,
                          saturated: np.ndarray) -> None:
        """One step at ``t`` [s]: the error of the true ``state`` (N, 17) from ``reference`` (N, 4) (roll, pitch,
        wrapped yaw [rad] from its quaternion, altitude [m] from its z), the rotor ``command`` (N, 4) [rad/s]
        and ``saturated`` (N,): the mixer clipped a rotor speed in this step. One compiled call."""
        steady, chatter = t >= self.steady_from, self._stepped       # chatter: from the second step on
        self.n += _update_from_state(t, steady, chatter, state, reference, command, saturated, self.max_angle,
                                     self.settle_band, self.stable, self.last_outside, self.sum, self.sum_sq,
                                     self.saturated_n, self.chatter_sum, self.prev_cmd, self._euler, self._e)
        if steady and chatter:
            self.chatter_n += 1
        self._stepped = True

    def results(self) -> list[dict]:
        n = max(self.n, 1)
        mean, ms = self.sum / n, self.sum_sq / n
        std = np.sqrt(np.maximum(ms - mean ** 2, 0.0))
        rms = np.sqrt(ms)
        scale = np.array([np.degrees(1.0)] * 3 + [1.0])
        out = []
        for b in range(mean.shape[0]):
            row = {}
            for j, key in enumerate(KEYS):
                unit = "m" if key == "alt" else "deg"
                row[f"{key}_mean_{unit}"] = float(mean[b, j] * scale[j])
                row[f"{key}_std_{unit}"] = float(std[b, j] * scale[j])
                row[f"{key}_rms_{unit}"] = float(rms[b, j] * scale[j])
            row["chattering"] = float(self.chatter_sum[b] / max(self.chatter_n, 1))
            row["settling_s"] = float(self.last_outside[b])
            row["saturation_share"] = float(self.saturated_n[b] / n)
            row["stable"] = bool(self.stable[b])
            out.append(row)
        return out


def error_summary(mean: np.ndarray, rms: np.ndarray) -> dict:
    """Mean and RMS of (roll, pitch, yaw [rad], altitude [m]) errors as the reports' keys (deg and m)."""
    out = {}
    for i, key in enumerate(("roll", "pitch", "yaw")):
        out[f"{key}_mean_deg"] = float(np.degrees(mean[i]))
        out[f"{key}_rms_deg"] = float(np.degrees(rms[i]))
    out["alt_mean_m"], out["alt_rms_m"] = float(mean[3]), float(rms[3])
    return out


class LatencyHistogram:
    """Latencies in fixed bins (``resolution`` wide, up to ``limit``): O(1) to record, O(bins) to summarise.

    A loop that records one latency per sample cannot afford a sorted list: the summary (median,
    p99, max, share above ``late_after``) would cost more every time the run grows. A sample that was
    never answered is recorded with :meth:`record_missing`: late, and beyond every quantile (infinite).
    """

    def __init__(self, resolution: float = 1e-5, limit: float = 0.1, late_after: float = 0.002):
        self.resolution, self.late_after, self.limit = resolution, late_after, limit
        self.counts = np.zeros(int(round(limit / resolution)) + 1, dtype=np.int64)  # last bin: beyond limit
        self._n = self.late = self.missing = 0
        self.max = 0.0
        # Recorded and not yet binned: a list append is the cheapest record a sample's loop can make; they are
        # binned together when read (a summary, n) or every FOLD_EVERY.
        self._recent: list[float] = []

    FOLD_EVERY = 4096

    def record(self, seconds: float) -> None:
        recent = self._recent
        recent.append(seconds)
        if len(recent) >= self.FOLD_EVERY:
            self._fold()

    def _fold(self) -> None:
        """Bin what :meth:`record` kept: as recording them one by one would (``seconds / resolution``, floored;
        none negative)."""
        if not self._recent:
            return
        seconds, self._recent = np.array(self._recent), []
        bins = np.minimum(np.where(seconds > 0, seconds / self.resolution, 0.0), self.counts.size - 1)
        self.counts += np.bincount(bins.astype(np.int64), minlength=self.counts.size)
        self._n += seconds.size
        self.late += int(np.count_nonzero(seconds > self.late_after))
        self.max = max(self.max, float(seconds.max()))

    @property
    def n(self) -> int:
        """The samples recorded, answered or missing."""
        self._fold()
        return self._n

    def record_missing(self) -> None:
        self.counts[-1] += 1
        self._n += 1
        self.late += 1
        self.missing += 1

    def quantile(self, q: float) -> float:
        """Upper edge of the bin holding the ``q`` quantile [s] (the limit's bin: the largest seen, or
        infinite when answers are missing)."""
        n = self.n
        if n == 0:
            return float("nan")
        i = int(np.searchsorted(np.cumsum(self.counts), q * n))
        if i == self.counts.size - 1:
            return math.inf if self.missing else self.max
        return min((i + 1) * self.resolution, self.max)

    def summary(self) -> dict[str, float]:
        """Median, p99 and max [ms] of the answers, the share later than ``late_after`` or missing, the counts."""
        self._fold()
        return {"median_ms": self.quantile(0.5) * 1e3, "p99_ms": self.quantile(0.99) * 1e3,
                "max_ms": self.max * 1e3, "late_share": self.late / max(self.n, 1), "samples": self.n,
                "missing": self.missing}


class AnswerLatency:
    """Wall time from each IMU sample to the command answering it (matched by stamp), two ways: from the
    sample's due time (its publication in lockstep, its place on the wall clock in real time) and from its
    publication. A sample with no answer within the histogram's limit counts as missing (late), once the
    controller has answered at all: samples sent before its first answer went out before it listened."""

    def __init__(self):
        self.from_due, self.from_publish = LatencyHistogram(), LatencyHistogram()
        self.answered = 0
        # stamp -> (due, published), oldest first; ordered by links, so that finding the oldest stays O(1)
        # however many were taken from the front (a dict scans past the holes they leave)
        self._pending: OrderedDict[int, tuple[float, float]] = OrderedDict()

    def sent(self, stamp: int, due: float, published: float) -> None:
        self._expire(published)
        self._pending[stamp] = (due, published)

    def answered_by(self, stamp: int, now: float) -> bool:
        """A command stamped ``stamp`` arrived at ``now``; True when it answered a pending sample."""
        sample = self._pending.pop(stamp, None)
        if sample is None:
            return False
        if not self.answered:
            for key in [k for k in self._pending if k < stamp]:
                del self._pending[key]
        self.answered += 1
        self.from_due.record(now - sample[0])
        self.from_publish.record(now - sample[1])
        return True

    def _expire(self, now: float) -> None:
        pending, limit = self._pending, now - self.from_due.limit
        while pending:
            key, (_, published) = next(iter(pending.items()))
            if published > limit:
                return
            del pending[key]
            if self.answered:
                self.from_due.record_missing()
                self.from_publish.record_missing()

    def diagnostics(self) -> dict[str, str]:
        if not self.from_due.n:
            return {}
        lat, pub = self.from_due.summary(), self.from_publish.summary()
        return {"latency_median_ms": f"{lat['median_ms']:.4f}", "latency_p99_ms": f"{lat['p99_ms']:.4f}",
                "latency_max_ms": f"{lat['max_ms']:.4f}", "late_command_share": f"{lat['late_share']:.6f}",
                "latency_samples": str(lat["samples"]), "latency_missing": str(lat["missing"]),
                "latency_from_publish_median_ms": f"{pub['median_ms']:.4f}",
                "latency_from_publish_p99_ms": f"{pub['p99_ms']:.4f}"}
