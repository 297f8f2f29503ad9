"""The ``facepuppet`` command as a user runs it: analyze on the default capture, convert, and bad input."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from puppet.capture.formats import read_capture
from puppet.capture.synth import synthesize
from puppet.face.model import FaceModel
from puppet.resources import synthetic_capture_path


def run(*args, check=True):
    proc = subprocess.run(
        [sys.executable, "-m", "puppet.cli", *args],
        capture_output=True,
        text=True,
        env={"COLUMNS": "200", "PATH": ""},
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"facepuppet {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


@pytest.fixture(scope="module")
def analyzed(tmp_path_factory):
    out = tmp_path_factory.mktemp("analyze")
    proc = run(
        "analyze", str(synthetic_capture_path()), "-o", str(out / "face.npz"), "--plot", str(out / "pcs.png"),
        "--scores", str(out / "s.csv"),
    )  # fmt: skip
    return proc.stdout, out


def test_default_capture_is_the_seeded_synthetic_rig():
    cap = read_capture(synthetic_capture_path())
    synth, _ = synthesize(n_frames=2000, seed=0)
    assert cap.n_frames == 2000 and cap.n_markers == 39 and cap.rate == 15.0
    assert cap.names == synth.names
    np.testing.assert_array_equal(cap.missing, synth.missing)
    ok = ~cap.missing
    assert np.abs(cap.frames[ok] - synth.frames[ok]).max() < 1e-3


def test_analyze_says_component_one_opens_the_jaw(analyzed):
    stdout, _ = analyzed
    assert "2000 frames, 39 markers, 15 fps" in stdout
    assert "PC1 (" in stdout
    line1 = next(line for line in stdout.splitlines() if line.startswith("PC1 ("))
    line2 = next(line for line in stdout.splitlines() if line.startswith("PC2 ("))
    assert "opens the jaw" in line1
    assert "sideways" in line2
    assert "filled:" in stdout and "by pca" in stdout
    assert "head stabilised on: FOREHEAD_C" in stdout


def test_scores_correlate_with_the_rigs_jaw(analyzed):
    _, out = analyzed
    with open(out / "s.csv") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], np.array(rows[1:], dtype=float)
    assert header[:3] == ["frame", "time", "pc1"]
    assert len(body) == 2000
    np.testing.assert_allclose(body[:, 1], np.arange(2000) / 15.0, atol=1e-6)
    _, params = synthesize(n_frames=2000, seed=0)
    r1 = np.corrcoef(body[:, 2], params["jaw_open"])[0, 1]
    r2 = np.corrcoef(body[:, 3], params["jaw_lateral"])[0, 1]
    assert r1 > 0.9  # positive: +pc1 opens the jaw
    assert abs(r2) > 0.9
    np.testing.assert_allclose(body[:, 2:].std(axis=0, ddof=1), 1.0, rtol=1e-3)


def test_saved_model_has_the_documented_contents(analyzed):
    _, out = analyzed
    with np.load(out / "face.npz", allow_pickle=False) as raw:
        k = raw["components"].shape[0]
        assert raw["mean"].shape == (117,)
        assert raw["components"].shape == (k, 117)
        assert raw["stddev"].shape == (k,)
        assert raw["explained_variance_ratio"].shape == (k,)
        meta = json.loads(str(raw["metadata"]))
    for key in ("names", "links", "rate", "units", "source", "source_sha256", "format_version"):
        assert key in meta
    assert meta["source"] == "synthetic_capture.trc" and len(meta["source_sha256"]) == 64
    assert meta["rate"] == 15.0 and meta["units"] == "mm"
    model = FaceModel.load(out / "face.npz")
    np.testing.assert_allclose(model.components @ model.components.T, np.eye(k), atol=1e-10)
    assert model.explained_variance_ratio.sum() >= 0.99


def test_plot_is_a_png(analyzed):
    _, out = analyzed
    data = (out / "pcs.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_convert_round_trip(tmp_path):
    run("convert", str(synthetic_capture_path()), str(tmp_path / "c.c3d"))
    run("convert", str(tmp_path / "c.c3d"), str(tmp_path / "c.csv"))
    a = read_capture(synthetic_capture_path())
    b = read_capture(tmp_path / "c.csv")
    assert b.names == a.names and b.rate == a.rate
    np.testing.assert_allclose(b.frames, a.frames, atol=1e-3)


@pytest.mark.parametrize(
    "name, text, where",
    [
        ("short.txt", "1 2 3 4 5 6\n1 2 3 4 5\n", "short.txt:2"),
        ("word.txt", "1 2 3\n1 x 3\n", "word.txt:2"),
        ("empty.trc", "", "empty.trc"),
    ],
)
def test_malformed_input_is_one_line_and_non_zero(tmp_path, name, text, where):
    bad = tmp_path / name
    bad.write_text(text)
    proc = run("analyze", str(bad), check=False)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert where in lines[0]
    assert "Traceback" not in proc.stderr


def test_missing_file_is_a_clear_error(tmp_path):
    proc = run("analyze", str(tmp_path / "nope.trc"), check=False)
    assert proc.returncode == 2
    assert "nope.trc" in proc.stderr and "Traceback" not in proc.stderr
