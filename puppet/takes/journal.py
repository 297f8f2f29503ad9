"""Crash-safe storage of a take: an append-only journal of checksummed records, which is also the finished file.

**Why a journal and not SQLite in WAL mode.** Both survive a killed process once their bytes reach the OS, but
what a take needs is simpler than a database: records only ever go on the end, nothing is updated or queried in
place, and recovery is "everything up to the last good record". An append-only file gives that directly:

- *bit-exact frames*: a frame is its float64 time and k little-endian float32 values copied byte for byte; reading
  them back is ``np.frombuffer``, with no text or type affinity in between;
- *a torn last record is detected and dropped*: every record carries its length and a CRC32 (zlib) over its tag,
  length and payload, so a record cut short by a crash, or garbage after it, fails the check and the reader stops
  there, keeping every record before it;
- *cheap appends that never block the frame loop*: :meth:`JournalWriter.write_frame` packs ~40 bytes into an
  in-memory buffer under a lock held for a microsecond; a writer thread hands the buffer to the OS and then
  fsyncs it every ``flush_interval`` (50 ms by default). ``os.write`` and ``fsync`` release the GIL, so the frame
  loop keeps its rate while the disk works, and a slow fsync never delays the next write. A killed process
  loses only what was not yet written to the OS; so that this stays under 100 ms even when the writer thread
  is starved of the GIL (a frame loop running flat out, with numpy calls that drop and retake the GIL, can keep
  a waiting thread out for half a second), an append that finds the buffer older than ``max_delay`` (80 ms)
  writes it itself: one ``os.write`` of a few kilobytes, no fsync;
- *no frame dropped*: the buffer is unbounded, so a stalled disk costs memory (144,000 frames at 240 Hz for ten
  minutes are 6 MB with k = 6), never frames; ``benchmarks/bench_record.py`` measures that it keeps up.

SQLite would need the same batching (a transaction every 100 ms, since a commit per frame costs an fsync and a
4 KiB WAL page for 40 bytes), its checkpoints can stall a writer, and a crashed database is recovered by SQLite's
rules rather than by ours; a reader of a journal needs only ``struct`` and ``zlib``.

**One file, from the first frame to the finished take.** The finished ``.take`` is the closed journal itself: there
is no conversion step at the end in which a crash could lose the take, the same reader opens crashed and finished
takes, and a take is complete exactly when its close record and trailer are there. Recovery
(:func:`recover_journal`) copies the valid prefix and appends a close record, atomically replacing the file.
While a recorder writes, it holds an exclusive ``flock`` on the file (released by the kernel when the process
dies), so "unfinished" never mistakes a take being recorded for a crashed one.

**The format** (all little-endian)::

    magic    b"FPTAKE\\r\\n"                                  8 bytes
    record   tag:u8  length:u32  payload[length]  crc32:u32   crc over tag, length and payload
    ...      'H' header (first, once): JSON {"format", "version", "k", "metadata"}
             'F' frame: time float64, then k float32 (seconds from the take's start, coefficients in sigma)
             'E' event: JSON of a ControlEvent (device, control, value, t, kind), t from the take's start
             'C' close (last, once): JSON {"frames", "events", "last_t", "closed", "summary", "recovery"?}
    trailer  close_offset:u64  b"FPTE"                        12 bytes, after the close record

The events a frame used are written just before it, so the file keeps each frame's batch of events
(:attr:`JournalReport.event_frames`, :func:`frame_batches`) and a recorded take can be re-run exactly.
"""

from __future__ import annotations

import contextlib
import json
import os
import struct
import threading
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from puppet.capture.capture import CaptureError
from puppet.takes.take import Take

try:  # POSIX: a recorder's lock on its take; elsewhere takes are simply never reported as being recorded
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

JOURNAL_VERSION = 1
MAGIC = b"FPTAKE\r\n"
TRAILER_MAGIC = b"FPTE"
TAG_HEADER, TAG_FRAME, TAG_EVENT, TAG_CLOSE = b"H"[0], b"F"[0], b"E"[0], b"C"[0]
_REC = struct.Struct("<BI")  # tag, payload length
_CRC = struct.Struct("<I")
_FRAME_HEAD = struct.Struct("<BId")  # tag, length, time: a frame record's first 13 bytes
_TRAILER = struct.Struct("<Q4s")
DEFAULT_FLUSH_INTERVAL = 0.05
MAX_K = 4096
"""The most components a take's header may claim (a forged header claiming more is refused before any read)."""
MAX_JSON_RECORD = 1 << 20
"""The longest event or close record the reader takes as one (a longer length is damage, not a record)."""


class JournalError(CaptureError):
    """A take file that cannot be read (not a take, a torn header, a newer format) or written; one line."""

    def __init__(self, path: str | Path | None, message: str, offset: int | None = None) -> None:
        super().__init__(path, message if offset is None else f"byte {offset}: {message}")
        self.offset = offset


def _record(tag: int, payload: bytes) -> bytes:
    rec = _REC.pack(tag, len(payload)) + payload
    return rec + _CRC.pack(zlib.crc32(rec))


def _json_bytes(obj: object) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode("utf-8")


def _now_iso() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _write_all(fd: int, data: bytes | bytearray | memoryview) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _sync(fd: int) -> None:
    (getattr(os, "fdatasync", None) or os.fsync)(fd)


def _sync_dir(path: Path) -> None:
    """Make a rename or a new file in ``path``'s folder durable (a no-op where folders cannot be opened)."""
    try:
        fd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@dataclass
class JournalStats:
    """What the writer did: records and bytes, flushes (writes to the OS), the longest gap between flushes, the
    longest flush (with any wait for the GIL after it) and fsync, the oldest a buffered record got before it
    was written to the OS (what a killed process can lose), and how often the frame loop wrote the buffer
    itself because the writer thread had not run in time."""

    frames: int = 0
    events: int = 0
    bytes: int = 0
    flushes: int = 0
    syncs: int = 0
    inline_writes: int = 0
    max_flush_gap_s: float = 0.0
    max_flush_s: float = 0.0
    max_sync_s: float = 0.0
    max_age_s: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


class JournalWriter:
    """Append a take's frames and events to a new journal at ``path`` as they happen; :meth:`close` finalises it.

    ``write_frame`` and ``write_event`` pack bytes into a buffer; a daemon thread (``thread=True``) writes it to
    the file and fsyncs it every ``flush_interval`` seconds, or call :meth:`flush` yourself. Should the writer
    thread not get to run (a frame loop that never sleeps keeps the GIL), the append that finds the buffer older
    than ``max_delay`` writes it to the OS itself, without fsync: a few microseconds, and a killed process then
    still loses at most ``max_delay`` of frames. An existing file is never overwritten (FileExistsError).
    Metadata must be JSON-serialisable; ``k`` is the coefficients per frame.
    """

    def __init__(
        self,
        path: str | Path,
        metadata: dict,
        k: int,
        *,
        flush_interval: float = DEFAULT_FLUSH_INTERVAL,
        max_delay: float = 0.08,
        fsync: bool = True,
        thread: bool = True,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not 0 < flush_interval <= 0.1:
            raise ValueError(f"flush_interval must be in (0, 0.1] seconds, got {flush_interval}")
        self.path = Path(path)
        self.k = int(k)
        self.flush_interval = float(flush_interval)
        self.max_delay = max(float(max_delay), self.flush_interval)
        self.fsync = fsync
        self.clock = clock
        self.metadata = {**metadata, "k": self.k}
        self.metadata.setdefault("started", _now_iso())
        header = {"format": "facepuppet-take", "version": JOURNAL_VERSION, "k": self.k, "metadata": self.metadata}
        head = MAGIC + _record(TAG_HEADER, _json_bytes(header))
        self._payload = 8 + 4 * self.k
        flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
        try:
            self._fd: int | None = os.open(self.path, flags, 0o644)
        except OSError as exc:
            if isinstance(exc, FileExistsError):
                raise
            raise JournalError(self.path, f"cannot create the take: {exc.strerror or exc}") from None
        try:
            if fcntl is not None:
                fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            _write_all(self._fd, head)
            if fsync:
                os.fsync(self._fd)
                _sync_dir(self.path)
        except BaseException as exc:
            os.close(self._fd)
            self._fd = None
            if isinstance(exc, OSError) and not isinstance(exc, BlockingIOError):
                with contextlib.suppress(OSError):
                    self.path.unlink()  # an empty take left on a full disk is only in the way
                raise JournalError(self.path, f"cannot write the take: {exc.strerror or exc}") from None
            raise
        self._offset = len(head)
        self._buf = bytearray()
        self._since: float | None = None
        self._unsynced = False
        self._lock = threading.Lock()  # guards the buffer (held for an append or a swap)
        self._io = threading.Lock()  # serialises writes to the file
        self._sync_lock = threading.Lock()  # held during an fsync, which runs outside _io
        self._error: BaseException | None = None
        self._last_flush = clock()
        self.stats = JournalStats(bytes=len(head))
        self.last_t: float | None = None
        self.closed = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if thread:
            self._thread = threading.Thread(target=self._run, name="facepuppet-journal", daemon=True)
            self._thread.start()

    # ---- the frame loop's side ---------------------------------------------------------------------------
    def _append(self, rec: bytes) -> None:
        if self._error is not None:
            raise JournalError(self.path, f"cannot write the take: {self._error}")
        if self.closed:
            raise JournalError(self.path, "the take is closed")
        with self._lock:
            now = self.clock()
            if not self._buf:
                self._since = now
            self._buf += rec
            overdue = now - self._since > self.max_delay
        # the writer thread is late: hand the bytes to the OS here. If that thread holds the file lock while it
        # waits for the GIL, waiting on the lock lets it run and finish; a disk that blocks a write is given 20 ms
        if overdue and self._io.acquire(timeout=0.02):
            try:
                if self._fd is not None:
                    self._write_out()
                    self.stats.inline_writes += 1
            finally:
                self._io.release()

    def write_frame(self, t: float, coeffs: np.ndarray) -> None:
        """Append one frame: ``t`` seconds from the take's start and ``k`` coefficients, stored as float32."""
        c = np.asarray(coeffs, dtype="<f4")
        if c.shape != (self.k,):
            raise ValueError(f"a frame has {self.k} coefficients, got shape {c.shape}")
        rec = _FRAME_HEAD.pack(TAG_FRAME, self._payload, t) + c.tobytes()
        self._append(rec + _CRC.pack(zlib.crc32(rec)))
        self.stats.frames += 1
        self.last_t = float(t)

    def write_event(self, event) -> None:
        """Append one control event (a ControlEvent, or its JSON dict); it belongs to the next frame written."""
        d = event.to_json() if hasattr(event, "to_json") else dict(event)
        self._append(_record(TAG_EVENT, _json_bytes(d)))
        self.stats.events += 1

    # ---- the writer's side -------------------------------------------------------------------------------
    def _write_out(self) -> None:
        """Hand the buffer to the OS (call with ``_io`` held): from here a killed process loses none of it.

        The figures are taken when the write is issued: the bytes are the OS's once ``os.write`` runs, which
        needs no GIL, while the time after it would include waiting for the GIL back."""
        with self._lock:
            data, self._buf = self._buf, bytearray()
            since, self._since = self._since, None
        issued = self.clock()
        if data:
            _write_all(self._fd, data)
            self._offset += len(data)
            self._unsynced = True
        st = self.stats
        st.bytes += len(data)
        st.flushes += 1
        st.max_flush_gap_s = max(st.max_flush_gap_s, issued - self._last_flush)
        st.max_flush_s = max(st.max_flush_s, self.clock() - issued)
        if since is not None:
            st.max_age_s = max(st.max_age_s, issued - since)
        self._last_flush = issued

    def flush(self) -> None:
        """Write everything appended so far and fsync it: after this returns, neither a crash nor a power cut
        loses any of it. The fsync runs after the file lock is let go, so a slow disk never holds up writes."""
        with self._io:
            if self._fd is None:
                return
            self._write_out()
            sync, self._unsynced = self.fsync and self._unsynced, False
        if sync:
            with self._sync_lock:
                if self._fd is None:
                    return
                start = self.clock()
                _sync(self._fd)
                self.stats.syncs += 1
                self.stats.max_sync_s = max(self.stats.max_sync_s, self.clock() - start)

    def _run(self) -> None:
        while not self._stop.wait(self.flush_interval):
            try:
                self.flush()
            except BaseException as exc:  # noqa: BLE001 - reported to the frame loop by the next append
                self._error = exc
                return

    def close(self, summary: dict | None = None) -> None:
        """Flush, append the close record (counts, the last time, ``summary``) and the trailer, fsync and
        release the file: the take is then complete. Safe to call twice."""
        if self.closed:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self._error is not None:
            self._release()
            self.closed = True
            raise JournalError(self.path, f"cannot write the take: {self._error}")
        self.flush()
        with self._io:
            close = {
                "frames": self.stats.frames,
                "events": self.stats.events,
                "last_t": self.last_t,
                "closed": _now_iso(),
                "summary": summary or {},
            }
            tail = _record(TAG_CLOSE, _json_bytes(close)) + _TRAILER.pack(self._offset, TRAILER_MAGIC)
            try:
                _write_all(self._fd, tail)
                if self.fsync:
                    os.fsync(self._fd)
                self._offset += len(tail)
                self.stats.bytes += len(tail)
            finally:
                self._release()
                self.closed = True

    def _release(self) -> None:
        with self._sync_lock:
            if self._fd is not None:
                os.close(self._fd)  # closing the descriptor releases the flock
                self._fd = None

    def __enter__(self) -> JournalWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(None if exc is None else {"aborted": f"{type(exc).__name__}: {exc}"})


# ---- reading --------------------------------------------------------------------------------------------
@dataclass
class JournalReport:
    """What reading a journal found: the records kept, whether the take was closed, and where and why reading
    stopped early (``problem``); ``dropped_bytes`` were not kept. ``event_frames[i]`` is the frame that event
    ``i`` went into (``frames`` for events after the last frame)."""

    path: str
    version: int
    frames: int
    events: int
    complete: bool
    file_bytes: int
    valid_bytes: int
    data_end: int
    problem: str | None = None
    trailing_bytes: int = 0
    event_frames: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    close: dict | None = None
    skipped: list[tuple[int, int, str]] = field(default_factory=list)
    """The damaged stretches read past in the middle of the file: (byte offset, bytes, why), each ended by the
    next record whose length and checksum hold; every record after one is kept."""
    spans: list[tuple[int, int]] = field(default_factory=list)
    """(start, end) of each record kept after the header, in file order (a recovery copies them byte for byte)."""

    @property
    def dropped_bytes(self) -> int:
        return sum(n for _, n, _ in self.skipped) + (self.file_bytes - self.valid_bytes)

    def __str__(self) -> str:
        state = "complete" if self.complete else "unfinished"
        text = f"{self.path}: {state}, {self.frames} frames, {self.events} events"
        if self.skipped:
            where = ", ".join(f"{n} at byte {at}" for at, n, _ in self.skipped[:3])
            more = f" and {len(self.skipped) - 3} more" if len(self.skipped) > 3 else ""
            text += f"; skipped {len(self.skipped)} damaged stretch(es) ({where}{more} bytes)"
        if self.problem:
            text += f"; {self.problem} ({self.file_bytes - self.valid_bytes} bytes dropped)"
        return text


def _parse_header(path: Path, data: bytes | memoryview) -> tuple[dict, int]:
    if not len(data):
        raise JournalError(path, "is empty (0 bytes: never written, a full disk?); nothing to recover")
    if bytes(data[: len(MAGIC)]) != MAGIC:
        raise JournalError(path, "not a facepuppet take (it does not start with the FPTAKE signature)")
    pos = len(MAGIC)
    if len(data) < pos + _REC.size:
        raise JournalError(path, "the header is torn: the recorder stopped before writing it; nothing to recover")
    tag, n = _REC.unpack_from(data, pos)
    end = pos + _REC.size + n
    if tag != TAG_HEADER or end + _CRC.size > len(data):
        raise JournalError(path, "the header is torn or missing; nothing to recover", pos)
    if zlib.crc32(data[pos:end]) != _CRC.unpack_from(data, end)[0]:
        raise JournalError(path, "the header fails its checksum; nothing to recover", pos)
    try:
        header = json.loads(bytes(data[pos + _REC.size : end]))
        if not isinstance(header, dict):
            raise ValueError("the header is not a JSON object")
        version = int(header.get("version", 0))
        k = header.get("k")
        if isinstance(k, bool) or not isinstance(k, int) or not 0 < k <= MAX_K:
            raise ValueError(f"k must be a component count 1..{MAX_K}, got {k!r}")
        if not isinstance(header.get("metadata", {}), dict):
            raise ValueError("its metadata is not a JSON object")
    except (ValueError, TypeError, UnicodeDecodeError) as exc:
        raise JournalError(path, f"the header is not a take's header ({exc}); nothing to recover", pos) from None
    if version > JOURNAL_VERSION:
        raise JournalError(
            path, f"take format version {version} is newer than this facepuppet reads ({JOURNAL_VERSION}); upgrade"
        )
    return header, end + _CRC.size


def read_header(path: str | Path) -> dict:
    """A take's header (``format``, ``version``, ``k``, ``metadata``) without reading its frames."""
    path = Path(path)
    with open(path, "rb") as fh:
        head = fh.read(1 << 16)
        if len(head) >= len(MAGIC) + _REC.size:
            n = _REC.unpack_from(head, len(MAGIC))[1]
            if len(head) < len(MAGIC) + _REC.size + n + _CRC.size:
                head += fh.read(n + _CRC.size)
    return _parse_header(path, head)[0]


def read_journal(path: str | Path) -> tuple[Take, bool, JournalReport]:
    """Read a take, crashed or finished: every record up to the last valid one, frames bit for bit.

    Returns the :class:`~puppet.take.Take` (metadata: the header's, plus ``summary`` and ``recovery`` from the
    close record), whether it was closed, and a :class:`JournalReport`. A torn or corrupt record ends the read
    and is reported, never raised; only a file with no valid header raises JournalError.
    """
    from devices.events import ControlEvent

    path = Path(path)
    data = path.read_bytes()
    header, pos = _parse_header(path, data)
    k = int(header["k"])
    payload = 8 + 4 * k
    size = len(data)
    mv = memoryview(data)
    times: list[bytes] = []
    coeffs: list[bytes] = []
    events: list = []
    event_frames: list[int] = []
    problem = None
    complete = False
    close = None
    trailing = 0
    data_end = pos
    unpack_rec, unpack_crc, crc32 = _REC.unpack_from, _CRC.unpack_from, zlib.crc32
    skipped: list[tuple[int, int, str]] = []
    spans: list[tuple[int, int]] = []
    while pos < size:
        why = None
        if size - pos < _REC.size + _CRC.size:
            why = f"a torn record at byte {pos}"
        else:
            tag, n = unpack_rec(data, pos)
            end = pos + _REC.size + n
            if end + _CRC.size > size:
                why = f"a torn record at byte {pos} (it needs {end + _CRC.size - pos} bytes, {size - pos} left)"
            elif crc32(mv[pos:end]) != unpack_crc(data, end)[0]:
                why = f"a record at byte {pos} fails its checksum"
            elif tag == TAG_FRAME and n != payload:
                why = f"a frame at byte {pos} has {n} bytes, not {payload}"
            elif tag not in (TAG_FRAME, TAG_EVENT, TAG_CLOSE):
                why = f"an unknown record {bytes([tag])!r} at byte {pos}"
            elif tag == TAG_EVENT:
                try:
                    event = ControlEvent.from_json(json.loads(mv[pos + _REC.size : end].tobytes()))
                except (ValueError, KeyError, TypeError):
                    why = f"an event at byte {pos} is not valid JSON"
        if why is not None:
            # damage in the middle: read on from the next record whose length and checksum hold
            nxt = _next_record(data, pos + 1, payload)
            if nxt is None:
                problem = why
                break
            skipped.append((pos, nxt - pos, why))
            pos = data_end = nxt
            continue
        body = pos + _REC.size
        if tag == TAG_FRAME:
            times.append(data[body : body + 8])
            coeffs.append(data[body + 8 : end])
            spans.append((pos, end + _CRC.size))
        elif tag == TAG_EVENT:
            events.append(event)
            event_frames.append(len(times))
            spans.append((pos, end + _CRC.size))
        elif tag == TAG_CLOSE:
            tpos = end + _CRC.size
            if size - tpos < _TRAILER.size:
                problem = f"the trailer after the close record at byte {pos} is torn"
                break
            offset, magic = _TRAILER.unpack_from(data, tpos)
            if offset != pos or magic != TRAILER_MAGIC:
                problem = f"the trailer at byte {tpos} does not match the close record"
                break
            try:
                close = json.loads(mv[body:end].tobytes())
            except ValueError:
                problem = f"the close record at byte {pos} is not valid JSON"
                break
            data_end = pos
            pos = tpos + _TRAILER.size
            complete = True
            trailing = size - pos
            if trailing:
                problem = f"{trailing} bytes of garbage after the trailer"
            break
        pos = end + _CRC.size
        data_end = pos
    valid = pos if not complete else size - trailing
    metadata = dict(header.get("metadata") or {})
    metadata["k"] = k
    if close is not None:
        metadata["summary"] = close.get("summary") or {}
        if close.get("recovery"):
            metadata["recovery"] = close["recovery"]
    t = np.frombuffer(b"".join(times), dtype="<f8").astype(np.float64)
    c = np.frombuffer(b"".join(coeffs), dtype="<f4").astype(np.float32).reshape(len(times), k)
    take = Take(t, c, events, metadata)
    report = JournalReport(
        str(path), int(header.get("version", 0)), len(times), len(events), complete, size, valid, data_end,
        problem, trailing, np.asarray(event_frames, dtype=np.int64), close, skipped, spans,
    )  # fmt: skip
    return take, complete, report


def _next_record(data: bytes, start: int, payload: int) -> int | None:
    """The offset of the first record at or after ``start`` whose tag, length and CRC all hold (a frame's
    length must be the take's), or None: where reading resumes after damage."""
    size = len(data)
    frame = bytes([TAG_FRAME]) + _CRC.pack(payload)  # a frame record's tag and length, as on disk
    q = start
    while q < size:
        hits = [i for i in (data.find(frame, q), data.find(b"E", q), data.find(b"C", q)) if i >= 0]
        if not hits:
            return None
        i = min(hits)
        if size - i >= _REC.size + _CRC.size:
            tag, n = _REC.unpack_from(data, i)
            ok = n == payload if tag == TAG_FRAME else n <= MAX_JSON_RECORD
            end = i + _REC.size + n
            if ok and end + _CRC.size <= size and zlib.crc32(data[i:end]) == _CRC.unpack_from(data, end)[0]:
                return i
        q = i + 1
    return None


def load_take(path: str | Path, allow_unfinished: bool = False) -> Take:
    """A finished take from its file; an unfinished one (crashed, or still recording) is a JournalError that
    says to recover it, unless ``allow_unfinished``."""
    take, complete, report = read_journal(path)
    if not complete and not allow_unfinished:
        why = "it is being recorded now" if is_recording(path) else "the recorder stopped before closing it"
        raise JournalError(
            path, f"unfinished take ({why}; {report.frames} frames so far): run facepuppet recover {path}"
        )
    return take


def frame_batches(take: Take, event_frames: np.ndarray) -> list[list]:
    """The events each frame of a recorded take was stepped with (from :attr:`JournalReport.event_frames`),
    so ``Engine.step`` over them re-runs the take exactly."""
    out: list[list] = [[] for _ in range(take.n_frames)]
    for ev, f in zip(take.events, event_frames, strict=True):
        if f < take.n_frames:
            out[int(f)].append(ev)
    return out


def is_complete(path: str | Path) -> bool:
    """True when the take at ``path`` has its close record and trailer (read from the end, not the whole file)."""
    try:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            if size < len(MAGIC) + _TRAILER.size:
                return False
            fh.seek(size - _TRAILER.size)
            offset, magic = _TRAILER.unpack(fh.read(_TRAILER.size))
            if magic != TRAILER_MAGIC or offset >= size:
                return False
            fh.seek(offset)
            rec = fh.read(size - _TRAILER.size - offset)
    except OSError:
        return False
    if len(rec) < _REC.size + _CRC.size:
        return False
    tag, n = _REC.unpack_from(rec)
    end = _REC.size + n
    return (
        tag == TAG_CLOSE and end + _CRC.size == len(rec) and zlib.crc32(rec[:end]) == _CRC.unpack_from(rec, end)[0]
    )


def is_recording(path: str | Path) -> bool:
    """True while a recorder holds the take's lock (it is being written now); False after it closed or died."""
    if fcntl is None:
        return False
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return True
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


# ---- writing finished takes and recovering crashed ones -------------------------------------------------
def _finish_in_place(path: Path, keep: int, tail: list[bytes | memoryview]) -> None:
    """Cut ``path`` to its first ``keep`` bytes (every valid record) and append ``tail`` (a close record and the
    trailer), then fsync: a few hundred bytes, where copying the take would need room for all of it."""
    try:
        fd = os.open(path, os.O_RDWR | getattr(os, "O_BINARY", 0))
    except OSError as exc:
        raise JournalError(path, f"cannot open it to finish it ({exc.strerror or exc})") from None
    try:
        os.ftruncate(fd, keep)
        os.lseek(fd, keep, os.SEEK_SET)
        for part in tail:
            _write_all(fd, part)
        os.fsync(fd)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.ftruncate(fd, keep)  # as it was, less only the torn bytes that held no record
        raise JournalError(path, f"could not finish it ({exc.strerror or exc})") from None
    finally:
        os.close(fd)


def write_take(take: Take, path: str | Path, summary: dict | None = None) -> Path:
    """Write an in-memory take as a finished ``.take`` file (atomically: a reader sees the old file or the new).

    Events go before the first frame at or after their time, so each frame keeps the events up to it."""
    path = Path(path)
    tmp = path.with_name(path.name + ".writing")
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    meta = {key: v for key, v in take.metadata.items() if key not in ("summary", "recovery")}
    writer = JournalWriter(tmp, meta, take.k, thread=False)
    try:
        events = sorted(take.events, key=lambda e: e.t)
        j = 0
        for t, c in zip(take.times, take.coeffs, strict=True):
            while j < len(events) and events[j].t <= t:
                writer.write_event(events[j])
                j += 1
            writer.write_frame(float(t), c)
        for ev in events[j:]:
            writer.write_event(ev)
        writer.close(summary if summary is not None else dict(take.metadata.get("summary") or {}))
    except BaseException:
        writer.close()
        tmp.unlink()
        raise
    os.replace(tmp, path)
    _sync_dir(path)
    return path


@dataclass
class RecoveryReport:
    """What :func:`recover_journal` did: the frames and events that came back, whether the take was already
    complete, the bytes dropped and why."""

    path: str
    frames: int
    events: int
    already_complete: bool
    dropped_bytes: int
    problem: str | None
    last_t: float | None

    def __str__(self) -> str:
        if self.already_complete:
            return f"{self.path}: already complete, {self.frames} frames, {self.events} events"
        text = f"{self.path}: {self.frames} frames and {self.events} events came back"
        if self.last_t is not None:
            text += f" ({self.last_t:.3f} s)"
        if self.dropped_bytes:
            text += f"; dropped {self.dropped_bytes} bytes ({self.problem})"
        return text


def recovered_path(path: str | Path) -> Path:
    """Where the recovery of a take with damage in its middle goes: beside it, ``<name>.recovered.take``."""
    path = Path(path)
    return path.with_name(path.stem + ".recovered" + path.suffix)


def _write_recovered(path: Path, out: Path, data: bytes, report: JournalReport, close: dict) -> None:
    """Copy the header and every kept record of ``data`` byte for byte into a new take at ``out``, closed with
    ``close``; a partial file is removed when the disk refuses (the original is never touched)."""
    header_end = report.spans[0][0] if report.spans else report.data_end
    if report.skipped and (not report.spans or report.skipped[0][0] < header_end):
        header_end = report.skipped[0][0]
    tmp = out.with_name(out.name + ".tmp")
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o644)
        try:
            mv = memoryview(data)
            _write_all(fd, mv[:header_end])
            offset = header_end
            for a, b in report.spans:
                _write_all(fd, mv[a:b])
                offset += b - a
            _write_all(fd, _record(TAG_CLOSE, _json_bytes(close)) + _TRAILER.pack(offset, TRAILER_MAGIC))
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, out)
        _sync_dir(out)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise JournalError(
            path, f"could not write the recovered take {out.name} ({exc.strerror or exc})"
        ) from None


def recover_journal(path: str | Path) -> tuple[Take, RecoveryReport]:
    """Make a crashed take finished, keeping every record that passes its checksum, bit for bit.

    A take that only lost its tail (the usual crash) is finished in place: the torn bytes, which hold no valid
    record, are cut and a close record noting the recovery is appended (no copy of the take, so it works on a
    full disk). A take with damage in its middle is read past it (:attr:`JournalReport.skipped`) and written
    whole beside the original as :func:`recovered_path`, the original left as it is. A complete take is left
    alone, and so is one whose recovered copy exists already."""
    path = Path(path)
    if is_recording(path):
        raise JournalError(path, "is being recorded now (a recorder holds it); stop that recorder first")
    take, complete, report = read_journal(path)
    last_t = float(take.times[-1]) if take.n_frames else None
    if complete and not report.trailing_bytes and not report.skipped:
        return take, RecoveryReport(str(path), take.n_frames, len(take.events), True, 0, None, last_t)
    recovery = {
        "frames": report.frames,
        "events": report.events,
        "dropped_bytes": report.dropped_bytes,
        "problem": report.problem,
        "recovered": _now_iso(),
    }
    if report.skipped:
        recovery["skipped"] = [{"byte": at, "bytes": n, "why": why} for at, n, why in report.skipped]
        out = recovered_path(path)
        if not out.exists():
            data = path.read_bytes()
            close = {
                "frames": report.frames,
                "events": report.events,
                "last_t": last_t,
                "closed": _now_iso(),
                "summary": dict((report.close or {}).get("summary") or {}),
                "recovery": recovery,
            }
            _write_recovered(path, out, data, report, close)
            del data
        problem = "; ".join(why for _, _, why in report.skipped[:3]) + (
            f"; {report.problem}" if report.problem else ""
        )
        dropped = report.dropped_bytes
        del take, report  # not held while the copy is read back: a take of millions of events is big twice
        again, ok, _ = read_journal(out)
        if not ok:
            raise JournalError(out, "the recovered take beside the damaged one does not read back whole")
        return again, RecoveryReport(str(out), again.n_frames, len(again.events), False, dropped, problem, last_t)
    valid_bytes, n_frames, problem = report.valid_bytes, take.n_frames, report.problem
    if complete:  # only garbage after a good trailer: cut it off
        tail: list[bytes] = []
    else:
        close = {
            "frames": report.frames,
            "events": report.events,
            "last_t": last_t,
            "closed": _now_iso(),
            "summary": {},
            "recovery": recovery,
        }
        tail = [_record(TAG_CLOSE, _json_bytes(close)) + _TRAILER.pack(valid_bytes, TRAILER_MAGIC)]
    dropped = report.dropped_bytes
    del take, report  # not held while the finished take is read back: a take of millions of events is big twice
    _finish_in_place(path, valid_bytes, tail)
    again, ok, _ = read_journal(path)
    if not ok or again.n_frames != n_frames:  # pragma: no cover - a failing disk
        raise JournalError(path, "the recovered take did not read back whole")
    return again, RecoveryReport(str(path), again.n_frames, len(again.events), False, dropped, problem, last_t)
