"""mcap_bytes.split_records against the mcap library's own chunk parser (breakup_chunk) on
the chunks of a real recording and on damaged copies of them: the same records wherever it
answers, and it declines (None, the library then parses) wherever a record is not well
formed."""

from __future__ import annotations

import io
import struct
from pathlib import Path

import pytest
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.records import Chunk
from mcap.stream_reader import breakup_chunk

from rvops.telemetry.mcap_bytes import split_records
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
