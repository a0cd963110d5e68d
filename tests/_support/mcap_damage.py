"""Byte-level damage to MCAP files: the record layout (offsets of top-level records and of the
fields in a chunk record) and edits that break one thing each (for the bad-input and fuzz tests).

An MCAP file is the 8-byte magic, then records (opcode u8, length u64 little-endian, body),
then the magic again. A chunk body is message_start_time u64, message_end_time u64,
uncompressed_size u64, uncompressed_crc u32, compression (u32 length + text), records length
u64, records.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

MAGIC_SIZE = 8
OPCODE_CHUNK = 0x06
OPCODE_MESSAGE_INDEX = 0x07
OPCODE_STATISTICS = 0x0B
OPCODE_CHUNK_INDEX = 0x08


@dataclass(frozen=True)
class Record:
    offset: int  # of the opcode byte
    opcode: int
    length: int  # of the body

    @property
    def end(self) -> int:
        return self.offset + 9 + self.length


def records(data: bytes) -> list[Record]:
    """Top-level records in file order (stops at the first that runs past the end)."""
    out, off = [], MAGIC_SIZE
    while off + 9 <= len(data) - MAGIC_SIZE:
        opcode = data[off]
        (length,) = struct.unpack_from("<Q", data, off + 1)
        out.append(Record(off, opcode, length))
        if off + 9 + length > len(data):
            break
        off += 9 + length
    return out


def chunks(data: bytes) -> list[Record]:
    return [r for r in records(data) if r.opcode == OPCODE_CHUNK]


def set_u64(data: bytes, offset: int, value: int) -> bytes:
    out = bytearray(data)
    struct.pack_into("<Q", out, offset, value)
    return bytes(out)


# Field offsets inside a chunk record, from its opcode byte.
CHUNK_LENGTH = 1
CHUNK_UNCOMPRESSED_SIZE = 9 + 16


def chunk_records_length_offset(data: bytes, chunk: Record) -> int:
    """Offset of a chunk's ``records length`` field (after the compression string)."""
    at = chunk.offset + 9 + 28
    (compression_length,) = struct.unpack_from("<I", data, at)
    return at + 4 + compression_length


def zero_chunk_header(data: bytes, chunk: Record) -> bytes:
    """Zero a chunk's body up to its records (times, sizes, CRC, compression, length)."""
    end = chunk_records_length_offset(data, chunk) + 8
    start = chunk.offset + 9
    return data[:start] + bytes(end - start) + data[end:]


def chunk_with_indexes(data: bytes, chunk: Record) -> tuple[int, int]:
    """(start, end) of a chunk and the message index records that follow it."""
    recs = records(data)
    i = recs.index(chunk)
    end = chunk.end
    for r in recs[i + 1 :]:
        if r.opcode != OPCODE_MESSAGE_INDEX:
            break
        end = r.end
    return chunk.offset, end


def swap_chunks(data: bytes, i: int, j: int) -> bytes:
    """Swap chunk i and chunk j (i < j) with their message indexes; the summary is unchanged."""
    cs = chunks(data)
    a0, a1 = chunk_with_indexes(data, cs[i])
    b0, b1 = chunk_with_indexes(data, cs[j])
    return data[:a0] + data[b0:b1] + data[a1:b0] + data[a0:a1] + data[b1:]


def unindexed_copy(src, dst, chunk_size: int = 4096):
    """A copy of ``src`` with the same records in chunks but no index and no statistics (read in
    file order), written with plain mcap calls."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, IndexType, Writer

    with open(src, "rb") as f_in, open(dst, "wb") as f_out:
        reader = make_reader(f_in)
        w = Writer(
            f_out,
            chunk_size=chunk_size,
            compression=CompressionType.ZSTD,
            index_types=IndexType.NONE,
            repeat_channels=False,
            repeat_schemas=False,
            use_statistics=False,
            use_summary_offsets=False,
        )
        w.start(profile="", library="test")
        for m in reader.iter_metadata():
            w.add_metadata(m.name, m.metadata)
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.id not in channels:
                sid = w.register_schema(schema.name, schema.encoding, schema.data) if schema else 0
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, sid
                )
            w.add_message(
                channels[channel.id], message.log_time, message.data, message.publish_time
            )
        w.finish()
    return dst


def statistics_offset(data: bytes) -> int:
    """Offset of the Statistics record (its opcode byte)."""
    return next(r.offset for r in records(data) if r.opcode == OPCODE_STATISTICS)


def promise_more_messages(data: bytes, extra: int) -> bytes:
    """Raise the Statistics record's message count and its first channel count by ``extra``."""
    body = statistics_offset(data) + 9
    out = bytearray(data)
    (total,) = struct.unpack_from("<Q", out, body)
    struct.pack_into("<Q", out, body, total + extra)
    # message_count u64, schema_count u16, channel_count u32, attachment_count u32,
    # metadata_count u32, chunk_count u32, start u64, end u64, then the channel counts map
    first = body + 8 + 2 + 4 * 4 + 8 + 8 + 4 + 2
    (count,) = struct.unpack_from("<Q", out, first)
    struct.pack_into("<Q", out, first, count + extra)
    return fix_summary_crc(bytes(out))


FOOTER_BYTES = 1 + 8 + 8 + 8 + 4


def fix_summary_crc(data: bytes) -> bytes:
    """Recompute the footer's summary CRC (CRC-32 from the summary start up to the CRC field),
    so that an edit of the summary section is seen only by what it changes."""
    footer = len(data) - MAGIC_SIZE - FOOTER_BYTES
    (summary_start,) = struct.unpack_from("<Q", data, footer + 9)
    out = bytearray(data)
    struct.pack_into("<I", out, footer + 25, zlib.crc32(data[summary_start : footer + 25]))
    return bytes(out)


MUTATIONS = ("flip", "truncate", "swap", "length")
LENGTHS = (0, 1, 2**31, 2**32, 2**40, 2**63, 2**64 - 1)


def mutate(data: bytes, kind: str, rng) -> bytes:
    """One random damage of ``kind`` (MUTATIONS) drawn with ``rng`` (a random.Random):
    1-8 bit flips anywhere; a cut at any byte; two chunks swapped; a record's length field
    or one of its 8-byte fields set to an extreme or random value."""
    out = bytearray(data)
    if kind == "flip":
        for _ in range(rng.randint(1, 8)):
            out[rng.randrange(len(out))] ^= 1 << rng.randrange(8)
    elif kind == "truncate":
        del out[rng.randrange(len(out)) :]
    elif kind == "swap":
        i, j = sorted(rng.sample(range(len(chunks(data))), 2))
        out = bytearray(swap_chunks(data, i, j))
    elif kind == "length":
        record = rng.choice(records(data))
        fields = max(1, record.length // 8)
        at = (
            record.offset + 1
            if rng.random() < 0.5
            else record.offset + 9 + 8 * rng.randrange(fields)
        )
        value = rng.choice([*LENGTHS, rng.randrange(2**64)])
        struct.pack_into("<Q", out, min(at, len(out) - 8), value)
    else:
        raise ValueError(f"unknown mutation {kind!r}")
    return bytes(out)


def without_data_crc(data: bytes) -> bytes:
    """The file as the plain mcap writer leaves it: the DataEnd record's data section CRC 0
    ("not recorded"); the summary CRC, which does not cover DataEnd, stays valid."""
    footer = len(data) - MAGIC_SIZE - FOOTER_BYTES
    (summary_start,) = struct.unpack_from("<Q", data, footer + 9)
    data_end = (summary_start or footer) - (1 + 8 + 4)
    assert data[data_end] == 0x0F, "no DataEnd record before the summary"
    out = bytearray(data)
    struct.pack_into("<I", out, data_end + 9, 0)
    return bytes(out)
