"""The GLSL files: each loads, each one the code names exists and compiles, and the numpy parts need no moderngl."""

from __future__ import annotations

import re
import subprocess
import sys
from importlib.resources import files
from pathlib import Path

import numpy as np
import pytest

from puppet.render import shader_source as shaders
from puppet.render.shader_source import shader_source

REPO_ROOT = Path(__file__).resolve().parents[3]
USERS = [
    "puppet/render/gl.py",
    "puppet/render/offscreen.py",
    "puppet/studio/overlay.py",
    "puppet/studio/window.py",
]


def _shader_files() -> list[str]:
    return sorted(p.name for p in (files("puppet.render") / "shaders").iterdir() if p.name.endswith(".glsl"))


def _asked_for() -> set[str]:
    """Every shader name the renderer and the overlay pass to ``shader_source``."""
    names: set[str] = set()
    for path in USERS:
        names |= set(re.findall(r'shader_source\("([^"]+)"\)', (REPO_ROOT / path).read_text()))
    return names


def test_every_shader_file_loads():
    names = _shader_files()
    assert names
    for name in names:
        text = shader_source(name)
        assert text.strip(), name
        assert "#include" not in text, name
        if name.endswith(".inc.glsl"):
            assert "#version" not in text, name
        else:
            assert text.startswith("#version 330 core\n"), name
            assert text.count("#version") == 1, name


def test_every_shader_asked_for_exists_and_every_stage_is_used():
    asked = _asked_for()
    stages = {n for n in _shader_files() if not n.endswith(".inc.glsl")}
    assert asked, "no shader_source calls found"
    assert asked - stages == set()
    assert stages - asked == set()


def test_includes_expand_in_place_and_cycles_are_refused(monkeypatch):
    fake = {
        "t_main.vert.glsl": '#version 330 core\n#include "t_a.inc.glsl"\nvoid main() {}\n',
        "t_a.inc.glsl": 'uniform int a;\n  #include "t_b.inc.glsl"\n',
        "t_b.inc.glsl": "uniform int b;",
        "t_loop.inc.glsl": '#include "t_loop.inc.glsl"\n',
    }
    monkeypatch.setattr(shaders, "_read", fake.__getitem__)
    assert shaders._expand("t_main.vert.glsl", ()) == (
        "#version 330 core\nuniform int a;\nuniform int b;\nvoid main() {}\n"
    )
    with pytest.raises(ValueError, match="cycle"):
        shaders._expand("t_loop.inc.glsl", ())


def test_every_program_compiles_and_draws(gl, model):
    pytest.importorskip("pygame")
    from puppet.render.offscreen import OffscreenStudio
    from puppet.studio.overlay import Overlay

    with OffscreenStudio((96, 64), left=model, right=model, levels=1, samples=4) as studio:
        assert studio._resolve is not None  # the resolve pass's programs too
        for mode in ("surface", "wire"):
            image = studio.render(np.zeros(model.k), mode=mode, markers=True)
            assert image.std() > 0
        studio.use()
        overlay = Overlay(studio.ctx)
        overlay.rect(2, 2, 10, 10, (1, 0, 0, 1))
        overlay.text("ok", 4, 4)
        overlay.flush(*studio.size)
        overlay.release()


def test_camera_and_paint_need_no_moderngl():
    code = (
        "import sys; sys.modules['moderngl'] = None\n"
        "import puppet.render.camera, puppet.render.paint, puppet.render.shader_source\n"
        "from puppet.render.camera import Camera\n"
        "assert Camera().view().shape == (4, 4)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
