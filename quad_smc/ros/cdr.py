"""CDR, the bytes of a ROS 2 message on the wire: the layout rules, and the templates :mod:`.cdr_codecs` fills in.

CDR (XCDR1, what rmw_fastrtps and rmw_cyclonedds send for these types): a
4-byte encapsulation header (``00 01`` little-endian, ``00 00`` big-endian),
then the fields, each aligned to its size counted from the end of that header.

A :class:`Template` is a message serialized by rclpy once, with the places of
the fields that change learnt from rclpy's own output (serialized with the
field at two marker values) rather than computed here; packing writes only
those fields into a copy of the bytes.
"""
from __future__ import annotations

import copy
import re
import struct

from rclpy.serialization import deserialize_message, serialize_message

ENDIAN = {b"\x00\x01": "<", b"\x00\x00": ">"}
STAMP = {"<": struct.Struct("<iI"), ">": struct.Struct(">iI")}
COUNT = {"<": struct.Struct("<I"), ">": struct.Struct(">I")}
_MARKERS = (1.5, -1.5)                                # a field set to each, to find its place
_SEC, _NANOSEC = 1_234_567_890, 987_654_321           # a stamp to find in a serialization


def align(pos: int, size: int) -> int:
    """Next offset aligned to ``size``, counted from the end of the encapsulation header."""
    return 4 + (-(-(pos - 4) // size) * size)


def skip_string(buf, pos: int, e: str) -> int:
    """The offset after the string at ``pos`` (its length aligned to 4, the length counting the NUL)."""
    pos = align(pos, 4)
    return pos + 4 + COUNT[e].unpack_from(buf, pos)[0]


def endianness(buf) -> str | None:
    """``<`` or ``>`` for CDR bytes this module reads; None for another encapsulation, or a message object."""
    if not isinstance(buf, (bytes, bytearray, memoryview)):
        return None
    return ENDIAN.get(bytes(buf[:2]))


def _parent(msg, path: str):
    """The object holding the last name of ``path`` (``a.b[0].c``: ``msg.a.b[0]``), and that name."""
    *parents, name = path.split(".")
    obj = msg
    for p in parents:
        m = re.fullmatch(r"(\w+)\[(\d+)\]", p)
        obj = getattr(obj, m.group(1))[int(m.group(2))] if m else getattr(obj, p)
    return obj, name


def _set(msg, path: str, value):
    """``msg`` with the field at ``path`` (or the first element of the sequence there) set to ``value``."""
    obj, name = _parent(msg, path)
    current = getattr(obj, name)
    if isinstance(current, (float, int)):
        setattr(obj, name, value)
    else:
        setattr(obj, name, [value] + list(current)[1:])
    return msg


def _exact(raw: bytes, msg_type) -> bytes:
    """``raw`` without trailing bytes past the message.

    rclpy's ``serialize_message`` sizes its buffer by an estimate and may return a few bytes more
    than the message (a JointState comes back 4 bytes long); the middleware ignores them, strict
    readers (rosbags) refuse them. The shortest prefix that still deserializes to the same message
    is the message.
    """
    whole = deserialize_message(raw, msg_type)
    n = len(raw)
    while n > 4:
        try:
            if deserialize_message(raw[:n - 1], msg_type) != whole:
                break
        except Exception:  # noqa: BLE001 - too short: the serializer says so with its own exception
            break
        n -= 1
    return raw[:n]


def _find(plus: bytes, minus: bytes, want_plus: bytes, want_minus: bytes, what: str, msg) -> int:
    """The one offset where ``plus`` holds ``want_plus`` and ``minus`` holds ``want_minus``."""
    n = len(want_plus)           # the fields placed here (float32, float64, a stamp) are 4-aligned
    at = [i for i in range(4, len(plus) - n + 1, 4) if plus[i:i + n] == want_plus and minus[i:i + n] == want_minus]
    if plus[:2] != b"\x00\x01" or len(at) != 1:
        raise ValueError(f"cannot place {what} in the little-endian CDR of {type(msg).__name__}")
    return at[0]


class Template:
    """A message serialized once, with the places of its stamp and of its changing fields learnt.

    ``fields``: ``(path, count)`` or ``(path, count, kind)`` per group that :meth:`pack` fills, in
    order: ``path`` names the first field of the group (``"orientation.x"``, ``"transforms[0]
    .transform.translation.x"``; a sequence such as ``"velocity"`` means its first element and must
    not be empty), ``count`` how many consecutive fields it fills, ``kind`` ``d`` (float64, the
    default) or ``f`` (float32). ``stamp``: the path of the builtin_interfaces/Time that :meth:`pack`
    sets, or None.
    """

    def __init__(self, msg, fields, stamp: str | None = "header.stamp"):
        msg = copy.deepcopy(msg)
        self._groups = []               # (offset, struct) per group of fields
        for field in fields:
            path, count, kind = (*field, "d")[:3]
            # Serialized with the field at two markers, the two differ where it is (and maybe in padding
            # bytes, which the serializer does not clear): whatever else the message holds.
            plus, minus = (serialize_message(_set(msg, path, v)) for v in _MARKERS)
            at = _find(plus, minus, *(struct.pack("<" + kind, v) for v in _MARKERS), f"field {path!r}", msg)
            self._groups.append((at, struct.Struct(f"<{count}{kind}")))
        self.stamp_at = None
        if stamp is not None:
            t, _ = _parent(msg, stamp + ".sec")
            t.sec, t.nanosec = _SEC, _NANOSEC
            plus = serialize_message(msg)
            t.sec, t.nanosec = _SEC + 1, _NANOSEC + 1
            minus = serialize_message(msg)
            self.stamp_at = _find(plus, minus, STAMP["<"].pack(_SEC, _NANOSEC),
                                  STAMP["<"].pack(_SEC + 1, _NANOSEC + 1), f"stamp {stamp!r}", msg)
            t.sec = t.nanosec = 0
        self.buf = bytearray(_exact(serialize_message(msg), type(msg)))

    @property
    def places(self) -> list[tuple[int, str]]:
        """(offset in :attr:`buf`, ``struct`` kind ``d`` or ``f``) of each group's first field, in the order
        of ``fields``; the stamp's seconds are at :attr:`stamp_at`, its nanoseconds 4 bytes on."""
        return [(at, st.format[-1]) for at, st in self._groups]

    def pack(self, sec: int, nanosec: int, *groups) -> bytes:
        """Bytes with this stamp and each group of values (wire order) at its place."""
        buf = self.buf
        if self.stamp_at is not None:
            STAMP["<"].pack_into(buf, self.stamp_at, sec, nanosec)
        for (at, st), values in zip(self._groups, groups):
            st.pack_into(buf, at, *values)
        return bytes(buf)

    def pack_one(self, sec: int, nanosec: int, *values) -> bytes:
        """:meth:`pack` of a template of one group, its values (wire order) the arguments: without the loop
        over groups and their tuples (the busy messages, hundreds a second)."""
        buf = self.buf
        if self.stamp_at is not None:
            STAMP["<"].pack_into(buf, self.stamp_at, sec, nanosec)
        at, st = self._groups[0]
        st.pack_into(buf, at, *values)
        return bytes(buf)
