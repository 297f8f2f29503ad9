"""The one root of every error a user can cause: a bad file, device, mapping, take or option.

Each carries what the user needs to mend it: the file (or device), the line where there is one, and a fix. The
command line turns any :class:`FacepuppetError` into one line on stderr and exit status 2; nothing below the CLI
prints or exits. Subclasses keep their old bases (``ValueError`` for bad data), so callers catching those still do.
"""

from __future__ import annotations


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
