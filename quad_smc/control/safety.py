"""Safety logic of the attitude controller: sample checks, timeouts, failsafe descent.

Modes: ``disarmed`` (motors at zero), ``armed``, ``landing`` (asked to land:
a descent at ``descent_rate`` holding the tracker's position, then motors off
on the ground), ``failsafe`` (a sensor went silent: level attitude and a
controlled descent, then motors off on the ground), ``emergency_stop``
(motors at zero, latched). Only ``arm`` leaves ``failsafe`` and
``emergency_stop``.

Arming is refused (:func:`arm_refusal`) without a fresh IMU sample, a valid
range sample, a level attitude and a setpoint, and (:func:`rate_refusal`) when
the IMU's stamps say another rate than the ``imu_rate`` the laws integrate at:
the pre-arm checks.

- IMU silent for more than ``sensor_timeout``: the rotors hold their last
  speeds (the best open-loop guess for a short gap) while the silence lasts;
  when it ends the controller flies level and descends. If the IMU stays
  silent for ``imu_loss_timeout`` the motors stop: without attitude there is
  nothing safe left to do in the air.
- Sonar silent or out of range for more than ``sonar_timeout``: the altitude
  estimate has carried on from the accelerometer until then; now the vehicle
  descends level at ``descent_rate``.
- On the way down, landing is detected when the sonar reads below its
  minimum range or the estimated altitude is below ``landed_altitude``, and
  has for ``landed_hold`` without a break (a land detector's trigger time, as
  PX4's: the estimate carries the sonar's noise); the motors then stop.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from quad_sim.config import Param

# Bounds of the sensor, not of a vehicle: no IMU reading can lie beyond the full scale of common MEMS
# gyros (2000 deg/s) and accelerometers (16 g), whatever the vehicle's size. A larger reading is a fault.
MAX_RATE = 35.0              # rad/s (2000 deg/s = 34.9 rad/s)
MAX_SPECIFIC_FORCE = 160.0   # m/s^2 (16 g)

SAFETY_SCHEMA = (
    Param("max_tilt_deg", "float", 35.0, "roll or pitch beyond this latches the emergency stop [deg]",
          low=1.0, high=90.0),
    Param("sensor_timeout", "float", 0.05, "IMU silent this long: failsafe [s]", low=0.005, high=5.0),
    Param("imu_loss_timeout", "float", 1.0, "IMU silent this long: motors off [s]", low=0.05, high=30.0),
    Param("imu_stuck_samples", "int", 5, "this many exact repeats of an IMU sample in a row count as a stuck "
          "sensor (0: off, for noiseless simulations)", low=0, high=10000),
    Param("sonar_timeout", "float", 0.5, "no valid sonar echo this long while flying: failsafe descent [s]",
          low=0.05, high=30.0),
    Param("descent_rate", "float", 0.3, "failsafe descent speed [m/s]", low=0.05, high=3.0),
    Param("landed_altitude", "float", 0.05, "below this estimated altitude the vehicle counts as landed [m]",
          low=0.0, high=1.0),
    Param("landed_hold", "float", 0.1, "on the ground this long without a break (the estimate below "
          "landed_altitude, or the sonar below its minimum) before the motors stop: one noisy range sample is "
          "no touchdown [s]", low=0.0, high=5.0),
    Param("arm_max_tilt_deg", "float", 15.0, "pre-arm check: roll and pitch within this of level [deg]",
          low=1.0, high=90.0),
    Param("arm_setpoint_age", "float", 1.0, "pre-arm check: a setpoint received within this long [s] (node "
          "clock)", low=0.01, high=600.0),
    Param("setpoint_timeout", "float", 1.0, "armed, no setpoint this long: hold level at the last setpoint's "
          "yaw and altitude, as PX4's offboard loss does [s] (node clock)", low=0.05, high=60.0),
    Param("setpoint_lost_land", "float", 4.0, "held this long without a setpoint, after setpoint_timeout: land "
          "[s]", low=0.0, high=600.0),
)


DESCENDING = ("landing", "failsafe")     # the modes whose setpoint is the supervisor's descent
MOTORS_TURN = ("armed",) + DESCENDING    # the modes in which the motors may turn: the tilt stop watches them all


def arm_refusal(p: dict, imu_age: float, range_age: float, setpoint_age: float, euler,
                source: str = "sonar") -> str:
    """Why arming is refused ("" when every pre-arm check passes). Ages in s on the node's clock (inf:
    never); ``euler`` the estimated attitude (rad). A range sample is valid when it is a range or one of
    REP-117's out-of-range values (on the ground: closer than the minimum); ``range_age`` is that of the
    altitude's source (``source``: sonar, odometry, or fused: the younger of the two)."""
    if not imu_age <= p["sensor_timeout"]:
        return ("no IMU sample yet" if math.isinf(imu_age) else f"the last IMU sample is {imu_age:.3f} s old") + \
            f" (pre-arm check: one within sensor_timeout {p['sensor_timeout']:g} s)"
    if not range_age <= p["sonar_timeout"]:
        what = {"sonar": "valid range sample", "odometry": "odometry sample"}.get(source, "range or odometry sample")
        return (f"no {what} yet" if math.isinf(range_age) else f"the last {what} is {range_age:.3f} s old") + \
            f" (pre-arm check: one within sonar_timeout {p['sonar_timeout']:g} s; altitude_source {source})"
    tilt = math.degrees(max(abs(float(euler[0])), abs(float(euler[1]))))
    if not tilt <= p["arm_max_tilt_deg"]:
        return f"tilted {tilt:.1f} deg (pre-arm check: within arm_max_tilt_deg {p['arm_max_tilt_deg']:g} of level)"
    if not setpoint_age <= p["arm_setpoint_age"]:
        return ("no setpoint yet" if math.isinf(setpoint_age) else f"the last setpoint is {setpoint_age:.2f} s old") \
            + f" (pre-arm check: a setpoint source, one within arm_setpoint_age {p['arm_setpoint_age']:g} s)"
    return ""


RATE_TOLERANCE = 0.1     # a real IMU's clock drifts by far less; a rate setting off by 10 % is a wrong setting


def rate_refusal(imu_hz: float, imu_rate: float) -> str:
    """Why arming is refused when the IMU's samples come at another rate than ``imu_rate``: the laws'
    integrators and filters step by 1/``imu_rate``, so a mismatch retunes every gain silently ("" when
    they agree, or no rate is known yet: ``imu_hz`` NaN)."""
    if math.isnan(imu_hz) or abs(imu_hz - imu_rate) <= RATE_TOLERANCE * imu_rate:
        return ""
    return (f"the IMU samples arrive at {imu_hz:.4g} Hz (by their stamps) but imu_rate is {imu_rate:g} Hz "
            f"(pre-arm check: within {RATE_TOLERANCE:.0%}; the laws integrate at imu_rate): set imu_rate to the "
            f"IMU's rate")


@njit(cache=True)
def imu_row_valid(q, w, f) -> bool:
    """One IMU sample, finite, a unit quaternion ``q`` (4,), and rates ``w`` and specific force ``f`` (3,) this
    vehicle can have. Each test is a "<" comparison, which NaN fails; an infinite component makes the norm
    infinite. The controller runtime's gate calls it on every sample."""
    norm = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    ok = abs(norm - 1.0) < 0.01
    for j in range(3):
        ok = ok and abs(w[j]) < MAX_RATE and abs(f[j]) < MAX_SPECIFIC_FORCE
    return ok


@njit(cache=True)
def imu_gate(q, w, f, previous, repeats, stuck_limit, accepted, q_unit):
    """Per vehicle: accept an IMU sample that is finite, has a unit quaternion and rates and specific force a
    sensor can give (:func:`imu_row_valid`), and is not the ``stuck_limit``-th exact
    repeat in a row (0: no such test). Writes ``accepted`` and the unit quaternions; returns the numbers
    of invalid and of stuck samples."""
    invalid = stuck = 0
    for n in range(q.shape[0]):
        ok = imu_row_valid(q[n], w[n], f[n])
        accepted[n] = ok
        if not ok:
            invalid += 1
            continue
        same = True
        for j in range(4):
            same = same and q[n, j] == previous[n, j]
        for j in range(3):
            same = same and w[n, j] == previous[n, 4 + j] and f[n, j] == previous[n, 7 + j]
        repeats[n] = repeats[n] + 1 if same else 0
        norm = math.sqrt(q[n, 0] ** 2 + q[n, 1] ** 2 + q[n, 2] ** 2 + q[n, 3] ** 2)
        for j in range(4):
            previous[n, j] = q[n, j]
            q_unit[n, j] = q[n, j] / norm
        for j in range(3):
            previous[n, 4 + j], previous[n, 7 + j] = w[n, j], f[n, j]
        if 0 < stuck_limit <= repeats[n]:
            accepted[n] = False
            stuck += 1
    return invalid, stuck


def imu_sample_valid(q, rates, force) -> bool:
    """:func:`imu_row_valid` of one sample given as sequences or arrays (of one row, or flat)."""
    return bool(imu_row_valid(*(np.ascontiguousarray(np.ravel(x), dtype=np.float64) for x in (q, rates, force))))


def range_sample_valid(r: float) -> bool:
    """A real range or one of REP-117's out-of-range values (+-inf); NaN and absurd values are not."""
    return not math.isnan(r) and (math.isinf(r) or 0.0 <= r <= 1e3)


class Supervisor:
    def __init__(self, params: dict):
        self.p = params
        self.mode, self.reason = "disarmed", ""
        self.descent_from: tuple[float, float] | None = None   # (time, altitude) the descent started at
        self.steered = False     # a fence failsafe: the tracker's attitude brings the vehicle back inside
        self.outside = False     # ... and the altitude is held while it is outside
        self.grounded_since = math.nan   # when the descent's touchdown condition last began (reset by arm())

    def arm(self) -> None:
        self.mode, self.reason, self.descent_from = "armed", "", None
        self.grounded_since = math.nan

    def disarm(self) -> None:
        self.mode, self.reason, self.descent_from = "disarmed", "", None

    def stop(self, reason: str) -> bool:
        """Latch the emergency stop; True when this call latched it."""
        first = self.mode != "emergency_stop"
        self.mode, self.reason = "emergency_stop", reason
        return first

    def land(self, t: float, altitude: float) -> bool:
        """Descend at ``descent_rate`` from here, on the tracker's attitude (it holds the position), and
        disarm on touchdown. Only while armed; True when the landing started."""
        if self.mode != "armed":
            return False
        self.mode, self.reason, self.descent_from = "landing", "landing requested", (t, altitude)
        self.steered, self.outside = True, False
        return True

    def failsafe(self, t: float, altitude: float, reason: str, steered: bool = False) -> bool:
        if self.mode not in ("armed", "landing"):
            return False
        self.mode, self.reason, self.descent_from, self.steered = "failsafe", reason, (t, altitude), steered
        return True

    def check_fence(self, t: float, altitude: float, breach: str) -> bool:
        """The vehicle's position against the geofence (``breach`` says how it is outside, "" inside).

        Leaving it starts a failsafe steered by the tracker, which flies the vehicle back inside: the
        altitude is held while it is outside, and the descent starts once it is back (PX4's geofence:
        hold, then land). True when this call started the failsafe.
        """
        if self.mode == "failsafe" and self.steered:
            if self.outside and not breach:                     # back inside: the descent starts now
                self.descent_from = (t, self.descent_from[1])
            self.outside = bool(breach)
            return False
        self.outside = bool(breach) and self.failsafe(t, altitude, breach, steered=True)
        return self.outside

    def check_tilt(self, euler: np.ndarray) -> str:
        """Why the emergency stop must latch ("" when it need not): roll or pitch (``euler``, rad) beyond
        ``max_tilt_deg`` in any mode in which the motors may turn (:data:`MOTORS_TURN`), landing included:
        a vehicle that flips on the way down is not landing any more."""
        tilt = math.degrees(max(abs(float(euler[0])), abs(float(euler[1]))))
        if self.mode in MOTORS_TURN and tilt > self.p["max_tilt_deg"]:
            return f"tilt {tilt:.1f} deg beyond max_tilt_deg {self.p['max_tilt_deg']:g}"
        return ""

    def check_sonar(self, t: float, sonar_age: float, altitude: float, source: str = "sonar") -> bool:
        """The altitude's measurement (a sonar echo, or odometry: ``source``) older than sonar_timeout."""
        if sonar_age > self.p["sonar_timeout"]:
            what = "valid sonar echo" if source == "sonar" else "altitude from odometry" if source == "odometry" \
                else "valid sonar echo nor altitude from odometry"
            return self.failsafe(t, altitude, f"no {what} for {sonar_age:.2f} s")
        return False

    def reference(self, t: float, reference: np.ndarray | None, yaw: float) -> np.ndarray | None:
        """The setpoint to fly: the tracker's while armed, a descent while landing and in failsafe."""
        if self.mode not in DESCENDING:
            return reference
        t0, z0 = self.descent_from
        z = max(z0 - self.p["descent_rate"] * (t - t0), -0.5)   # aim below ground: keep settling on it
        if self.steered and reference is not None:
            return np.array([[reference[0, 0], reference[0, 1], reference[0, 2], z0 if self.outside else z]])
        return np.array([[0.0, 0.0, yaw, z]])

    def landed(self, t: float, altitude: float, sonar_below_min: bool) -> bool:
        """Disarm at touchdown, at ``t`` (s): descending, and on the ground for ``landed_hold`` since the
        condition last began; True when this call disarmed."""
        if not (self.mode in DESCENDING and self.descent_from is not None and (
                sonar_below_min or altitude < self.p["landed_altitude"])):
            self.grounded_since = math.nan
            return False
        if math.isnan(self.grounded_since):
            self.grounded_since = t
        if t - self.grounded_since >= self.p["landed_hold"]:
            self.mode, self.reason = "disarmed", ("landed after failsafe: " + self.reason if self.mode == "failsafe"
                                                  else "landed")
            return True
        return False
