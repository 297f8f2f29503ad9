"""The one root of every error a user can cause: a bad file, device, mapping, take or option.

Each carries what the user needs to mend it: the file (or device), the line where there is one, and a fix. The
command line turns any :class:`FacepuppetError` into one line on stderr and exit status 2; nothing below the CLI
prints or exits. Subclasses keep their old bases (``ValueError`` for bad data), so callers catching those still do.
"""

from __future__ import annotations

import stat
from collections.abc import Callable
from pathlib import Path


class FacepuppetError(Exception):
    """A failure the user can mend. ``str()`` is the whole one-line message: ``file:line: message; fix``.

    ``file``, ``line`` and ``fix`` are optional; when given they are kept as attributes too, so a caller can
    point at the place without parsing the text.
    """

    def __init__(
        self, message: str = "", *, file: object | None = None, line: int | None = None, fix: str | None = None
    ) -> None:
        self.message = str(message)
        self.file = None if file is None else str(file)
        self.line = line
        self.fix = fix
        super().__init__(self._text())

    def _text(self) -> str:
        where = ""
        if self.file:
            where = f"{self.file}:{self.line}: " if self.line is not None else f"{self.file}: "
        text = where + self.message
        if self.fix:
            text += f"; {self.fix}"
        return text

    def __str__(self) -> str:
        return self.args[0] if self.args else ""


class UsageError(FacepuppetError, ValueError):
    """An option or a combination of options that cannot work (what was asked and what to ask instead)."""


def name_list(names, limit: int = 8, what: str = "") -> str:
    """``names`` joined for a one-line message, at most ``limit`` of them then "and N more" (a capture can have
    thousands of markers; a message lists a few and counts the rest). ``what`` names them in the count."""
    names = [str(n) for n in names]
    if len(names) <= limit:
        return ", ".join(names)
    rest = len(names) - limit
    return f"{', '.join(names[:limit])} and {rest:,} more{' ' + what if what else ''}"


def read_user_text(
    path: str | Path,
    what: str,
    error: Callable[[str, int | None], Exception] | None = None,
    missing: str | None = None,
    kind: type[FacepuppetError] | None = None,
) -> str:
    """The whole UTF-8 text of a file a user named (a byte order mark dropped), or the one-line error that says
    why it cannot be read: missing, a directory, not a regular file (a pipe or a device, which could hang or
    never end), unreadable, or not UTF-8 (with the line of the first bad byte).

    ``what`` names the kind of file in messages (``"mapping"``); the error is ``kind(message, file=, line=)``
    (default :class:`FacepuppetError`), or ``error(message, line)`` for an error class with its own signature;
    ``missing`` replaces "no such <what> file".
    """
    p = Path(path)

    def fail(message: str, line: int | None = None) -> Exception:
        if error is not None:
            return error(message, line)
        return (kind or FacepuppetError)(message, file=p, line=line)

    data = read_user_bytes(p, what, error=error, missing=missing, kind=kind)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise fail("not a text file (invalid UTF-8)", data[: exc.start].count(b"\n") + 1) from None


def read_user_bytes(
    path: str | Path,
    what: str,
    error: Callable[[str, int | None], Exception] | None = None,
    missing: str | None = None,
    kind: type[FacepuppetError] | None = None,
) -> bytes:
    """The bytes of a file a user named, or the one-line error of :func:`read_user_text` (missing, a directory,
    not a regular file, unreadable); for binary files such as C3D."""
    p = Path(path)

    def fail(message: str, line: int | None = None) -> Exception:
        if error is not None:
            return error(message, line)
        return (kind or FacepuppetError)(message, file=p, line=line)

    check_user_file(p, what, error=error, missing=missing, kind=kind)
    try:
        return p.read_bytes()
    except OSError as exc:
        raise fail(f"cannot read: {exc.strerror or exc}") from None


def check_user_file(
    path: str | Path,
    what: str,
    error: Callable[[str, int | None], Exception] | None = None,
    missing: str | None = None,
    kind: type[FacepuppetError] | None = None,
) -> Path:
    """``path`` when it names a regular file that exists, or the one-line error of :func:`read_user_text`
    (missing, a directory, not a regular file, unreadable); for readers that open the file themselves."""
    p = Path(path)

    def fail(message: str, line: int | None = None) -> Exception:
        if error is not None:
            return error(message, line)
        return (kind or FacepuppetError)(message, file=p, line=line)

    try:
        mode = p.stat().st_mode
    except FileNotFoundError:
        raise fail(missing or f"no such {what} file") from None
    except OSError as exc:
        raise fail(f"cannot read: {exc.strerror or exc}") from None
    if stat.S_ISDIR(mode):
        raise fail(f"is a directory, not a {what} file")
    if not stat.S_ISREG(mode):
        raise fail("is not a regular file (a pipe or a device?)")
    return p


def check_output_path(path: str | Path, what: str = "output", kind: type[FacepuppetError] | None = None) -> Path:
    """``path`` when a file can be written there, or the one-line error that says why not: it is a directory
    (or ends in a slash), is not a regular file, its folder does not exist or cannot be written."""
    import os

    text = str(path)
    p = Path(path)
    cls = kind or UsageError
    if text.endswith(("/", os.sep)) or p.is_dir():
        raise cls(f"is a directory, not a {what} file", file=p, fix="give a file name in it")
    if p.exists() and not p.is_file():
        raise cls("is not a regular file (a pipe or a device?)", file=p, fix=f"give a {what} file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        what_is = "is not a folder" if parent.exists() else "no such folder"
        raise cls(f"{what_is}: {parent}", file=p, fix="create the folder first, or write elsewhere")
    if not os.access(parent, os.W_OK | os.X_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise cls("cannot write here (permission denied)", file=p, fix="write to a folder you own")
    return p
