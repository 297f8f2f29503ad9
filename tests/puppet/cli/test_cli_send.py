"""``--send`` as a user runs it: a take recorded while a python-osc receiver on loopback gets every frame over
VMC, what ``facepuppet monitor vmc://`` shows of a sender, the headless performance sent live, and mistyped
specs as one-line errors."""

from __future__ import annotations

import os
import re
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from puppet.capture.arkit import ARKIT_NAMES
from puppet.cli.main import main
from puppet.export.send import Sender, arkit_matrix
from puppet.takes.journal import read_journal
from tests.osc_receiver import APPLY, OscReceiver

ROOT = Path(__file__).resolve().parents[3]
JAW = ARKIT_NAMES.index("JawOpen")


@pytest.fixture(scope="module")
def stage():
    from puppet.live.stage import open_stage

    return open_stage()  # the model record and perform fit by default


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.system
def test_record_sends_every_frame_over_vmc(stage, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    take_path = tmp_path / "sent.take"
    closed = free_udp_port()  # a second destination with nothing listening: warned about once, nothing blocks
    with OscReceiver() as rx:
        argv = ["record", "--device", "sim://sim_demo", "--seconds", "3", "-o", str(take_path),
                "--send", f"vmc://127.0.0.1:{rx.port}", "--send", f"vmc://127.0.0.1:{closed}"]  # fmt: skip
        assert main(argv) == 0
        take, complete, _ = read_journal(take_path)
        assert complete and take.n_frames >= 170
        out = capsys.readouterr().out
        # a frame the sender could not keep up with is dropped and counted (its queue holds 8), never lost silently
        said = re.search(rf"sent: vmc://127\.0\.0\.1:{rx.port}: (\d+) frames sent(?:, (\d+) dropped)?", out)
        assert said is not None, out
        sent, dropped = int(said[1]), int(said[2] or 0)
        assert sent + dropped == take.n_frames and dropped <= take.n_frames // 20, out
        assert rx.wait(lambda: rx.count(APPLY) >= sent, 10.0)  # a loaded machine parses late
        frames = rx.vmc_frames()
    assert rx.count(APPLY) == sent == len(frames) == rx.datagrams  # every frame sent arrived and was applied
    model = stage.model
    assert take.metadata["model_sha256"] == model.hash()
    stamps = np.array([f["_t"] for f in frames])
    at = np.abs(take.times[None, :] - stamps[:, None]).argmin(axis=1)  # each frame's own take frame
    np.testing.assert_allclose(take.times[at], stamps, atol=1e-5)
    assert np.all(np.diff(at) > 0)  # in order, none twice
    want = model.rig_weights(take.coeffs[at].astype(np.float64)) @ arkit_matrix(model)
    got = np.array([[f[n] for n in ARKIT_NAMES] for f in frames])
    assert got.min() >= 0.0 and got.max() <= 1.0
    jaw = got[:, JAW]
    assert jaw.std() > 0.01 and np.corrcoef(jaw, want[:, JAW])[0, 1] > 0.99
    np.testing.assert_allclose(got, want, atol=1e-5)  # the take's own frames, through the model
    assert out.count("warning: ") == 1 and f"vmc://127.0.0.1:{closed}: nothing is listening" in out


@pytest.mark.system
def test_monitor_shows_what_a_vmc_receiver_gets(stage, capsys):
    port = free_udp_port()
    sender = Sender(f"vmc://127.0.0.1:{port}", stage.model)
    stop = threading.Event()

    def play():
        i = 0
        while not stop.is_set():
            sender.send(i / 60, stage.scores[i % 600], stage.head[i % 600])
            i += 1
            time.sleep(1 / 60)

    player = threading.Thread(target=play, daemon=True)
    player.start()
    try:
        assert main(["monitor", f"vmc://127.0.0.1:{port}", "--seconds", "1.0"]) == 0
    finally:
        stop.set()
        player.join(2)
        sender.close()
    out = capsys.readouterr().out
    assert f"monitoring vmc://127.0.0.1:{port}" in out and "connected" in out
    lines = [line.split() for line in out.splitlines()]
    jaw = [float(p[3]) for p in lines if len(p) >= 5 and p[2] == "JawOpen"]
    yaw = [float(p[3]) for p in lines if len(p) >= 5 and p[2] == "HeadYaw"]
    assert len(jaw) >= 20 and abs(len(yaw) - len(jaw)) <= 1  # the monitor may stop inside a frame
    assert all(0.0 <= v <= 1.0 for v in jaw) and max(jaw) > min(jaw)


@pytest.mark.system
def test_perform_headless_sends_the_rendered_frames_with_the_head(stage, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    with OscReceiver() as rx:
        argv = ["perform", "--headless", "--seconds", "0.5", "--fps", "20", "--size", "160x90", "--levels", "0",
                "-o", str(tmp_path / "p.mp4"), "--send", f"vmc://127.0.0.1:{rx.port}"]  # fmt: skip
        t0 = time.monotonic()
        rc = main(argv)
        err = capsys.readouterr().err
        if rc == 2 and "cannot render" in err:
            pytest.skip(f"no offscreen OpenGL here: {err.strip()}")
        assert rc == 0, err
        assert time.monotonic() - t0 >= 0.45  # paced to real time
        assert rx.wait(lambda: rx.count(APPLY) >= 10, 2.0)
        frames = rx.vmc_frames()
    assert len(frames) == 10 and all("_head" in f for f in frames)
    from puppet.live.playback import playback_frames

    want = playback_frames(stage.scores, stage.rate, 20, 0.5)
    arkit = stage.model.rig_weights(stage.model.clamp(want).astype(np.float64)) @ arkit_matrix(stage.model)
    np.testing.assert_allclose([f["JawOpen"] for f in frames], arkit[:, JAW], atol=1e-5)


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (
            ["record", "--device", "sim://sim_demo", "--seconds", "1", "--send", "vmc//127.0.0.1"],
            "is not a sender spec",
        ),
        (
            ["record", "--device", "sim://sim_demo", "--seconds", "1", "--send", "udp://x:1"],
            "cannot send to 'udp'",
        ),
        (
            ["record", "--device", "sim://sim_demo", "--seconds", "1", "--send", "vmc://:99999"],
            "is not a UDP port",
        ),
        (
            ["record", "--device", "sim://sim_demo", "--seconds", "1", "--send", "midi://virtual:x?bits=9"],
            "bits=9",
        ),
        (["perform", "--send", "osc://:9000?colour=red"], "unknown option 'colour' for osc://"),
        (["perform", "--headless", "-o", "x.mp4", "--send", "vmc//"], "is not a sender spec"),
    ],
)
def test_bad_send_specs_are_one_line_errors_and_exit_2(argv, says, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DISPLAY", raising=False)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert says in err and err.startswith("facepuppet: error: ") and err.count("\n") == 1
    assert "Traceback" not in err and not list(tmp_path.iterdir())  # nothing recorded or rendered


def test_a_marker_model_cannot_send_vmc(tmp_path, monkeypatch, capsys):
    from puppet.face.model import FaceModel

    rng = np.random.default_rng(0)
    comps = np.linalg.qr(rng.normal(size=(117, 3)))[0].T
    path = tmp_path / "markers.npz"
    FaceModel(np.zeros(117), comps, np.ones(3), np.full(3, 1 / 3)).save(path)
    monkeypatch.chdir(ROOT)
    argv = ["record", "--device", "sim://sim_demo", "--seconds", "1", "--model", str(path),
            "--send", "vmc://", "-o", str(tmp_path / "x.take")]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "vmc://: this face model has no rig" in err and err.count("\n") == 1
    assert not (tmp_path / "x.take").exists()
    assert os.listdir(tmp_path) == ["markers.npz"]
