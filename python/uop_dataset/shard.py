"""Reading one shard: an MCAP file of protobuf records, decoded with the schemas it embeds.

The layout (``dataset/README.md``): per object an annotation chunk, then a chunk with the plane
arrows, the surface cloud, its Foxglove twin and the views; object ``k`` logs in ``[k s, k+1 s)``;
a ``uop.shard`` metadata record lists the object ids in log order. A whole shard is read through
its summary (chunk indexes), so one object costs one seek; a shard whose summary is missing or
damaged is scanned linearly. Either way every whole object is returned first and the damage is
raised afterwards as :class:`TruncatedShardError` or :class:`CorruptShardError`, naming the file.
"""

from __future__ import annotations

import io
import json
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, Iterator, List, Optional, Sequence, Tuple

from mcap.data_stream import ReadDataStream
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)
from mcap.stream_reader import breakup_chunk
from mcap_protobuf.decoder import DecoderFactory

from .errors import (
    CorruptShardError,
    NotAShardError,
    ObjectNotFoundError,
    ShardError,
    TruncatedShardError,
)
from .records import Annotation, ObjectRecord, PartialView, SurfaceCloud

MAGIC = b"\x89MCAP0\r\n"
TOPIC_ANNOTATION = "/uop/annotation"
TOPIC_SURFACE = "/uop/surface"
TOPIC_VIEW = "/uop/view"
#: Channel ids are part of the format (``dataset/src/lib.rs``), so a reader whose channel records
#: are damaged still knows the topics.
FIXED_CHANNELS = {
    1: TOPIC_ANNOTATION,
    2: "/foxglove/planes",
    3: TOPIC_SURFACE,
    4: "/foxglove/surface",
    5: TOPIC_VIEW,
}
SHARD_METADATA_NAME = "uop.shard"
SHARD_FORMAT = "uop-sim-shard/1"
#: Nanoseconds of log time per object.
OBJECT_TIME_NS = 1_000_000_000

_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_CHUNK_INDEX, _OP_STATISTICS, _OP_METADATA, _OP_METADATA_INDEX = 8, 0x0B, 0x0C, 0x0D
_OP_DATA_END = 0x0F
_RECORD_HEADER = struct.Struct("<BQ")
# Footer record (opcode, length, summary_start, summary_offset_start, summary_crc) + magic.
_FOOTER_BYTES = 1 + 8 + 8 + 8 + 4
_TAIL_BYTES = _FOOTER_BYTES + len(MAGIC)


def _parse(cls, body: bytes):
    return cls.read(ReadDataStream(io.BytesIO(body)))


def _definition(op: int, body: bytes, schemas: Dict[int, Schema],
                channels: Dict[int, Channel]) -> bool:
    """Stores a top-level Schema or Channel record; False for any other record."""
    if op == _OP_SCHEMA:
        r = _parse(Schema, body)
        schemas[r.id] = r
    elif op == _OP_CHANNEL:
        r = _parse(Channel, body)
        channels[r.id] = r
    else:
        return False
    return True


# Decoders are built once per distinct schema (name and bytes), not once per shard: building the
# message classes from a FileDescriptorSet costs far more than decoding a record.
_DECODERS: Dict[Tuple[str, bytes], Callable[[bytes], object]] = {}


def _decoder(schema: Schema) -> Callable[[bytes], object]:
    key = (schema.name, schema.data)
    d = _DECODERS.get(key)
    if d is None:
        d = DecoderFactory().decoder_for("protobuf", schema)
        if d is None:
            raise ValueError(f"schema {schema.name} is not a protobuf schema")
        _DECODERS[key] = d
    return d


@dataclass
class ShardMetadata:
    """The shard's ``uop.shard`` metadata record."""

    format: str
    generator_version: str
    shard_index: int
    params_json: str
    params_sha256: str
    seed: int
    objects: int
    views: int
    #: In log order: object ``k`` of the shard logs in ``[k s, k+1 s)``.
    object_ids: List[str]
    #: Objects per source collection.
    sources: Dict[str, int]
    #: Every key as written.
    raw: Dict[str, str] = field(repr=False)

    @classmethod
    def from_record(cls, m: Dict[str, str]) -> "ShardMetadata":
        """Parses the string map of the MCAP metadata record."""
        return cls(
            format=m.get("format", ""),
            generator_version=m.get("generator_version", ""),
            shard_index=int(m.get("shard_index", "0")),
            params_json=m.get("params_json", ""),
            params_sha256=m.get("params_sha256", ""),
            seed=int(m.get("seed", "0")),
            objects=int(m.get("objects", "0")),
            views=int(m.get("views", "0")),
            object_ids=json.loads(m.get("object_ids", "[]")),
            sources=json.loads(m.get("sources", "{}")),
            raw=dict(m),
        )


@dataclass
class _Index:
    chunks: List[ChunkIndex]
    metadata: List[MetadataIndex]
    schemas: Dict[int, Schema]
    channels: Dict[int, Channel]
    statistics: Optional[Statistics]


class _Pass:
    """One walk over a shard's chunks, collecting the damage met on the way."""

    def __init__(self, shard: "Shard", channel_ids: Sequence[int],
                 window: Optional[Tuple[int, int]] = None):
        self.shard = shard
        self.channel_ids = set(channel_ids)
        self.window = window
        self.damage: List[Tuple[int, str]] = []
        # Linear scans only: where the file stopped being readable.
        self.cut_at: Optional[int] = None
        self.valid_bytes = 0
        self.schemas: Dict[int, Schema] = {}
        self.channels: Dict[int, Channel] = {}
        self.metadata: Optional[Dict[str, str]] = None

    def _topic(self, channel_id: int) -> Optional[str]:
        idx = self.shard._index
        ch = (idx.channels if idx else self.channels).get(channel_id)
        return ch.topic if ch is not None else FIXED_CHANNELS.get(channel_id)

    def _schema(self, channel_id: int) -> Optional[Schema]:
        idx = self.shard._index
        channels, schemas = (idx.channels, idx.schemas) if idx else (self.channels, self.schemas)
        ch = channels.get(channel_id)
        if ch is None:
            # Channels are fixed; their schema ids equal their channel ids.
            return schemas.get(channel_id)
        return schemas.get(ch.schema_id)

    def _chunk_messages(self, offset: int, chunk: Chunk):
        """The wanted messages of one chunk: (topic, log_time, proto, offset)."""
        out = []
        for r in breakup_chunk(chunk, validate_crc=True):
            if isinstance(r, Schema):
                self.schemas[r.id] = r
            elif isinstance(r, Channel):
                self.channels[r.id] = r
            elif isinstance(r, Message) and r.channel_id in self.channel_ids:
                if self.window and not self.window[0] <= r.log_time < self.window[1]:
                    continue
                schema = self._schema(r.channel_id)
                if schema is None:
                    raise ValueError(f"no schema for channel {r.channel_id}")
                out.append((self._topic(r.channel_id), r.log_time, _decoder(schema)(r.data),
                            offset))
        return out

    def chunks(self) -> Iterator[list]:
        """Per chunk read, its wanted messages (a damaged chunk is recorded and skipped)."""
        if self.shard._index is not None:
            yield from self._indexed()
        else:
            yield from self._linear()

    def _indexed(self):
        idx = self.shard._index
        with open(self.shard.path, "rb") as f:
            for c in idx.chunks:
                if c.message_index_offsets and not self.channel_ids & set(c.message_index_offsets):
                    continue
                if self.window and (c.message_end_time < self.window[0]
                                    or c.message_start_time >= self.window[1]):
                    continue
                try:
                    f.seek(c.chunk_start_offset)
                    head = f.read(_RECORD_HEADER.size)
                    op, length = _RECORD_HEADER.unpack(head)
                    if op != _OP_CHUNK or length != c.chunk_length - _RECORD_HEADER.size:
                        raise ValueError("chunk index points at no chunk")
                    body = f.read(length)
                    if len(body) != length:
                        raise ValueError("chunk extends past the end of the file")
                    yield self._chunk_messages(c.chunk_start_offset, _parse(Chunk, body))
                except Exception as e:  # noqa: BLE001 - any failure is damage to report
                    self.damage.append((c.chunk_start_offset, f"chunk unreadable: {_why(e)}"))

    def _linear(self):
        size = self.shard.file_bytes
        with open(self.shard.path, "rb") as f:
            pos = len(MAGIC)
            f.seek(pos)
            self.valid_bytes = pos
            while True:
                head = f.read(_RECORD_HEADER.size)
                if len(head) < _RECORD_HEADER.size:
                    self.cut_at = pos
                    return
                op, length = _RECORD_HEADER.unpack(head)
                end = pos + _RECORD_HEADER.size + length
                if end > size:
                    self.cut_at = pos
                    return
                body = f.read(length)
                try:
                    if op == _OP_CHUNK:
                        yield self._chunk_messages(pos, _parse(Chunk, body))
                    elif _definition(op, body, self.schemas, self.channels):
                        pass
                    elif op == _OP_METADATA:
                        m = _parse(Metadata, body)
                        if m.name == SHARD_METADATA_NAME:
                            self.metadata = dict(m.metadata)
                    elif op == _OP_DATA_END:
                        self.valid_bytes = end
                        return
                    elif op == _OP_HEADER and pos != len(MAGIC):
                        raise ValueError("header record inside the data section")
                except Exception as e:  # noqa: BLE001
                    self.damage.append((pos, f"record (opcode {op:#x}) unreadable: {_why(e)}"))
                pos = end
                self.valid_bytes = end

    def error(self, complete: int) -> Optional[ShardError]:
        """The error to raise after the records of this pass, if any."""
        if self.cut_at is not None or self.shard._cut:
            detail = "; ".join(f"at byte {o}: {r}" for o, r in self.damage)
            return TruncatedShardError(self.shard.path, complete, self.valid_bytes,
                                       self.shard.file_bytes, detail)
        if self.damage or self.shard._summary_problem and self.shard._index is None:
            offset, reason = self.damage[0] if self.damage else (0, self.shard._summary_problem)
            if len(self.damage) > 1:
                reason += f" (and {len(self.damage) - 1} more problems)"
            return CorruptShardError(self.shard.path, complete, offset, reason)
        return None


def _why(e: Exception) -> str:
    text = str(e) or type(e).__name__
    return f"{type(e).__name__}: {text}" if text != type(e).__name__ else text


class _Assembler:
    """Groups decoded messages into whole objects, in log order."""

    def __init__(self):
        self.pending: Dict[str, list] = {}  # id -> [annotation, surface, {index: view}, offset]
        self.problems: List[Tuple[int, str]] = []

    def add(self, topic: str, proto, offset: int) -> None:
        oid = proto.object_id
        if topic == TOPIC_ANNOTATION:
            if oid in self.pending:
                self.problems.append((offset, f"object {oid} appears twice"))
            self.pending[oid] = [proto, None, {}, offset]
            return
        entry = self.pending.get(oid)
        if entry is None:
            self.problems.append((offset, f"{topic} message of object {oid} without annotation"))
            return
        if topic == TOPIC_SURFACE:
            entry[1] = proto
        elif topic == TOPIC_VIEW:
            entry[2][proto.view_index] = proto

    def complete(self) -> List[ObjectRecord]:
        """Objects that are now whole, removed from the pending ones."""
        done = []
        for oid, (a, s, views, offset) in list(self.pending.items()):
            if s is None or len(views) < a.num_views:
                continue
            del self.pending[oid]
            try:
                done.append(ObjectRecord(
                    annotation=Annotation.from_proto(a),
                    surface=SurfaceCloud.from_proto(s),
                    views=[PartialView.from_proto(views[i]) for i in range(a.num_views)],
                ))
            except (KeyError, ValueError) as e:
                self.problems.append((offset, f"object {oid}: {_why(e)}"))
        return done

    def incomplete(self) -> List[Tuple[int, str]]:
        """Objects still missing records, as problems."""
        out = []
        for oid, (a, s, views, offset) in self.pending.items():
            missing = [] if s is not None else ["surface"]
            if len(views) < a.num_views:
                missing.append(f"{a.num_views - len(views)} of {a.num_views} views")
            out.append((offset, f"object {oid} is incomplete: {', '.join(missing)} missing"))
        return out


class Shard:
    """One shard file. Cheap to create (reads only the summary); every read opens the file anew,
    so a Shard can be shared with worker processes.

    >>> shard = Shard("uop-data/shard-00000.mcap")          # doctest: +SKIP
    >>> for obj in shard:                                     # doctest: +SKIP
    ...     print(obj.object_id, obj.surface.points.shape, len(obj.views))
    """

    def __init__(self, path: "os.PathLike[str] | str"):
        self.path = Path(path)
        try:
            self.file_bytes = self.path.stat().st_size
            with open(self.path, "rb") as f:
                magic = f.read(len(MAGIC))
                f.seek(max(0, self.file_bytes - _TAIL_BYTES))
                tail = f.read(_TAIL_BYTES)
        except OSError as e:
            raise ShardError(self.path, e.strerror or str(e)) from e
        if magic != MAGIC:
            raise NotAShardError(self.path, "not an MCAP file (bad magic)")
        # A shard is written whole and renamed into place: no closing magic means it was cut.
        self._cut = self.file_bytes < len(MAGIC) + _TAIL_BYTES or not tail.endswith(MAGIC)
        self._summary_problem: Optional[str] = None
        self._index: Optional[_Index] = None
        self._metadata: Optional[ShardMetadata] = None
        self._scanned_ids: Optional[List[str]] = None
        if not self._cut:
            try:
                self._index = self._read_summary(tail)
            except Exception as e:  # noqa: BLE001 - any failure means: scan instead
                self._summary_problem = f"summary unreadable: {_why(e)}"
        if self._index is not None:
            self._metadata = self._read_metadata()

    def __repr__(self) -> str:
        return f"Shard({str(self.path)!r})"

    # ---- summary ------------------------------------------------------------------------------

    def _read_summary(self, tail: bytes) -> Optional[_Index]:
        op, length, summary_start, _offsets, crc = struct.unpack("<BQQQI", tail[:_FOOTER_BYTES])
        if op != _OP_FOOTER or length != _FOOTER_BYTES - _RECORD_HEADER.size:
            raise ValueError("no footer record")
        footer_at = self.file_bytes - _TAIL_BYTES
        if summary_start == 0:
            raise ValueError("the shard has no summary section")
        if not len(MAGIC) <= summary_start <= footer_at:
            raise ValueError(f"summary start {summary_start} out of range")
        with open(self.path, "rb") as f:
            f.seek(summary_start)
            summary = f.read(footer_at - summary_start)
        # The CRC covers the summary and the footer up to the CRC field itself.
        if crc != 0 and zlib.crc32(summary + tail[:_FOOTER_BYTES - 4]) != crc:
            raise ValueError("summary CRC mismatch")
        idx = _Index([], [], {}, {}, None)
        pos = 0
        while pos < len(summary):
            op, length = _RECORD_HEADER.unpack_from(summary, pos)
            body = summary[pos + _RECORD_HEADER.size: pos + _RECORD_HEADER.size + length]
            if len(body) != length:
                raise ValueError("summary record cut short")
            if op == _OP_CHUNK_INDEX:
                idx.chunks.append(_parse(ChunkIndex, body))
            elif op == _OP_METADATA_INDEX:
                idx.metadata.append(_parse(MetadataIndex, body))
            elif _definition(op, body, idx.schemas, idx.channels):
                pass
            elif op == _OP_STATISTICS:
                idx.statistics = _parse(Statistics, body)
            pos += _RECORD_HEADER.size + length
        idx.chunks.sort(key=lambda c: c.chunk_start_offset)
        return idx

    def _read_metadata(self) -> Optional[ShardMetadata]:
        for m in self._index.metadata:
            if m.name != SHARD_METADATA_NAME:
                continue
            try:
                with open(self.path, "rb") as f:
                    f.seek(m.offset)
                    record = f.read(m.length)
                op, length = _RECORD_HEADER.unpack_from(record)
                if op != _OP_METADATA:
                    raise ValueError("metadata index points at no metadata record")
                meta = ShardMetadata.from_record(
                    _parse(Metadata, record[_RECORD_HEADER.size:_RECORD_HEADER.size + length]
                           ).metadata)
                if meta.format != SHARD_FORMAT:
                    raise NotAShardError(self.path, f"unknown shard format {meta.format!r}")
                return meta
            except NotAShardError:
                raise
            except Exception as e:  # noqa: BLE001
                self._summary_problem = f"shard metadata unreadable: {_why(e)}"
        return None

    # ---- properties ---------------------------------------------------------------------------

    @property
    def is_indexed(self) -> bool:
        """Whether reads go through the summary's chunk indexes (else: a linear scan)."""
        return self._index is not None

    @property
    def metadata(self) -> Optional[ShardMetadata]:
        """The ``uop.shard`` record; ``None`` for a cut or damaged shard."""
        return self._metadata

    @property
    def object_ids(self) -> List[str]:
        """Object ids in log order: from the metadata, else from a scan of the annotations (which
        raises the shard's damage after the scan)."""
        if self._metadata is not None:
            return list(self._metadata.object_ids)
        if self._scanned_ids is None:
            self._scanned_ids = [a.object_id for a in self.annotations()]
        return list(self._scanned_ids)

    def __len__(self) -> int:
        return len(self.object_ids)

    def __contains__(self, object_id: str) -> bool:
        return object_id in self.object_ids

    # ---- reading ------------------------------------------------------------------------------

    def _objects(self, window=None, only: Optional[str] = None) -> Iterator[ObjectRecord]:
        p = _Pass(self, channel_ids=(1, 3, 5), window=window)
        asm = _Assembler()
        emitted = 0
        for messages in p.chunks():
            for topic, _t, proto, offset in messages:
                if only is None or proto.object_id == only:
                    asm.add(topic, proto, offset)
            for o in asm.complete():
                emitted += 1
                yield o
        problems = asm.problems
        if p.cut_at is None and not self._cut:
            problems = problems + asm.incomplete()
        p.damage.extend(problems)
        if self._index is None and p.metadata is not None and self._metadata is None:
            self._metadata = ShardMetadata.from_record(p.metadata)
        err = p.error(emitted)
        if err is not None:
            raise err

    def __iter__(self) -> Iterator[ObjectRecord]:
        """Every whole object, in log order; then the shard's damage, if any, is raised."""
        return self._objects()

    def objects(self) -> Iterator[ObjectRecord]:
        """Same as ``iter(shard)``."""
        return self._objects()

    def annotations(self) -> Iterator[Annotation]:
        """Every annotation (reads only the small annotation chunks of an indexed shard); then the
        shard's damage, if any, is raised."""
        p = _Pass(self, channel_ids=(1,))
        emitted = 0
        for messages in p.chunks():
            for _topic, _t, proto, offset in messages:
                try:
                    a = Annotation.from_proto(proto)
                except ValueError as e:
                    p.damage.append((offset, _why(e)))
                    continue
                emitted += 1
                yield a
        err = p.error(emitted)
        if err is not None:
            raise err

    def get(self, object_id: str) -> ObjectRecord:
        """One object by id. Reads only its chunks when the shard is indexed (the metadata gives
        its position k, the chunk indexes the chunks logged in ``[k s, k+1 s)``); otherwise scans.
        Raises :class:`ObjectNotFoundError`, or the shard's damage when the object is not whole."""
        window = None
        if self._index is not None and self._metadata is not None:
            try:
                k = self._metadata.object_ids.index(object_id)
            except ValueError:
                raise ObjectNotFoundError(self.path, object_id) from None
            window = (k * OBJECT_TIME_NS, (k + 1) * OBJECT_TIME_NS)
        for o in self._objects(window=window, only=object_id):
            return o
        raise ObjectNotFoundError(self.path, object_id)

    def __getitem__(self, object_id: str) -> ObjectRecord:
        return self.get(object_id)

    def message_counts(self) -> Optional[Dict[str, int]]:
        """Messages per topic from the MCAP statistics record (indexed shards only)."""
        if self._index is None or self._index.statistics is None:
            return None
        out = {}
        for cid, n in self._index.statistics.channel_message_counts.items():
            ch = self._index.channels.get(cid)
            out[ch.topic if ch else FIXED_CHANNELS.get(cid, str(cid))] = n
        return out


def open_shard(path: "os.PathLike[str] | str") -> Shard:
    """Opens a shard (``.mcap``)."""
    return Shard(path)
