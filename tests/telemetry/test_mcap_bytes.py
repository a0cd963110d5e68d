"""mcap_bytes.split_records against the mcap library's own chunk parser (breakup_chunk) on
the chunks of a real recording and on damaged copies of them: the same records wherever it
answers, and it declines (None, the library then parses) wherever a record is not well
formed."""

from __future__ import annotations

import io
import struct
import zlib
from pathlib import Path

import lz4.frame
import pytest
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.records import Chunk
from mcap.stream_reader import breakup_chunk

from rvops.telemetry.mcap_bytes import BoundedFile, split_records, truncated_chunk
from rvops.telemetry.mcap_source import McapSource

SAMPLE = Path(__file__).resolve().parents[2] / "recordings" / "sample_pass.mcap"


def _chunk_data() -> list[bytes]:
    source = McapSource(SAMPLE)
    try:
        out = []
        with SAMPLE.open("rb") as f:
            for index in source.summary.chunk_indexes:
                f.seek(index.chunk_start_offset + 9)
                raw = f.read(index.chunk_length - 9)
                chunk = Chunk.read(_stream(raw))
                data = chunk.data
                if chunk.compression == "zstd":
                    data = zstandard.ZstdDecompressor().decompress(
                        data, max_output_size=chunk.uncompressed_size
                    )
                assert chunk.compression in ("zstd", "")
                out.append(data)
        return out
    finally:
        source.close()


def _stream(raw: bytes) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(raw))


def _library(data: bytes):
    chunk = Chunk(
        compression="", data=data, message_start_time=0, message_end_time=0,
        uncompressed_crc=0, uncompressed_size=len(data),
    )  # fmt: skip
    return breakup_chunk(chunk)


CHUNKS = _chunk_data()


def test_split_records_equals_the_library_on_every_chunk_of_the_sample():
    assert CHUNKS
    for data in CHUNKS:
        records = split_records(data)
        assert records is not None
        assert records == _library(data)
    kinds = {type(r).__name__ for data in CHUNKS for r in split_records(data)}
    assert {"Message", "Channel", "Schema"} <= kinds  # every record kind the fast path reads


def _damaged(data: bytes) -> list[bytes]:
    out = [data[:cut] for cut in (1, 8, 9, 20, 31, len(data) // 2, len(data) - 1)]
    length = struct.unpack_from("<Q", data, 1)[0]
    for wrong in (0, 5, 21, length - 1, length + 1, 1 << 40):
        out.append(data[:1] + struct.pack("<Q", wrong) + data[9:])
    return out


@pytest.mark.parametrize("which", range(len(CHUNKS)))
def test_split_records_declines_or_agrees_on_damaged_chunks(which):
    for data in _damaged(CHUNKS[which]):
        records = split_records(data)
        if records is None:
            continue  # the library parses (and raises or not) as it always did
        assert records == _library(data)


def _chunk_record(data: bytes, compression: str) -> bytes:
    """A chunk record (opcode, length, header, records) of the uncompressed records ``data``."""
    packed = {
        "zstd": lambda d: zstandard.ZstdCompressor().compress(d),
        "lz4": lz4.frame.compress,
        "": bytes,
    }[compression](data)
    name = compression.encode()
    body = (
        struct.pack("<QQQII", 0, 0, len(data), zlib.crc32(data), len(name))
        + name
        + struct.pack("<Q", len(packed))
        + packed
    )
    return struct.pack("<BQ", 0x06, len(body)) + body


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
def test_a_chunk_cut_off_by_the_end_of_the_file_gives_a_prefix_of_its_records(
    tmp_path, compression
):
    data = CHUNKS[0]
    whole = split_records(data)
    record = _chunk_record(data, compression)
    got = []
    for fraction in (0.02, 0.3, 0.6, 0.97):
        path = tmp_path / f"cut{fraction}.bin"
        path.write_bytes(b"\x89MCAP0\r\n" + record[: int(len(record) * fraction)])
        with path.open("rb") as f:
            head = truncated_chunk(BoundedFile(f, path.stat().st_size), 8)
        assert head is not None
        assert head.start == 8
        assert head.records == whole[: len(head.records)]  # a prefix, in file order
        got.append(len(head.records))
    assert got == sorted(got)  # more of the file, more records
    assert got[-1] > 0.5 * len(whole)
    assert got[-1] < len(whole)  # the cut-off block's records are not guessed


def test_a_whole_or_non_chunk_record_is_not_a_truncated_chunk(tmp_path):
    record = _chunk_record(CHUNKS[0], "zstd")
    for name, content in (("whole", record), ("message", b"\x05" + record[1:])):
        path = tmp_path / f"{name}.bin"
        path.write_bytes(b"\x89MCAP0\r\n" + content[: len(content) if name == "whole" else 900])
        with path.open("rb") as f:
            assert truncated_chunk(BoundedFile(f, path.stat().st_size), 8) is None
