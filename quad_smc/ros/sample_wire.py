"""The simulator's sensor messages in one byte buffer, which the fused sampling writes its readings into.

:meth:`quad_sim.runtime.SimRuntime.sample_into` writes each reading at a slot (:mod:`quad_sim.fused`); a
:class:`SampleWire` lays the CDR templates of the IMU, range, odometry, /tf and motor-speed messages out in
one buffer and works out those slots from the places the templates learnt, so that a sample's bytes are
its message's slice, copied out as it is sent. Each template starts 4 bytes past a multiple of 8: CDR
aligns its doubles to 8 counted from the end of the 4-byte encapsulation header, so every double of every
message is then aligned in the buffer too, and the buffer's float64, float32 and int32 views reach them.
"""
from __future__ import annotations

import numpy as np

from quad_sim import fused

_HEADER = 4                     # the encapsulation header: CDR counts alignment from its end

# The slots of each message's groups of fields (Template.places order), w last in the wire's quaternions.
_LAYOUT = {
    "imu": ((fused.IMU_Q + 1, fused.IMU_Q + 2, fused.IMU_Q + 3, fused.IMU_Q),
            tuple(range(fused.IMU_RATES, fused.IMU_RATES + 3)), tuple(range(fused.IMU_FORCE, fused.IMU_FORCE + 3))),
    "range": ((fused.RANGE,),),
    "odometry": (tuple(range(fused.ODOM_POSITION, fused.ODOM_POSITION + 3)) +
                 (fused.ODOM_Q + 1, fused.ODOM_Q + 2, fused.ODOM_Q + 3, fused.ODOM_Q),
                 tuple(range(fused.ODOM_VELOCITY, fused.ODOM_VELOCITY + 3)) +
                 tuple(range(fused.ODOM_RATES, fused.ODOM_RATES + 3))),
    "transform": (tuple(range(fused.TF_POSITION, fused.TF_POSITION + 3)) +
                  (fused.TF_Q + 1, fused.TF_Q + 2, fused.TF_Q + 3, fused.TF_Q),),
    "motors": (tuple(range(fused.MOTOR_SPEEDS, fused.MOTOR_SPEEDS + 4)),),
}
_STAMP = {"imu": fused.IMU_STAMP, "range": fused.SONAR_STAMP, "odometry": fused.ODOM_STAMP,
          "transform": fused.TF_STAMP, "motors": fused.MOTOR_STAMP}


class SampleWire:
    """One vehicle's sensor messages, from its wires (:mod:`.cdr_codecs` templates: ``imu``, ``range``,
    ``odometry``, ``motors`` and, with /tf, ``transform``), in one buffer; ``slots`` (1, SLOTS) says
    :meth:`~quad_sim.runtime.SimRuntime.sample_into` where each reading goes."""

    def __init__(self, wires: dict):
        starts, at = {}, _HEADER
        for name, wire in wires.items():
            starts[name] = at
            at += len(wire.buf)
            at += -(at - _HEADER) % 8
        self.buffer = np.zeros(at + -at % 8, np.uint8)
        self.slots = fused.blank_slots(1)
        self._messages = {}
        for name, wire in wires.items():
            start, size = starts[name], len(wire.buf)
            self.buffer[start:start + size] = np.frombuffer(bytes(wire.buf), np.uint8)
            self._messages[name] = self.buffer[start:start + size]
            self.slots[0, _STAMP[name]] = (start + wire.stamp_at) // 4
            for (offset, kind), columns in zip(wire.places, _LAYOUT[name], strict=True):
                width = 8 if kind == "d" else 4
                if (start + offset) % width:
                    raise ValueError(f"the {name} template's field at byte {offset} is not aligned to {width}")
                for j, column in enumerate(columns):
                    self.slots[0, column] = (start + offset) // width + j

    @classmethod
    def of(cls, owner) -> "SampleWire | None":
        """The wire of a simulator (``owner``'s ``imu_wire``, ``range_wire``, ``odom_wire``, ``motor_wire``
        and ``tf_wire``, CDR templates), or None when they are message objects (``cdr_codec: false``) or
        this machine's byte order is not the wire's."""
        wires = {"imu": owner.imu_wire, "range": owner.range_wire, "odometry": owner.odom_wire,
                 "motors": owner.motor_wire}
        if owner.tf_wire is not None:
            wires["transform"] = owner.tf_wire
        if not fused.NATIVE_LITTLE_ENDIAN or not all(hasattr(w, "places") for w in wires.values()):
            return None
        return cls(wires)

    def message(self, name: str) -> bytes:
        """The bytes of message ``name`` as the last sampling left them."""
        return self._messages[name].tobytes()
