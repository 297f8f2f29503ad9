"""The README matches the program: every subcommand has a row in its command table, every package a row in
its layout table."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from puppet.cli.main import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _subcommands() -> set[str]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {p.prog.split()[-1] for p in sub.choices.values()}  # each command once, by its own name (no aliases)


def test_every_subcommand_has_a_row_in_the_command_table():
    rows = set(re.findall(r"^\| `facepuppet (\w+)", README, flags=re.M))
    missing = _subcommands() - rows
    assert not missing, f"README's command table lacks: {', '.join(sorted(missing))}"
    unknown = rows - _subcommands()
    assert not unknown, f"README's command table names commands that do not exist: {', '.join(sorted(unknown))}"


def test_every_package_has_a_row_in_the_layout_table():
    packages = {p.parent.relative_to(ROOT).as_posix() for p in ROOT.glob("puppet/*/__init__.py")}
    packages -= {"puppet/shipped"}
    rows = set(re.findall(r"^\| `(puppet/\w+)/`", README, flags=re.M))
    assert packages <= rows, f"README's layout table lacks: {', '.join(sorted(packages - rows))}"


def _keys_table() -> list[str]:
    """The key column of the README's keys table (``| key | does |``)."""
    table = README.split("| key | does |\n|---|---|\n", 1)[1].split("\n\n", 1)[0]
    return [row.split(" | ", 1)[0].removeprefix("| ") for row in table.splitlines()]


# the README's word for each pygame key name the window handles (a letter is itself, upper case)
PYGAME_WORDS = {
    "ESCAPE": "Esc", "SPACE": "Space", "RIGHT": "Right", "LEFT": "Left", "HOME": "Home", "KP0": "0",
    "BACKSPACE": "Backspace", "TAB": "Tab", "F1": "F1", "0": "0", "1": "1-8", "8": "1-8",
}  # fmt: skip


def test_every_key_the_window_handles_has_a_row_in_the_keys_table():
    from puppet.studio.ui import KEYS

    keys = _keys_table()
    missing = [k for k, _ in KEYS if k not in keys]
    assert not missing, f"README's keys table lacks the help overlay's keys: {', '.join(missing)}"
    words = {w for k in keys for w in re.findall(r"[A-Za-z0-9]+(?:-[0-9]+)?", k)}
    source = (ROOT / "puppet" / "studio" / "window.py").read_text(encoding="utf-8")
    handled = set(re.findall(r"\bpg\.K_(\w+)", source))
    assert {"r", "l", "i", "o", "p", "SPACE", "ESCAPE"} <= handled  # the scan sees the key handling
    unnamed = sorted(h for h in handled if PYGAME_WORDS.get(h, h.upper() if len(h) == 1 else h) not in words)
    assert not unnamed, f"README's keys table lacks keys the window handles: {', '.join(unnamed)}"
    for mouse, word in (("MOUSEBUTTONDOWN", "click"), ("MOUSEWHEEL", "wheel"), ("MOUSEMOTION", "drag")):
        assert mouse not in source or any(word in k for k in keys), f"README's keys table has no {word!r} row"
