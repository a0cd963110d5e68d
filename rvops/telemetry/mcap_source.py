"""MCAP container layer: open checks, summary, and raw messages in log-time order, streaming.

Shared by the rvops JSON reader (mcap_io) and the ROS 2 reader (ros2). Every failure of the
container (empty, not MCAP, truncated, corrupt chunk) becomes one McapFormatError line naming
the file and the record (byte offset, chunk).

Order policy (docs/mcap-schema.md §Time): an indexed file is read in log_time order by merging
its chunks (memory: the chunks whose time ranges overlap); an unindexed file (no chunk index,
or a salvaged one) is read in file order and a message older than its predecessor raises
TimeOrderError (with ``recover``: dropped and counted).
"""

from __future__ import annotations

import heapq
import io
import os
import stat
import struct
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import zstandard
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Message, MessageIndex, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, CRCValidationError, StreamReader

from rvops.errors import McapFormatError, TimeOrderError
from rvops.telemetry.mcap_bytes import (
    BoundedFile,
    TruncatedChunk,
    chunk_records,
    read_indexed_chunk,
    section_crc_problems,
    truncated_chunk,
)

MCAP_MAGIC = b"\x89MCAP0\r\n"
# magic, an empty header record, a footer record, magic: nothing shorter is a whole MCAP
MIN_MCAP_BYTES = 8 + 17 + 29 + 8
# Everything that a damaged file can make the mcap library raise while decoding a record
# (rvops's own reads are bounded by the file size: mcap_bytes).
DAMAGE_ERRORS = (
    McapError,
    zstandard.ZstdError,
    RuntimeError,  # lz4 for a damaged frame, RecursionError
    CRCValidationError,
    struct.error,
    EOFError,
    UnicodeDecodeError,
    ValueError,
    KeyError,
    IndexError,
    OverflowError,
    MemoryError,
    OSError,
)


@dataclass
class LossReport:
    """How much of a damaged file was lost (filled while iterating with ``recover=True``)."""

    damaged: bool = False
    bytes_total: int = 0
    bytes_readable: int = 0
    messages_read: int = 0
    messages_lost: int | None = 0  # None: unknown (the summary was lost with the tail)
    chunks_skipped: int = 0
    detail: str = ""
    truncated_chunk_at: int | None = None  # byte offset of a chunk the file's end cut off
    messages_from_truncated_chunk: int = 0  # messages read from its head (no CRC to check)

    def describe(self) -> str:
        if not self.damaged:
            return "file intact, nothing lost"
        lost = "an unknown number of" if self.messages_lost is None else str(self.messages_lost)
        pct = 100.0 * (self.bytes_total - self.bytes_readable) / max(self.bytes_total, 1)
        text = (
            f"{self.detail}; recovered {self.messages_read} messages, lost {lost} messages "
            f"({self.bytes_total - self.bytes_readable} of {self.bytes_total} bytes, "
            f"{pct:.1f} % unreadable; {self.chunks_skipped} chunks skipped)"
        )
        if self.truncated_chunk_at is None:
            return text
        return (
            f"{text}; the chunk at byte {self.truncated_chunk_at}, cut off by the file's end, "
            f"counts as unreadable, but its whole compressed blocks gave "
            f"{self.messages_from_truncated_chunk} messages of all topics (its CRC cannot be "
            "checked)"
        )


def _fail(path: Path, what: str) -> McapFormatError:
    return McapFormatError(f"{path}: {what}")


class McapSource:
    """An opened MCAP file; ``iter_raw`` yields (schema, channel, message) in log-time order."""

    def __init__(self, path: str | os.PathLike, recover: bool = False):
        self.path = Path(path)
        self.recover = recover
        self.loss = LossReport()
        self.salvage = False
        # messages stored in the file after a message with a later log_time (merged into order)
        self.reordered = 0
        self.dropped_out_of_order = 0
        self.epoch_ns: int | None = None  # set by the reader once the run metadata is known
        self._file = self._open_checked()
        self.loss.bytes_total = self.loss.bytes_readable = self.size
        self.summary = None
        self._data_problem: str | None = None
        try:
            self._read_summary_and_metadata()
        except BaseException:
            self._file.close()
            raise

    def _read_summary_and_metadata(self) -> None:
        if not self.salvage:
            self._check_section_crcs()
        if not self.salvage:
            try:
                self._file.seek(0)
                self.summary = SeekingReader(self._file, record_size_limit=self.size).get_summary()
            except DAMAGE_ERRORS as e:
                self._damaged_tail(f"unreadable summary section ({_why(e)})")
        self.metadata_records = self._read_metadata()

    # ------------------------------------------------------------------ opening
    def _open_checked(self) -> BoundedFile:
        try:
            st = self.path.stat()
            if not stat.S_ISREG(st.st_mode):
                kind = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file"
                raise _fail(self.path, f"{kind}; the input must be a regular MCAP file")
            self.size = st.st_size
            f = BoundedFile(open(self.path, "rb"), self.size)  # noqa: SIM115 - closed in close()
        except OSError as e:
            raise _fail(self.path, f"cannot open ({e.strerror})") from None
        if self.size == 0:
            f.close()
            raise _fail(self.path, "empty file (0 bytes), not an MCAP recording")
        head = f.read(min(MAGIC_SIZE, self.size))
        if head != MCAP_MAGIC:
            f.close()
            if MCAP_MAGIC.startswith(head):
                raise _fail(self.path, f"truncated MCAP: only {self.size} bytes, no header record")
            raise _fail(
                self.path, f"not an MCAP file (starts with {head!r}, expected the MCAP magic)"
            )
        self._file = f
        if self.size < MIN_MCAP_BYTES:
            self._damaged_tail(
                f"truncated MCAP: only {self.size} bytes, less than a header, a footer and "
                f"the magic bytes ({MIN_MCAP_BYTES})"
            )
            return f
        f.seek(-MAGIC_SIZE, io.SEEK_END)
        if f.read(MAGIC_SIZE) != MCAP_MAGIC:
            self._damaged_tail(f"truncated MCAP: no footer/end magic at byte {self.size}")
        return f

    def _check_section_crcs(self) -> None:
        """A summary whose CRC fails is not trusted (read in file order, as a salvage); a data
        section whose CRC fails is reported after reading (``_check_data_section``), so that a
        damaged chunk is named first."""
        try:
            summary_problem, data_problem = section_crc_problems(self._file)
        except DAMAGE_ERRORS as e:
            summary_problem, data_problem = f"no valid footer ({_why(e)})", None
        if summary_problem:
            self._damaged_tail(summary_problem)
        self._data_problem = data_problem

    def _check_data_section(self) -> None:
        """After reading: a data section CRC that failed although every chunk decoded means a
        metadata value, a channel or an index record may be wrong."""
        problem = self._data_problem
        if problem is None:
            return
        if not self.recover:
            raise _fail(
                self.path,
                f"{problem}: the file is damaged (a metadata value, a channel or an index may "
                "be wrong); use --recover (recover=True) to analyse what still decodes",
            )
        self.loss.damaged = True
        self.loss.detail = self.loss.detail or f"{problem} (values may be wrong)"

    def _damaged_tail(self, what: str) -> None:
        if not self.recover:
            self._file.close()
            raise _fail(
                self.path, f"{what}; use --recover (recover=True) to salvage the readable part"
            )
        self.salvage = True
        self.loss.damaged = True
        self.loss.messages_lost = None
        self.loss.detail = what

    @property
    def indexed(self) -> bool:
        return (
            not self.salvage
            and self.summary is not None
            and bool(self.summary.chunk_indexes)
            and bool(self.summary.channels)  # written with repeat_channels=False: scan instead
        )

    def _read_metadata(self) -> list[Metadata]:
        summary = None if self.salvage else self.summary
        stats = None if summary is None else summary.statistics
        if summary is not None and (
            summary.metadata_indexes or (stats is not None and stats.metadata_count == 0)
        ):
            # Indexed, or statistics say there is none: no need to scan the file.
            out = []
            for index in self.summary.metadata_indexes:
                record = self._record_at(index.offset, f"metadata record at byte {index.offset}")
                if isinstance(record, Metadata):
                    out.append(record)
            return out
        # No index: scan the top-level records (chunks are not decompressed).
        return [r for r in self._scan(note_end=True) if isinstance(r, Metadata)]

    def _record_at(self, offset: int, what: str):
        try:
            self._file.seek(offset)
            return next(
                StreamReader(self._file, skip_magic=True, record_size_limit=self.size).records
            )
        except (*DAMAGE_ERRORS, StopIteration) as e:
            raise _fail(self.path, f"corrupt {what} ({_why(e)})") from None

    def _scan(self, note_end: bool = False, heads: bool = False) -> Iterator:
        """Top-level records in file order (chunks not opened) up to the first damage (which
        ends a salvage, else raises). With ``heads``, a salvage ends with the head of a chunk
        the end of the file cuts off (``TruncatedChunk``), if that is the damage."""
        self._file.seek(0)
        reader = StreamReader(self._file, emit_chunks=True, record_size_limit=self.size)
        start = MAGIC_SIZE  # of the record being read
        try:
            for record in reader.records:
                start = self._file.tell()
                if note_end and self.salvage:
                    self.loss.bytes_readable = start
                yield record
        except DAMAGE_ERRORS as e:
            what = f"corrupt record after byte {self._file.tell()} ({_why(e)})"
            if not self.recover:
                raise _fail(self.path, what) from None
            self._note_unreadable_rest(what)
            head = truncated_chunk(self._file, start) if heads else None
            if head is not None:
                yield head

    # ------------------------------------------------------------------ messages
    def channel_topics(self) -> dict[int, str]:
        return (
            {}
            if self.summary is None or self.salvage
            else {channel_id: ch.topic for channel_id, ch in self.summary.channels.items()}
        )

    def iter_raw(self, want) -> Iterator[tuple[Schema | None, Channel, Message]]:
        """Messages whose channel satisfies ``want(channel)``, in log-time order.

        At the end, fewer messages than the summary's statistics promise on those channels is
        a McapFormatError (with ``recover``: a counted loss, ``loss.messages_lost``)."""
        read: Counter = Counter()  # channel id -> messages read
        if self.indexed:
            yield from self._iter_indexed(want, read)
        else:
            yield from self._iter_file_order(want, read)
        self._check_promised_counts(want, read)
        self._check_data_section()

    def _iter_indexed(self, want, read: Counter):
        summary = self.summary
        wanted_ids = {channel_id for channel_id, ch in summary.channels.items() if want(ch)}
        heap: list = []
        for chunk_index in summary.chunk_indexes:
            ids = set(chunk_index.message_index_offsets)
            if not ids or ids & wanted_ids:
                heap.append(
                    (
                        chunk_index.message_start_time,
                        chunk_index.chunk_start_offset,
                        -1,
                        chunk_index,
                    )
                )
        heapq.heapify(heap)
        bounds: list[tuple[int, int, int]] = []  # (offset, first, last log_time) of read chunks
        while heap:
            log_time, offset, idx, item = heapq.heappop(heap)
            if idx >= 0:
                schema_id = summary.channels[item.channel_id].schema_id
                yield summary.schemas.get(schema_id), summary.channels[item.channel_id], item
                continue
            messages = self._chunk_messages(item)
            if messages is None:
                continue
            if messages:
                bounds.append((offset, messages[0].log_time, messages[-1].log_time))
            for i, m in enumerate(messages):
                if i and m.log_time < messages[i - 1].log_time:
                    self.reordered += 1
                if m.channel_id in wanted_ids:
                    read[m.channel_id] += 1
                    heapq.heappush(heap, (m.log_time, offset, i, m))
        bounds.sort()
        self.reordered += sum(1 for a, b in zip(bounds, bounds[1:]) if b[1] < a[2])

    def _chunk_messages(self, chunk_index) -> list[Message] | None:
        if self.epoch_ns is None:
            span = f"log_time {chunk_index.message_start_time}..{chunk_index.message_end_time} ns"
        else:
            span = (
                f"t = {(chunk_index.message_start_time - self.epoch_ns) / 1e9}.."
                f"{(chunk_index.message_end_time - self.epoch_ns) / 1e9} s"
            )
        where = f"chunk at byte {chunk_index.chunk_start_offset} ({span})"
        try:
            records = chunk_records(read_indexed_chunk(self._file, chunk_index))
        except DAMAGE_ERRORS as e:
            if not self.recover:
                raise _fail(
                    self.path,
                    f"corrupt {where} ({_why(e)}); use --recover (recover=True) to skip "
                    "damaged chunks",
                ) from None
            self._note_skipped_chunk(chunk_index, where)
            return None
        return [r for r in records if isinstance(r, Message)]

    def _note_skipped_chunk(self, chunk_index, where: str) -> None:
        self.loss.damaged = True
        self.loss.chunks_skipped += 1
        self.loss.bytes_readable -= min(chunk_index.chunk_length, self.loss.bytes_readable)
        self.loss.detail = self.loss.detail or f"corrupt {where}"
        if self.loss.messages_lost is not None:
            self.loss.messages_lost += self._count_indexed_messages(chunk_index)

    def _count_indexed_messages(self, chunk_index) -> int:
        n = 0
        for offset in chunk_index.message_index_offsets.values():
            try:
                record = self._record_at(offset, f"message index at byte {offset}")
            except McapFormatError:
                continue  # the statistics check at the end counts what this cannot
            if isinstance(record, MessageIndex):
                n += len(record.records)
        return n

    def _check_promised_counts(self, want, read: Counter) -> None:
        """Compare the messages read with the Statistics record's count per wanted channel."""
        stats = None if self.salvage or self.summary is None else self.summary.statistics
        if stats is None or not stats.channel_message_counts:
            return
        channels = self.summary.channels
        promised = sum(
            n
            for channel_id, n in stats.channel_message_counts.items()
            if channel_id in channels and want(channels[channel_id])
        )
        missing = promised - sum(read.values())
        if missing <= 0:
            return
        what = (
            f"{missing} fewer messages than its summary promises ({sum(read.values())} read, "
            f"{promised} in the statistics record)"
        )
        if not self.recover:
            raise _fail(
                self.path,
                f"{what}: a chunk or its index is damaged; use --recover (recover=True) to "
                "analyse the rest and count the loss",
            )
        self.loss.damaged = True
        self.loss.detail = self.loss.detail or what
        self.loss.messages_lost = max(self.loss.messages_lost or 0, missing)

    def _iter_file_order(self, want, read: Counter):
        schemas: dict[int, Schema] = (
            dict(self.summary.schemas) if self.summary and not self.salvage else {}
        )
        channels: dict[int, Channel] = (
            dict(self.summary.channels) if self.summary and not self.salvage else {}
        )
        last = None
        for record in self._file_order_records():
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    raise _fail(
                        self.path,
                        f"message at log_time {record.log_time} refers to "
                        f"unknown channel {record.channel_id}",
                    )
                if not want(channel):
                    continue
                read[channel.id] += 1
                if last is not None and record.log_time < last:
                    if self.recover:
                        self.dropped_out_of_order += 1
                        continue
                    raise TimeOrderError(
                        f"{self.path} {channel.topic}: log_time {record.log_time} ns goes back "
                        f"before {last} ns in an unindexed file (rvops sorts only indexed files)"
                    )
                last = record.log_time
                yield schemas.get(channel.schema_id), channel, record

    def _file_order_records(self) -> Iterator:
        """Every record in file order, chunks opened (a damaged chunk ends a salvage)."""
        for record in self._scan(note_end=True, heads=True):
            if isinstance(record, TruncatedChunk):
                self.loss.truncated_chunk_at = record.start
                self.loss.messages_from_truncated_chunk = sum(
                    isinstance(r, Message) for r in record.records
                )
                yield from record.records
                continue
            if not isinstance(record, Chunk):
                yield record
                continue
            try:
                inner = chunk_records(record)
            except DAMAGE_ERRORS as e:
                what = f"corrupt chunk before byte {self._file.tell()} ({_why(e)})"
                if not self.recover:
                    raise _fail(
                        self.path, f"{what}; use --recover (recover=True) to skip it"
                    ) from None
                self.loss.chunks_skipped += 1
                self._note_unreadable_rest(what, rest=False)
                continue
            yield from inner

    def _note_unreadable_rest(self, what: str, rest: bool = True) -> None:
        """A damage found while reading in file order: the loss is unknown (until the
        statistics tell); ``rest``: nothing after it can be read (the record framing is lost)."""
        self.loss.damaged = True
        self.loss.messages_lost = None
        self.loss.detail = self.loss.detail or what
        if rest and not self.salvage:
            self.loss.bytes_readable = min(self.loss.bytes_readable, self._file.tell())

    def close(self) -> None:
        self._file.close()


def _why(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text[:200]}" if text else type(e).__name__


def topic_counts(source: McapSource) -> Counter | None:
    """Messages per topic from the summary statistics; None when the file does not tell."""
    summary = None if source.salvage else source.summary
    if summary is None or summary.statistics is None:
        return None
    topics = source.channel_topics()
    counts: Counter = Counter()
    for channel_id, n in summary.statistics.channel_message_counts.items():
        if channel_id not in topics:
            return None  # channels not repeated in the summary: topics unknown until read
        counts[topics[channel_id]] += n
    return counts
