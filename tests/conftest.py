"""Shared fixtures: a real X server (Xvfb) for the window tests; the ``system`` marker put on the tests that need
a real part of the system (``pytest -m "not system"`` runs the fast unit tests, ``pytest -m system`` the rest)."""

from __future__ import annotations

import dis
import os
import shutil
import subprocess
import time
import types
from pathlib import Path

import pytest

# fitted models are cached per test session, not in the user's cache (subprocesses inherit the variable)
os.environ.setdefault("FACEPUPPET_CACHE", __import__("tempfile").mkdtemp(prefix="facepuppet-cache-"))

# A test is ``system`` when it uses one of these fixtures, directly or through another fixture ...
SYSTEM_FIXTURES = {
    "xvfb": "an X server (Xvfb)",  # here
    "gl": "a headless OpenGL context (EGL)",  # tests/puppet/render/conftest.py
    "egl": "a headless OpenGL context (EGL)",  # tests/puppet/export/test_export.py, tests/puppet/cli/test_cli_render.py
    "jack": "a JACK server",  # tests/devices/test_midi_jack.py
    "sdl": "SDL's virtual joysticks",  # tests/devices/test_gamepad_virtual.py
    "pty_pair": "a pseudo-terminal pair",  # tests/devices/test_serial_pty.py
    "osc": "an OSC server on a UDP port",  # tests/devices/test_osc.py
    "analyzed": "python -m puppet.cli in a subprocess",  # tests/puppet/cli/test_cli.py
}
# ... or when it calls one of these helpers of its module (in its body, or in a function or lambda defined there).
SYSTEM_HELPERS = {
    ("test_cli.py", "run"): "python -m puppet.cli in a subprocess",
    ("test_cli_live.py", "run"): "python -m puppet.cli in a subprocess",
    ("test_cli_render.py", "run"): "python -m puppet.cli in a subprocess",
    ("test_cli_retarget.py", "run"): "python -m puppet.cli in a subprocess",
    ("test_record.py", "facepuppet"): "python -m puppet.cli in a subprocess",
    ("test_export.py", "_validator"): "Node.js (the Khronos glTF validator)",
    ("test_serial_pty.py", "Pty"): "a pseudo-terminal pair",
}
# A module that is system-level as a whole says so itself: ``pytestmark = pytest.mark.system``.


def _globals_loaded(code: types.CodeType) -> set[str]:
    """The global names a function's code reads, with those of the functions and lambdas defined in it."""
    names = {ins.argval for ins in dis.get_instructions(code) if ins.opname == "LOAD_GLOBAL"}
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= _globals_loaded(const)
    return names


def system_part(item: pytest.Item) -> str | None:
    """The real system part a collected test needs (None for a unit test), by the rules above."""
    for name in getattr(item, "fixturenames", ()):
        if name in SYSTEM_FIXTURES:
            return SYSTEM_FIXTURES[name]
    func = getattr(item, "function", None)
    code = getattr(func, "__code__", None)
    if code is None:
        return None
    module = Path(str(item.path)).name
    for name in sorted(_globals_loaded(code)):
        if (module, name) in SYSTEM_HELPERS:
            return SYSTEM_HELPERS[module, name]
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("system") is None and system_part(item) is not None:
            item.add_marker(pytest.mark.system)


def _free_display() -> int:
    for n in range(90, 140):
        if not Path(f"/tmp/.X{n}-lock").exists() and not Path(f"/tmp/.X11-unix/X{n}").exists():
            return n
    raise RuntimeError("no free X display number")


@pytest.fixture(scope="session")
def xvfb():
    """A virtual X display (1280x720x24) for the whole session; the tests that need it skip without Xvfb."""
    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb xauth)")
    n = _free_display()
    proc = subprocess.Popen(
        ["Xvfb", f":{n}", "-screen", "0", "1280x720x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 10
    while not Path(f"/tmp/.X11-unix/X{n}").exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.skip(f"Xvfb :{n} did not start")
        time.sleep(0.05)
    old = os.environ.get("DISPLAY")
    os.environ["DISPLAY"] = f":{n}"
    os.environ.pop("SDL_VIDEODRIVER", None)
    yield f":{n}"
    if old is None:
        os.environ.pop("DISPLAY", None)
    else:
        os.environ["DISPLAY"] = old
    proc.terminate()
    proc.wait(timeout=5)


@pytest.fixture(scope="session")
def egl():
    """Skips a test where no OpenGL context can be made offscreen (EGL), with the renderer's reason."""
    from puppet.render.offscreen import RenderError, create_context

    try:
        create_context().release()
    except RenderError as exc:
        pytest.skip(str(exc))
