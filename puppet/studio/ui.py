"""The window's layout and controls as geometry: where the faces, sliders and status line go, and hit tests.

Pure arithmetic on pixel rectangles (origin at the top left, as pygame reports the mouse), so the window's
behaviour under the mouse is tested without a display.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Rect:
    """A pixel rectangle, origin at the window's top left."""

    x: float
    y: float
    w: float
    h: float

    def contains(self, px: float, py: float) -> bool:
        return self.x <= px < self.x + self.w and self.y <= py < self.y + self.h

    @property
    def center(self) -> tuple[float, float]:
        return (self.x + self.w / 2, self.y + self.h / 2)

    def inside(self, other: Rect) -> bool:
        """True when this rectangle lies wholly within ``other`` (edges may touch)."""
        return (
            self.x >= other.x
            and self.y >= other.y
            and self.x + self.w <= other.x + other.w
            and self.y + self.h <= other.y + other.h
        )


PANEL_WIDTH = 250
STATUS_HEIGHT = 26
ROW_HEIGHT = 38
TRACK_MARGIN = 14


@dataclass(frozen=True)
class Layout:
    """Where everything goes in a window of ``width`` x ``height`` with ``k`` sliders."""

    width: int
    height: int
    k: int

    @property
    def panel(self) -> Rect:
        return Rect(0, 0, min(PANEL_WIDTH, self.width // 3), self.height - STATUS_HEIGHT)

    @property
    def status(self) -> Rect:
        return Rect(0, self.height - STATUS_HEIGHT, self.width, STATUS_HEIGHT)

    @property
    def faces(self) -> Rect:
        p = self.panel
        return Rect(p.w, 0, self.width - p.w, self.height - STATUS_HEIGHT)

    @property
    def left_face(self) -> Rect:
        f = self.faces
        return Rect(f.x, f.y, f.w / 2, f.h)

    @property
    def right_face(self) -> Rect:
        f = self.faces
        return Rect(f.x + f.w / 2, f.y, f.w / 2, f.h)

    @property
    def timeline(self) -> Rect:
        """The scrub bar along the bottom of the face views."""
        f = self.faces
        return Rect(f.x + 10, f.y + f.h - 16, f.w - 20, 10)

    def timeline_fraction(self, px: float) -> float:
        """Where along the take a press at x = ``px`` on the timeline points, 0..1."""
        t = self.timeline
        return max(0.0, min(1.0, (px - t.x) / t.w)) if t.w > 0 else 0.0

    def rows_visible(self) -> int:
        return max(0, int((self.panel.h - 34) // ROW_HEIGHT))

    def row(self, i: int) -> Rect:
        """The i-th slider's row (label above, track below)."""
        return Rect(0, 30 + i * ROW_HEIGHT, self.panel.w, ROW_HEIGHT)

    def track(self, i: int) -> Rect:
        """The i-th slider's track: the full range -limit .. +limit runs from its left to its right end."""
        r = self.row(i)
        return Rect(r.x + TRACK_MARGIN, r.y + 20, r.w - 2 * TRACK_MARGIN, 10)

    def value_x(self, i: int, value: float, limit: float) -> float:
        """The x pixel of ``value`` on slider ``i`` whose ends are +-``limit``."""
        t = self.track(i)
        frac = 0.5 + 0.5 * max(-1.0, min(1.0, value / limit)) if limit > 0 else 0.5
        return t.x + frac * t.w

    def slider_at(self, px: float, py: float) -> int | None:
        """Which slider a press at (px, py) grabs: its row, anywhere on it, or None."""
        if not self.panel.contains(px, py):
            return None
        for i in range(min(self.k, self.rows_visible())):
            if self.row(i).contains(px, py):
                return i
        return None

    def slider_value(self, i: int, px: float, limit: float) -> float:
        """The value in sigma that the mouse at x = ``px`` sets on slider ``i`` (clipped to the limits)."""
        t = self.track(i)
        frac = (px - t.x) / t.w if t.w > 0 else 0.5
        frac = max(0.0, min(1.0, frac))
        return (2.0 * frac - 1.0) * limit

    def face_at(self, px: float, py: float) -> str | None:
        """``"left"`` or ``"right"`` for a point over a face view, else None."""
        if self.left_face.contains(px, py):
            return "left"
        if self.right_face.contains(px, py):
            return "right"
        return None


KEYS: tuple[tuple[str, str], ...] = (
    ("Space", "play / pause the capture (or the take)"),
    ("R", "record: a count-in, then a take; over a take, a pass of the mapped components"),
    ("L", "loop on / off"),
    ("I / O / P", "punch in / punch out here / clear the punch range"),
    ("click the timeline", "scrub"),
    ("Left / Right", "step one frame (Shift: ten)"),
    ("Home", "back to the first frame"),
    ("0", "reset to the mean face"),
    ("Backspace", "release every slider back to playback"),
    ("drag a slider", "hold that component (right-click: release it)"),
    ("W", "draw mode: surface / wireframe / both"),
    ("M", "markers on / off"),
    ("C", "valid-space clamp on / off"),
    ("drag a face / wheel", "orbit / zoom;  V resets the view"),
    ("E", "edit mode for the new face (right)"),
    ("Tab / Shift+Tab", "edit mode: select the component to edit (or the mean)"),
    ("drag a marker", "edit mode: move it; its mirror follows (Shift: alone)"),
    ("Ctrl+Z / Ctrl+Y", "undo / redo an edit (outside edit mode: undo the last pass)"),
    ("Ctrl+S / Ctrl+O", "save / load the new face"),
    ("H or F1", "show / hide these keys"),
    ("Esc or Q", "quit"),
)
"""The key bindings, shown by the help overlay and the README."""


# ------------------------------------------------------------------------------------------------ text layout
Measure = Callable[[str, bool], tuple[int, int]]
"""``measure(text, small) -> (width, height)`` in pixels: the font's metrics (pygame's ``Font.size``)."""
ELLIPSIS = "\u2026"


@dataclass(frozen=True)
class TextRow:
    """One line of text as drawn: its string, where it goes (its rectangle is the rendered text's), which font
    and a colour (RGBA)."""

    text: str
    rect: Rect
    small: bool = False
    color: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)


@dataclass(frozen=True)
class TextBox:
    """A box of the window (the help overlay, the panel, the status line) and the text rows drawn in it."""

    name: str
    rect: Rect
    rows: tuple[TextRow, ...]


def text_row(
    measure: Measure, text: str, x: float, y: float, small: bool = False, color=(1.0, 1.0, 1.0, 1.0)
) -> TextRow:
    """A row of ``text`` with its top left at (x, y), its rectangle measured."""
    w, h = measure(text or " ", small)
    return TextRow(text, Rect(x, y, w, h), small, color)


def fit_text(text: str, width: float, measure: Measure, small: bool = False) -> str:
    """``text``, or as much of it as fits in ``width`` pixels followed by an ellipsis (empty when not even the
    ellipsis fits)."""
    if measure(text or " ", small)[0] <= width:
        return text
    lo, hi = 0, len(text)  # the longest prefix that fits with the ellipsis: binary search
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if measure(text[:mid].rstrip() + ELLIPSIS, small)[0] <= width:
            lo = mid
        else:
            hi = mid - 1
    out = text[:lo].rstrip() + ELLIPSIS
    return out if measure(out, small)[0] <= width else ""


def wrap_text(text: str, width: float, measure: Measure, small: bool = False) -> list[str]:
    """``text`` broken at spaces into lines no wider than ``width`` pixels (a word too long for a line of its own
    is cut with an ellipsis)."""
    if measure(text or " ", small)[0] <= width:
        return [text]
    lines: list[str] = []
    line = ""
    for word in text.split():
        trial = f"{line} {word}" if line else word
        if measure(trial, small)[0] <= width:
            line = trial
            continue
        if line:
            lines.append(line)
        line = fit_text(word, width, measure, small)
    if line or not lines:
        lines.append(line)
    return lines


HELP_MARGIN = 10
"""The least gap (pixels) between the help overlay and the window's edges."""
HELP_PAD = 14
HELP_GAP = 24
"""Between the help overlay's key column and its description column."""
HELP_TITLE = (0.98, 0.85, 0.35, 1.0)
HELP_KEY = (0.92, 0.93, 0.95, 1.0)
HELP_DESC = (0.62, 0.65, 0.70, 1.0)


def help_layout(
    width: int, height: int, measure: Measure, keys: Sequence[tuple[str, str]] | None = None
) -> TextBox:
    """The help overlay in a ``width`` x ``height`` window: a box sized to its rows as the font measures them,
    centred. Descriptions too wide for the window wrap onto more lines; rows too many for its height take the
    small font, and if they still do not fit the last row says how many more there are."""
    keys = KEYS if keys is None else keys
    room_w = max(width - 2 * HELP_MARGIN, 1)
    room_h = max(height - 2 * HELP_MARGIN, 1)
    title = "keys"
    for small in (False, True):
        line_h = measure("Ag", small)[1] + (7 if not small else 4)
        key_w = max(measure(k, small)[0] for k, _ in keys)
        key_w = min(key_w, max(room_w // 3, 1))
        desc_room = max(room_w - 2 * HELP_PAD - key_w - HELP_GAP, 1)
        lines = [([fit_text(k, key_w, measure, small)], wrap_text(d, desc_room, measure, small)) for k, d in keys]
        title_h = measure(title, small)[1] + 10
        n_lines = sum(max(len(d), 1) for _, d in lines)
        box_h = HELP_PAD // 2 + title_h + n_lines * line_h + HELP_PAD // 2
        if box_h <= room_h:
            break
    desc_w = max(measure(line or " ", small)[0] for _, d in lines for line in d)
    box_w = min(2 * HELP_PAD + key_w + HELP_GAP + desc_w, room_w)
    max_lines = max(int((room_h - HELP_PAD - title_h) // line_h), 0)
    box_h = min(box_h, HELP_PAD // 2 + title_h + max_lines * line_h + HELP_PAD // 2)
    x0 = max((width - box_w) / 2, HELP_MARGIN)
    y0 = max((height - box_h) / 2, HELP_MARGIN)
    x_key, x_desc = x0 + HELP_PAD, x0 + HELP_PAD + key_w + HELP_GAP
    rows = [text_row(measure, title, x_key, y0 + HELP_PAD // 2 + 1, small, HELP_TITLE)]
    y = y0 + HELP_PAD // 2 + title_h
    if n_lines > max_lines:  # keep whole keys and a last line that says how many are left out
        kept, used = 0, 0
        while kept < len(lines) and used + len(lines[kept][1]) <= max_lines - 1:
            used += len(lines[kept][1])
            kept += 1
    else:
        kept = len(lines)
    for key, desc in lines[:kept]:
        rows.append(text_row(measure, key[0], x_key, y + 1, small, HELP_KEY))
        for line in desc:
            rows.append(text_row(measure, line, x_desc, y + 1, small, HELP_DESC))
            y += line_h
    if kept < len(lines) and max_lines > 0:
        more = fit_text(
            f"and {len(lines) - kept} more keys: enlarge the window", box_w - 2 * HELP_PAD, measure, small
        )
        rows.append(text_row(measure, more, x_key, y + 1, small, HELP_DESC))
    return TextBox("help", Rect(x0, y0, box_w, box_h), tuple(rows))
