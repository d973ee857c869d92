"""The attitude controller's fused IMU sample: CDR bytes in, command bytes out, in one compiled call.

A sample that needs no supervisor between its stages (steady: every vehicle armed on the tracker's setpoint,
none due a failsafe; or idle: no vehicle's motors turn; :meth:`quad_smc.control.runtime.ControllerRuntime
.fused_sample`) is decoded as
:func:`.cdr_codecs.decode_imu_into` decodes it, flown through the fused sample
(:func:`quad_smc.control.fused.fly_sample`), and the command it computes is written with the sample's stamp
into the command's template bytes (:class:`.cdr_codecs.JointStateWire`), which the node then publishes. The
same kernels run in the same order as decoding, :meth:`ControllerRuntime.imu` and packing one after the
other, so the numbers are theirs; what goes is the Python between the three calls.
"""
from __future__ import annotations

import copy
import struct
import sys

import numpy as np
from numba import njit

from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu

from ..control.fused import COMMAND, SampleStep, fly_sample
from ..control.runtime import ControllerRuntime
from .cdr_codecs import JointStateWire, _imu_little_endian

_STAMP = struct.Struct("<iI")


@njit(cache=True)
def _fly_bytes(raw, sample, reference, seen_ns, fb, layout, ib, bb, prime, d_prime, stage, out, stamp_at, speeds_at):
    """One vehicle's IMU bytes ``raw`` decoded into ``sample`` (11,), flown (:func:`fly_sample` on its views);
    unless the gate rejected it, the command and the stamp written into ``out`` (the command's bytes) at
    ``speeds_at`` and ``stamp_at``. Returns (read, invalid, stuck, saturated, max_tilt): read False for bytes
    the compiled decoder does not read (nothing else ran)."""
    read, sec, nanosec = _imu_little_endian(raw, sample)
    if not read:
        return False, 0, 0, 0, 0.0
    q, w, f = sample[0:4].reshape((1, 4)), sample[5:8].reshape((1, 3)), sample[8:11].reshape((1, 3))
    invalid, stuck, saturated, max_tilt = fly_sample(q, w, f, reference, seen_ns, fb, layout, ib, bb, prime,
                                                     d_prime, stage)
    if invalid + stuck == 0:
        for i in range(8):                      # the stamp as the sample's bytes have it (little-endian both)
            out[stamp_at + i] = raw[4 + i]
        speeds, at = fb.view(np.uint8), layout[COMMAND, 0] * 8
        for i in range(32):
            out[speeds_at + i] = speeds[at + i]
    return True, invalid, stuck, saturated, max_tilt


class FusedWire:
    """:func:`_fly_bytes` writing into ``command_wire``'s bytes (a JointStateWire of four speeds).

    On a little-endian host only (the speeds are copied as they lie in memory); :meth:`of` says None
    elsewhere, and for message objects (``cdr_codec`` false).
    """

    def __init__(self, command_wire: JointStateWire):
        self.wire = command_wire
        self.out = np.frombuffer(command_wire.buf, np.uint8)        # writes land in the template's bytes
        self.stamp_at, self.speeds_at = command_wire.stamp_at, command_wire.places[0][0]

    @classmethod
    def of(cls, command_wire, runtime: ControllerRuntime) -> FusedWire | None:
        """For the commands of ``command_wire`` and the samples of ``runtime``, warmed up (:meth:`warm_up`)."""
        if sys.byteorder != "little" or not isinstance(command_wire, JointStateWire):
            return None
        wire = cls(command_wire)
        wire.warm_up(runtime)
        return wire

    @staticmethod
    def stamp(raw) -> tuple[int, int] | None:
        """(sec, nanosec) of little-endian IMU bytes, None for anything else (a message, big-endian bytes)."""
        if type(raw) is bytes and len(raw) >= 16 and raw[0] == 0 and raw[1] == 1:
            return _STAMP.unpack_from(raw, 4)
        return None

    def __call__(self, step: SampleStep, reference: np.ndarray, stage: int, raw: bytes, sample: np.ndarray,
                 seen_ns: float) -> tuple[int, int] | None:
        """``step`` (one vehicle's) with ``reference`` and ``stage`` (what ControllerRuntime.fused_sample gave)
        on the IMU bytes ``raw``, decoded into ``sample`` (11,: the layout of decode_imu_into); (invalid, stuck)
        from its gate, both 0 with the command in :meth:`command`. None: bytes it does not read, nothing ran."""
        prime, d_prime = step.primes()
        read, invalid, stuck, saturated, max_tilt = _fly_bytes(
            raw, sample, reference, float(seen_ns), step.arena.buffer, step.arena.layout, step.ints, step.bools,
            prime, d_prime, stage, self.out, self.stamp_at, self.speeds_at)
        if not read:
            return None
        return step.took(invalid, stuck, saturated, max_tilt, stage)

    def warm_up(self, runtime) -> None:
        """Compile (or load from numba's cache) the kernel now, on a throw-away runtime of ``runtime``'s
        parameters, armed on a setpoint, and a copy of the template: no state of either is touched, and the
        first fused sample of a flight does not wait (a compile there stalls the stack for a second)."""
        rt = ControllerRuntime(runtime.vehicle, runtime.p, runtime.imu_rate, model=runtime.model, law=runtime.law)
        rt.arm(0)
        rt.setpoint(0.0, 0, 1.0, (1.0, 0.0, 0.0, 0.0))
        imu = Imu()
        imu.orientation.w, imu.linear_acceleration.z = 1.0, 9.81
        spare = copy.copy(self.wire)
        spare.buf = bytearray(self.wire.buf)            # the template's bytes untouched
        spare = FusedWire(spare)
        for t_ns in (2_000_000, 4_000_000):
            imu.header.stamp.nanosec = t_ns
            fused = rt.fused_sample(t_ns / 1e9, t_ns)
            assert fused is not None, "the warm-up's runtime is not steady"
            rt.fused_done(t_ns / 1e9, t_ns, *spare(*fused, serialize_message(imu), np.zeros(11), t_ns),
                          np.zeros((1, 3)), np.array([[0.0, 0.0, 9.81]]))

    def command(self) -> bytes:
        """The command the last fused sample computed, stamped with that sample's stamp."""
        return bytes(self.wire.buf)
