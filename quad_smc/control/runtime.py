"""The attitude controller between two samples, with no ROS in it.

:class:`ControllerRuntime` holds the estimator, the law and mixer
(:class:`~quad_smc.control.controller.FlightController`), one
:class:`~quad_smc.control.safety.Supervisor` per vehicle, and the gating of the
samples (NaN or impossible values, a stuck IMU, bad setpoints). The
``attitude_controller`` node and the offline simulation both call it::

    runtime.sonar(stamp_ns, seen_ns, ranges)      # (N,) [m], REP-117
    runtime.set_reference(reference)              # (N, 4) roll, pitch, yaw [rad], altitude [m]
    speeds = runtime.imu(t, seen_ns, q, w, f)     # one command per IMU sample
    runtime.watch(now_ns)                         # every 10 ms: a silent IMU starts the failsafe

Times: ``t`` is a sample's stamp [s]; ``*_ns`` are when a sample counts as
seen and the clock's now, both on the node's clock [ns] (offline: simulated
time). What a node logs comes out in ``events`` (level, text).

``supervised=False`` (offline studies only) flies the law as the paper's
studies do: no gating, no tilt stop and no failsafe.
"""
from __future__ import annotations

import math
import statistics
from collections import deque

import numpy as np
from numba import njit

from quad_sim.rotation import quat_to_euler_into
from quad_sim.vehicle import RotorSet, Vehicle

from ..rotors.identification import asymmetry_from_integrals
from .controller import FlightController
from .fused import ESTIMATE, IDLE, LAW, WHOLE, SampleStep
from .safety import DESCENDING, MOTORS_TURN, Supervisor, arm_refusal, imu_gate, rate_refusal

FLYING = MOTORS_TURN
# The controller's row of a trace, field by field in column order: what it knew and did after an IMU sample.
TRACE_FIELDS = (("measured_euler", 3),       # estimated roll, pitch, yaw [rad]
                ("measured_altitude", 1),    # estimated altitude [m]
                ("reference", 4),            # roll, pitch, yaw [rad], altitude [m]; NaN before a setpoint
                ("integral", 4),             # the offset-cancellation (integral) terms; NaN without
                ("saturated", 1))            # 1.0 when the mixer clipped a rotor speed
TRACE_WIDTH = sum(width for _, width in TRACE_FIELDS)


def trace_columns() -> dict[str, slice]:
    """Each field of :data:`TRACE_FIELDS` as its columns of a trace row."""
    out, start = {}, 0
    for name, width in TRACE_FIELDS:
        out[name], start = slice(start, start + width), start + width
    return out
WATCH_PERIOD_S = 0.01        # how often ``watch`` runs in the node (a timer on its clock) and offline


def seen_at(now_ns: int, stamp_ns: int, sensor_timeout: float, sim_time: bool) -> int:
    """When a sample stamped ``stamp_ns`` counts as seen, arriving at ``now_ns`` on the node's clock.

    Under simulated time that clock advances in /clock steps and lags the samples by a step or two, so
    an age read from it could exceed the true silence. The simulator stamps samples on the timeline of
    /clock, so a stamp newer than the clock is taken instead (a delayed sample still counts from its
    arrival): a silence is then caught at most the clock's lag late, never early. A stamp further ahead
    than ``sensor_timeout`` is another timeline (a driver stamping the system clock in a graph on
    simulated time), and on the wall clock a driver's stamps need not share the node's clock: arrival
    alone counts then.
    """
    if sim_time and now_ns < stamp_ns <= now_ns + sensor_timeout * 1e9:
        return stamp_ns
    return now_ns


@njit(cache=True)
def _sonar_seen(ranges, supervised, seen_ns, echo_counts, valid, last_sonar, below_min, last_echo):
    """Per vehicle: a range sample is valid when it is a range or one of REP-117's out-of-range values
    (:func:`quad_smc.control.safety.range_sample_valid`; every sample, unsupervised); a valid one counts as seen,
    says whether the vehicle is closer than the minimum range, and (``echo_counts``) as an echo unless it
    is +inf. Writes ``valid``; returns the number of invalid samples."""
    invalid = 0
    for n in range(ranges.shape[0]):
        r = ranges[n]
        ok = not supervised or (not math.isnan(r) and (math.isinf(r) or (r >= 0.0 and r <= 1e3)))
        valid[n] = ok
        if not ok:
            invalid += 1
            continue
        last_sonar[n] = seen_ns
        below_min[n] = r == -math.inf
        if echo_counts and r != math.inf:
            last_echo[n] = seen_ns
    return invalid


def _period(last_ns: int | None, stamp_ns: int, first: float) -> float:
    """A measurement's period from its stamp and the one before [s], within 1 ms .. 0.1 s; ``first`` for
    the first one."""
    return first if last_ns is None else min(max((stamp_ns - last_ns) / 1e9, 0.001), 0.1)


class ControllerRuntime:
    def __init__(self, vehicle: Vehicle, params: dict, imu_rate: float, batch: int = 1,
                 model: RotorSet | None = None, law: str | None = None, supervised: bool = True,
                 sonar_min_range: float = 0.02):
        self.vehicle, self.p, self.batch, self.model, self.law = vehicle, params, batch, model, law
        self.imu_rate, self.supervised = imu_rate, supervised
        self.ctrl = self._controller()
        self.estimator = self.ctrl.new_estimator(params, imu_rate, sonar_min_range)
        self.supervisors = [Supervisor(params) for _ in range(batch)]
        self.reference: np.ndarray | None = None
        self.command = np.zeros((batch, 4))            # rotor speeds last commanded [rad/s]
        self.events: list[tuple[str, str]] = []        # (level: info, warning, error; text) for the node's log
        self.rejected = {"imu": 0, "imu_stuck": 0, "sonar": 0, "setpoint": 0}
        self.saturated_count = self.command_count = 0
        self.last_sample_t = 0.0                       # stamp of the last IMU sample answered [s]
        self._imu_periods: deque[float] = deque(maxlen=33)   # recent stamp intervals [s], for imu_hz
        self._last_imu_stamp = math.nan
        self.setpoint_lag = self.setpoint_lag_max = math.nan    # IMU stamp - setpoint stamp [s]
        never = np.full(batch, np.nan)
        self.last_imu, self.last_echo, self.last_sonar = never.copy(), never.copy(), never.copy()   # seen [ns]
        self.last_odom = never.copy()                  # odometry's altitude, when it is a source [ns]
        self.altitude_source = params.get("altitude_source", "sonar")
        self.last_setpoint = math.nan
        self.sonar_below_min = np.zeros(batch, dtype=bool)
        self._range_valid = np.zeros(batch, dtype=np.bool_)
        self._setpoint_q, self._setpoint_euler = np.zeros((1, 4)), np.zeros((1, 3))
        self._last_sonar_stamp: int | None = None
        self._last_odom_stamp: int | None = None
        self._previous = np.full((batch, 10), np.nan)  # the last valid IMU sample, for the stuck test
        self._repeats = np.zeros(batch, dtype=np.int64)
        self._accepted = np.zeros(batch, dtype=np.bool_)
        self._steered = np.zeros(batch, dtype=np.bool_)
        self._no_reference = np.zeros((batch, 4))      # the setpoint an idle fused sample is given (unread)
        self._q_unit = np.zeros((batch, 4))
        self._silence_suspected = np.zeros(batch, dtype=bool)
        self.setpoint_lost_at = np.full(batch, np.nan)  # when each began to hold for want of setpoints [s]
        self.armed_at_ns: float | None = None          # when the vehicle was armed, on the node's clock [ns]
        self.armed_at_wall: float | None = None        # ... and on the wall clock (UNIX time) [s]
        self.failsafe_at = np.full(batch, np.nan)      # when each vehicle went to failsafe [s]
        self.landed_at = np.full(batch, np.nan)        # when each landed after a landing or a failsafe [s]
        self.touchdowns = 0                            # how many landings stopped the motors: a cheap "any new?"
        self.arm_at = self.land_at = math.inf          # commands at a stated tick: schedule() [s]
        self._arm_refused = ""
        self._standing_setpoint = False                # set_reference(): a source always fresh
        self.trace: list | None = None                 # [] to record each IMU sample taken: trace_arrays()
        self._step: SampleStep | None = None
        self._sample_step()                            # the arrays in its arena from the start

    def _controller(self) -> FlightController:
        return FlightController(self.vehicle, self.p, self.law, batch=self.batch, rate=self.imu_rate,
                                model=self.model)

    # ------------------------------------------------------------ modes
    @property
    def mode(self) -> str:
        """Vehicle 0's mode (the node flies one)."""
        return self.supervisors[0].mode

    @property
    def reason(self) -> str:
        return self.supervisors[0].reason

    def _say(self, n: int, level: str, text: str) -> None:
        self.events.append((level, text if self.batch == 1 else f"vehicle {n}: {text}"))

    def retune(self, params: dict) -> None:
        self.ctrl.retune(params, self.law)
        self.p = params
        for s in self.supervisors:
            s.p = params
        self._sample_step()

    def arm(self, now_ns: float, wall: float | None = None) -> None:
        """Arm every vehicle with fresh integrators; the sonar's silence counts from the newest IMU sample
        (armed before any, this node's clock may not run yet: then from the first one)."""
        self.ctrl = self._controller()
        self._sample_step()
        self.setpoint_lag_max = math.nan
        for s in self.supervisors:
            s.arm()
        last = np.nanmax(self.last_imu) if not np.isnan(self.last_imu).all() else None
        now = now_ns if last is None else max(now_ns, last)
        self.armed_at_ns = now if last is not None and now > 0 else None
        self.armed_at_wall = wall
        self.failsafe_at[:] = self.landed_at[:] = self.setpoint_lost_at[:] = np.nan

    def request_arm(self, now_ns: float, wall: float | None = None) -> tuple[bool, str]:
        """The arm service: (success, what happened). Armed already: success, and nothing is reset (a second
        call in flight must not zero the integrators); else the pre-arm checks, then :meth:`arm`."""
        if self.mode == "armed":
            return True, "already armed"
        refusal = self.arm_refusal(now_ns)
        if refusal:
            return False, f"arming refused: {refusal}"
        self.arm(now_ns, wall)
        return True, self._acted("armed") + ("" if self.reference is not None else "; idling until a setpoint arrives")

    def request_disarm(self, force: bool = False) -> tuple[bool, str]:
        """The disarm service: (success, what happened). In the air (the motors may turn and the estimate is
        above ``landed_altitude``) it is refused unless ``force``: land instead, or stop."""
        if self.mode == "disarmed":
            return True, "already disarmed"
        altitude = float(self.estimator.altitude[0])
        airborne = self.mode in FLYING and altitude > self.p["landed_altitude"]
        if airborne and not force:
            return False, (f"disarm refused: {self.mode} in the air at {altitude:.2f} m; land first (the land "
                           "service), or force it (force_disarm: motors off at once)")
        self.disarm()
        return True, self._acted("disarmed" + (f" in the air at {altitude:.2f} m (forced)" if airborne else ""))

    def request_land(self) -> tuple[bool, str]:
        """The land service: (success, what happened); success unless in an emergency stop."""
        if self.land():
            return True, self._acted("landing")
        return self.mode != "emergency_stop", {"landing": "already landing",
                                               "failsafe": "already descending in failsafe",
                                               "disarmed": "disarmed: motors off"}.get(self.mode,
                                                                                       f"{self.mode}: motors off")

    def _acted(self, what: str) -> str:
        """What a command did, and the IMU sample it acts after (the next one obeys it)."""
        return f"{what} after the IMU sample at t = {self.last_sample_t:.3f} s"

    def disarm(self) -> None:
        for s in self.supervisors:
            s.disarm()

    def arm_refusal(self, now_ns: float) -> str:
        """Why arming vehicle 0 is refused now: the pre-arm checks (safety.arm_refusal); "" when it may."""
        def age(seen):
            return math.inf if math.isnan(seen) else max(now_ns - seen, 0.0) / 1e9
        source = {"sonar": age(self.last_sonar[0]), "odometry": age(self.last_odom[0]),
                  "fused": min(age(self.last_sonar[0]), age(self.last_odom[0]))}[self.altitude_source]
        setpoint_age = 0.0 if self._standing_setpoint else age(self.last_setpoint)
        return arm_refusal(self.p, age(self.last_imu[0]), source, setpoint_age, self.estimator.euler[0],
                           self.altitude_source) or rate_refusal(self.imu_hz, self.imu_rate)

    @property
    def imu_hz(self) -> float:
        """The IMU's rate by its stamps: the median of the last 33 intervals (robust to dropouts); NaN
        before two distinct stamps."""
        return 1.0 / statistics.median(self._imu_periods) if self._imu_periods else math.nan

    def land(self) -> bool:
        """Every vehicle that is armed descends at ``descent_rate`` on the tracker's attitude, and disarms on
        touchdown; True when vehicle 0 started to land."""
        started = False
        for n, sup in enumerate(self.supervisors):
            if sup.land(self.last_sample_t, float(self.estimator.altitude[n])):
                started |= n == 0
                self._say(n, "info", f"LANDING from {self.estimator.altitude[n]:.2f} m at "
                          f"{self.p['descent_rate']:g} m/s; motors off on touchdown")
        return started

    def stop(self, reason: str, rows=None) -> None:
        """Latch the emergency stop (motors at zero until re-armed)."""
        for n in range(self.batch) if rows is None else rows:
            if self.supervisors[n].stop(reason):
                self._say(n, "error", f"EMERGENCY STOP: {reason}; motors off until re-armed")

    def schedule(self, arm_at: float | None = None, land_at: float | None = None) -> None:
        """Commands at a stated tick: arm after the first IMU sample stamped at or after ``arm_at`` s (the
        pre-arm checks first; while one fails, tried again after each sample, the reason said once), land after
        the first one stamped at or after ``land_at`` s. A stamp, not the host's speed, says when."""
        self.arm_at = math.inf if arm_at is None else float(arm_at)
        self.land_at = math.inf if land_at is None else float(land_at)
        self._arm_refused = ""

    def _scheduled(self, t: float, now_ns: float) -> None:
        """After the IMU sample stamped ``t``: the commands :meth:`schedule` set that fall due."""
        if t >= self.land_at:
            self.land_at = math.inf
            if self.arm_at != math.inf:
                self.arm_at = math.inf
                self._say(0, "warning", f"landing at t = {t:.3f} s before arming: the arming is cancelled")
            elif not self.land():
                self._say(0, "info", f"landing at t = {t:.3f} s: {self.mode}, nothing to land")
        elif t >= self.arm_at:
            refusal = self.arm_refusal(now_ns)
            if refusal:
                if refusal != self._arm_refused:
                    self._say(0, "warning", f"arming at t = {t:.3f} s refused: {refusal}; tried again after "
                              f"each IMU sample")
                self._arm_refused = refusal
                return
            self.arm_at = math.inf
            self.arm(now_ns)
            self._say(0, "info", f"armed after the IMU sample at t = {t:.3f} s")

    # ------------------------------------------------------------ samples
    def set_reference(self, reference: np.ndarray, standing: bool = False) -> None:
        """The setpoints to fly (N, 4); ``standing``: a fixed reference (an offline scenario's) that counts as a
        fresh setpoint for the pre-arm check until a setpoint arrives."""
        self.reference = np.ascontiguousarray(np.broadcast_to(np.asarray(reference, float), (self.batch, 4)))
        self._standing_setpoint = standing

    def setpoint(self, stamp_s: float, seen_ns: float, z, orientation) -> bool:
        """A pose setpoint: attitude (quaternion w, x, y, z) and altitude; False when refused (not finite,
        not a unit quaternion). One vehicle's (``z`` a number, ``orientation`` 4 numbers) for every row, or
        one per row (``z`` (N,), ``orientation`` (N, 4): an offline batch). Its lag behind the IMU is the
        outer loop's delay."""
        per_row = not isinstance(z, float) and np.ndim(z) > 0
        rows = [(z[n], orientation[n]) for n in range(self.batch)] if per_row else [(z, orientation)]
        reference = np.empty((self.batch, 4))     # a new one: the last may be held elsewhere
        for n, (row_z, row_q) in enumerate(rows):
            euler = self._euler(row_z, row_q)
            if euler is None:
                self.rejected["setpoint"] += 1
                return False
            target = reference[n] if per_row else reference
            target[..., :3], target[..., 3] = euler, row_z
        self.reference = reference
        self._standing_setpoint = False
        self.last_setpoint = seen_ns
        if not all(map(math.isnan, self.setpoint_lost_at.tolist())):
            self._setpoints_back(seen_ns)
        self.setpoint_lag = self.last_sample_t - stamp_s
        if self.mode == "armed" and not self.setpoint_lag <= self.setpoint_lag_max:     # also the first (nan)
            self.setpoint_lag_max = self.setpoint_lag
        return True

    def _euler(self, z, orientation) -> np.ndarray | None:
        """Roll, pitch, yaw [rad] of a setpoint's quaternion; None when it or ``z`` is not fit to fly."""
        norm = math.hypot(*orientation)
        if not (all(map(math.isfinite, orientation)) and math.isfinite(z)) or abs(norm - 1.0) > 0.01:
            return None
        q, euler = self._setpoint_q, self._setpoint_euler
        q[0] = [c / norm for c in orientation]
        quat_to_euler_into(q, euler)
        return euler[0]

    def sonar(self, stamp_ns: int, seen_ns: float, ranges: np.ndarray) -> None:
        """Sonar ranges (N,) [m]: +inf no echo, -inf closer than the minimum range (REP-117)."""
        ranges = np.ascontiguousarray(ranges, dtype=float)
        invalid = _sonar_seen(ranges, self.supervised, float(seen_ns), self.altitude_source != "odometry",
                              self._range_valid, self.last_sonar, self.sonar_below_min, self.last_echo)
        self.rejected["sonar"] += invalid
        if invalid == self.batch:
            return
        period = _period(self._last_sonar_stamp, stamp_ns, 0.02)
        self._last_sonar_stamp = stamp_ns
        if self.altitude_source == "odometry":
            return                                     # seen and counted, not the altitude's source
        self.estimator.sonar_update(stamp_ns / 1e9, ranges, period, self._range_valid)

    def odometry(self, stamp_ns: int, seen_ns: float, z: np.ndarray) -> None:
        """Odometry's altitude (N,) [m] above the take-off point: the observer's correction when
        ``altitude_source`` is odometry or fused (ignored with sonar)."""
        if self.altitude_source == "sonar":
            return
        z = np.asarray(z, float)
        valid = np.isfinite(z) & (np.abs(z) < 1e4)
        if not valid.any():
            return
        period = _period(self._last_odom_stamp, stamp_ns, 0.01)
        self._last_odom_stamp = stamp_ns
        self.last_odom[valid] = self.last_echo[valid] = seen_ns
        self.estimator.altitude_update(stamp_ns / 1e9, np.where(valid, z, np.nan), period)

    def imu(self, t: float, seen_ns: float, q: np.ndarray, w: np.ndarray, f: np.ndarray) -> np.ndarray:
        """One IMU sample of every vehicle in, the rotor speeds (N, 4) to command out.

        A rejected sample (not valid, or ``imu_stuck_samples`` exact repeats: a noisy sensor never repeats
        itself) changes nothing: the vehicle keeps its last command. Then the commands :meth:`schedule` set
        that fall due (they act from the next sample on, as a service call between two samples does).
        """
        return self._imu_done(t, seen_ns, self._imu(t, seen_ns, q, w, f))

    def fused_sample(self, t: float, seen_ns: float) -> tuple[SampleStep, np.ndarray, int] | None:
        """For a node that runs the fused sample itself (decoding the IMU into it): the sample stamped ``t``
        counted, and what to run it with when it needs no supervisor between its stages: (the
        :class:`SampleStep`, the setpoint, its stage) for a steady sample (:meth:`_steady`, stage WHOLE) or one
        with no vehicle's motors turning (:meth:`_idle`, stage IDLE); else None (then :meth:`imu` takes it).
        After running it, :meth:`fused_done` with the gate's verdicts: the two are what :meth:`imu` does for
        such a sample."""
        self._count_period(t)
        fused = self._fused_stage(seen_ns) if self.supervised else None
        return None if fused is None else (self._sample_step(), *fused)

    def fused_done(self, t: float, seen_ns: float, invalid: int, stuck: int, w: np.ndarray,
                   f: np.ndarray) -> np.ndarray:
        """:meth:`imu` after the step of :meth:`fused_sample` ran on a sample (its rates ``w`` and force ``f``:
        C-contiguous float) with the gate's verdicts ``invalid``, ``stuck``: the rotor speeds (N, 4) to
        command."""
        return self._imu_done(t, seen_ns, self._fused_after(t, seen_ns, invalid, stuck, w, f))

    _fused_idle = False

    def _fused_stage(self, seen_ns: float) -> tuple[np.ndarray, int] | None:
        """(the setpoint, the stage) of a supervised sample the fused step takes whole: steady (WHOLE) or with no
        vehicle's motors turning (IDLE); None for any other. Which it was is kept for :meth:`_fused_after`."""
        if self._steady(seen_ns):
            self._fused_idle = False
            return self.reference, WHOLE
        if self._idle():
            self._fused_idle = True
            return self._no_reference, IDLE
        return None

    def _fused_after(self, t: float, seen_ns: float, invalid: int, stuck: int, w: np.ndarray,
                     f: np.ndarray) -> np.ndarray:
        """After the fused step of :meth:`_fused_stage`'s sample, with its gate's verdicts: the steady sample's
        bookkeeping, or the idle one's, or on vehicle by vehicle when the gate rejected some."""
        if invalid or stuck:
            return self._gate_rejected(t, seen_ns, invalid, stuck, w, f)
        if self._fused_idle:
            self.last_sample_t = t
        else:
            self._steady_after(t, seen_ns)
        return self.command

    def _imu_done(self, t: float, seen_ns: float, command: np.ndarray) -> np.ndarray:
        """After a sample: the scheduled commands that fall due, the trace."""
        if t >= self.arm_at or t >= self.land_at:
            self._scheduled(t, seen_ns)
        if self.trace is not None:
            self.trace.append((round(t * 1e9), self._trace_row()))
        return command

    def _trace_row(self) -> np.ndarray:
        est, ctrl, nan = self.estimator, self.ctrl, np.full((self.batch, 4), np.nan)
        fields = {"measured_euler": est.euler, "measured_altitude": est.altitude,
                  "reference": nan if self.reference is None else np.broadcast_to(self.reference, (self.batch, 4)),
                  "integral": nan if ctrl.integral is None else ctrl.integral, "saturated": ctrl.saturated}
        return np.column_stack([fields[name] for name, _ in TRACE_FIELDS])

    def trace_arrays(self) -> dict[str, np.ndarray]:
        """What :attr:`trace` recorded, one row per IMU sample taken: ``stamp_ns`` (M,) its stamp, ``control``
        (M, N, TRACE_WIDTH) the state after it, by the columns of :data:`TRACE_FIELDS`."""
        rows = self.trace or []
        return {"stamp_ns": np.array([r[0] for r in rows], dtype=np.int64),
                "control": np.array([r[1] for r in rows]).reshape(len(rows), self.batch, TRACE_WIDTH)}

    def _imu(self, t: float, seen_ns: float, q: np.ndarray, w: np.ndarray, f: np.ndarray) -> np.ndarray:
        """One sample in three steps: accept it (per vehicle), steer the vehicles that fly, land or stop them."""
        self._count_period(t)
        q, w, f = np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(w, dtype=float), \
            np.ascontiguousarray(f, dtype=float)
        step = self._sample_step()
        if not self.supervised:
            step(q, w, f, self._reference(), seen_ns)
            self.last_sample_t = t
            return self.command
        fused = self._fused_stage(seen_ns)
        if fused is not None:
            # Every vehicle armed on the tracker's setpoint, none due a failsafe: gate to mixer in one call; or no
            # vehicle's motors turn: the gate and the estimate in one call, the commands zero.
            reference, stage = fused
            return self._fused_after(t, seen_ns, *step(q, w, f, reference, seen_ns, stage), w, f)
        if self._descending():
            # Every vehicle landing or in failsafe: the estimate, the supervisors' descent on it, the law.
            invalid, stuck = step(q, w, f, self._no_reference, seen_ns, ESTIMATE)
            if invalid or stuck:
                return self._gate_rejected(t, seen_ns, invalid, stuck, w, f)
            self.last_sample_t = t
            step(q, w, f, self._reference(), seen_ns, LAW)
            self.saturated_count += step.saturated
            self.command_count += self.batch
            self._land(t, list(range(self.batch)))
            return self._held()
        return self._by_vehicle(t, seen_ns, self._accept(q, w, f), w, f)

    def _gate_rejected(self, t: float, seen_ns: float, invalid: int, stuck: int, w: np.ndarray,
                       f: np.ndarray) -> np.ndarray:
        """A steady sample whose fused step's gate rejected some vehicle's: on, vehicle by vehicle, from its
        verdicts."""
        self.rejected["imu"] += invalid
        self.rejected["imu_stuck"] += stuck
        return self._by_vehicle(t, seen_ns, None if invalid + stuck == self.batch else self._accepted, w, f)

    def _by_vehicle(self, t: float, seen_ns: float, kept: np.ndarray | None, w: np.ndarray,
                    f: np.ndarray) -> np.ndarray:
        """The taken samples (``kept``, None: none) through the estimator, the supervisors and the law, stage
        by stage."""
        est = self.estimator
        if kept is None:                                  # every vehicle's sample rejected: nothing changes
            return self._held()
        held = () if all(kept.tolist()) else [(a, a[~kept].copy()) for a in est.row_state()]
        est.imu_update(self._q_unit, w, f)
        self.last_sample_t = t
        flying = self._steer(t, seen_ns, kept)
        self._land(t, flying)
        for array, rows in held:                          # a rejected sample leaves its vehicle's estimate
            array[~kept] = rows
        return self._held()

    def _sample_step(self) -> SampleStep:
        """The fused sample of the controller in use: built again for a new one (arming) or a new law (retune:
        new parameters come with one)."""
        step = self._step
        if step is None or not step.current(self.ctrl):
            step = self._step = SampleStep(self.estimator, self.ctrl, self, self.p.get("imu_stuck_samples", 0))
        return step

    def _steady(self, seen_ns: float) -> bool:
        """Every vehicle armed with a setpoint, and the altitude's measurement of none older than
        ``sonar_timeout`` (the check :meth:`_steer` makes): the sample needs no supervisor between its stages."""
        if self.reference is None:
            return False
        armed_at = self.armed_at_ns if self.armed_at_ns is not None else (seen_ns if seen_ns > 0 else None)
        timeout = self.p["sonar_timeout"]
        for sup, echo in zip(self.supervisors, self.last_echo.tolist()):
            if sup.mode != "armed":
                return False
            since = echo if echo == echo else armed_at
            if since is not None and (seen_ns - since) / 1e9 > timeout:
                return False
        return True

    def _idle(self) -> bool:
        """No vehicle's motors turn (each disarmed, stopped or landed): a sample only gates and estimates (what
        :meth:`_steer` and :meth:`_land` do then), and commands zero."""
        for sup in self.supervisors:
            if sup.mode in FLYING:
                return False
        return True

    def _descending(self) -> bool:
        """Every vehicle landing or in failsafe: a sample is what :meth:`_steer` and :meth:`_land` do then, the law
        on the supervisors' descent (which needs the estimate of the sample)."""
        for sup in self.supervisors:
            if sup.mode not in DESCENDING:
                return False
        return True

    def _steady_after(self, t: float, seen_ns: float) -> None:
        """What :meth:`_steer` and :meth:`_land` do after a steady sample: every vehicle steered, counted,
        checked for tilt."""
        self.last_sample_t = t
        if self.armed_at_ns is None and seen_ns > 0:
            self.armed_at_ns = seen_ns
        step = self._step                          # it wrote the commands, last_imu and _steered
        self.saturated_count += step.saturated
        self.command_count += self.batch
        for sup in self.supervisors:
            sup.grounded_since = math.nan          # armed, not descending: no touchdown under way
        limit = self.p["max_tilt_deg"]
        if math.degrees(step.max_tilt) > limit:
            for n, tilt in enumerate(step.tilt.tolist()):
                if math.degrees(tilt) > limit:
                    self.stop(self.supervisors[n].check_tilt(self.estimator.euler[n]), [n])
            self._held()

    def _count_period(self, t: float) -> None:
        """The IMU's period from the stamps, for the rate check before arming."""
        if not t <= self._last_imu_stamp:          # a newer stamp, or the first (NaN before it)
            if self._last_imu_stamp == self._last_imu_stamp:
                self._imu_periods.append(t - self._last_imu_stamp)
            self._last_imu_stamp = t

    def _accept(self, q: np.ndarray, w: np.ndarray, f: np.ndarray) -> np.ndarray | None:
        """The vehicles whose sample is taken (valid and not stuck: :func:`imu_gate`, which also writes the unit
        quaternions); None when no vehicle's is. The rejected are counted. ``q``, ``w``, ``f``: C-contiguous
        float arrays (:meth:`_imu` made them so)."""
        invalid, stuck = imu_gate(q, w, f, self._previous, self._repeats, self.p["imu_stuck_samples"],
                                  self._accepted, self._q_unit)
        self.rejected["imu"] += invalid
        self.rejected["imu_stuck"] += stuck
        return None if invalid + stuck == self.batch else self._accepted

    def _steer(self, t: float, seen_ns: float, kept: np.ndarray) -> list[int]:
        """The supervisors' checks on the taken sample (a silent sonar starts a failsafe), then the law for every
        vehicle that flies with a setpoint; one armed without a setpoint idles. The law's state of a vehicle it
        did not steer stays as it was. Returns the vehicles that fly."""
        est, sups, steered, flying, n_steered = self.estimator, self.supervisors, self._steered, [], 0
        for n in range(self.batch):
            steered[n] = False
            if not kept[n]:
                continue
            self.last_imu[n] = seen_ns
            sup = sups[n]
            if sup.mode == "armed":
                if self.armed_at_ns is None and seen_ns > 0:   # a time to count from (a /clock came, or a stamp)
                    self.armed_at_ns = seen_ns
                since = self.last_echo[n] if not math.isnan(self.last_echo[n]) else self.armed_at_ns
                age = (seen_ns - since) / 1e9 if since is not None else 0.0
                if sup.check_sonar(t, age, float(est.altitude[n]), self.altitude_source):
                    self._failsafe_started(n, t, "descending level")
            if sup.mode in FLYING:
                flying.append(n)
                if sup.mode == "armed" and self.reference is None:
                    self.command[n] = self.vehicle.rotor_speed_min   # armed without a setpoint: idle, the law waits
                else:
                    steered[n] = True
                    n_steered += 1
        if n_steered:
            partial = n_steered < self.batch
            law_state = [(a, a[~steered].copy()) for a in self.ctrl.row_state()] if partial else ()
            speeds = self.ctrl.update(t, est, self._reference())
            saturated = self.ctrl.saturated
            for n in flying:
                if steered[n]:
                    self.command[n] = speeds[n]
                    self.saturated_count += bool(saturated[n])
            self.command_count += n_steered
            for array, rows in law_state:
                array[~steered] = rows
        return flying

    def _land(self, t: float, flying: list[int]) -> None:
        """After the law: the tilt stop, and the touchdown that turns the motors off."""
        est, sups = self.estimator, self.supervisors
        for n in flying:
            sup = sups[n]
            tilt = sup.check_tilt(est.euler[n])
            if tilt:
                self.stop(tilt, [n])
            elif sup.landed(t, float(est.altitude[n]), bool(self.sonar_below_min[n])):
                self.landed_at[n] = t
                self.touchdowns += 1
                self._say(n, "info", f"{sup.reason}; motors off")

    def _reference(self) -> np.ndarray:
        """The setpoint each vehicle flies: the tracker's while armed, the supervisor's while landing and in
        failsafe."""
        ref = np.zeros((self.batch, 4)) if self.reference is None else self.reference
        if not self.supervised:
            return ref
        out = None
        for n, sup in enumerate(self.supervisors):
            if sup.mode in DESCENDING:
                out = ref.copy() if out is None else out
                mine = None if self.reference is None else ref[n:n + 1]
                out[n] = sup.reference(self.last_sample_t, mine, float(self.estimator.euler[n, 2]))[0]
        return ref if out is None else out

    def _held(self) -> np.ndarray:
        """The command out: zero for a vehicle that is not flying."""
        for n, sup in enumerate(self.supervisors):
            if sup.mode not in FLYING:
                self.command[n] = 0.0
        return self.command

    def _failsafe_started(self, n: int, t: float, then: str) -> None:
        self.failsafe_at[n] = t
        self._say(n, "error", f"FAILSAFE: {self.supervisors[n].reason}; {then}")

    def fence(self, t: float, breaches: list[str]) -> bool:
        """The tracker's geofence verdicts ("" inside, else how the vehicle is outside): leaving the fence
        starts a failsafe on the tracker's attitude; True when one started."""
        started = False
        for n, breach in enumerate(breaches):
            sup = self.supervisors[n]
            if sup.mode in FLYING and sup.check_fence(t, float(self.estimator.altitude[n]), breach):
                self._failsafe_started(n, t, "back inside on the tracker's setpoints, then descending")
                started = True
        return started

    def watch(self, now_ns: float) -> bool:
        """The IMU's silence (run every WATCH_PERIOD_S): failsafe after ``sensor_timeout``, motors off after
        ``imu_loss_timeout``. True when the node must send the held command (to feed the motors' watchdog)."""
        send = False
        for n, sup in enumerate(self.supervisors):
            if sup.mode not in FLYING or math.isnan(self.last_imu[n]):
                continue
            age = max(now_ns - self.last_imu[n], 0) / 1e9     # < 0: the clock behind the newest stamp
            if age <= self.p["sensor_timeout"]:
                self._silence_suspected[n] = False
                continue
            if not self._silence_suspected[n]:
                # After a stall of the process a node's executor may run this before the samples that
                # queued meanwhile: confirm on the next call, once they had their turn.
                self._silence_suspected[n] = True
                continue
            if sup.failsafe(now_ns / 1e9, float(self.estimator.altitude[n]), f"IMU silent for {age:.3f} s"):
                self._failsafe_started(n, now_ns / 1e9, "holding the rotors, then descending level")
            if age > self.p["imu_loss_timeout"]:
                self.stop(f"IMU silent for {age:.2f} s", [n])
            send = True
        self._watch_setpoints(now_ns)
        self._held()
        return send

    def _watch_setpoints(self, now_ns: float) -> None:
        """The setpoint heartbeat (run with :meth:`watch`): armed and flying setpoints, none for
        ``setpoint_timeout``: hold level at the last setpoint's yaw and altitude; none for
        ``setpoint_lost_land`` more: land. A fixed reference (an offline study's) has no heartbeat."""
        if math.isnan(self.last_setpoint) or self._standing_setpoint or self.reference is None:
            return
        age = max(now_ns - self.last_setpoint, 0) / 1e9
        timeout, land_after = self.p["setpoint_timeout"], self.p["setpoint_lost_land"]
        if age <= timeout:
            return
        t = now_ns / 1e9
        for n, sup in enumerate(self.supervisors):
            if sup.mode != "armed":
                continue
            if math.isnan(self.setpoint_lost_at[n]):
                self.setpoint_lost_at[n] = t
                reference = np.array(np.broadcast_to(self.reference, (self.batch, 4)))
                reference[n, :2] = 0.0                      # level: a held tilt would accelerate on and on
                self.reference = reference
                self._say(n, "warning", f"no setpoint for {age:.2f} s (setpoint_timeout {timeout:g} s): holding "
                          f"level at {reference[n, 3]:.2f} m; landing after {land_after:g} s more without one")
            elif age > timeout + land_after and sup.land(t, float(self.estimator.altitude[n])):
                sup.reason, sup.steered = f"no setpoint for {age:.2f} s: landing", False    # level, not steered
                self._say(n, "warning", f"LANDING: no setpoint for {age:.2f} s (setpoint_timeout + "
                          f"setpoint_lost_land); motors off on touchdown")

    def _setpoints_back(self, seen_ns: float) -> None:
        """A setpoint after a hold for want of them: fly it again (a landing that began goes on)."""
        for n in np.flatnonzero(~np.isnan(self.setpoint_lost_at)):
            if self.supervisors[n].mode == "armed":
                self._say(int(n), "info", f"setpoints again at t = {seen_ns / 1e9:.3f} s: flying them")
            self.setpoint_lost_at[n] = np.nan

    # ------------------------------------------------------------ reports
    def diagnostics(self, now_ns: float) -> dict[str, str]:
        """Vehicle 0's state as /diagnostics key-values: what a program reads (docs/interfaces.md)."""
        def age(t):
            return "never" if math.isnan(t) else f"{max(now_ns - t, 0) / 1e9:.3f}"

        def when(t):
            return "" if t is None or math.isnan(t) else f"{t:.3f}"
        est, sup = self.estimator, self.supervisors[0]
        values = {
            "mode": sup.mode, "reason": sup.reason, "controller": self.law or self.p["controller"],
            "armed_at_s": when(None if self.armed_at_ns is None else self.armed_at_ns / 1e9),
            "armed_at_wall": when(self.armed_at_wall),
            "failsafe_at_s": when(self.failsafe_at[0]), "landed_at_s": when(self.landed_at[0]),
            "setpoint_lost_at_s": when(self.setpoint_lost_at[0]),
            "saturation_share": f"{self.saturated_count / max(self.command_count, 1):.4f}",
            "imu_age_s": age(self.last_imu[0]), "sonar_age_s": age(self.last_sonar[0]),
            "setpoint_age_s": age(self.last_setpoint),
            "rejected_imu": str(self.rejected["imu"]), "rejected_imu_stuck": str(self.rejected["imu_stuck"]),
            "rejected_sonar": str(self.rejected["sonar"]), "rejected_setpoint": str(self.rejected["setpoint"]),
            "setpoint_lag_s": f"{self.setpoint_lag:.4f}", "setpoint_lag_max_s": f"{self.setpoint_lag_max:.4f}",
            "roll_deg": f"{np.degrees(est.euler[0, 0]):.3f}", "pitch_deg": f"{np.degrees(est.euler[0, 1]):.3f}",
            "altitude_m": f"{est.altitude[0]:.3f}",
        }
        integ = self.ctrl.integral
        if integ is not None:
            for axis, v in zip(("roll", "pitch", "yaw", "altitude"), integ[0]):
                values[f"oc_integral_{axis}"] = f"{v:.5f}"
            # In hover the integral cancels the rotors' unknown torque: an estimate of their asymmetry.
            est_asym = asymmetry_from_integrals(self.vehicle, integ[0])
            values["lift_asymmetry_roll"], values["lift_asymmetry_pitch"] = f"{est_asym[0]:.5f}", f"{est_asym[1]:.5f}"
        return values

    def warm_up(self) -> None:
        """Run every call a flight makes once, on a throw-away runtime of the same parameters, so that no
        kernel compiles or loads from numba's cache in flight (tens of milliseconds each: a stall in real
        time). This runtime's state is untouched."""
        rt = ControllerRuntime(self.vehicle, self.p, self.imu_rate, model=self.model, law=self.law,
                               supervised=self.supervised)
        q, w, f = np.array([[1.0, 0.0, 0.0, 0.0]]), np.zeros((1, 3)), np.array([[0.0, 0.0, 9.81]])
        for i, t_ns in enumerate((0, 2_000_000, 4_000_000, 6_000_000)):
            rt.sonar(t_ns, t_ns, np.array([1.0]))
            rt.odometry(t_ns, t_ns, np.array([1.0]))
            rt.setpoint(t_ns / 1e9, t_ns, 1.0, (1.0, 0.0, 0.0, 0.0))
            rt.imu(t_ns / 1e9, t_ns, q, w, f)
            rt.watch(t_ns)
            if i == 0:
                rt.arm(t_ns)         # then the law flies the setpoint (test_runtimes checks nothing is left)
            elif i == 2:
                rt.land()            # the stage-by-stage path of a descent
