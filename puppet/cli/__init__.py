"""The ``facepuppet`` command line: argument parsing and printing only, one module per group of commands."""

from puppet.cli.main import main

__all__ = ["main"]
