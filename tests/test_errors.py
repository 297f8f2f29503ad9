"""One error root: every error a user can cause derives from FacepuppetError, and the CLI turns any of them into
one line on stderr and exit status 2."""

from __future__ import annotations

import importlib
import inspect
import os
import pkgutil

import pytest

import devices
import puppet
from puppet.cli.main import main
from puppet.errors import FacepuppetError, UsageError


def _error_classes() -> dict[str, type]:
    found = {}
    for pkg in (puppet, devices):
        for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            if info.name.endswith("__main__"):
                continue
            try:
                mod = importlib.import_module(info.name)
            except ImportError:  # a backend whose system library is missing here
                continue
            for name, obj in vars(mod).items():
                if inspect.isclass(obj) and issubclass(obj, Exception) and obj.__module__ == mod.__name__:
                    found[f"{mod.__name__}.{name}"] = obj
    return found


def test_every_error_class_derives_from_the_one_root():
    classes = _error_classes()
    assert len(classes) >= 8
    stray = [n for n, c in classes.items() if n.endswith("Error") and not issubclass(c, FacepuppetError)]
    assert not stray, f"error classes outside FacepuppetError: {', '.join(stray)}"
    names = [n.rsplit(".", 1)[1] for n in classes]
    twice = sorted({n for n in names if names.count(n) > 1})
    assert not twice, f"error classes defined twice: {', '.join(twice)}"


def test_the_message_carries_file_line_and_fix():
    err = FacepuppetError("unknown curve 'wobbly'", file="faders.toml", line=12, fix="use linear or expo")
    assert str(err) == "faders.toml:12: unknown curve 'wobbly'; use linear or expo"
    assert (err.file, err.line, err.fix) == ("faders.toml", 12, "use linear or expo")
    assert str(FacepuppetError("no display")) == "no display"


@pytest.mark.parametrize(
    "argv, says",
    [
        (["record", "--device", "sim://nosuch_script", "--seconds", "1", "-o", "{tmp}/a.take"], "sim_demo"),
        (["record", "--device", "sim://sim_demo", "--mapping", "nosuch", "--seconds", "1"], "sim_default"),
        (["record", "--device", "sim://sim_demo", "--seconds", "1", "--rate", "500"], "between 1 and 240"),
        (["record", "--device", "nonsense", "--seconds", "1"], "scheme://target"),
        (["render", "-o", "{tmp}/x.png", "--face", "nosuch"], "no such face file"),
        (["analyze", "{tmp}/nosuch.trc"], "no such file"),
        (["export", "{tmp}/nosuch.take", "--to", "{tmp}/x.csv"], "no such take"),
        (["record", "--device", "sim://sim_demo", "--mapping", "{tmp}/bytes.toml", "--seconds", "1"], "UTF-8"),
        (["record", "--device", "sim://sim_demo", "--mapping", "{tmp}", "--seconds", "1"], "is a directory"),
        (["record", "--device", "sim://sim_demo", "--mapping", "{tmp}/fifo.toml", "--seconds", "1"], "regular"),
        (["record", "--device", "sim://{tmp}/bytes.toml", "--seconds", "1"], "bytes.toml:2: not a text file"),
        (
            ["record", "--device", "replay://{tmp}/bytes.toml", "--mapping", "sim_default", "--seconds", "1"],
            "bytes.toml:2: not a text file",
        ),
        (["analyze", "{tmp}/bytes.toml", "--format", "trc"], "bytes.toml:2: not a text file"),
        (["render", "-o", "{tmp}/x.gif"], "render cannot write a .gif file; write .png or .jpg"),
        (["analyze", "{tmp}/still.trc"], "nothing moves"),
        (["analyze", "{tmp}/unseen.trc", "--keep-unseen"], "1 marker(s) never seen in the capture: VIRT1"),
        (
            ["analyze", "{tmp}/unseen.trc", "--rigid", "NOPE"],
            "--rigid names markers the capture does not have: NOPE",
        ),
        (["anlyze"], "unknown command 'anlyze'; did you mean 'analyze'?"),
        (["preform", "--headless"], "did you mean 'perform'?"),
        (["xyzzy"], "the commands are analyze, analyse, convert"),
        (["analyse", "{tmp}/nosuch.trc"], "no such file"),  # the British spelling is the same command
        # the device is blamed, not its mapping (here MIDI may not work at all: either way the device is named)
        (["record", "--device", "midi://nosuchdevice", "--seconds", "1"], "error: midi://nosuchdevice"),
        (
            ["record", "--device", "serial:///nosuch/tty", "--seconds", "1"],
            "serial:///nosuch/tty is not connected",
        ),
        (["record", "--device", "gamepad://7", "--seconds", "1"], "gamepad://7: no gamepad"),
        (["perform", "--headless", "-o", "{tmp}/x.mp4", "--face", "nosuch.npz"], "no such face file"),
        (
            ["analyze", "{tmp}/gaps.trc", "--no-fill"],
            "1 marker(s) have gaps (frames where they are not seen) and --no-fill leaves them: TEMPLE_L",
        ),
    ],
)
def test_the_cli_turns_every_error_into_one_line_and_exit_2(argv, says, tmp_path, capsys):
    (tmp_path / "bytes.toml").write_bytes(b"version = 1\n\xff\xfe")
    _capture_files(tmp_path)
    os.mkfifo(tmp_path / "fifo.toml")  # a pipe nobody writes to: reading it would hang
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("facepuppet: error: ") and says in lines[0], err


def _capture_files(tmp_path) -> None:
    """still.trc (nothing moves), unseen.trc (a marker never seen) and gaps.trc (TEMPLE_L missing for ten frames),
    from the synthetic capture."""
    import numpy as np

    from puppet.capture.formats import read_capture, write_capture
    from puppet.resources import synthetic_capture_path

    cap = read_capture(synthetic_capture_path())
    write_capture(cap.copy(frames=np.repeat(cap.frames[:1], 30, axis=0)), tmp_path / "still.trc")
    frames = np.concatenate([cap.frames[:200], np.full((200, 1, 3), np.nan)], axis=1)
    write_capture(cap.copy(frames=frames, names=[*cap.names, "VIRT1"]), tmp_path / "unseen.trc")
    gaps = cap.frames[~cap.missing.any(axis=1)].copy()  # the frames where every marker is seen
    gaps[100:110, cap.names.index("TEMPLE_L")] = np.nan
    write_capture(cap.copy(frames=gaps), tmp_path / "gaps.trc")


def test_a_marker_never_seen_is_dropped_with_one_line(tmp_path, capsys):
    _capture_files(tmp_path)
    assert main(["analyze", str(tmp_path / "unseen.trc")]) == 0
    out = capsys.readouterr().out
    assert "dropped 1 marker(s) never seen in the capture: VIRT1" in out and "39 markers" not in out


def test_usage_errors_are_also_value_errors():
    assert issubclass(UsageError, ValueError) and issubclass(UsageError, FacepuppetError)


def test_a_long_name_list_is_counted_not_listed():
    from puppet.errors import name_list

    assert name_list(["a", "b"]) == "a, b"
    assert name_list([f"M{i}" for i in range(26719)], 3) == "M0, M1, M2 and 26,716 more"


def test_retarget_onto_a_capture_of_another_layout_says_so_in_one_short_line(tmp_path, capsys):
    # the session model is the head's (26,719 vertices): a 39-marker capture has none of them
    assert main(["retarget", "--target", "synthetic_capture", "-o", str(tmp_path / "f.npz")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and len(err) < 400, err
    assert "none of the model's 26,719 markers" in err and "--model" in err
    assert main(["analyze", "synthetic_capture", "-o", str(tmp_path / "m.npz")]) == 0
    args = ["retarget", "--model", str(tmp_path / "m.npz"), "--target", "synthetic_capture"]
    assert main([*args, "-o", str(tmp_path / "f.npz")]) == 0
    assert (tmp_path / "f.npz").is_file()
