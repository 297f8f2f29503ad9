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
