"""Rigid-body quadrotor plant: per-rotor lift and drag, rotor inertia, motor lag.

State of one vehicle, a row of ``(N, 17)`` (batch first):

====  ========  =============================================
0:3   position  world ENU [m], z up, ground at z = 0
3:6   velocity  world [m/s]
6:10  attitude  unit quaternion (w, x, y, z), body FLU to world
10:13 rates     body angular velocity p, q, r [rad/s]
13:17 rotors    rotor speeds omega_i [rad/s]
====  ========  =============================================

The equations (``docs/plant.md``): rotor i gives lift ``k_i w_i^2`` along body z
and drag torque ``alpha_i w_i^2`` against its spin; the body feels the
reaction ``-d_i (alpha_i w_i^2 + J dw_i/dt)`` about z and the gyroscopic
torque ``-J Omega_r (w x e_z)`` with ``Omega_r = sum d_i w_i``. Integration is
fixed-step RK4 in a numba kernel that loops over the batch, so batch size 1
costs a few microseconds and a thousand vehicles cost well under a millisecond.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit

from .rotation import euler_to_quat
from .vehicle import ROTORS, RotorSet, Vehicle

STATE_SIZE = 13 + ROTORS
POS, VEL, QUAT, RATE, ROTOR = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13), slice(13, 17)
# The vehicle's frame constants the integrator reads, in the order of Plant._frame (_rk4_frame).
_FRAME = ("positions", "spin", "inertia", "body_drag", "mass", "rotor_inertia", "motor_time_constant", "gravity",
          "h_force", "rotor_speed_max")


@njit(cache=True)
def _derivative(x, cmd, k, alpha, pos, spin, mass, inertia, J, tau_m, g, drag, h_force, ext, dx):
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    p, q, r = x[10], x[11], x[12]
    # rotation matrix body -> world
    r00 = 1 - 2 * (qy * qy + qz * qz); r01 = 2 * (qx * qy - qw * qz); r02 = 2 * (qx * qz + qw * qy)
    r10 = 2 * (qx * qy + qw * qz); r11 = 1 - 2 * (qx * qx + qz * qz); r12 = 2 * (qy * qz - qw * qx)
    r20 = 2 * (qx * qz - qw * qy); r21 = 2 * (qy * qz + qw * qx); r22 = 1 - 2 * (qx * qx + qy * qy)

    thrust = 0.0; tx = 0.0; ty = 0.0; tz = 0.0; omega_r = 0.0; speed_sum = 0.0
    for i in range(4):
        w = x[13 + i]
        wd = (cmd[i] - w) / tau_m if tau_m > 0.0 else 0.0
        dx[13 + i] = wd
        f = k[i] * w * w
        thrust += f
        tx += pos[i, 1] * f
        ty -= pos[i, 0] * f
        tz -= spin[i] * (alpha[i] * w * w + J * wd)   # reaction of drag and of spinning up
        omega_r += spin[i] * w
        speed_sum += abs(w)

    vx, vy, vz = x[3], x[4], x[5]
    bx = r00 * vx + r10 * vy + r20 * vz             # body-frame velocity for drag terms
    by = r01 * vx + r11 * vy + r21 * vz
    bz = r02 * vx + r12 * vy + r22 * vz
    fx = -(drag[0] + h_force * speed_sum) * bx
    fy = -(drag[1] + h_force * speed_sum) * by
    fz = thrust - drag[2] * bz
    dx[0] = vx; dx[1] = vy; dx[2] = vz
    dx[3] = (r00 * fx + r01 * fy + r02 * fz + ext[0]) / mass
    dx[4] = (r10 * fx + r11 * fy + r12 * fz + ext[1]) / mass
    dx[5] = (r20 * fx + r21 * fy + r22 * fz + ext[2]) / mass - g

    ix, iy, iz = inertia[0], inertia[1], inertia[2]
    tx += -J * omega_r * q + ext[3]                 # gyroscopic: -J Omega_r (w x e_z)
    ty += J * omega_r * p + ext[4]
    tz += ext[5]
    dx[10] = (tx - (iz - iy) * q * r) / ix          # Euler: I dw = tau - w x I w
    dx[11] = (ty - (ix - iz) * r * p) / iy
    dx[12] = (tz - (iy - ix) * p * q) / iz
    dx[6] = 0.5 * (-qx * p - qy * q - qz * r)       # dq = q (x) (0, w) / 2
    dx[7] = 0.5 * (qw * p + qy * r - qz * q)
    dx[8] = 0.5 * (qw * q - qx * r + qz * p)
    dx[9] = 0.5 * (qw * r + qx * q - qy * p)


# Inlined into their callers (numba's inlining: the same operations): a call of nineteen arrays costs more
# than the four derivatives it makes.
@njit(cache=True, inline="always")
def _rk4_batch(X, CMD, K, ALPHA, POS_, SPIN, MASS, INERTIA, J, TAU_M, G, DRAG, H_FORCE, EXT,
               SPEED_MAX, dt, steps, OUT, ACC, WORK):
    """``steps`` RK4 steps of every vehicle from X into OUT (which may be X), the command held; the frame
    arguments in capitals have a row per vehicle (one batch may mix vehicles). ``WORK`` (7, 17) is the
    integrator's work space (nothing is allocated per step)."""
    for s in range(steps):
        _rk4_step(X if s == 0 else OUT, CMD, K, ALPHA, POS_, SPIN, MASS, INERTIA, J, TAU_M, G, DRAG, H_FORCE, EXT,
                  SPEED_MAX, dt, OUT, ACC, WORK)


@njit(cache=True)
def _rk4_frame(X, CMD, K, ALPHA, EXT, FRAME, dt, steps, OUT, ACC, WORK):
    """:func:`_rk4_batch` with the frame's constant arrays read from one buffer (:meth:`Plant._frame_views`'s
    layout): a call takes a few arrays, not eighteen (numba's dispatch costs about 0.1 us per array)."""
    n = X.shape[0]
    POS_, SPIN = FRAME[:12 * n].reshape((n, 4, 3)), FRAME[12 * n:16 * n].reshape((n, 4))
    INERTIA, DRAG = FRAME[16 * n:19 * n].reshape((n, 3)), FRAME[19 * n:22 * n].reshape((n, 3))
    MASS, J, TAU_M = FRAME[22 * n:23 * n], FRAME[23 * n:24 * n], FRAME[24 * n:25 * n]
    G, H_FORCE, SPEED_MAX = FRAME[25 * n:26 * n], FRAME[26 * n:27 * n], FRAME[27 * n:28 * n]
    _rk4_batch(X, CMD, K, ALPHA, POS_, SPIN, MASS, INERTIA, J, TAU_M, G, DRAG, H_FORCE, EXT, SPEED_MAX, dt, steps,
               OUT, ACC, WORK)


@njit(cache=True, inline="always")
def _rk4_step(X, CMD, K, ALPHA, POS_, SPIN, MASS, INERTIA, J, TAU_M, G, DRAG, H_FORCE, EXT,
              SPEED_MAX, dt, OUT, ACC, WORK):
    n, m = X.shape[0], STATE_SIZE        # a constant: the loops over the state unroll
    k1, k2, k3, k4, xt, x0, cmd = WORK[0], WORK[1], WORK[2], WORK[3], WORK[4], WORK[5], WORK[6, :4]
    for b in range(n):
        pos, spin, mass, inertia, drag = POS_[b], SPIN[b], MASS[b], INERTIA[b], DRAG[b]
        j_r, tau_m, g, h_force = J[b], TAU_M[b], G[b], H_FORCE[b]
        for i in range(4):
            c = CMD[b, i]
            if not c > 0.0:                          # also catches NaN: a NaN command stops the rotor
                c = 0.0
            cmd[i] = min(c, SPEED_MAX[b])
        for j in range(m):
            x0[j] = X[b, j]
        if tau_m <= 0.0:
            for i in range(4):
                x0[13 + i] = cmd[i]
        k_b = K[b]; a_b = ALPHA[b]; e_b = EXT[b]
        _derivative(x0, cmd, k_b, a_b, pos, spin, mass, inertia, j_r, tau_m, g, drag, h_force, e_b, k1)
        for j in range(m):
            xt[j] = x0[j] + 0.5 * dt * k1[j]
        _derivative(xt, cmd, k_b, a_b, pos, spin, mass, inertia, j_r, tau_m, g, drag, h_force, e_b, k2)
        for j in range(m):
            xt[j] = x0[j] + 0.5 * dt * k2[j]
        _derivative(xt, cmd, k_b, a_b, pos, spin, mass, inertia, j_r, tau_m, g, drag, h_force, e_b, k3)
        for j in range(m):
            xt[j] = x0[j] + dt * k3[j]
        _derivative(xt, cmd, k_b, a_b, pos, spin, mass, inertia, j_r, tau_m, g, drag, h_force, e_b, k4)
        for j in range(m):
            OUT[b, j] = x0[j] + dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        norm = np.sqrt(OUT[b, 6] ** 2 + OUT[b, 7] ** 2 + OUT[b, 8] ** 2 + OUT[b, 9] ** 2)
        for j in range(6, 10):
            OUT[b, j] /= norm
        # Ground contact: the plane z = 0 stops the vehicle; while pressed onto it
        # (not climbing) it rests: no sliding, no rotation.
        if OUT[b, 2] <= 0.0:
            OUT[b, 2] = 0.0
            if OUT[b, 5] <= 0.0:
                for j in (3, 4, 5, 10, 11, 12):
                    OUT[b, j] = 0.0
        for j in range(3):
            ACC[b, j] = (OUT[b, 3 + j] - x0[3 + j]) / dt


class Plant:
    """A batch of N quadrotors, each with its own rotor truth: of one vehicle type, or a row per vehicle
    (a fleet: ``Plant([large, small])``).

    ``step(state, command)`` advances ``(N, 17)`` states by ``dt`` with rotor
    speed commands ``(N, 4)`` held constant over the step (zero-order hold). Rows never mix: a vehicle's
    state is the same, bit for bit, whether it flies alone or in a batch.
    """

    def __init__(self, vehicle: Vehicle | Sequence[Vehicle], rotors: RotorSet | None = None, batch: int = 1,
                 dt: float = 1e-3, k: np.ndarray | None = None, alpha: np.ndarray | None = None):
        """``vehicle`` one type for the whole batch, or one per row (then ``batch`` is their count and each
        row's rotors default to its vehicle's nominal ones)."""
        rows = [vehicle] * int(batch) if isinstance(vehicle, Vehicle) else list(vehicle)
        batch = len(rows)
        self.vehicle, self.vehicles, self.batch, self.dt = rows[0], rows, batch, float(dt)
        nominal_k = np.array([v.nominal.k for v in rows]) if rotors is None else rotors.k
        nominal_alpha = np.array([v.nominal.alpha for v in rows]) if rotors is None else rotors.alpha
        # Own, writable copies: faults change them in flight (loss of effectiveness).
        self.k = np.array(np.broadcast_to(nominal_k if k is None else k, (batch, ROTORS)), dtype=float)
        self.alpha = np.array(np.broadcast_to(nominal_alpha if alpha is None else alpha, (batch, ROTORS)),
                              dtype=float)
        #: external force (world, N) and torque (body, N m) per vehicle, e.g. gusts
        self.external_wrench = np.zeros((batch, 6))
        #: world acceleration over the last step (for the accelerometer)
        self.accel = np.zeros((batch, 3))
        self._work = np.zeros((7, STATE_SIZE))      # the integrator's stages, rewritten by every step
        # The frame's constants, a row per vehicle, in one buffer (_rk4_frame reads it), each a view of it.
        self._frame = np.concatenate([np.ravel([getattr(v, name) for v in rows]).astype(float) for name in _FRAME])
        (self._pos, self._spin, self._inertia, self._drag, self._mass, self._rotor_inertia, self._tau_m,
         self._gravity, self._h_force, self._speed_max) = self._frame_views(batch)

    def adopt(self, k, alpha, external_wrench, accel, frame, work) -> None:
        """Keep these arrays, views of a caller's buffer (quad_sim.fused) of its own shapes holding its values,
        as its lift and drag coefficients, external wrench, acceleration, frame constants and work space."""
        self.k, self.alpha, self.external_wrench, self.accel, self._frame, self._work = (
            k, alpha, external_wrench, accel, frame, work)
        (self._pos, self._spin, self._inertia, self._drag, self._mass, self._rotor_inertia, self._tau_m,
         self._gravity, self._h_force, self._speed_max) = self._frame_views(self.batch)

    def _frame_views(self, n: int) -> list[np.ndarray]:
        views, at = [], 0
        for shape in ((n, 4, 3), (n, 4), (n, 3), (n, 3)) + ((n,),) * 6:
            size = int(np.prod(shape))
            views.append(self._frame[at:at + size].reshape(shape))
            at += size
        return views

    def initial_state(self, position=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0),
                      rotor_speed=0.0, velocity=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0)) -> np.ndarray:
        """States for the whole batch (each argument broadcasts over it)."""
        x = np.zeros((self.batch, STATE_SIZE))
        x[:, POS] = position
        x[:, VEL] = velocity
        x[:, QUAT] = euler_to_quat(np.broadcast_to(np.asarray(euler, float), (self.batch, 3)))
        x[:, RATE] = rates
        x[:, ROTOR] = rotor_speed
        return x

    def step(self, state: np.ndarray, command: np.ndarray, dt: float | None = None,
             out: np.ndarray | None = None, steps: int = 1) -> np.ndarray:
        """Advance by ``steps`` steps of ``dt`` (the command held); returns the new state (``out`` when given,
        may be ``state``). Several steps in one call give the same state, bit for bit, as one call each."""
        if out is None:
            out = np.empty_like(state)
        _rk4_frame(state, command, self.k, self.alpha, self.external_wrench, self._frame,
                   self.dt if dt is None else dt, steps, out, self.accel, self._work)
        return out

    # Quantities the model predicts, used by tests, sensors and docs.
    def wrench(self, state: np.ndarray) -> np.ndarray:
        """Thrust and body torques (T, tau_x, tau_y, tau_z) of the rotors at steady speed, (N, 4)."""
        w2 = state[:, ROTOR] ** 2
        f = self.k * w2
        return np.stack([f.sum(1), (f * self._pos[:, :, 1]).sum(1), -(f * self._pos[:, :, 0]).sum(1),
                         -(self.alpha * w2 * self._spin).sum(1)], axis=1)
