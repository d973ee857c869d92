"""What a recorder that died leaves behind, read and made whole again.

A recorder killed (SIGKILL, power loss, a full disk) leaves an MCAP file with
no summary and no footer, maybe a chunk cut short, and no ``metadata.yaml``:
no rosbag2 tool opens it. :func:`salvage` reads such a file record by record,
as far as it is whole, and keeps every message of every complete chunk;
:func:`recover` writes them into a new rosbag2 bag (index, summary and
``metadata.yaml`` rebuilt). The MCAP format: https://mcap.dev/spec.
"""
from __future__ import annotations

import shutil
import struct
from dataclasses import dataclass, field
from pathlib import Path

from quad_sim.config import ConfigError

MAGIC = b"\x89MCAP0\r\n"
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_FOOTER, OP_DATA_END = 0x03, 0x04, 0x05, 0x06, 0x02, 0x0F


@dataclass
class Channel:
    id: int
    topic: str
    msgtype: str
    schema_encoding: str
    schema_data: str
    metadata: dict


@dataclass
class Salvage:
    """What a (possibly damaged) MCAP file holds: channels, messages (channel id, log time ns, data) of its
    whole records, and what had to be dropped."""

    path: Path
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    chunks: int = 0
    complete: bool = False            # the file ends as a whole MCAP file does (a footer and the magic)
    dropped_bytes: int = 0            # a record cut short at the end (a partial chunk)
    problem: str = ""                 # what is wrong with it, "" when whole

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for cid, _, _ in self.messages:
            topic = self.channels[cid].topic
            out[topic] = out.get(topic, 0) + 1
        return out

    def span_ns(self) -> tuple[int, int] | None:
        if not self.messages:
            return None
        times = [t for _, t, _ in self.messages]
        return min(times), max(times)


def _string(buf: bytes, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise ValueError("a string runs past its record")
    return buf[pos + 4:end].decode(), end


def _map(buf: bytes, pos: int) -> tuple[dict, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    end, pos, out = pos + 4 + n, pos + 4, {}
    while pos < end:
        key, pos = _string(buf, pos)
        value, pos = _string(buf, pos)
        out[key] = value
    return out, end


def _records(buf: bytes, pos: int, end: int):
    """(opcode, body, start offset) of each whole record in ``buf[pos:end]``; stops at the first cut short."""
    while pos + 9 <= end:
        op, length = buf[pos], struct.unpack_from("<Q", buf, pos + 1)[0]
        if pos + 9 + length > end:
            return
        yield op, buf[pos + 9:pos + 9 + length], pos
        pos += 9 + length


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame
        return lz4.frame.decompress(data)
    raise ValueError(f"chunk compression '{compression}' is not supported")


def salvage(path: str | Path) -> Salvage:
    """Read an MCAP file as far as it is whole: every schema, channel and message of each complete record."""
    path = Path(path)
    buf = path.read_bytes()
    out = Salvage(path)
    if not buf.startswith(MAGIC):
        out.problem = "not an MCAP file (no MCAP magic at its start)"
        out.dropped_bytes = len(buf)
        return out
    schemas: dict[int, tuple[str, str, str]] = {}
    pos, end = len(MAGIC), len(buf)

    def take(op, body):
        if op == OP_SCHEMA:
            (sid,) = struct.unpack_from("<H", body, 0)
            name, p = _string(body, 2)
            encoding, p = _string(body, p)
            (n,) = struct.unpack_from("<I", body, p)
            schemas[sid] = (name, encoding, body[p + 4:p + 4 + n].decode())
        elif op == OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", body, 0)
            topic, p = _string(body, 4)
            _encoding, p = _string(body, p)
            metadata, _ = _map(body, p)
            name, encoding, data = schemas.get(sid, ("", "", ""))
            out.channels[cid] = Channel(cid, topic, name, encoding, data, metadata)
        elif op == OP_MESSAGE:
            cid, _seq, log_time = struct.unpack_from("<HIQ", body, 0)
            out.messages.append((cid, log_time, bytes(body[22:])))

    last = pos
    for op, body, start in _records(buf, pos, end):
        last = start + 9 + len(body)
        try:
            if op == OP_CHUNK:
                _start, _end, size, _crc = struct.unpack_from("<QQQI", body, 0)
                compression, p = _string(body, 28)
                (n,) = struct.unpack_from("<Q", body, p)
                inner = _decompress(body[p + 8:p + 8 + n], compression, size)
                for inner_op, inner_body, _ in _records(inner, 0, len(inner)):
                    take(inner_op, inner_body)
                out.chunks += 1
            elif op == OP_FOOTER:
                out.complete = buf.endswith(MAGIC) and last + len(MAGIC) == end
                break
            else:
                take(op, body)
        except (ValueError, struct.error, UnicodeDecodeError) as exc:
            out.problem = f"record at byte {start} is damaged ({exc}); read up to it"
            last = start
            break
    if not out.complete:
        out.dropped_bytes = end - last
        out.problem = out.problem or (f"the file ends without its summary and footer (a recorder that died?): "
                                      f"{out.dropped_bytes} bytes at the end were not a whole record")
    return out


def mcap_file(bag: Path) -> Path:
    """The MCAP file of a bag folder (or the file itself)."""
    if bag.is_file():
        return bag
    files = sorted(bag.glob("*.mcap"))
    if not files:
        raise ConfigError(f"{bag}: no .mcap file in it (nothing to recover; sqlite3 bags are not handled)")
    if len(files) > 1:
        raise ConfigError(f"{bag}: {len(files)} .mcap files; recover them one at a time")
    return files[0]


def recover(bag: str | Path, output: str | Path | None = None, in_place: bool = False) -> dict:
    """A readable rosbag2 bag from what ``bag`` holds: at ``output`` (default ``<bag>.recovered``), or in
    ``bag`` itself with ``in_place`` (the damaged file kept beside it as ``*.mcap.damaged``). Returns what was
    recovered: messages per topic, the time span, what was dropped."""
    import tempfile

    bag = Path(bag)
    if not bag.exists():
        raise ConfigError(f"{bag}: no such bag")
    source = mcap_file(bag)
    found = salvage(source)
    if not found.channels:
        raise ConfigError(f"{source}: nothing to recover ({found.problem or 'no channel in it'})")
    if in_place:
        with tempfile.TemporaryDirectory(dir=bag.parent, prefix=".recovering-") as tmp:
            fresh = Path(tmp) / bag.name          # named as the bag: its file names and metadata fit it
            _write(found, fresh)
            shutil.move(str(source), str(source) + ".damaged")
            for f in fresh.iterdir():
                shutil.move(str(f), str(bag / f.name))
        target = bag
    else:
        target = Path(output) if output else bag.with_name(bag.name + ".recovered")
        if target.exists():
            raise ConfigError(f"{target}: already exists (the recovered bag is a new folder)")
        _write(found, target)
    span = found.span_ns()
    return {"bag": str(target), "source": str(source), "messages": len(found.messages), "topics": found.counts(),
            "start_s": span[0] / 1e9 if span else None, "end_s": span[1] / 1e9 if span else None,
            "chunks": found.chunks, "dropped_bytes": found.dropped_bytes, "was_whole": found.complete,
            "problem": found.problem}


def _write(found: Salvage, target: Path) -> None:
    """The salvaged channels and messages as a new rosbag2 bag (MCAP) at ``target``."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.metadata import parse_qos

    from .writer import typestore

    store = typestore()
    writer = Writer(target, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    try:
        connections = {}
        for cid, ch in sorted(found.channels.items()):
            qos = parse_qos(ch.metadata.get("offered_qos_profiles", ""))
            if ch.msgtype in store.types:
                connections[cid] = writer.add_connection(ch.topic, ch.msgtype, typestore=store,
                                                         offered_qos_profiles=qos)
            else:                                   # a type of the writer's own: its definition as it came
                connections[cid] = writer.add_connection(ch.topic, ch.msgtype, msgdef=ch.schema_data, rihs01="",
                                                         offered_qos_profiles=qos)
        for cid, t, data in sorted(found.messages, key=lambda m: m[1]):
            writer.write(connections[cid], t, data)
    finally:
        writer.close()


@dataclass
class _Connection:
    id: int
    topic: str
    msgtype: str
    msgcount: int


class SalvageReader:
    """What :func:`salvage` finds, read as rosbags' ``AnyReader`` reads a whole bag (the calls
    ``quad_smc.bags.flights`` makes): ``connections``, ``messages(connections)``, ``deserialize``."""

    def __init__(self, bag: str | Path):
        from .writer import typestore
        self.found = salvage(mcap_file(Path(bag)))
        if not self.found.channels:
            raise ConfigError(f"{bag}: nothing to read ({self.found.problem or 'no channel in it'})")
        counts = self.found.counts()
        self.connections = [_Connection(c.id, c.topic, c.msgtype, counts.get(c.topic, 0))
                            for c in self.found.channels.values()]
        self.store = typestore()

    def open(self) -> None:
        pass

    def close(self) -> None:
        pass

    def messages(self, connections=None):
        by_id = {c.id: c for c in (connections if connections is not None else self.connections)}
        for cid, t, data in sorted(self.found.messages, key=lambda m: m[1]):
            if cid in by_id:
                yield by_id[cid], t, data

    def deserialize(self, raw: bytes, msgtype: str):
        return self.store.deserialize_cdr(raw, msgtype)
