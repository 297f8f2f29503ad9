"""Opening the display: pygame's warning that vsync is not available is one plain line, other warnings pass."""

from __future__ import annotations

import types
import warnings

import pytest

from puppet.studio.window import open_display


class _Display:
    def __init__(self, warn: str | None, fail: bool = False):
        self.warn, self.fail, self.calls = warn, fail, []

    def set_mode(self, size, flags, vsync=None):
        self.calls.append(vsync)
        if self.fail and vsync is not None:
            raise _Error("no vsync at all")
        if self.warn and vsync:
            warnings.warn(self.warn, Warning, stacklevel=1)


class _Error(Exception):
    pass


def _pygame(display):
    return types.SimpleNamespace(display=display, error=_Error)


def test_the_vsync_warning_is_one_plain_line(capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning that escaped would fail here
        open_display(_pygame(_Display("Warning: regular vsync for OpenGL *not* available")), (64, 64), 0, True)
    err = capsys.readouterr().err
    assert err == "facepuppet: warning: no vsync for OpenGL here: frames are paced by the clock\n"


def test_no_warning_says_nothing_and_a_set_mode_error_falls_back(capsys):
    d = _Display(None, fail=True)
    open_display(_pygame(d), (64, 64), 0, True)
    assert d.calls == [1, None] and capsys.readouterr().err == ""


def test_other_warnings_still_show():
    with pytest.warns(UserWarning, match="something else"):
        d = _Display(None)
        d.warn = "something else"
        d.set_mode = lambda size, flags, vsync=None: warnings.warn("something else", UserWarning, stacklevel=1)
        open_display(_pygame(d), (64, 64), 0, True)
