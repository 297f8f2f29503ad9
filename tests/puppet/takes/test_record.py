"""Headless recording end to end, a real SIGKILL mid-take and its recovery, the take library, the edit command."""

import datetime as dt
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from puppet.cli.main import main
from puppet.face.model import FaceModel
from puppet.live.engine import Engine
from puppet.live.mapping import load_mapping
from puppet.takes.journal import JournalWriter, frame_batches, is_complete, read_journal
from puppet.takes.library import TakeLibrary

ROOT = Path(__file__).resolve().parents[3]
SIM = "sim://mappings/sim_demo.toml"
MAPPING = "mappings/sim_default.toml"


@pytest.fixture(scope="module")
def model_file(tmp_path_factory) -> Path:
    """The session's default model, saved, so recorders start without fitting it again."""
    from puppet.live.stage import open_stage

    path = tmp_path_factory.mktemp("model") / "model.npz"
    open_stage().model.save(path)  # the default: the real performance's model on the shipped head
    return path


def facepuppet(*args: str, **kw) -> subprocess.Popen:
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    return subprocess.Popen(
        [sys.executable, "-m", "puppet.cli", *args], cwd=ROOT, env=env, text=True,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw,
    )  # fmt: skip


def rerun(take, report, model: FaceModel, rate: float) -> np.ndarray:
    """Step a fresh engine over the events each recorded frame used: the recorder's frames, if it was honest."""
    engine = Engine(model, load_mapping(ROOT / MAPPING, k=model.k), rate=rate)
    return np.stack([engine.step(batch, 0.0).copy() for batch in frame_batches(take, report.event_frames)])


def test_record_writes_a_take_with_its_metadata(tmp_path, model_file):
    out = tmp_path / "perf.take"
    proc = facepuppet("record", "--device", SIM, "--mapping", MAPPING, "--seconds", "1", "-o", str(out),
                      "--slate", "s02_sh01_t004", "--notes", "first pass")  # fmt: skip
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr
    assert "60 frames of 60" in stdout or "frames of 60" in stdout
    assert "latency: median" in stdout and "take written to" in stdout
    take, complete, report = read_journal(out)
    assert complete and report.problem is None
    assert 55 <= take.n_frames <= 60 and take.events
    meta = take.metadata
    assert meta["model_sha256"] == FaceModel.load(model_file).hash()  # the default model, fitted in the recorder
    assert meta["mapping"]["path"] == MAPPING and meta["mapping"]["text"] == (ROOT / MAPPING).read_text()
    assert meta["devices"] == [{"spec": SIM, "name": "sim:sim_demo"}]
    assert meta["rate"] == 60.0 and meta["slate"] == "s02_sh01_t004" and meta["notes"] == "first pass"
    assert meta["summary"]["frames"] == take.n_frames and "p99_ms" in meta["summary"]
    np.testing.assert_allclose(np.diff(take.times), 1 / 60, atol=1e-6)  # no late frame at 60 Hz
    assert rerun(take, report, FaceModel.load(model_file), 60.0).tobytes() == take.coeffs.tobytes()
    again = facepuppet("record", "--device", SIM, "--mapping", MAPPING, "--seconds", "1", "-o", str(out))
    assert again.wait(timeout=60) == 2 and "never overwritten" in again.stderr.read()


def test_sigkill_mid_take_loses_at_most_the_last_flush(tmp_path, model_file):
    rate = 240.0
    out = tmp_path / "crash.take"
    proc = facepuppet("record", "--device", SIM, "--mapping", MAPPING, "--seconds", "30", "--rate", "240",
                      "-o", str(out), "--model", str(model_file))  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while not (out.exists() and out.stat().st_size > 2000):  # the header and the first flush
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() < deadline, "the recorder never started writing"
            time.sleep(0.01)
        time.sleep(1.5)
    finally:
        proc.send_signal(signal.SIGKILL)
        killed = dt.datetime.now(dt.UTC)
        proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL

    take, complete, report = read_journal(out)
    again, _, _ = read_journal(out)
    assert not complete and not is_complete(out)
    assert take.coeffs.tobytes() == again.coeffs.tobytes() and take.times.tobytes() == again.times.tobytes()
    assert np.all(np.diff(take.times) > 0) and np.isfinite(take.coeffs).all()
    # every frame up to the last flush (50 ms, at most 100) is there: the last frame is that close to the kill
    started = dt.datetime.fromisoformat(take.metadata["started"])
    elapsed = (killed - started).total_seconds()
    last = float(take.times[-1])
    assert 1.4 < elapsed < 10 and elapsed - last < 0.1 + 0.05, (elapsed, last)  # 50 ms for scheduling
    assert take.n_frames <= last * rate + 1 and take.n_frames >= 0.9 * last * rate  # one frame a period
    # the frames are exactly what the engine makes of the events recorded with them
    model = FaceModel.load(model_file)
    assert rerun(take, report, model, rate).tobytes() == take.coeffs.tobytes()

    rec = facepuppet("recover", str(out))
    stdout, stderr = rec.communicate(timeout=60)
    assert rec.returncode == 0, stderr
    assert f"{take.n_frames} frames" in stdout and "came back" in stdout
    back, complete, report2 = read_journal(out)
    assert complete and report2.problem is None
    assert back.coeffs.tobytes() == take.coeffs.tobytes() and back.times.tobytes() == take.times.tobytes()
    assert back.events == take.events and back.metadata["recovery"]["frames"] == take.n_frames


def test_library_numbers_takes_and_finds_the_crashed_ones(tmp_path):
    lib = TakeLibrary(tmp_path / "takes")
    assert lib.next_slate(1, 2) == "s01_sh02_t001" and lib.list() == [] and lib.unfinished() == []
    slates = []
    for _ in range(3):
        w = lib.create({"rate": 60.0}, 2, scene=1, shot=2)
        w.write_frame(1 / 60, np.ones(2, np.float32))
        w.close()
        slates.append(w.metadata["slate"])
    assert slates == ["s01_sh02_t001", "s01_sh02_t002", "s01_sh02_t003"]
    assert lib.next_slate("s01", "sh02") == "s01_sh02_t004" and lib.next_slate(2, 2) == "s02_sh02_t001"
    assert lib.path_for("s01_sh02_t002") == tmp_path / "takes" / "s01_sh02_t002.take"
    # a take being recorded is not unfinished; the same bytes after the recorder died are
    live = lib.create({"rate": 60.0}, 2, scene="s01", shot="sh02")
    assert live.path.name == "s01_sh02_t004.take"
    for i in range(10):
        live.write_frame((i + 1) / 60, np.full(2, i, np.float32))
    live.flush()
    assert lib.unfinished() == [] and [i.state for i in lib.list()][-1] == "recording"
    shutil.copyfile(live.path, lib.folder / "s01_sh02_t005.take")
    live.close()
    crashed = lib.folder / "s01_sh02_t005.take"
    assert lib.unfinished() == [crashed]
    assert [i.state for i in lib.list()] == ["complete"] * 4 + ["unfinished"]
    take = lib.recover("s01_sh02_t005")
    assert take.n_frames == 10 and take.metadata["recovery"]["frames"] == 10
    assert lib.unfinished() == [] and lib.next_slate(1, 2) == "s01_sh02_t006"
    with pytest.raises(ValueError):
        lib.path_for("../escape")


def test_record_into_the_library_recover_and_edit_commands(tmp_path, model_file, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    lib = tmp_path / "lib"
    for _ in range(2):
        args = ["record", "--device", SIM, "--mapping", MAPPING, "--seconds", "0.5", "--library", str(lib),
                "--scene", "3", "--model", str(model_file)]  # fmt: skip
        assert main(args) == 0
    names = sorted(p.name for p in lib.iterdir())
    assert names == ["s03_sh01_t001.take", "s03_sh01_t002.take"]
    assert read_journal(lib / names[1])[0].metadata["slate"] == "s03_sh01_t002"

    first = lib / names[0]
    data = first.read_bytes()
    crashed = lib / "s03_sh01_t003.take"
    crashed.write_bytes(data[: read_journal(first)[2].data_end - 5])
    capsys.readouterr()
    assert main(["recover", "--library", str(lib)]) == 0
    said = capsys.readouterr().out
    assert "1 unfinished" in said and "came back" in said and is_complete(crashed)
    monkeypatch.chdir(tmp_path)
    assert main(["recover"]) == 0 and "no unfinished takes in takes" in capsys.readouterr().out

    take = read_journal(first)[0]
    out = tmp_path / "edited.take"
    assert main(["edit", str(first), "--trim", "0.1:0.4", "-o", str(out)]) == 0
    trimmed = read_journal(out)[0]
    assert 17 <= trimmed.n_frames <= 18 and trimmed.metadata["edits"][0]["op"] == "trim"
    assert main(["edit", str(first), "--resample", "120", "--cubic", "-o", str(out)]) == 0
    assert read_journal(out)[0].rate == 120.0
    assert main(["edit", str(first), "--retime", "2", "-o", str(out)]) == 0
    assert read_journal(out)[0].n_frames == 2 * take.n_frames - 1
    assert main(["edit", str(first), "--smooth", "5", "-o", str(out)]) == 0
    assert main(["edit", str(first), "--blend", f"{lib / names[1]}:0.25", "-o", str(out)]) == 0
    assert read_journal(out)[0].metadata["edits"][-1]["weight"] == 0.25
    capsys.readouterr()
    unfinished = tmp_path / "unfinished.take"
    unfinished.write_bytes(data[: read_journal(first)[2].data_end])
    assert main(["edit", str(unfinished), "--smooth", "5", "-o", str(out)]) == 2
    assert "facepuppet recover" in capsys.readouterr().err
    assert main(["edit", str(first), "--smooth", "50", "-o", str(out)]) == 2


def test_writer_refuses_bad_frames(tmp_path):
    w = JournalWriter(tmp_path / "a.take", {}, 3, thread=False)
    with pytest.raises(ValueError, match="3 coefficients"):
        w.write_frame(0.0, np.zeros(4))
    w.close()


def test_a_replay_with_nan_and_inf_records_every_frame_and_exits_0(tmp_path, capsys):
    import json

    from puppet.cli.main import main
    from puppet.takes.journal import read_journal

    log = tmp_path / "log.jsonl"
    lines = []
    for i in range(60):
        value = [0.25, float("nan"), 0.75, float("inf"), float("-inf")][i % 5]
        ev = {"device": "replay", "control": "fader1", "value": value, "t": i / 60.0, "kind": "continuous"}
        lines.append(json.dumps(ev))  # NaN and Infinity literals, as Python's json writes them
    lines.append(
        json.dumps({"device": "replay", "control": "fader2", "value": None, "nonfinite": "nan", "t": 0.5})
    )
    log.write_text("\n".join(lines) + "\n")
    out = tmp_path / "nan.take"
    argv = ["record", "--device", f"replay://{log}", "--mapping", "sim_default", "--seconds", "1", "-o", str(out)]
    assert main(argv) == 0
    take, complete, _ = read_journal(out)
    assert complete and take.n_frames == 60 and np.isfinite(take.coeffs).all()
    assert "non-finite values (NaN, inf) dropped: replay 37" in capsys.readouterr().out
    # the odd values are kept in the take's events, flagged, as they came
    values = [e.value for e in take.events if e.control == "fader1"]
    assert any(v != v for v in values) and float("inf") in values
