"""The records of an MCAP file read one by one from its start, as far as they go, each chunk
checked against its CRC.

A recorder that was killed leaves an MCAP file without its summary and footer (rosbags then
refuses it), often with its last chunk cut short. Read here:

- a whole chunk is decompressed (none, zstd or lz4) and, where it has a CRC (not 0), its
  uncompressed bytes are checked against it. The messages of a chunk that fails the check
  come with `damage` set (their bytes cannot be trusted), the chunk's other records are
  still read for the channels and the names; a chunk that cannot be decompressed or parsed
  gives one ChunkLost and the scan goes on with the next record.
- a chunk cut short gives the complete records of what was written of it: uncompressed
  bytes as they are, a zstd or lz4 stream decompressed as far as its complete blocks go.
  Its CRC covers the whole chunk, so these messages are unchecked (as messages outside
  chunks are: MCAP gives them no CRC of their own). Then the scan ends with CutShortError.

mcap's StreamReader does neither: it checks no CRC unless asked, and with the check on a
cut chunk (or a damaged one) stops the whole file.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import BinaryIO

MAGIC = b"\x89MCAP0\r\n"
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_FOOTER = 0x03, 0x04, 0x05, 0x06, 0x02
_CHUNK_HEAD = struct.Struct("<QQQII")  # start time, end time, uncompressed size, uncompressed CRC, compression length
MAX_CHUNK_BYTES = 1 << 29  # an uncompressed chunk above this is not decompressed (recorders write about 1 MiB)


class CutShortError(EOFError):
    """The file ends before its footer: str() says where."""


class McapFormatError(ValueError):
    """Bytes that are not MCAP where a record should begin (or a record larger than allowed)."""


@dataclass(frozen=True)
class Schema:
    id: int
    name: str


@dataclass(frozen=True)
class Channel:
    id: int
    schema_id: int
    topic: str


@dataclass(frozen=True)
class Message:
    channel_id: int
    log_time: int
    data: bytes
    damage: str | None = None  # why these bytes cannot be trusted (their chunk fails its CRC check)


@dataclass(frozen=True)
class ChunkLost:
    """A chunk whose messages cannot be listed at all (it cannot be decompressed or parsed)."""

    start_ns: int
    end_ns: int
    reason: str


Record = Schema | Channel | Message | ChunkLost


def scan(file: BinaryIO, record_size_limit: int) -> Iterator[Record]:
    """The records of the MCAP file open in `file`, in file order (see the module docstring)."""
    if file.read(len(MAGIC)) != MAGIC:
        raise McapFormatError("not an MCAP file (its first bytes are not MCAP's magic)")
    chunks = 0
    while True:
        head = file.read(9)
        if len(head) < 9:
            where = "after" if not head else "in the middle of a record after"
            raise CutShortError(f"the file ends {where} {chunks} chunks, before its footer: it was cut short")
        opcode, length = struct.unpack("<BQ", head)
        if length > record_size_limit:
            raise McapFormatError(f"a record of {length} bytes, more than the {record_size_limit} allowed")
        if opcode == OP_FOOTER:
            return
        if opcode == OP_CHUNK:
            chunks += 1
            yield from _chunk(file, length, chunks)
            continue
        body = file.read(length)
        if len(body) < length:
            raise CutShortError(f"the file ends in the middle of a record after {chunks} chunks: it was cut short")
        record = _record(opcode, body)
        if record is not None:
            yield record


def _chunk(file: BinaryIO, length: int, number: int) -> Iterator[Record]:
    body = file.read(length)
    cut = len(body) < length
    try:
        start_ns, end_ns, size, crc, name_length = _CHUNK_HEAD.unpack_from(body, 0)
        offset = _CHUNK_HEAD.size
        compression = body[offset : offset + name_length].decode("utf-8")
        offset += name_length
        (data_length,) = struct.unpack_from("<Q", body, offset)
    except (struct.error, UnicodeDecodeError):
        if cut:
            raise CutShortError(f"the file ends in the header of chunk {number}: it was cut short") from None
        raise McapFormatError(f"chunk {number} has a damaged header") from None
    data = body[offset + 8 : offset + 8 + data_length]
    cut = cut or len(data) < data_length
    if size > MAX_CHUNK_BYTES:
        yield ChunkLost(
            start_ns, end_ns, f"chunk {number} claims {size} bytes uncompressed, more than the {MAX_CHUNK_BYTES} read"
        )
    elif cut:
        # What was written of the chunk: its complete records, unchecked (the CRC covers the whole chunk).
        try:
            raw = _decompress(data, compression, size, partial=True)
        except Exception as error:  # zstandard's and lz4's errors have no common base
            raw = b""
            yield ChunkLost(start_ns, end_ns, f"chunk {number}, cut short, cannot be decompressed ({_reason(error)})")
        yield from _records_in(raw, None, partial=True)
    else:
        try:
            raw = _decompress(data, compression, size, partial=False)
        except Exception as error:  # as above: damaged compressed data raises the library's own errors
            yield ChunkLost(start_ns, end_ns, f"chunk {number} cannot be decompressed ({_reason(error)})")
            return
        damage = None
        if crc != 0 and zlib.crc32(raw) != crc:
            damage = (
                f"its chunk ({number} of the file) fails its CRC check: the recorded bytes were damaged, "
                "so this message is not used"
            )
        try:
            yield from _records_in(raw, damage, partial=False)
        except (McapFormatError, struct.error, UnicodeDecodeError) as error:
            yield ChunkLost(
                start_ns,
                end_ns,
                f"chunk {number} cannot be read ({_reason(error)})" + ("; it fails its CRC check" if damage else ""),
            )
    if cut:
        raise CutShortError(f"the file ends inside chunk {number}: it was cut short")


def _decompress(data: bytes, compression: str, size: int, partial: bool) -> bytes:
    """The chunk's records as bytes; with partial, as much as the complete part of the stream gives."""
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data)) as reader:
            raw = reader.read(size + 1)  # bounded by the chunk's own claim, whatever the stream holds
    elif compression == "lz4":
        import lz4.frame

        raw = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1)
    else:
        raise McapFormatError(f"unknown compression {compression!r}")
    if len(raw) > size or (not partial and len(raw) != size):
        raise McapFormatError(f"{len(raw)} bytes decompressed where the chunk says {size}")
    return raw


def _records_in(raw: bytes, damage: str | None, partial: bool) -> Iterator[Record]:
    """The records of a chunk's uncompressed bytes; with partial, up to the last complete one."""
    offset = 0
    while offset < len(raw):
        if offset + 9 > len(raw):
            if partial:
                return
            raise McapFormatError("a record header runs past the end of the chunk")
        opcode, length = struct.unpack_from("<BQ", raw, offset)
        end = offset + 9 + length
        if end > len(raw):
            if partial:
                return
            raise McapFormatError("a record runs past the end of the chunk")
        record = _record(opcode, raw[offset + 9 : end], damage)
        if record is not None:
            yield record
        offset = end


def _record(opcode: int, body: bytes, damage: str | None = None) -> Record | None:
    """The records the scan uses (schemas, channels, messages); None for any other."""
    if opcode == OP_SCHEMA:
        schema_id, name_length = struct.unpack_from("<HI", body, 0)
        return Schema(schema_id, _text(body, 6, name_length))
    if opcode == OP_CHANNEL:
        channel_id, schema_id, topic_length = struct.unpack_from("<HHI", body, 0)
        return Channel(channel_id, schema_id, _text(body, 8, topic_length))
    if opcode == OP_MESSAGE:
        channel_id, _, log_time, _ = struct.unpack_from("<HIQQ", body, 0)
        return Message(channel_id, log_time, body[22:], damage)
    return None


def _text(body: bytes, offset: int, length: int) -> str:
    text = body[offset : offset + length]
    if len(text) != length:
        raise McapFormatError("a name runs past the end of its record")
    return text.decode("utf-8")


def _reason(error: BaseException) -> str:
    text = " ".join(str(error).split())
    return text[:300] if text else type(error).__name__
