"""Hostile input: hundreds of malformed models, faces, mappings, scripts, logs and output paths, each run through
the command line in-process. Every one must end in exit 2 and one line, ``facepuppet: error: ...``, naming the
file, never a traceback."""

from __future__ import annotations

import errno
import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest

from puppet.cli.main import main
from puppet.face.model import FaceModel

K, D = 8, 117


def _model(rig: bool = True) -> FaceModel:
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.standard_normal((D, K)))
    kw = {"rig_mean": np.full(5, 0.1), "rig_components": rng.standard_normal((K, 5)) * 0.01} if rig else {}
    return FaceModel(rng.standard_normal(D), q.T, np.linspace(2.0, 0.5, K), np.full(K, 0.1), {"rate": 30.0}, **kw)


def _arrays(m: FaceModel) -> dict[str, np.ndarray]:
    buf = io.BytesIO()
    m.save(buf)
    buf.seek(0)
    with np.load(buf) as d:
        return {k: d[k] for k in d.files}


def _npz(arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _bomb(shape: tuple) -> bytes:
    """An .npz whose mean.npy header claims ``shape`` but holds 16 bytes."""
    from numpy.lib import format as npformat

    member = io.BytesIO()
    npformat.write_array_header_1_0(member, {"descr": "<f8", "fortran_order": False, "shape": shape})
    member.write(b"\0" * 16)
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as zf:
        zf.writestr("mean.npy", member.getvalue())
    return out.getvalue()


def _model_cases() -> list[tuple[str, object]]:
    """(name, bytes or a callable giving arrays) of broken model files."""
    good = _arrays(_model())
    raw = _npz(good)
    cases: list[tuple[str, object]] = []
    for n in sorted(set(np.linspace(0, len(raw) - 1, 70).astype(int).tolist())):
        cases.append((f"trunc{n}", raw[:n]))
    rng = np.random.default_rng(1)
    for i in range(15):
        cases.append((f"random{i}", rng.bytes(int(rng.integers(1, 4000)))))
        cases.append((f"zipjunk{i}", b"PK\x03\x04" + rng.bytes(int(rng.integers(10, 2000)))))
    buf = io.BytesIO()
    np.savez_compressed(buf, **good)
    packed = buf.getvalue()
    with zipfile.ZipFile(io.BytesIO(packed)) as zf:
        infos = zf.infolist()
    for i, info in enumerate(infos):  # a byte flipped inside each member's compressed data
        b = bytearray(packed)
        b[info.header_offset + 30 + len(info.filename) + info.compress_size // 2] ^= 0xFF
        cases.append((f"flip{i}", bytes(b)))
    cases += [("bomb", _bomb((10**11,))), ("bomb2d", _bomb((10**6, 10**6))), ("npy", b"\x93NUMPY" + raw[:40])]
    buf = io.BytesIO()
    np.save(buf, good["mean"])
    cases.append(("plainnpy", buf.getvalue()))
    bad_values = {
        "nan": lambda v: (
            np.where(np.arange(v.size).reshape(v.shape) == 0, np.nan, v) if v.ndim else np.array(np.nan)
        ),
        "inf": lambda v: (
            np.where(np.arange(v.size).reshape(v.shape) == 0, np.inf, v) if v.ndim else np.array(np.inf)
        ),
        "neg": lambda v: -np.abs(v) - 1,
        "zero": lambda v: np.zeros_like(v),
        "shape": lambda v: np.zeros(v.shape[:-1] + (v.shape[-1] + 1,)) if v.ndim else np.zeros(3),
        "empty": lambda v: np.zeros((0,)),
        "str": lambda v: np.array("hello"),
        "obj": lambda v: np.array([{"a": 1}], dtype=object),
        "cplx": lambda v: v.astype(complex) + 1j,
        "3d": lambda v: np.zeros((2, 2, 2)),
    }
    numeric = ["mean", "components", "stddev", "limits", "max_norm", "rig_mean", "rig_components"]
    refused = {  # what each corruption breaks (zero mean, say, is a valid face)
        "mean": {"nan", "inf", "shape", "empty", "str", "obj", "cplx", "3d"},
        "explained_variance_ratio": {"nan", "inf", "neg", "shape", "empty", "str", "obj", "cplx", "3d"},
        "rig_mean": {"nan", "inf", "shape", "empty", "str", "obj", "cplx", "3d"},
        "rig_components": {"nan", "inf", "shape", "empty", "str", "obj", "cplx", "3d"},
    }
    for key in [*numeric, "explained_variance_ratio"]:
        for how, fn in bad_values.items():
            if how not in refused.get(key, set(bad_values)):
                continue
            arrays = dict(good)
            arrays[key] = fn(np.asarray(good[key], dtype=np.float64))
            cases.append((f"{key}-{how}", arrays))
    for key in ["mean", "components", "stddev", "explained_variance_ratio", "rig_mean"]:
        arrays = dict(good)
        del arrays[key]
        cases.append((f"no-{key}", arrays))
    for how, meta in [("list", "[1, 2]"), ("bad", "{nope"), ("num", "3"), ("deep", "[" * 100_000)]:
        cases.append((f"meta-{how}", {**good, "metadata": np.array(meta)}))
    cases += [
        ("meta-bytes", {**good, "metadata": np.array(b"{}")}),
        ("meta-names", {**good, "metadata": np.array(json.dumps({"names": [1, 2]}))}),
        ("version-new", {**good, "format_version": np.array(99)}),
        ("version-str", {**good, "format_version": np.array("one")}),
        ("comps-skew", {**good, "components": good["components"] * 1.5}),
        ("maxnorm-neg1", {**good, "max_norm": np.array(-1.0)}),
        ("limits-nan-all", {**good, "limits": np.full(K, np.nan)}),
        ("stddev-tiny-neg", {**good, "stddev": np.array([1.0] * (K - 1) + [-1e-9])}),
        ("extra-member-ok-but-bad-albedo", {**good, "albedo": np.full((D // 3, 3), 300)}),
        ("albedo-shape", {**good, "albedo": np.zeros((4, 3), np.uint8)}),
    ]
    return cases


def _face_cases() -> list[tuple[str, object]]:
    good = _arrays(_model(rig=False))
    raw = _npz(good)
    cases: list[tuple[str, object]] = [(f"ftrunc{n}", raw[:n]) for n in range(0, len(raw), max(1, len(raw) // 25))]
    for key, val in [
        ("mean", np.full(D, np.nan)),
        ("components", np.full((K, D), np.inf)),
        ("stddev", np.zeros(K)),
        ("max_norm", np.array(-1.0)),
        ("limits", np.full(K, np.nan)),
        ("albedo", np.full((D // 3, 4), 1, np.uint8)),
        ("metadata", np.array("[]")),
    ]:
        cases.append((f"face-{key}", {**good, key: val}))
    cases.append(("face-bomb", _bomb((10**11,))))
    return cases


def _write(path: Path, content: object) -> Path:
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif isinstance(content, str):
        path.write_text(content)
    else:
        path.write_bytes(_npz(content))
    return path


MAP_HEAD = 'version = 1\n[[map]]\ncontrol = "fader1"\ntarget = "pc1"\n'
WRONG = ["1", "true", '"x"', "[1, 2, 3]", "{ a = 1 }", "nan", "-inf", "[]", '["a", "b"]', "1e400"]
ENTRY_KEYS = [
    "control", "controls", "target", "targets", "input", "output", "curve", "expo", "points", "invert",
    "deadzone", "smoothing", "takeover", "button", "attack", "release", "priority", "device",
]  # fmt: skip


def _mapping_cases() -> list[tuple[str, str | bytes]]:
    cases: list[tuple[str, str | bytes]] = []
    for key in ENTRY_KEYS:
        for j, v in enumerate(WRONG):
            base = MAP_HEAD
            if key in ("control", "target"):
                base = base.replace(f"{key} = ", f"# {key} = ")
            text = base + f"{key} = {v}\n"
            cases.append((f"map-{key}-{j}", text))
    cases = [c for c in cases if c[0] not in _VALID_MAPPINGS]
    cases += [
        ("map-list", "version = 1\nmap = [1, 2]\n"),
        ("map-strs", 'version = 1\nmap = ["a"]\n'),
        ("map-deep", "version = 1\nx = " + "[" * 50_000 + "]" * 50_000 + "\n"),
        ("map-deeptable", "version = 1\nx = " + "{a = " * 5_000 + "1" + "}" * 5_000 + "\n"),
        ("map-bytes", b"version = 1\n\xff\xfe\n"),
        ("map-version", 'version = "1"\n'),
        ("map-poses", "version = 1\nposes = 3\n" + MAP_HEAD.replace("version = 1\n", "")),
        ("map-pose-vec", 'version = 1\n[poses]\nsmile = { pc1 = "x" }\n' + MAP_HEAD.replace("version = 1\n", "")),
        ("map-empty", ""),
        ("map-combine", "combine = 3\n" + MAP_HEAD),
    ]
    return cases


_VALID_MAPPINGS = {"map-expo-0", "map-invert-1", "map-priority-0", "map-device-2", "map-control-2"}  # valid

SIM_HEAD = 'version = 1\n[[control]]\nname = "fader1"\n'
SIM_KEYS = ["wave", "freq", "amplitude", "offset", "phase", "lo", "hi", "kind", "seed", "times", "values", "name"]


def _sim_cases() -> list[tuple[str, str | bytes]]:
    cases: list[tuple[str, str | bytes]] = []
    for key in SIM_KEYS:
        for j, v in enumerate(["true", "[1]", "{ a = 1 }", "nan", "inf", '"x"']):
            if key in ("wave", "kind") and v == '"x"' or key == "name" and v == '"x"':
                continue
            head = SIM_HEAD.replace('name = "fader1"\n', "") if key == "name" else SIM_HEAD
            extra = (
                'wave = "noise"\n' if key == "seed" else 'wave = "steps"\n' if key in ("times", "values") else ""
            )
            other = {"times": "values = [1]\n", "values": "times = [0]\n"}.get(key, "")
            if key in ("times", "values") and v == "[1]":
                v = '["a"]'
            cases.append((f"sim-{key}-{j}", head + extra + other + f"{key} = {v}\n"))
    cases += [
        ("sim-controlint", "version = 1\ncontrol = [1, 2]\n"),
        ("sim-rate", SIM_HEAD.replace("version = 1\n", 'version = 1\nrate = "x"\n')),
        ("sim-duration", SIM_HEAD.replace("version = 1\n", 'version = 1\nduration = "x"\n')),
        ("sim-name", SIM_HEAD.replace("version = 1\n", "version = 1\nname = [1]\n")),
        ("sim-deep", "version = 1\nx = " + "[" * 50_000 + "]" * 50_000 + "\n"),
        ("sim-bytes", b"version = 1\n\xc3\x28\n"),
        ("sim-version", "version = 2\n"),
    ]
    return cases


def _replay_cases() -> list[tuple[str, str | bytes]]:
    ok = json.dumps({"device": "d", "control": "fader1", "value": 0.5, "t": 0.0})
    bad_lines = [
        "{", "[]", "1", '"x"', "null", '{"device": "d"}', '{"device": "d", "control": "c", "value": "x", "t": 0}',
        '{"device": "d", "control": "c", "value": 1, "t": [1]}', "[" * 100_000, '{"a": ' * 50_000,
        '{"device": "d", "control": "c", "value": {}, "t": 0}', "\x00\x01", "NaN NaN",
    ]  # fmt: skip
    cases: list[tuple[str, str | bytes]] = []
    for i, line in enumerate(bad_lines):
        cases.append((f"log-{i}", f"{ok}\n{line}\n"))
        cases.append((f"log-first{i}", f"{line}\n"))
    cases.append(("log-bytes", (ok + "\n").encode() + b"\xff\xfe{}\n"))
    return cases


@pytest.fixture(scope="module")
def tmp(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("hostile")


@pytest.fixture(scope="module")
def good(tmp) -> Path:
    path = tmp / "good.npz"
    _model().save(path)
    return path


def _run(argv: list[str], capsys) -> tuple[int, str]:
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    return rc, err


def _check(rc: int, err: str, name: str) -> None:
    lines = err.strip().splitlines()
    assert rc == 2, f"exit {rc}, stderr {err!r}"
    assert len(lines) == 1, f"not one line: {err!r}"
    assert lines[0].startswith("facepuppet: error:"), err
    assert "Traceback" not in err
    assert name in lines[0], f"{name!r} not named in {lines[0]!r}"


REC = ["record", "--seconds", "0.05"]


@pytest.mark.parametrize("name, content", _model_cases(), ids=lambda x: x if isinstance(x, str) else "")
def test_broken_model(name, content, tmp, capsys):
    path = _write(tmp / f"{name}.npz", content)
    argv = [*REC, "--device", "sim://sim_demo", "--model", path, "-o", tmp / f"{name}.take"]
    _check(*_run(argv, capsys), path.name)


@pytest.mark.parametrize("name, content", _face_cases(), ids=lambda x: x if isinstance(x, str) else "")
def test_broken_face(name, content, tmp, good, capsys):
    path = _write(tmp / f"{name}.npz", content)
    _check(*_run(["render", "-o", tmp / "x.png", "--model", good, "--face", path], capsys), path.name)


@pytest.mark.parametrize("name, content", _mapping_cases(), ids=lambda x: x if isinstance(x, str) else "")
def test_broken_mapping(name, content, tmp, good, capsys):
    path = _write(tmp / f"{name}.toml", content)
    argv = [*REC, "--device", "sim://sim_demo", "--model", good, "--mapping", path, "-o", tmp / f"{name}.take"]
    _check(*_run(argv, capsys), path.name)


@pytest.mark.parametrize("name, content", _sim_cases(), ids=lambda x: x if isinstance(x, str) else "")
def test_broken_sim_script(name, content, tmp, good, capsys):
    path = _write(tmp / f"{name}.toml", content)
    argv = [*REC, "--device", f"sim://{path}", "--mapping", "sim_default", "--model", good, "-o", tmp / "s.take"]
    _check(*_run(argv, capsys), path.name)


@pytest.mark.parametrize("name, content", _replay_cases(), ids=lambda x: x if isinstance(x, str) else "")
def test_broken_replay_log(name, content, tmp, good, capsys):
    path = _write(tmp / f"{name}.jsonl", content)
    argv = [
        *REC,
        "--device",
        f"replay://{path}",
        "--mapping",
        "sim_default",
        "--model",
        good,
        "-o",
        tmp / "r.take",
    ]
    _check(*_run(argv, capsys), path.name)


def _special(tmp: Path) -> list[tuple[str, Path]]:
    fifo = tmp / "fifo.npz"
    if not fifo.exists():
        os.mkfifo(fifo)
    folder = tmp / "folder.npz"
    folder.mkdir(exist_ok=True)
    empty = tmp / "empty.npz"
    empty.write_bytes(b"")
    return [("devnull", Path(os.devnull)), ("fifo", fifo), ("dir", folder), ("empty", empty)]


@pytest.mark.parametrize("option", ["--model", "--face", "--mapping", "--device-sim", "--device-replay"])
@pytest.mark.parametrize("which", ["devnull", "fifo", "dir", "empty"])
def test_not_a_regular_file(option, which, tmp, good, capsys):
    if which == "empty" and option == "--device-replay":
        pytest.skip("an empty event log is a valid log of no events")
    path = dict(_special(tmp))[which]
    if option == "--face":
        argv = ["render", "-o", tmp / "x.png", "--model", good, "--face", path]
    elif option.startswith("--device"):
        scheme = option.split("-")[-1]
        argv = [*REC, "--device", f"{scheme}://{path}", "--mapping", "sim_default", "--model", good]
    else:
        argv = [*REC, "--device", "sim://sim_demo", option, path]
        argv += ["--model", good] if option == "--mapping" else []
    if option != "--face":
        argv += ["-o", tmp / f"{which}{option}.take"]
    _check(*_run(argv, capsys), path.name)


def _outputs(tmp: Path) -> list[tuple[list, str]]:
    d = tmp / "outdir"
    d.mkdir(exist_ok=True)
    nowhere = Path("/nonexistent-facepuppet")
    take = tmp / "nosuch.take"
    cases = []
    for target, name in [(d, d.name), (f"{d}/", d.name), (nowhere / "x", "nonexistent"), (os.devnull, "null")]:
        t = str(target)
        cases += (
            [
                (["export", take, "--to", t if t.endswith("/") or Path(t).is_dir() else t + ".csv"], name),
            ]
            if t != os.devnull
            else []
        )
        cases += [
            (["analyze", "synthetic_capture", "-o", t], name),
            (["analyze", "synthetic_capture", "--plot", t], name),
            (["analyze", "synthetic_capture", "--scores", t], name),
            ([*REC, "--device", "sim://sim_demo", "-o", t], name),
            (["edit", take, "--trim", "0:1", "-o", t], name),
            (["convert", "synthetic_capture", t], name),
            (["retarget", "--target", "synthetic_capture", "-o", t], name),
            (["render", "-o", t if t.endswith("/") or Path(t).is_dir() or t == os.devnull else t + ".png"], name),
            (["perform", "--headless", "--device", "sim://sim_demo", "-o", t], name),
            (["calibrate", "serial://nosuchport", "--seconds", "0.1", "-o", t], name),
        ]
    return cases


def test_bad_output_paths(tmp, good, capsys):
    failures = []
    for argv, name in _outputs(tmp):
        try:
            rc, err = _run(argv, capsys)
        except SystemExit as exc:
            failures.append(f"{argv}: argparse exit {exc.code}")
            continue
        try:
            _check(rc, err, name)
        except AssertionError as exc:
            failures.append(f"{argv}: {exc}")
    assert not failures, "\n".join(failures)


def test_record_on_a_full_disk(tmp, good, capsys, monkeypatch):
    import puppet.takes.journal as journal

    def full(fd, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(journal, "_write_all", full)
    lib = tmp / "library"
    argv = [*REC, "--device", "sim://sim_demo", "--model", good, "--library", lib]
    rc, err = _run(argv, capsys)
    _check(rc, err, "library")
    assert "No space left" in err
    assert not list(lib.glob("*.take")), "an empty take was left behind"


def test_the_suite_is_big_enough():
    n = (
        len(_model_cases()) + len(_face_cases()) + len(_mapping_cases()) + len(_sim_cases()) + len(_replay_cases())
    ) + 20
    assert n >= 300, n


def test_a_good_model_still_loads(good):
    m = FaceModel.load(good)
    assert m.k == K and m.has_rig
