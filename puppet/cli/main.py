"""The ``facepuppet`` command line: one subcommand a job, every user error in one line with exit status 2."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from puppet.cli import capture, devices, face, studio, takes
from puppet.errors import FacepuppetError

GROUPS = (capture, studio, devices, takes, face)
"""The modules that add subcommands, in the order ``--help`` lists them."""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser for every subcommand."""
    p = argparse.ArgumentParser(prog="facepuppet", description="Real-time facial puppetry on a PCA face model.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for group in GROUPS:
        group.add_commands(sub)
    return p


def _commands(parser: argparse.ArgumentParser) -> list[str]:
    """Every subcommand name (aliases included)."""
    for action in parser._actions:  # noqa: SLF001 - argparse keeps its subparsers here
        if isinstance(action, argparse._SubParsersAction):  # noqa: SLF001
            return list(action.choices)
    return []


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``facepuppet`` script."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and not argv[0].startswith("-"):
        names = _commands(parser)
        if argv[0] not in names:
            import difflib

            near = difflib.get_close_matches(argv[0], names, n=1, cutoff=0.6)
            hint = f"; did you mean {near[0]!r}?" if near else f"; the commands are {', '.join(names)}"
            print(f"facepuppet: error: unknown command {argv[0]!r}{hint}", file=sys.stderr)
            return 2
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except FacepuppetError as exc:
        print(f"facepuppet: error: {exc}", file=sys.stderr)
        return 2
    except FileNotFoundError as exc:
        print(f"facepuppet: error: {exc.filename}: no such file", file=sys.stderr)
        return 2
    except OSError as exc:  # the last funnel: a full disk, a folder gone read-only while writing
        where = f"{exc.filename}: " if exc.filename else ""
        why = exc.strerror or " ".join(str(exc).split())
        print(f"facepuppet: error: {where}{why}; free some space or write elsewhere", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
