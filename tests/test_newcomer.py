"""A scripted newcomer pass: each command of the README's table as a new user first types it, output piped (not
a terminal), then the natural mistakes of a first hour; every message must name the right cause in one line.

Each row runs ``python -m puppet.cli`` in a subprocess with no display, in a scratch folder, so nothing here
depends on the test process's state. The MediaPipe row reads the real GRID clip beside the checkout and skips
cleanly where it is absent.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.shared_data import SHARED_DATA

ROOT = Path(__file__).resolve().parents[1]
GRID = SHARED_DATA / "speech-landmarks" / "bbaf2n_mp468.csv"


def run(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "COLUMNS")}
    return subprocess.run(
        [sys.executable, "-m", "puppet.cli", *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=300
    )


@pytest.fixture(scope="module")
def home(tmp_path_factory) -> Path:
    """A newcomer's folder, with a recorded take for the commands that need one."""
    d = tmp_path_factory.mktemp("newcomer")
    proc = run(d, "record", "--device", "sim://sim_demo", "--seconds", "0.5", "-o", "first.take")
    assert proc.returncode == 0, proc.stderr
    return d


def one_line_error(proc: subprocess.CompletedProcess) -> str:
    """The error of a failed command: exit 2, one line, no traceback."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout[-500:], proc.stderr[-2000:])
    err = proc.stderr.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith("facepuppet: error: ")
    return err


# ---- every command of the README's table, as first typed -------------------------------------------------------
COMMANDS = [
    (["analyze"], ["PC1", "opens the jaw"]),
    (["analyze", "synthetic_capture", "--plot", "components.png"], ["PC1", "opens the jaw", "components.png"]),
    (["perform", "--headless", "--seconds", "0.3", "--size", "96x64", "-o", "play.mp4"], ["rendering play.mp4"]),
    (["render", "-o", "frame.png", "--size", "96x64", "--frame", "40", "--coeffs", "2.2"], ["frame.png"]),
    (["render", "--window", "-o", "window.png", "--help-overlay"], ["window.png"]),
    (["record", "--device", "sim://sim_demo", "--seconds", "0.3", "-o", "t.take"], ["take written to t.take"]),
    (["recover", "first.take"], ["first.take"]),
    (["edit", "first.take", "--trim", "0:0.2", "-o", "trim.take"], ["trim.take"]),
    (["export", "first.take", "--to", "first.csv"], ["first.csv", "frames"]),
    (["analyze", "synthetic_capture", "-o", "markers.npz"], ["model written to markers.npz"]),
    (["devices"], ["MIDI", "gamepads", "HID", "serial"]),
    (["monitor", "sim://sim_demo", "--seconds", "0.3"], ["fader1"]),
    (["convert", "synthetic_capture", "markers.c3d"], ["markers.c3d"]),
    (["synth", "-o", "synth.trc", "--frames", "50"], ["synth.trc"]),
]


@pytest.mark.parametrize(("argv", "says"), COMMANDS, ids=[" ".join(a[:2]) for a, _ in COMMANDS])
def test_each_readme_command_works_as_first_typed(home, argv, says):
    proc = run(home, *argv)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = proc.stdout + proc.stderr
    for word in says:
        assert word in out, (word, out[-2000:])
    assert "Traceback" not in out


def test_the_readme_retarget_example_works(home):
    assert run(home, "analyze", "synthetic_capture", "-o", "m39.npz").returncode == 0
    proc = run(home, "retarget", "--model", "m39.npz", "--target", "mediapipe_face",
               "--landmarks", "mediapipe_face_landmarks", "-o", "mp_face.npz")  # fmt: skip
    assert proc.returncode == 0 and "468 vertices" in proc.stdout, proc.stderr
    proc = run(home, "render", "--window", "--capture", "synthetic_capture", "--model", "m39.npz",
               "--face", "mp_face.npz", "-o", "mp.png")  # fmt: skip
    assert proc.returncode == 0 and (home / "mp.png").stat().st_size > 1000, proc.stderr


# ---- the mistakes of a first hour ------------------------------------------------------------------------------
MISTAKES = [
    # what was typed, words the error must contain, words it must not
    (
        ["perform", "--face", "nosuch.npz", "--headless", "-o", "x.mp4"],
        ["nosuch.npz", "no such face file"],
        ["model"],
    ),
    (["record", "--device", "midi://nosuchdevice", "--seconds", "1"], ["midi://nosuchdevice"], ["no mapping"]),
    (["record", "--device", "keyboard://", "--seconds", "1"], ["keyboard", "window", "perform"], []),
    (["perform"], ["no display", "--headless"], []),
    (["render", "-o", "x.gif"], ["x.gif", ".png", ".mp4"], []),
    (["analyse", "nosuch.trc"], ["nosuch.trc"], ["invalid choice"]),
    (["anlyze"], ["analyze"], []),
    (["export", "nosuch.take", "--to", "x.csv"], ["nosuch.take", "no such take"], []),
    (["record", "--device", "sim://sim_demo", "--seconds", "1", "-o", "nofolder/x.take"], ["no such folder"], []),
    (["retarget", "--target", "synthetic_capture", "-o", "f.npz"], ["none of the model's", "--model"], ["M100,"]),
]


@pytest.mark.parametrize(("argv", "says", "never"), MISTAKES, ids=[" ".join(a[:2]) for a, _, _ in MISTAKES])
def test_each_mistake_names_its_cause(home, argv, says, never):
    err = one_line_error(run(home, *argv))
    for word in says:
        assert word in err, (word, err)
    for word in never:
        assert word not in err, (word, err)


def test_analyze_no_fill_on_gaps_says_gaps_not_never_seen(home):
    import numpy as np

    from puppet.capture.formats import read_capture, write_capture
    from puppet.resources import synthetic_capture_path

    cap = read_capture(synthetic_capture_path())
    frames = cap.frames.copy()
    frames[100:110, 5] = np.nan
    write_capture(cap.copy(frames=frames), home / "gaps.trc")
    err = one_line_error(run(home, "analyze", "gaps.trc", "--no-fill"))
    assert "have gaps" in err and "never seen" not in err and "leave out --no-fill" in err


def test_piped_output_is_not_wrapped_mid_phrase(home):
    # rich wraps at 80 columns on a terminal-less console; piped, each message is one line however long
    out = run(home, "analyze").stdout.splitlines()
    assert max(len(line) for line in out) > 100
    readings = [line for line in out if line.lstrip().startswith("PC1")]
    assert readings and "opens the jaw" in readings[0]


def test_learn_echoes_the_table_it_wrote(home):
    proc = run(home, "learn", "--device", "sim://sim_demo", "--target", "pc2", "--mapping", "learned.toml",
               "--seconds", "5")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "[[map]]" in proc.stdout and "-> pc2" in proc.stdout


def test_devices_says_every_kind_it_looked_for(home):
    out = run(home, "devices").stdout
    for kind in ("MIDI ports", "gamepads", "HID devices", "serial ports", "OSC listeners", "simulated"):
        assert kind in out
    assert "none found" in out or "unavailable" in out


def test_render_says_a_videos_length_first(home):
    proc = run(home, "render", "-o", "short.mp4", "--seconds", "0.2", "--size", "96x64")
    assert proc.returncode == 0, proc.stderr
    first = proc.stdout.splitlines()[0]
    assert first.startswith("rendering short.mp4:") and "frames at 30 fps" in first and "s of video" in first


@pytest.mark.skipif(not GRID.is_file(), reason="the GRID landmark clips are not in ../shared/data")
def test_a_mediapipe_capture_reads_in_words_and_lists_no_468_names(home):
    out = run(home, "analyze", str(GRID)).stdout
    lines = out.splitlines()
    assert len([line for line in lines if line.count(", L") > 20]) == 0  # no list of hundreds of landmarks
    pc1 = next(line for line in lines if line.lstrip().startswith("PC1"))
    assert "opens the" in pc1 and ("jaw" in pc1 or "mouth" in pc1)
