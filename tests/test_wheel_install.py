"""The wheel built from the repository works installed: not editable, with no file of the repository on the path.

The wheel is built from a copy of the checkout (so no ``build/`` or egg-info lands in it, and no stale
``build/lib`` file from an earlier build reaches the wheel), installed with ``pip --target`` into a fresh venv made
``--without-pip``, and given the running venv's dependencies through a ``deps.pth`` line. A directory named in a
``.pth`` file joins ``sys.path`` but its own ``.pth`` files (the editable-install finder among them) are not run,
so ``import puppet`` finds the installed copy. Every command runs from an empty folder, without PYTHONPATH.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest

from puppet.live.evaluator import NATIVE

pytestmark = pytest.mark.system

ROOT = Path(__file__).resolve().parents[1]
BUILD_TIMEOUT = 300
RUN_TIMEOUT = 180

SKIP_AT_ROOT = {".git", ".venv", "venv", "build", "dist", "out", "takes", "node_modules", ".benchmarks"}
SKIP_ANYWHERE = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", ".pytest_cache", ".ruff_cache")

DEPS = list(dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib")))
"""The running venv's site-packages: the installed copy's dependencies (named in its ``deps.pth``)."""

PROBE = """
import json, sys
import devices, puppet, puppet.resources as r
import puppet.live.evaluator as ev
print(json.dumps({"puppet": puppet.__file__, "devices": devices.__file__, "mappings": str(r.mappings_dir()),
                  "data": str(r.data_dir()), "path": sys.path,
                  "native": ev._native.__file__ if ev.NATIVE else None,
                  "editable": [m for m in sys.modules if m.startswith("__editable__")]}))
"""
"""Where the installed interpreter finds the packages and the shipped files, and whether an editable finder ran."""


def _output(proc: subprocess.CompletedProcess[str]) -> str:
    """A command's exit status, stdout and stderr, for a failure message."""
    args = " ".join(map(str, proc.args))
    return f"$ {args}\nexit status {proc.returncode}\n--- stdout\n{proc.stdout}\n--- stderr\n{proc.stderr}"


def _run(
    args: Sequence[str | Path], cwd: Path, timeout: float = RUN_TIMEOUT, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    """Run a command to completion and capture its output; a timeout fails the test with what it had printed."""
    try:
        return subprocess.run(
            [str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False
        )
    except subprocess.TimeoutExpired as exc:
        out = exc.stdout.decode(errors="replace") if isinstance(exc.stdout, bytes) else exc.stdout
        err = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else exc.stderr
        pytest.fail(
            f"timed out after {timeout} s: {' '.join(map(str, args))}\n--- stdout\n{out}\n--- stderr\n{err}"
        )


def _clean_env() -> dict[str, str]:
    """The environment of the installed commands: no PYTHONPATH or user site, SDL without a display."""
    drop = {"PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "PYTHONSAFEPATH", "VIRTUAL_ENV"}
    env = {k: v for k, v in os.environ.items() if k not in drop}
    env.update(SDL_VIDEODRIVER="dummy", PYTHONNOUSERSITE="1")
    return env


def _skip_in_copy(folder: str, names: list[str]) -> set[str]:
    """What the source copy leaves out: the checkout's venv, git and build outputs, caches."""
    skipped = set(SKIP_ANYWHERE(folder, names))
    if Path(folder) == ROOT:
        skipped |= SKIP_AT_ROOT & set(names)
    return skipped


def _inside(path: str | Path, folder: Path) -> bool:
    """Whether ``path`` (links resolved) lies in ``folder``."""
    return Path(path).resolve().is_relative_to(folder.resolve())


def _python(env_dir: Path) -> Path:
    """The interpreter of a venv."""
    return env_dir / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def _site(env_dir: Path) -> Path:
    """The site-packages of a venv made by this interpreter's version."""
    found = sorted(env_dir.glob("lib/python*/site-packages")) + sorted(env_dir.glob("Lib/site-packages"))
    assert found, f"no site-packages under {env_dir}"
    return found[0]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The facepuppet wheel, built once from a copy of the checkout (with build isolation where the index allows,
    else with the running venv's setuptools)."""
    work = tmp_path_factory.mktemp("wheel")
    src = work / "src"
    shutil.copytree(ROOT, src, symlinks=True, ignore=_skip_in_copy)
    failures = []
    for extra in ([], ["--no-build-isolation"]):
        out = work / ("dist" + "".join(extra))
        proc = _run(
            [sys.executable, "-m", "pip", "wheel", "--no-deps", *extra, "-w", out, src], work, BUILD_TIMEOUT
        )
        built = sorted(out.glob("facepuppet-*.whl"))
        if proc.returncode == 0 and built:
            return built[0]
        failures.append(_output(proc))
    pytest.fail("could not build the wheel:\n" + "\n\n".join(failures))


@pytest.fixture(scope="module")
def venv(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh venv with the wheel installed (not editable) and the running venv's site-packages as its
    dependencies."""
    work = tmp_path_factory.mktemp("venv")
    env_dir = work / "env"
    proc = _run([sys.executable, "-m", "venv", "--without-pip", env_dir], work)
    assert proc.returncode == 0, _output(proc)
    site = _site(env_dir)
    proc = _run([sys.executable, "-m", "pip", "install", "--no-deps", "--target", site, wheel], work)
    assert proc.returncode == 0, _output(proc)
    (site / "deps.pth").write_text("".join(f"{d}\n" for d in DEPS), encoding="utf-8")
    return env_dir


@pytest.fixture
def facepuppet(venv: Path, tmp_path: Path) -> Callable[..., subprocess.CompletedProcess[str]]:
    """Run ``python -m puppet.cli ARGS`` with the installed copy, in an empty folder (``tmp_path``)."""
    env = _clean_env()

    def run(*args: str | Path, timeout: float = RUN_TIMEOUT) -> subprocess.CompletedProcess[str]:
        return _run([_python(venv), "-m", "puppet.cli", *args], tmp_path, timeout, env)

    return run


def test_installed_copy_and_shipped_files(venv: Path, tmp_path: Path):
    """``import puppet`` is the venv's copy, nothing of the checkout is on sys.path, and the shipped mappings,
    data and device profiles are installed."""
    proc = _run([_python(venv), "-c", PROBE], tmp_path, env=_clean_env())
    assert proc.returncode == 0, _output(proc)
    found = json.loads(proc.stdout.strip().splitlines()[-1])
    if NATIVE:  # built here, so built into the wheel too
        assert found["native"] and _inside(found["native"], venv), f"the compiled frame is {found['native']}"
    for key in ("puppet", "devices", "mappings", "data"):
        assert _inside(found[key], venv) and not _inside(found[key], ROOT), f"{key} is {found[key]}, not in {venv}"
    deps = [Path(d).resolve() for d in DEPS]
    on_path = [p for p in found["path"] if p and _inside(p, ROOT) and Path(p).resolve() not in deps]
    assert not on_path, f"repository folders on sys.path: {on_path}"
    assert not found["editable"], f"the editable-install finder ran: {found['editable']}"
    mappings, data = Path(found["mappings"]), Path(found["data"])
    for folder, names in (
        (mappings, ("sim_default.toml", "sim_demo.toml", "keyboard_default.toml")),
        (data, ("synthetic_capture.trc", "livelinkface_sentien.csv", "ict_head.npz", "fox.npz")),
    ):
        missing = [n for n in names if not (folder / n).is_file()]
        assert not missing, f"missing from {folder}: {missing}; it holds {sorted(os.listdir(folder))}"
    for kind in ("midi", "hid"):
        profiles = sorted((_site(venv) / "devices" / "profiles" / kind).glob("*.toml"))
        assert profiles, f"no devices/profiles/{kind}/*.toml installed in {_site(venv)}"


def test_analyze_default_capture(facepuppet: Callable[..., subprocess.CompletedProcess[str]]):
    """``facepuppet analyze`` fits the embedded default capture and describes its components."""
    proc = facepuppet("analyze")
    assert proc.returncode == 0, _output(proc)
    assert re.search(r"components? explain", proc.stdout) and re.search(r"\bPC1\b", proc.stdout), _output(proc)


def test_record_shipped_script_by_name(
    facepuppet: Callable[..., subprocess.CompletedProcess[str]], tmp_path: Path
):
    """``sim://sim_demo`` names the shipped simulation script ``mappings/sim_demo.toml`` by its short name."""
    proc = facepuppet("record", "--device", "sim://sim_demo", "--seconds", "2", "-o", "t.take")
    assert proc.returncode == 0, _output(proc)
    assert (tmp_path / "t.take").is_file(), _output(proc)


def test_record_and_export_glb(
    facepuppet: Callable[..., subprocess.CompletedProcess[str]], venv: Path, tmp_path: Path
):
    """A take recorded from the installed sim_demo script (by its path) exports to a binary glTF."""
    script = _site(venv) / "puppet" / "shipped" / "mappings" / "sim_demo.toml"
    assert script.is_file(), f"{script} is not installed"
    proc = facepuppet("record", "--device", f"sim://{script}", "--seconds", "2", "-o", "t.take")
    assert proc.returncode == 0, _output(proc)
    assert (tmp_path / "t.take").is_file(), _output(proc)
    proc = facepuppet("export", "t.take", "--to", "t.glb")
    assert proc.returncode == 0, _output(proc)
    glb = tmp_path / "t.glb"
    assert glb.is_file() and glb.read_bytes()[:4] == b"glTF", _output(proc)


def test_perform_headless_video(facepuppet: Callable[..., subprocess.CompletedProcess[str]], tmp_path: Path):
    """``facepuppet perform --headless`` renders a short video offscreen (skipped where EGL is unavailable)."""
    proc = facepuppet("perform", "--headless", "--seconds", "1", "-o", "p.mp4")
    text = proc.stdout + proc.stderr
    if proc.returncode != 0 and re.search(r"needs EGL|EGL\b.*\b(unavailable|not available)", text, re.I):
        pytest.skip(f"EGL is unavailable: {text.strip().splitlines()[-1]}")
    assert proc.returncode == 0, _output(proc)
    video = tmp_path / "p.mp4"
    assert video.is_file() and video.stat().st_size > 0, _output(proc)
