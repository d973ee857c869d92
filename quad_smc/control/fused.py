"""One IMU sample through the whole controller in one compiled call: gate, estimator, law, mixer, saturation.

Each stage is its own numba kernel (:mod:`.estimator`, :mod:`.laws`, :mod:`.controller`), and the runtime
called them one by one, each call paying numba's dispatch (about 40 ns per array argument) and the Python
around it: for one vehicle that was most of the sample. :func:`fly_sample` calls the same kernels from
inside one compiled function, so the numbers are the same, computed in the same order.

The arrays those kernels read and write live in one :class:`Arena`: a float, an integer and a boolean
buffer, with the estimator's, the law's and the controller's attributes re-pointed at views of it. The
call then takes a handful of arguments, and nothing is allocated per sample.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .controller import FlightController, _allocate, _errors
from .estimator import Estimator, _imu_update
from .filters import filter_step
from .laws import PID, AdaptiveSlidingMode, _adapt, _integrate, _sliding
from .safety import imu_gate

PID_LAW, SMC_LAW, ADAPTIVE_LAW, OFFSET_LAW = 0, 1, 2, 3
# What fly_sample runs: all of it; the estimate with the commands zero (no motor turns); the estimate only;
# the law only (on the estimate the call before made, with a setpoint computed in between: a descent's).
WHOLE, IDLE, ESTIMATE, LAW = 0, 1, 2, 3

# The arena's float arrays, in slot order: (owner, attribute) of each, read where it lives.
# 2-D float slots
(PREVIOUS, Q_UNIT, AZ1, AZ2, RZ1, RZ2, EULER, RATES, EULER_RATE, E, DE, M, S, A, VALUE, M_MIN, DZ1, DZ2,
 INVERSE, WRENCH, SPEEDS, SCRATCH, COMMAND) = range(23)
# 1-D float slots
(COEFFS, YAW_RAW, YAW_UNWRAPPED, COS_TILT, ALTITUDE, CLIMB_RATE, RAW, LAM, PHI, I_GAIN, I_LIMIT, BAND,
 DEAD_ZONE, GAMMA, M_MAX, KP, KD, D_COEFFS, BODY, SPIN, TILT, LAST_IMU, SCALARS) = range(23, 46)
# SCALARS: gravity, estimator dt, law dt, u_min, u_max, thrust_min, thrust_max
# the integers: (unused), the flags gated, filtered, law, stuck_limit, then the gate's repeat counts
# the booleans: the gate's verdicts, the mixer's saturation, the runtime's steered, a row per vehicle each


# Inlined: a view made in the caller's body costs half what one returned from a call does (its reference counts).
@njit(cache=True, inline="always")
def _v2(buf, layout, k):
    o, r, c = layout[k, 0], layout[k, 1], layout[k, 2]
    return buf[o:o + r * c].reshape((r, c))


@njit(cache=True, inline="always")
def _v1(buf, layout, k):
    o = layout[k, 0]
    return buf[o:o + layout[k, 1] * layout[k, 2]]


@njit(cache=True)
def fly_sample(q, w, f, reference, seen_ns, fb, layout, ib, bb, prime, d_prime, stage):
    """One IMU sample (q, w, f: (N, 4), (N, 3), (N, 3)) and the setpoint (N, 4) through the arena's state.

    Gated (``ib[1]``): the IMU gate first (:func:`.safety.imu_gate`); when it rejects any vehicle's
    sample nothing else runs, and its counts are returned for the runtime to go on vehicle by vehicle.
    Else the estimator on the unit quaternions (on ``q`` itself, ungated), the errors, the law ``ib[3]``,
    the allocation with its saturation, and each vehicle's tilt ``max(|roll|, |pitch|)`` [rad] into the
    TILT slot for the supervisor; then the speeds into the runtime's command and, supervised, as its
    steering does for vehicles that all fly, ``seen_ns`` into its last_imu and every vehicle steered.
    ``prime``, ``d_prime``: the attitude and the PID's derivative filters start on this sample. ``stage``
    WHOLE runs all of it; IDLE (no vehicle's motors turn) after the estimator only the commands (zero) and,
    supervised, the steering's bookkeeping of vehicles that do not fly (``seen_ns`` into last_imu, none
    steered); ESTIMATE the gate and the estimator alone; LAW all after the estimator (which the ESTIMATE call
    before ran). Returns (invalid, stuck, saturated vehicles, largest tilt [rad]).
    """
    batch = q.shape[0]
    repeats, accepted, saturated, steered = ib[5:5 + batch], bb[:batch], bb[batch:2 * batch], bb[2 * batch:]
    sc = _v1(fb, layout, SCALARS)
    euler, rates, euler_rate = _v2(fb, layout, EULER), _v2(fb, layout, RATES), _v2(fb, layout, EULER_RATE)
    altitude, climb_rate = _v1(fb, layout, ALTITUDE), _v1(fb, layout, CLIMB_RATE)
    if stage != LAW:
        attitude = q
        if ib[1]:
            q_unit = _v2(fb, layout, Q_UNIT)
            invalid, stuck = imu_gate(q, w, f, _v2(fb, layout, PREVIOUS), repeats, ib[4], accepted, q_unit)
            if invalid + stuck:
                return invalid, stuck, 0, 0.0
            attitude = q_unit
        _imu_update(attitude, w, f, ib[2] != 0, prime, _v1(fb, layout, COEFFS), _v2(fb, layout, AZ1),
                    _v2(fb, layout, AZ2), _v2(fb, layout, RZ1), _v2(fb, layout, RZ2), _v1(fb, layout, YAW_RAW),
                    _v1(fb, layout, YAW_UNWRAPPED), sc[0], sc[1], euler, rates, euler_rate,
                    _v1(fb, layout, COS_TILT), altitude, climb_rate, _v1(fb, layout, RAW))
    if stage == ESTIMATE:
        return 0, 0, 0, 0.0
    if stage == IDLE:
        command, last_imu = _v2(fb, layout, COMMAND), _v1(fb, layout, LAST_IMU)
        for n in range(batch):
            for j in range(4):
                command[n, j] = 0.0
            if ib[1]:
                last_imu[n] = seen_ns
                steered[n] = False
        return 0, 0, 0, 0.0
    e, de, a = _v2(fb, layout, E), _v2(fb, layout, DE), _v2(fb, layout, A)
    _errors(euler, euler_rate, altitude, climb_rate, reference, e, de)
    law = ib[3]
    if law == PID_LAW:
        # numpy's kp * e + kd * lowpass(de), element by element (the filter's state flat, as LowPass keeps it)
        z1, z2 = _v1(fb, layout, DZ1), _v1(fb, layout, DZ2)
        kp, kd, c = _v1(fb, layout, KP), _v1(fb, layout, KD), _v1(fb, layout, D_COEFFS)
        for n in range(e.shape[0]):
            for j in range(4):
                y = filter_step(de[n, j], z1, z2, n * 4 + j, c[0], c[1], c[2], c[3], c[4], d_prime)
                a[n, j] = kp[j] * e[n, j] + kd[j] * y
    else:
        s, m = _v2(fb, layout, S), _v2(fb, layout, M)
        _sliding(e, de, _v1(fb, layout, LAM), m, _v1(fb, layout, PHI), s, a)
        if law == ADAPTIVE_LAW:
            _adapt(s, _v1(fb, layout, DEAD_ZONE), _v1(fb, layout, GAMMA), sc[2], saturated, m,
                   _v2(fb, layout, M_MIN), _v1(fb, layout, M_MAX))
    if law == PID_LAW or law == OFFSET_LAW:
        _integrate(e, sc[2], saturated, _v2(fb, layout, VALUE), _v1(fb, layout, I_GAIN), _v1(fb, layout, I_LIMIT),
                   _v1(fb, layout, BAND), a)
    speeds = _v2(fb, layout, SPEEDS)
    _allocate(a, euler, euler_rate, speeds, _v1(fb, layout, BODY), _v1(fb, layout, SPIN), _v2(fb, layout, INVERSE),
              sc[3], sc[4], sc[5], sc[6], _v2(fb, layout, WRENCH), speeds, saturated, _v2(fb, layout, SCRATCH))
    tilt, command, last_imu = _v1(fb, layout, TILT), _v2(fb, layout, COMMAND), _v1(fb, layout, LAST_IMU)
    n_saturated, max_tilt = 0, 0.0
    for n in range(batch):
        tilt[n] = max(abs(euler[n, 0]), abs(euler[n, 1]))
        max_tilt = max(max_tilt, tilt[n])
        for j in range(4):
            command[n, j] = speeds[n, j]
        if ib[1]:                                   # supervised: the runtime's steering bookkeeping
            last_imu[n] = seen_ns
            steered[n] = True
        n_saturated += saturated[n]
    return 0, 0, n_saturated, max_tilt


class Arena:
    """Float slots in one buffer, each a view; an owner's attribute re-pointed at its slot keeps its values."""

    def __init__(self, arrays: list[np.ndarray]):
        sizes = [a.size for a in arrays]
        self.buffer = np.zeros(sum(sizes))
        self.layout = np.zeros((len(arrays), 3), dtype=np.int64)
        self.views, offset = [], 0
        for k, a in enumerate(arrays):
            rows, cols = (a.shape[0], a.shape[1]) if a.ndim == 2 else (a.size, 1)
            self.layout[k] = offset, rows, cols
            view = self.buffer[offset:offset + a.size].reshape(a.shape)
            view[...] = a
            self.views.append(view)
            offset += a.size


class SampleStep:
    """:func:`fly_sample` bound to one estimator, one controller and the runtime (``quad_smc.control.runtime``)
    whose command, last_imu and steered rows it writes; supervised, with the runtime's IMU gate (its last
    samples, repeat counts, verdicts, unit quaternions and ``stuck_limit``). Building it moves their arrays
    into its arena; they keep their values and stay where their owners find them."""

    def __init__(self, est: Estimator, ctrl: FlightController, runtime: object | None, stuck_limit: int = 0):
        law, m, batch = ctrl.law, ctrl.mixer, ctrl.batch
        self.ctrl, self.law = ctrl, law
        gate = runtime if runtime is not None and runtime.supervised else None
        af, rf = est.angle_filter, est.rate_filter
        self.filters = (af, rf)
        integ = law.integrator
        pid = isinstance(law, PID)
        self.derivative = law.derivative_filter if pid else None
        kind = (PID_LAW if pid else ADAPTIVE_LAW if isinstance(law, AdaptiveSlidingMode)
                else OFFSET_LAW if integ is not None else SMC_LAW)
        rows4, axes, rows3 = np.zeros((batch, 4)), np.zeros(4), np.zeros((1, 3))
        # (owner, attribute) to re-point, or an array to copy (read only), per slot in slot order
        slots = [
            (gate, "_previous") if gate else np.zeros((batch, 10)), (gate, "_q_unit") if gate else rows4,
            *(((af, "z1"), (af, "z2"), (rf, "z1"), (rf, "z2")) if af else (rows3,) * 4),
            (est, "euler"), (est, "rates"), (est, "euler_rate"), (ctrl, "_e"), (ctrl, "_de"),
            (law, "M") if not pid else rows4, (law, "s") if not pid else rows4,
            (law, "_a") if not pid else rows4, (integ, "value") if integ else rows4,
            (law, "M_min") if kind == ADAPTIVE_LAW else rows4,
            (self.derivative, "z1") if pid else rows4, (self.derivative, "z2") if pid else rows4,
            np.ascontiguousarray(m.inverse), (ctrl, "wrench"), (ctrl, "speeds"), (ctrl, "_scratch"),
            (runtime, "command") if runtime else rows4,
            # 1-D
            est._coeffs, (est, "_yaw_raw"), (est, "_yaw_unwrapped"), (est, "_cos_tilt"), (est, "altitude"),
            (est, "climb_rate"), (est, "_raw"),
            law.lam if not pid else axes, law.phi if not pid else axes,
            integ.gain if integ else axes, integ.limit if integ else axes, integ.band if integ else axes,
            *((law.dead_zone, law.gamma, law.M_max) if kind == ADAPTIVE_LAW else (axes,) * 3),
            *((np.broadcast_to(law.kp, 4), np.broadcast_to(law.kd, 4),
               np.array(self.derivative.b + self.derivative.a)) if pid else (axes, axes, np.zeros(5))),
            ctrl._body, np.asarray(ctrl.vehicle.spin, float), np.zeros(batch),
            (runtime, "last_imu") if runtime else np.zeros(batch),
            np.array([est.gravity, est.dt, law.dt, m.u_min, m.u_max, m.thrust_min, m.thrust_max]),
        ]
        arrays = [np.asarray(getattr(*s) if isinstance(s, tuple) else s, float) for s in slots]
        self.arena = arena = Arena(arrays)
        for s, view in zip(slots, arena.views):
            if isinstance(s, tuple):
                setattr(*s, view)
        self.tilt = arena.views[TILT]
        self.ints = np.zeros(5 + batch, dtype=np.int64)
        self.ints[1:5] = gate is not None, af is not None, kind, stuck_limit
        self.bools = np.zeros(3 * batch, dtype=np.bool_)
        for k, (owner, name) in enumerate(((gate, "_repeats"), (gate, "_accepted"), (ctrl, "saturated"),
                                           (runtime, "_steered"))):
            view = self.ints[5:] if k == 0 else self.bools[(k - 1) * batch:k * batch]
            if owner is not None:
                view[...] = getattr(owner, name)
                setattr(owner, name, view)
        self.saturated, self.max_tilt = 0, 0.0

    def current(self, ctrl: FlightController) -> bool:
        """Still bound to the controller and law in use."""
        return ctrl is self.ctrl and ctrl.law is self.law

    def __call__(self, q: np.ndarray, w: np.ndarray, f: np.ndarray, reference: np.ndarray,
                 seen_ns: float, stage: int = WHOLE) -> tuple[int, int]:
        """One sample of every vehicle; (invalid, stuck) from the gate. Both 0: the commands are in the
        controller's ``speeds`` and the runtime's ``command``, the tilts in :attr:`tilt` (the largest in
        :attr:`max_tilt`), the number of saturated vehicles in :attr:`saturated`. ``stage``: what of it runs
        (:func:`fly_sample`)."""
        prime, d_prime = self.primes()
        return self.took(*fly_sample(q, w, f, reference, float(seen_ns), self.arena.buffer, self.arena.layout,
                                     self.ints, self.bools, prime, d_prime, stage), stage)

    def primes(self) -> tuple[bool, bool]:
        """``prime`` and ``d_prime`` of :func:`fly_sample`: whether the attitude's and the PID's derivative
        filters start on this sample (a kernel that calls it takes them from here)."""
        af, d = self.filters[0], self.derivative
        return af is not None and not af.primed, d is not None and not d.primed

    def took(self, invalid: int, stuck: int, saturated: int, max_tilt: float, stage: int) -> tuple[int, int]:
        """What :func:`fly_sample` returned (``stage`` as it was called), kept: the filters that a sample went
        through primed; (invalid, stuck)."""
        self.saturated, self.max_tilt = saturated, max_tilt
        if not (invalid or stuck):
            af, rf = self.filters
            if af is not None and stage != LAW:
                af.primed = rf.primed = True
            if self.derivative is not None and stage in (WHOLE, LAW):
                self.derivative.primed = True
        return invalid, stuck
