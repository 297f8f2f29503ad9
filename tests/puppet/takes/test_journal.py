"""The take journal: bit-exact round trips, flushed frames surviving a crash, torn and garbage tails dropped."""

import json
import time

import numpy as np
import pytest

from devices.events import ControlEvent
from puppet.takes.journal import (
    JournalError,
    JournalWriter,
    frame_batches,
    is_complete,
    is_recording,
    load_take,
    read_journal,
    recover_journal,
    write_take,
)
from puppet.takes.take import Take

K = 6
FRAME_BYTES = 5 + 8 + 4 * K + 4  # tag + length, time, coefficients, crc


def frames(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    times = (np.arange(n) + 1) / 240.0 + rng.uniform(0, 1e-4, n)  # not on a grid: as a real clock gives
    coeffs = rng.standard_normal((n, K)).astype(np.float32)
    # values that a text format would mangle: -0.0, a subnormal, the largest float32, an odd bit pattern
    coeffs[0, :4] = [-0.0, np.float32(1e-45), np.finfo(np.float32).max, np.float32(1.0) + np.float32(2**-23)]
    return times, coeffs


def write(
    path, n: int = 500, events_every: int = 7, close: bool = True, **kw
) -> tuple[np.ndarray, np.ndarray, list]:
    times, coeffs = frames(n)
    events = []
    w = JournalWriter(path, {"slate": "s01_sh01_t001", "rate": 240.0, "notes": "ü ok"}, K, **kw)
    for i in range(n):
        if i % events_every == 0:
            ev = ControlEvent("sim:demo", "fader1", float(i) / n + 1e-17, float(times[i]) - 1e-3)
            w.write_event(ev)
            events.append((i, ev))
        w.write_frame(float(times[i]), coeffs[i])
    if close:
        w.close({"frames": n})
    else:
        w.flush()
    return times, coeffs, (w, events)


def test_round_trip_is_bit_exact(tmp_path):
    path = tmp_path / "a.take"
    times, coeffs, (_, events) = write(path)
    take, complete, report = read_journal(path)
    assert complete and report.problem is None and report.dropped_bytes == 0
    np.testing.assert_array_equal(take.coeffs, coeffs)
    assert take.coeffs.tobytes() == coeffs.tobytes() and take.times.tobytes() == times.tobytes()
    assert take.coeffs.dtype == np.float32 and take.times.dtype == np.float64
    assert [e for _, e in events] == take.events  # JSON keeps every float bit for bit
    assert list(report.event_frames) == [i for i, _ in events]  # each event before the frame it went into
    assert frame_batches(take, report.event_frames)[7] == [events[1][1]]
    assert take.metadata["slate"] == "s01_sh01_t001" and take.metadata["k"] == K
    assert take.metadata["notes"] == "ü ok" and take.metadata["summary"] == {"frames": 500}
    assert is_complete(path) and not is_recording(path)
    assert load_take(path).coeffs.tobytes() == coeffs.tobytes()


def test_a_non_finite_value_is_kept_flagged_and_never_aborts_a_take(tmp_path):
    path = tmp_path / "nan.take"
    w = JournalWriter(path, {"rate": 60.0}, K)
    odd = [float("nan"), float("inf"), float("-inf")]
    for i, v in enumerate(odd):
        w.write_event(ControlEvent("replay:log", "fader1", v, i / 60.0))
        c = np.zeros(K, np.float32)
        c[0] = np.nan  # a coefficient the caller let through: stored as it is, bit for bit
        w.write_frame((i + 1) / 60.0, c)
    w.close({"frames": 3})
    take, complete, _ = read_journal(path)
    assert complete and take.n_frames == 3 and np.isnan(take.coeffs[:, 0]).all()
    values = [e.value for e in take.events]
    assert np.isnan(values[0]) and values[1:] == [float("inf"), float("-inf")]


def test_an_existing_file_is_never_overwritten(tmp_path):
    path = tmp_path / "a.take"
    path.write_bytes(b"precious")
    with pytest.raises(FileExistsError):
        JournalWriter(path, {}, K)
    assert path.read_bytes() == b"precious"


def test_flushed_frames_survive_a_crash_and_the_writer_thread_flushes_on_its_own(tmp_path):
    path = tmp_path / "live.take"
    times, coeffs = frames(100)
    w = JournalWriter(path, {"rate": 240.0}, K, flush_interval=0.05)
    for i in range(60):
        w.write_frame(float(times[i]), coeffs[i])
    assert is_recording(path)  # the recorder's lock: not mistaken for a crashed take
    time.sleep(0.25)  # no explicit flush: the writer thread must have written them
    crashed = tmp_path / "crashed.take"
    crashed.write_bytes(path.read_bytes())  # the bytes a SIGKILL now would leave on disk
    take, complete, report = read_journal(crashed)
    assert not complete and report.problem is None
    assert take.n_frames == 60 and take.coeffs.tobytes() == coeffs[:60].tobytes()
    assert w.stats.flushes >= 3 and w.stats.max_flush_gap_s < 0.1
    for i in range(60, 100):
        w.write_frame(float(times[i]), coeffs[i])
    w.close()
    assert not is_recording(path)
    assert read_journal(path)[0].coeffs.tobytes() == coeffs.tobytes()
    with pytest.raises(JournalError, match="closed"):
        w.write_frame(1.0, coeffs[0])


@pytest.mark.parametrize("cut", [1, 4, 5, 13, FRAME_BYTES - 4, FRAME_BYTES - 1])
def test_a_torn_last_frame_is_dropped_and_everything_before_it_kept(tmp_path, cut):
    path = tmp_path / "a.take"
    times, coeffs, _ = write(path, n=200, events_every=1000)
    _, _, report = read_journal(path)
    crashed = tmp_path / "crashed.take"
    crashed.write_bytes(path.read_bytes()[: report.data_end - cut])  # no close record, the last frame cut short
    take, complete, rep = read_journal(crashed)
    assert not complete and "torn" in rep.problem and rep.dropped_bytes == FRAME_BYTES - cut
    assert take.n_frames == 199
    assert take.coeffs.tobytes() == coeffs[:199].tobytes() and take.times.tobytes() == times[:199].tobytes()


def test_garbage_and_a_flipped_bit_are_dropped(tmp_path):
    path = tmp_path / "a.take"
    times, coeffs, _ = write(path, n=200)
    data = path.read_bytes()
    end = read_journal(path)[2].data_end
    crashed = tmp_path / "garbage.take"
    crashed.write_bytes(data[:end] + np.random.default_rng(1).bytes(37))
    take, complete, rep = read_journal(crashed)
    assert not complete and rep.dropped_bytes == 37 and rep.problem
    assert take.coeffs.tobytes() == coeffs.tobytes()
    flipped = bytearray(data[:end])
    flipped[end - 10] ^= 0x10  # inside the last frame's coefficients
    crashed.write_bytes(bytes(flipped))
    take, _, rep = read_journal(crashed)
    assert "checksum" in rep.problem and take.coeffs.tobytes() == coeffs[:-1].tobytes()
    # garbage after a closed take: still complete, the garbage reported
    closed = tmp_path / "closed.take"
    closed.write_bytes(data + b"\x00junk")
    take, complete, rep = read_journal(closed)
    assert complete and rep.trailing_bytes == 5 and take.coeffs.tobytes() == coeffs.tobytes()


def test_recover_finishes_a_crashed_take_in_place(tmp_path):
    path = tmp_path / "a.take"
    times, coeffs, (_, events) = write(path, n=300)
    data = path.read_bytes()
    crashed = tmp_path / "crashed.take"
    crashed.write_bytes(data[: read_journal(path)[2].data_end - 3])
    assert not is_complete(crashed)
    with pytest.raises(JournalError, match="recover"):
        load_take(crashed)
    take, report = recover_journal(crashed)
    assert not report.already_complete and report.frames == 299 and report.dropped_bytes == FRAME_BYTES - 3
    assert "299 frames" in str(report)
    assert is_complete(crashed)
    again, complete, rep = read_journal(crashed)
    assert complete and rep.problem is None
    assert again.coeffs.tobytes() == coeffs[:299].tobytes() and again.times.tobytes() == times[:299].tobytes()
    assert again.events == [e for i, e in events if i < 299] + [e for i, e in events if i == 299]
    assert again.metadata["recovery"]["frames"] == 299
    # a take cut inside its trailer keeps all its frames
    torn = tmp_path / "torn.take"
    torn.write_bytes(data[:-3])
    assert not read_journal(torn)[1]
    assert recover_journal(torn)[0].coeffs.tobytes() == coeffs.tobytes()
    # a complete take is left alone
    before = path.read_bytes()
    assert recover_journal(path)[1].already_complete and path.read_bytes() == before


def test_unreadable_takes_are_one_line_errors(tmp_path):
    bad = tmp_path / "bad.take"
    bad.write_bytes(b"hello world, not a take")
    with pytest.raises(JournalError, match="not a facepuppet take"):
        read_journal(bad)
    path = tmp_path / "a.take"
    write(path, n=3)
    data = bytearray(path.read_bytes())
    header_len = int.from_bytes(data[9:13], "little")
    header = json.loads(bytes(data[13 : 13 + header_len]))
    assert header["version"] == 1 and header["k"] == K
    bad.write_bytes(bytes(data[:20]))
    with pytest.raises(JournalError, match="header"):
        read_journal(bad)


def test_write_take_round_trips_an_in_memory_take(tmp_path):
    times, coeffs = frames(50)
    evs = [ControlEvent("d", "c", 0.5, float(times[10])), ControlEvent("d", "c", 0.7, 99.0)]
    take = Take(times, coeffs, evs, {"rate": 240.0, "slate": "x", "summary": {"old": 1}})
    out = write_take(take, tmp_path / "x.take")
    back, complete, report = read_journal(out)
    assert complete and back.coeffs.tobytes() == coeffs.tobytes() and back.times.tobytes() == times.tobytes()
    assert back.events == evs and list(report.event_frames) == [10, 50]
    write_take(back, out)  # over itself, atomically
    assert read_journal(out)[0].coeffs.tobytes() == coeffs.tobytes()


def crashed(path, n: int, **kw):
    """A take whose recorder died: written, then cut before its close record (no lock left behind)."""
    out = write(path, n=n, **kw)
    path.write_bytes(path.read_bytes()[: read_journal(path)[2].data_end])
    return out


def _frame_offsets(path) -> list[int]:
    """Byte offsets of each frame record of a take."""
    _, _, report = read_journal(path)
    data = path.read_bytes()
    return [a for a, _ in report.spans if data[a] == ord("F")]


def test_a_flipped_byte_costs_only_its_own_frame_and_recovery_writes_beside(tmp_path):
    path = tmp_path / "a.take"
    times, coeffs, (_, events) = crashed(path, n=300)
    original = path.read_bytes()
    at = _frame_offsets(path)[100]
    damaged = bytearray(original)
    damaged[at + 20] ^= 0x40  # inside frame 100's coefficients
    path.write_bytes(bytes(damaged))
    take, complete, report = read_journal(path)
    keep = np.r_[0:100, 101:300]
    assert not complete and take.n_frames == 299 and len(report.skipped) == 1
    assert take.coeffs.tobytes() == coeffs[keep].tobytes() and take.times.tobytes() == times[keep].tobytes()
    assert len(take.events) == len(events)  # every event passed its checksum: all kept
    assert "skipped 1 damaged stretch" in str(report)
    before = path.read_bytes()
    again, rep = recover_journal(path)
    out = tmp_path / "a.recovered.take"
    assert path.read_bytes() == before  # the original is never altered
    assert rep.path == str(out) and rep.frames == 299 and "checksum" in rep.problem
    back, ok, r2 = read_journal(out)
    assert ok and r2.problem is None and not r2.skipped
    assert back.coeffs.tobytes() == coeffs[keep].tobytes() and back.events == take.events
    assert back.metadata["recovery"]["skipped"][0]["byte"] == at
    assert recover_journal(path)[1].path == str(out)  # again: the copy beside is what it gives, made once


def test_nineteen_single_flips_cost_nineteen_frames(tmp_path):
    path = tmp_path / "a.take"
    _, coeffs, _ = write(path, n=600, events_every=1000)
    offsets = _frame_offsets(path)
    damaged = bytearray(path.read_bytes())
    rng = np.random.default_rng(3)
    hit = sorted(rng.choice(np.arange(1, 599), size=19, replace=False))
    for f in hit:
        damaged[offsets[f] + int(rng.integers(0, FRAME_BYTES))] ^= 1 << int(rng.integers(0, 8))
    path.write_bytes(bytes(damaged))
    take, complete, report = read_journal(path)
    # each flip costs its own frame (two damaged frames side by side are one stretch read past)
    assert complete and take.n_frames == 600 - 19 and 15 <= len(report.skipped) <= 19
    assert take.coeffs.tobytes() == np.delete(coeffs, hit, axis=0).tobytes()


@pytest.mark.parametrize(
    "header, says",
    [
        (b"[1, 2]", "not a JSON object"),
        (b'{"format": "facepuppet-take", "version": 1, "k": -1}', "k must be"),
        (b'{"format": "facepuppet-take", "version": 1, "k": "six"}', "k must be"),
        (b'{"format": "facepuppet-take", "version": 1, "k": 100000000000}', "k must be"),
        (b'{"version": 1, "k": 6, "metadata": [1]}', "metadata"),
        (b"\xff\xfe not json", "not a take's header"),
    ],
)
def test_a_forged_header_is_a_clean_error(tmp_path, header, says):
    import struct
    import zlib

    rec = struct.pack("<BI", ord("H"), len(header)) + header
    path = tmp_path / "forged.take"
    path.write_bytes(b"FPTAKE\r\n" + rec + struct.pack("<I", zlib.crc32(rec)))
    with pytest.raises(JournalError, match=says) as info:
        read_journal(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_an_empty_or_foreign_file_in_the_library_is_skipped_and_the_rest_recovered(tmp_path, capsys):
    from puppet.cli.main import main

    lib = tmp_path / "takes"
    lib.mkdir()
    take = lib / "s01_sh01_t001.take"
    crashed(take, n=50)
    (lib / "s01_sh01_t002.take").write_bytes(b"")
    (lib / "s01_sh01_t003.take").write_bytes(b"a text file, not a take\n")
    assert main(["recover", "--library", str(lib)]) == 0
    out = capsys.readouterr().out
    assert "50 frames" in out and "is empty" in out and "not a facepuppet take" in out
    assert is_complete(take)


def test_a_take_that_cannot_be_finished_is_left_as_it_was(tmp_path):
    import os

    path = tmp_path / "a.take"
    crashed(path, n=40)
    before = path.read_bytes()
    os.chmod(path, 0o444)
    try:
        if os.access(path, os.W_OK):  # running as root: permissions do not stop a write
            pytest.skip("root can write a read-only file")
        with pytest.raises(JournalError, match="cannot open it to finish it"):
            recover_journal(path)
    finally:
        os.chmod(path, 0o644)
    assert path.read_bytes() == before
