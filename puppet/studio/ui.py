"""The window's layout and controls as geometry: where the faces, sliders and status line go, and hit tests.

Pure arithmetic on pixel rectangles (origin at the top left, as pygame reports the mouse), so the window's
behaviour under the mouse is tested without a display.
"""

from __future__ import annotations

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
