"""MCAP at the byte level: bounded reading (no length field in a damaged file makes rvops
allocate more than the file holds, no chunk decompresses to more than it declares) and the
section CRCs.

``BoundedFile`` wraps the input file for the mcap library: a read or seek past the end of the
file raises ``LengthBeyondFile`` (a damage, reported with the byte offset) instead of asking
for 2^40 bytes. ``read_indexed_chunk`` reads the chunk a chunk index points to and checks the
chunk against its index; ``chunk_records`` decompresses a chunk into at most its declared
size (``MAX_CHUNK_BYTES`` at most) and splits it into records (``split_records``, the mcap
library's parser where a record is not well formed). ``section_crc_problems``
checks the summary and data section CRCs (a damaged metadata value, channel or index record
is found by them, not by the chunk CRCs); ``write_data_section_crc`` fills in the data section
CRC the mcap library's writer leaves at 0.
"""

from __future__ import annotations

import dataclasses
import io
import struct
import zlib

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, ChunkIndex, McapRecord, Message, Schema
from mcap.stream_reader import breakup_chunk

OPCODE_CHUNK = 0x06
OPCODE_FOOTER = 0x02
OPCODE_DATA_END = 0x0F
MAGIC_BYTES = 8
FOOTER_BYTES = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc
DATA_END_BYTES = 1 + 8 + 4  # opcode, length, data_section_crc
# Larger than any chunk a telemetry writer makes (MCAP writers default to 1 MiB; rvops 1 MiB,
# ros2 bag 768 KiB), small enough to decompress in memory.
MAX_CHUNK_BYTES = 1 << 30
_DECOMPRESS_STEP = 1 << 20


class LengthBeyondFile(McapError):
    """A length or offset field that points past the end of the file."""


class ChunkMismatch(McapError):
    """A chunk that disagrees with its index or with its own declared size and CRC."""


class BoundedFile:
    """A read-only binary file that refuses to read or seek past its end (see module doc)."""

    def __init__(self, raw, size: int):
        self._raw = raw
        self.size = size

    def read(self, n: int = -1) -> bytes:
        at = self._raw.tell()
        if n is None or n < 0:
            n = self.size - at
        if n > self.size - at:
            raise LengthBeyondFile(
                f"a length field asks for {n} bytes at byte {at}, past the end of the file "
                f"({self.size} bytes)"
            )
        return self._raw.read(n)

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._raw.tell(), io.SEEK_END: self.size}[whence]
        target = base + offset
        if not 0 <= target <= self.size:
            raise LengthBeyondFile(
                f"an offset field points to byte {target}, outside the file ({self.size} bytes)"
            )
        return self._raw.seek(target)

    def tell(self) -> int:
        return self._raw.tell()

    def seekable(self) -> bool:
        return True

    def readable(self) -> bool:
        return True

    def close(self) -> None:
        self._raw.close()


def read_indexed_chunk(f: BoundedFile, index: ChunkIndex) -> Chunk:
    """The chunk record ``index`` points to, checked against the index (``ChunkMismatch``)."""
    end = index.chunk_start_offset + index.chunk_length
    if index.chunk_length < 9 or end > f.size:
        raise LengthBeyondFile(
            f"its index gives {index.chunk_length} bytes from byte {index.chunk_start_offset}, "
            f"past the end of the file ({f.size} bytes)"
        )
    f.seek(index.chunk_start_offset)
    raw = f.read(index.chunk_length)
    opcode, length = raw[0], struct.unpack_from("<Q", raw, 1)[0]
    if opcode != OPCODE_CHUNK or length != index.chunk_length - 9:
        raise ChunkMismatch(
            f"the record there (opcode {opcode:#04x}, {length} bytes) is not the chunk its "
            f"index describes ({index.chunk_length - 9} bytes)"
        )
    chunk = Chunk.read(ReadDataStream(io.BytesIO(raw[9:])))
    at = 9 + 28 + 4 + len(chunk.compression.encode())  # the records length field
    declared = struct.unpack_from("<Q", raw, at)[0] if at + 8 <= len(raw) else None
    if declared != len(chunk.data):
        raise ChunkMismatch(
            f"its records length field says {declared} bytes, the record holds {len(chunk.data)}"
        )
    disagree = [
        name
        for name, mine, theirs in (
            ("message_start_time", chunk.message_start_time, index.message_start_time),
            ("message_end_time", chunk.message_end_time, index.message_end_time),
            ("uncompressed_size", chunk.uncompressed_size, index.uncompressed_size),
            ("compression", chunk.compression, index.compression),
            ("compressed size", len(chunk.data), index.compressed_size),
        )
        if mine != theirs
    ]
    if disagree:
        raise ChunkMismatch(f"its header disagrees with its index ({', '.join(disagree)})")
    return chunk


def chunk_records(chunk: Chunk) -> list[McapRecord]:
    """The records in ``chunk``: decompressed into at most its declared size, CRC checked."""
    size = chunk.uncompressed_size
    if size > MAX_CHUNK_BYTES:
        raise ChunkMismatch(
            f"it declares {size} bytes uncompressed, more than rvops reads ({MAX_CHUNK_BYTES})"
        )
    data = _decompress(chunk, size)
    if len(data) != size:
        raise ChunkMismatch(f"it decompresses to {len(data)} bytes, not the {size} it declares")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ChunkMismatch(
            f"CRC {zlib.crc32(data):#010x} of its records, not {chunk.uncompressed_crc:#010x}"
        )
    records = split_records(data)
    if records is None:  # not well formed: the mcap library's parse says what is wrong
        return breakup_chunk(dataclasses.replace(chunk, compression="", data=data))
    return records


_RECORD_HEADER = struct.Struct("<BQ")  # opcode, length
_MESSAGE_HEADER = struct.Struct("<HIQQ")  # channel_id, sequence, log_time, publish_time
_READ_BY_STREAM = {Opcode.CHANNEL: Channel, Opcode.SCHEMA: Schema}


def split_records(data: bytes) -> list[McapRecord] | None:
    """``breakup_chunk``'s records of a chunk's uncompressed records ``data``, each message
    unpacked by one struct call (the library reads a message field by field through a
    stream, ~3 us each); None unless every record is well formed (inside ``data``, a message
    at least its 22-byte header, a schema or channel ending where its length says), for the
    library to parse and report."""
    records, whole = _well_formed_records(data)
    return records if whole else None


def _well_formed_records(data: bytes) -> tuple[list[McapRecord], bool]:
    """The records of ``data`` up to the first one that is not well formed (``split_records``)
    and whether that is all of ``data``."""
    records: list[McapRecord] = []
    pos, end = 0, len(data)
    while pos < end:
        if pos + _RECORD_HEADER.size > end:
            return records, False
        opcode, length = _RECORD_HEADER.unpack_from(data, pos)
        body, next_pos = pos + _RECORD_HEADER.size, pos + _RECORD_HEADER.size + length
        if next_pos > end:
            return records, False
        if opcode == Opcode.MESSAGE:
            if length < _MESSAGE_HEADER.size:
                return records, False
            channel_id, sequence, log_time, publish_time = _MESSAGE_HEADER.unpack_from(data, body)
            records.append(
                Message(channel_id=channel_id, log_time=log_time, publish_time=publish_time,
                        sequence=sequence, data=data[body + _MESSAGE_HEADER.size : next_pos])
            )  # fmt: skip
        elif opcode in _READ_BY_STREAM:
            stream = ReadDataStream(io.BytesIO(data[body:next_pos]))
            try:
                records.append(_READ_BY_STREAM[opcode].read(stream))
            except (McapError, struct.error, ValueError):
                return records, False
            if stream.count != length:
                return records[:-1], False
        pos = next_pos
    return records, True


@dataclasses.dataclass(frozen=True)
class TruncatedChunk:
    """The head of a chunk record that the end of the file cuts off: the records its
    compressed prefix decompresses to, up to the last whole one (``truncated_chunk``)."""

    start: int  # byte offset of the chunk record
    records: list[McapRecord]


_CHUNK_FIXED = struct.Struct("<QQQII")  # start and end times, uncompressed size, crc, len


def truncated_chunk(f: BoundedFile, start: int) -> TruncatedChunk | None:
    """The records at the head of the chunk record at byte ``start`` whose declared length
    runs past the end of the file (a writer that stopped mid-chunk), or None if the record
    there is not such a chunk. Compressed data decompresses block by block, so the prefix
    in the file gives the records of its whole blocks; the chunk's CRC covers all of its
    records and cannot be checked, so these are only as good as the checks of each message."""
    if start + _RECORD_HEADER.size + _CHUNK_FIXED.size > f.size:
        return None
    f.seek(start)
    raw = f.read(f.size - start)
    opcode, length = _RECORD_HEADER.unpack_from(raw, 0)
    if opcode != OPCODE_CHUNK or _RECORD_HEADER.size + length <= len(raw):
        return None
    t0, t1, size, crc, name_length = _CHUNK_FIXED.unpack_from(raw, _RECORD_HEADER.size)
    at = _RECORD_HEADER.size + _CHUNK_FIXED.size + name_length
    if at + 8 > len(raw) or size > MAX_CHUNK_BYTES:
        return None
    try:
        compression = raw[at - name_length : at].decode()
    except UnicodeDecodeError:
        return None
    head = Chunk(
        compression=compression, data=raw[at + 8 :], message_end_time=t1,
        message_start_time=t0, uncompressed_crc=crc, uncompressed_size=size,
    )  # fmt: skip
    try:
        data = _decompress(head, size)
    except (McapError, zstandard.ZstdError, RuntimeError):
        return None
    return TruncatedChunk(start, _well_formed_records(data[:size])[0])


def _decompress(chunk: Chunk, size: int) -> bytes:
    """At most ``size + 1`` bytes of the chunk's records (one more shows a lie about the size)."""
    if chunk.compression == "":
        return chunk.data
    if chunk.compression == "zstd":
        reader = zstandard.ZstdDecompressor().stream_reader(chunk.data)
        out = bytearray()
        while len(out) <= size:
            piece = reader.read(min(_DECOMPRESS_STEP, size + 1 - len(out)))
            if not piece:
                break
            out += piece
        return bytes(out)
    if chunk.compression == "lz4":
        return lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=size + 1)
    raise ChunkMismatch(f"unknown compression {chunk.compression!r} (rvops reads zstd, lz4, none)")


@dataclasses.dataclass(frozen=True)
class Sections:
    """Where the sections of an MCAP file end, from its footer."""

    footer_at: int
    summary_start: int  # 0: no summary section
    summary_crc: int  # 0: not recorded
    data_end_at: int  # offset of the DataEnd record


def sections(f) -> Sections:
    """The section layout from the footer (``ChunkMismatch`` when the footer or DataEnd record
    is not where it must be)."""
    f.seek(0, io.SEEK_END)
    footer_at = f.tell() - MAGIC_BYTES - FOOTER_BYTES
    if footer_at < MAGIC_BYTES:
        raise ChunkMismatch("no room for a footer record")
    f.seek(footer_at)
    raw = f.read(FOOTER_BYTES)
    if raw[0] != OPCODE_FOOTER:
        raise ChunkMismatch(f"no footer record at byte {footer_at}")
    summary_start, _, summary_crc = struct.unpack_from("<QQI", raw, 9)
    data_end_at = (summary_start or footer_at) - DATA_END_BYTES
    if not MAGIC_BYTES <= data_end_at < footer_at:
        raise ChunkMismatch(f"the footer's summary start {summary_start} is outside the file")
    f.seek(data_end_at)
    if f.read(1)[0] != OPCODE_DATA_END:
        raise ChunkMismatch(f"no data end record at byte {data_end_at}")
    return Sections(footer_at, summary_start, summary_crc, data_end_at)


def section_crc_problems(f: BoundedFile) -> tuple[str | None, str | None]:
    """(summary problem, data section problem): why either section's recorded CRC-32 does not
    match its bytes, or None (also when the file records no CRC)."""
    layout = sections(f)
    summary = None
    if layout.summary_start and layout.summary_crc:
        actual = crc32_of(f, layout.summary_start, layout.footer_at + FOOTER_BYTES - 4)
        if actual != layout.summary_crc:
            summary = (
                f"summary section CRC {actual:#010x}, not the recorded {layout.summary_crc:#010x}"
            )
    f.seek(layout.data_end_at + 9)
    recorded = struct.unpack("<I", f.read(4))[0]
    data = None
    if recorded:
        actual = crc32_of(f, 0, layout.data_end_at)
        if actual != recorded:
            data = f"data section CRC {actual:#010x}, not the recorded {recorded:#010x}"
    return summary, data


def write_data_section_crc(path) -> None:
    """Record the CRC-32 of the data section in the file's DataEnd record (in place)."""
    with open(path, "r+b") as f:
        layout = sections(f)
        crc = crc32_of(f, 0, layout.data_end_at)
        f.seek(layout.data_end_at + 9)
        f.write(struct.pack("<I", crc))


def crc32_of(f, start: int, end: int) -> int:
    """CRC-32 of the file's bytes [start, end)."""
    f.seek(start)
    crc, left = 0, end - start
    while left > 0:
        piece = f.read(min(left, _DECOMPRESS_STEP))
        if not piece:
            break
        crc = zlib.crc32(piece, crc)
        left -= len(piece)
    return crc
