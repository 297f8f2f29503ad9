"""The studio window (pygame + moderngl): the captured face and the new face side by side, played and varied.

Left, the captured subject's PCA face; right, the new face (the fox by default), both driven by the same
coefficients. The capture plays back, a slider per component holds a coefficient, and in edit mode the new face's
mean and components are dragged into shape. Time comes from an injected clock, so a scripted run is repeatable.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from puppet.face.editor import FaceEditor
from puppet.face.model import FaceModel
from puppet.live.playback import Playback
from puppet.studio.state import StudioState, mapped_controls
from puppet.studio.ui import Layout, Rect, TextBox, TextRow, fit_text, help_layout, text_row

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

PANEL_BG = (0.13, 0.14, 0.16, 1.0)
TRACK = (0.30, 0.32, 0.36, 1.0)
HELD = (0.95, 0.62, 0.25, 1.0)
FOLLOW = (0.45, 0.70, 0.95, 1.0)
TEXT = (0.92, 0.93, 0.95, 1.0)
DIM = (0.62, 0.65, 0.70, 1.0)
SELECT = (0.98, 0.85, 0.35, 1.0)
VIEW_BG = (0.22, 0.24, 0.28)
"""The face views' background (sRGB), the colour the whole window is cleared to before the panel is drawn over
it: a clear of part of a framebuffer costs a software rasteriser a draw over its pixels, a whole one next to
nothing (each view its own tint, as before, cost 3.5 ms a frame)."""
EDIT_SHOW_SIGMA = 2.0
"""While a component is being edited, the new face shows it at this many sigma so its displacement can be seen."""
PICK_RADIUS = 14.0
"""How near (pixels) a press must be to a marker to grab it in edit mode."""
DRAW_MODES = ("surface", "wire", "both")
TARGET_FPS = 60.0
"""The frame rate the window holds on software GL by drawing the face views at a lower resolution."""
MIN_SCALE = 0.5
"""The lowest resolution (a fraction of the window's) the face views are drawn at to hold :data:`TARGET_FPS`."""


def next_scale(scale: float, fps: float, target: float = TARGET_FPS, floor: float = MIN_SCALE) -> float:
    """The face views' next resolution (a fraction of the window's) from the frame rate they held at ``scale``:
    down when short of ``target`` (the pixels' share of a frame goes with the square of the scale), up again,
    a step at a time, when there is a fifth to spare; in steps of 0.05, so a steady frame rate holds it still."""
    if fps <= 0:
        return scale
    if fps < 0.95 * target:
        new = scale * max(0.8, (fps / target) ** 0.5)
    elif fps > 1.2 * target:
        new = scale + 0.05
    else:
        return scale
    return float(min(1.0, max(floor, round(new / 0.05) * 0.05)))


@dataclass
class ScaleGovernor:
    """The face views' resolution, chosen from the frame rates measured at each: :func:`next_scale`'s steps,
    except that a step down is not taken where a lower resolution was measured no faster (on a software
    rasteriser whose cost goes with the triangles rather than the pixels, drawing the views smaller and
    stretching them can cost what it saves), and a higher resolution measured about as fast is gone back to.
    A step down that does not pay is followed by one look at the floor, which can (on llvmpipe the views'
    stretch costs what a little less resolution saves, but half the resolution saves more). What was measured
    is forgotten after ``memory`` steps, so a change of load is found again."""

    target: float = TARGET_FPS
    floor: float = MIN_SCALE
    memory: int = 40
    seen: dict[float, tuple[float, int]] = field(default_factory=dict)
    steps: int = 0

    def step(self, scale: float, fps: float) -> float:
        """The next resolution, ``fps`` having been measured at ``scale``."""
        if fps <= 0:
            return scale
        self.steps += 1
        self.seen[round(scale, 2)] = (fps, self.steps)
        self.seen = {s: v for s, v in self.seen.items() if self.steps - v[1] <= self.memory}
        higher = [s for s, (f, _) in self.seen.items() if s > scale + 1e-9 and f >= 0.95 * fps]
        if higher:  # as fast with more pixels: the sharper picture
            return max(higher)
        new = next_scale(scale, fps, self.target, self.floor)
        if new < scale:
            lower = [f for s, (f, _) in self.seen.items() if s <= new + 1e-9]
            if lower and max(lower) < 1.05 * fps:  # measured: drawing a little smaller does not pay here
                # but the floor may: the stretch costs the same at any scale, the pixels saved go as its square
                return self.floor if round(self.floor, 2) not in self.seen else scale
        return new


@dataclass
class Drag:
    """What the mouse is dragging: a slider, a face's camera, or a marker of the new face."""

    kind: str  # "slider", "orbit", "marker"
    index: int = -1
    side: str = ""
    last: tuple[float, float] = (0.0, 0.0)
    mirror: bool = True


def open_display(pygame, size, flags: int, vsync: bool) -> None:
    """``pygame.display.set_mode`` with vsync when it can have it; pygame's warning that vsync is not available
    (a Python warning, several lines once formatted) becomes one plain line on stderr."""
    import sys
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            pygame.display.set_mode(size, flags, vsync=1 if vsync else 0)
        except pygame.error:
            pygame.display.set_mode(size, flags)
    if any("vsync" in str(w.message).lower() for w in caught):
        print("facepuppet: warning: no vsync for OpenGL here: frames are paced by the clock", file=sys.stderr)
    for w in caught:
        if "vsync" not in str(w.message).lower():
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


class StudioWindow:
    """The interactive studio. ``run()`` opens the loop; tests call ``frame(events, dt)`` themselves.

    ``adaptive`` (default: on a software rasteriser, in a window) draws rig faces at their level of detail and
    scales the face views' resolution to hold :data:`TARGET_FPS` (see :func:`next_scale`); False draws every
    triangle at every pixel, as the offscreen window for pictures and videos does."""

    def __init__(
        self,
        model: FaceModel,
        new_face: FaceModel | None = None,
        scores: np.ndarray | None = None,
        rate: float = 15.0,
        size: tuple[int, int] = (1280, 720),
        levels: int = 3,
        face_path: str | Path = "new_face.npz",
        clock: Callable[[], float] = time.perf_counter,
        vsync: bool = True,
        offscreen: bool = False,
        rig=None,
        library: str | Path | None = None,
        adaptive: bool | None = None,
        senders=None,
        head: np.ndarray | None = None,
        character=None,
    ) -> None:
        import moderngl
        import pygame

        from puppet.render.camera import Camera
        from puppet.render.gl import FaceRenderer
        from puppet.render.offscreen import release_egl_thread
        from puppet.studio.overlay import Overlay

        pygame.font.init()
        self.pygame = pygame
        self.offscreen = offscreen
        self.pads = None
        if offscreen:
            # the same window drawn into a framebuffer of a headless (EGL) context: pictures and videos of the
            # studio on a machine with no display
            from puppet.render.offscreen import create_context

            self.ctx = create_context()
            self.size = (int(size[0]), int(size[1]))
            self.target = self.ctx.framebuffer(
                color_attachments=[self.ctx.renderbuffer(self.size, 4)],
                depth_attachment=self.ctx.depth_renderbuffer(self.size),
            )
        else:
            release_egl_thread()
            from devices.gamepad import GamepadHub

            # the window's thread now owns SDL's event queue: gamepads are fed from handle(), not their own thread
            self.pads = GamepadHub.get()
            self.pads.use_window()
            pygame.display.init()
            for attr, value in (
                (pygame.GL_CONTEXT_MAJOR_VERSION, 3),
                (pygame.GL_CONTEXT_MINOR_VERSION, 3),
                (pygame.GL_CONTEXT_PROFILE_MASK, pygame.GL_CONTEXT_PROFILE_CORE),
            ):
                pygame.display.gl_set_attribute(attr, value)
            flags = pygame.OPENGL | pygame.DOUBLEBUF | pygame.RESIZABLE
            open_display(pygame, size, flags, vsync)
            pygame.display.set_caption("facepuppet studio")
            self.ctx = moderngl.create_context(require=330)
            self.size = pygame.display.get_window_size()
            self.target = self.ctx.screen
        from puppet.face.faces import is_mesh_face

        self.model = model
        self.editor = FaceEditor(new_face if new_face is not None else model)
        # a bound mesh is drawn as it is and not edited here (its vertices are not the markers)
        self.mesh_face = new_face if new_face is not None and is_mesh_face(new_face) else None
        # the performer's character (puppet.face.character.Character) takes the right side: its targets' weights
        # from the coefficients, its head turned by the capture's head rotation
        self.character = character.bind(model) if character is not None else None
        self.face_path = Path(face_path)
        if scores is None:
            scores = np.zeros((1, model.k), dtype=np.float32)
        self.state = StudioState(model, Playback(np.asarray(scores, dtype=np.float32), rate))
        self.rig = rig  # a puppet.live.LiveRig: devices, their mapping and the engine
        self._nonfinite_said: set[str] = set()
        self.senders = senders  # puppet.export.send.Senders: each drawn frame goes out live (--send)
        self.capture_head = head  # (N, 3) yaw, pitch, roll of the capture's head, sent with its frames
        from puppet.takes.library import take_metadata
        from puppet.takes.recorder import PassRecorder

        if rig is not None:
            meta = take_metadata(
                model, rig.mapping, rig.specs, rig.engine.rate, device_names=[d.name for d in rig.devices]
            )
        else:
            meta = {"model_sha256": model.hash(), "k": model.k}
        meta["source"] = model.metadata.get("source")
        self.recorder = PassRecorder(model.k, meta)
        self.library = None
        if library is not None:
            # every recording goes to a crash-safe journal in the take library as it is made
            from puppet.takes.library import TakeLibrary

            self.library = TakeLibrary(library)
            self.recorder.sink_factory = lambda m: self.library.create(m, model.k)
        self.capture_playback = self.state.playback
        from puppet.render.gl import software_gl

        # on software GL a window draws rig faces at their level of detail and scales its face views to hold
        # the frame rate (pictures and videos, drawn offscreen, keep every triangle and pixel)
        self.adaptive = software_gl(self.ctx) and not offscreen if adaptive is None else bool(adaptive)
        self.overlap = self.adaptive
        """Whether a frame hands the heads to the GL driver (``glFlush``) before laying out the panel, so that a
        software rasteriser draws them on its own threads meanwhile (on when ``adaptive``)."""
        self.render_scale = 1.0
        """The resolution the face views are drawn at, as a fraction of the window's: 1 draws every pixel; below
        1 the views are drawn smaller and stretched over their viewports. Adjusted every half second while
        ``adaptive``; set it (and ``adaptive`` False) to fix it."""
        self._scaled: tuple | None = None
        self._upscale: tuple | None = None
        self.left = FaceRenderer(self.ctx, model, levels=levels, lod=self.adaptive)
        self.right = FaceRenderer(self.ctx, self._right_model(), levels=levels, lod=self.adaptive)
        self._revision = self.editor.revision
        lo = np.minimum(*(r.mesh.bounds()[0] for r in (self.left, self.right)))
        hi = np.maximum(*(r.mesh.bounds()[1] for r in (self.left, self.right)))
        self._bounds = (lo, hi)
        self._side_bounds = {"left": self._bounds, "right": self._bounds}
        if self.character is not None:  # a character, in its own units and size, is framed alone
            self._side_bounds = {"left": self.left.mesh.bounds(), "right": self.right.mesh.bounds()}
        # a three-quarter view, so that depth (the fox's muzzle, protruding lips) reads at first sight
        self.cameras = {"left": Camera(yaw=22.0, pitch=6.0), "right": Camera(yaw=22.0, pitch=6.0)}
        self.overlay = Overlay(self.ctx)
        self.draw_mode = 0
        self.show_markers = False
        self.show_help = False
        self.edit_mode = False
        self.edit_component: int | None = None  # None edits the mean
        self.drag: Drag | None = None
        self.message = ""
        self._message_until = 0.0
        self.clock = clock
        self.running = True
        self.frames_drawn = 0
        self._fps = 0.0
        self._governor = ScaleGovernor()
        self._fps_t = clock()
        self._fps_n = 0
        self._last = clock()
        self._frame_cameras()

    def _right_model(self) -> FaceModel:
        """What the right face draws: the character or the mesh face as it is, else the editor's new face."""
        if self.character is not None:
            return self.character.face
        return self.mesh_face if self.mesh_face is not None else self.editor.to_model()

    def right_pose(self) -> np.ndarray | None:
        """The character's model matrix this frame: its head turned by the capture's head rotation at the
        playback's frame while the capture plays (None for no character, no head rotation, or the mean face)."""
        heads = self.capture_head
        pb = self.state.playback
        if self.character is None or heads is None or not len(heads) or self.state.at_mean:
            return None
        if pb is not self.capture_playback:
            return None
        return self.character.head_pose(heads[min(pb.frame, len(heads) - 1)])

    # ------------------------------------------------------------------ geometry
    @property
    def layout(self) -> Layout:
        return Layout(self.size[0], self.size[1], self.model.k)

    def viewport(self, side: str) -> tuple[int, int, int, int]:
        """GL viewport (x, y from the bottom, w, h) of a face view."""
        r = self.layout.left_face if side == "left" else self.layout.right_face
        return (int(r.x), int(self.size[1] - r.y - r.h), int(r.w), int(r.h))

    def _frame_cameras(self) -> None:
        for side, cam in self.cameras.items():
            lo, hi = self._side_bounds[side]
            vp = self.viewport(side)
            cam.frame(lo, hi, vp[2] / max(vp[3], 1), margin=1.3)

    def coefficients(self) -> np.ndarray:
        """What both faces show this frame (the right one shows the edited component raised in edit mode)."""
        return self.state.coefficients()

    def right_coefficients(self) -> np.ndarray:
        """What the right face shows: a character's target weights, else the coefficients (the edited component
        raised in edit mode)."""
        if self.character is not None:
            return self.character.weights(self.coefficients())
        c = self.coefficients().copy()
        if self.edit_mode and self.edit_component is not None:
            c[self.edit_component] = EDIT_SHOW_SIGMA
        return c

    def marker_pixels(self, side: str = "right") -> np.ndarray:
        """Window pixel positions (M, 2) of a face's markers as drawn now (a character has none)."""
        if side == "right" and self.character is not None:
            return np.zeros((0, 2))
        if side == "right":
            pts = self.editor.markers(self.right_coefficients())
        else:
            pts = self.model.markers(self.coefficients())
        return self.cameras[side].project(pts, self.viewport(side), self.size[1])

    def pick_marker(self, px: float, py: float) -> int | None:
        """The new face's marker under the mouse (within PICK_RADIUS pixels), or None."""
        pix = self.marker_pixels("right")
        if not len(pix):
            return None
        d = np.hypot(pix[:, 0] - px, pix[:, 1] - py)
        i = int(np.argmin(d))
        return i if d[i] <= PICK_RADIUS else None

    def _screen_to_world(self, side: str, dx: float, dy: float, at: np.ndarray) -> np.ndarray:
        """A mouse motion of (dx, dy) pixels as a world motion in the view plane through point ``at``."""
        cam = self.cameras[side]
        view = cam.view()
        right, up = view[0, :3], view[1, :3]
        depth = float(np.linalg.norm(at - cam.eye))
        vp = self.viewport(side)
        per_pixel = 2.0 * depth * np.tan(np.radians(cam.fov) / 2.0) / max(vp[3], 1)
        return (dx * right - dy * up) * per_pixel

    def say(self, text: str, seconds: float = 3.0) -> None:
        """Show a message in the status line for a while."""
        self.message = text
        self._message_until = self.clock() + seconds

    # ------------------------------------------------------------------ events
    def handle(self, event) -> None:
        """Apply one pygame event to the studio."""
        pg = self.pygame
        if self.pads is not None:
            self.pads.feed(event)  # joystick and controller events go to the gamepad devices
        if event.type == pg.QUIT:
            self.running = False
        elif event.type == pg.VIDEORESIZE or event.type == getattr(pg, "WINDOWSIZECHANGED", -1):
            self.size = pg.display.get_window_size()
            self._frame_cameras()
        elif event.type == pg.KEYDOWN:
            if not self._fader_key(event, True):
                self._key(event)
        elif event.type == pg.KEYUP:
            self._fader_key(event, False)
        elif event.type == pg.MOUSEBUTTONDOWN:
            self._press(event)
        elif event.type == pg.MOUSEMOTION:
            self._motion(event)
        elif event.type == pg.MOUSEBUTTONUP:
            self._release(event)
        elif event.type == pg.MOUSEWHEEL:
            side = self.layout.face_at(*pg.mouse.get_pos()) or "left"
            for s in ("left", "right") if not pg.key.get_mods() & pg.KMOD_SHIFT else (side,):
                self.cameras[s].zoom(0.9 ** float(event.y))

    def _record_frame(self, dt: float) -> None:
        """Record this frame: for a new take with live devices, every engine step that came due since the last
        frame (its coefficients and the events it used), so that a take is the same at any display rate (several
        steps in a slow frame, none in a fast one); otherwise the frame as shown."""
        rec = self.recorder
        if rec.state == "idle":
            return
        take_time = self.state.playback._t if rec.overdubbing else None
        if self.rig is not None and rec.state == "recording" and not rec.overdubbing:
            # a fresh take from live devices is the engine's steps, whatever the display rate
            latest = self.state.live
            started = False
            try:
                for t, c, used in self.rig.last_steps:
                    self.state.live = c
                    started |= rec.tick(self.rig.engine.period, None, self.coefficients(), used, now=t)
            finally:
                self.state.live = latest
        else:
            # the count-in in display time; an overdub pass frame by frame, on the take playing underneath
            events = self.rig.last_events if self.rig is not None else None
            now = self.rig.clock() if self.rig is not None else None
            started = rec.tick(dt, take_time, self.coefficients(), events, now=now)
        if started and rec.overdubbing:
            self.state.playback.playing = True  # the take underneath plays while the pass records
            self.state.at_mean = False

    def _send_frame(self) -> None:
        """Queue the frame about to be drawn on the live senders, with the capture's head rotation while the
        capture plays; a sender's error shows once in the status line."""
        if not self.senders:
            return
        pb = self.state.playback
        head = None
        heads = self.capture_head
        if heads is not None and len(heads) and pb is self.capture_playback:
            head = heads[min(pb.frame, len(heads) - 1)]
        self.senders.send(pb.time, self.coefficients(), head)
        for err in self.senders.new_errors():
            self.say(err.split("; ")[0], seconds=8.0)

    def _poll_rig(self) -> None:
        if self.rig is not None:
            self.state.live = self.rig.poll(recording=self.recorder.state == "recording")
            self.state.live_mask = self.rig.active
            # a device that sends NaN or infinities: its values are dropped; said once per device
            for dev in self.rig.engine.stats.nonfinite:
                if dev not in self._nonfinite_said:
                    self._nonfinite_said.add(dev)
                    self.say(f"{dev} sent a non-finite value (NaN or inf): dropped, and counted", seconds=6.0)

    def _fader_key(self, event, down: bool) -> bool:
        """Keys 1-8 play the keyboard fader box when one is open (Shift lowers); True when used."""
        pg = self.pygame
        kb = self.rig.keyboard() if self.rig is not None else None
        if kb is None or not pg.K_1 <= event.key <= pg.K_8:
            return False
        direction = (-1 if event.mod & pg.KMOD_SHIFT else 1) if down else 0
        kb.key(event.key - pg.K_1, direction)
        return True

    def _key(self, event) -> None:
        pg = self.pygame
        ctrl = event.mod & pg.KMOD_CTRL
        shift = event.mod & pg.KMOD_SHIFT
        k = event.key
        st = self.state
        if k in (pg.K_ESCAPE, pg.K_q) and not ctrl:
            if self.show_help and k == pg.K_ESCAPE:
                self.show_help = False
            else:
                self.running = False
        elif k == pg.K_SPACE:
            st.toggle_play()
        elif k == pg.K_RIGHT:
            st.step(10 if shift else 1)
        elif k == pg.K_LEFT:
            st.step(-10 if shift else -1)
        elif k == pg.K_HOME:
            st.home()
        elif k in (pg.K_0, pg.K_KP0):
            st.reset_to_mean()
            self.say("mean face")
        elif k == pg.K_BACKSPACE:
            st.release()
            self.say("sliders released")
        elif k in (pg.K_h, pg.K_F1):
            self.show_help = not self.show_help
        elif k == pg.K_w:
            self.draw_mode = (self.draw_mode + 1) % len(DRAW_MODES)
        elif k == pg.K_m:
            self.show_markers = not self.show_markers
        elif k == pg.K_c and not ctrl:
            st.clamp = not st.clamp
            self.say(f"valid-space clamp {'on' if st.clamp else 'off'}")
        elif k == pg.K_v:
            for cam in self.cameras.values():
                cam.reset()
        elif k == pg.K_e and self.character is not None:
            self.say("a character is played, not edited here: shape it in its own tool and export it again")
        elif k == pg.K_e and self.mesh_face is not None:
            self.say("a mesh face cannot be edited here: rebind it with facepuppet retarget")
        elif k == pg.K_e:
            self.edit_mode = not self.edit_mode
            self.show_markers = self.show_markers or self.edit_mode
            self.say("edit mode: drag the new face's markers" if self.edit_mode else "edit mode off")
        elif k == pg.K_TAB:
            order: list[int | None] = [None, *range(self.model.k)]
            i = order.index(self.edit_component)
            self.edit_component = order[(i + (-1 if shift else 1)) % len(order)]
            what = "the mean" if self.edit_component is None else f"PC{self.edit_component + 1}"
            self.say(f"editing {what}")
        elif ctrl and k == pg.K_z and not self.edit_mode and self.recorder.overdubbing:
            ok = self.recorder.undo_pass()
            self._show_take(keep_time=True)
            self.say("last pass undone" if ok else "no pass to undo")
        elif ctrl and k == pg.K_z:
            self.say("undone" if self.editor.undo() else "nothing to undo")
        elif k == pg.K_r and not ctrl:
            self._record_key()
        elif k == pg.K_l and not ctrl:
            pb = self.state.playback
            pb.loop = not pb.loop
            self.say(f"loop {'on' if pb.loop else 'off'}")
        elif k == pg.K_i and not ctrl:
            t = self.state.playback.time
            hi = self.recorder.punch[1] if self.recorder.punch else float("inf")
            self.recorder.punch = (t, max(hi, t))
            self.say(f"punch in at {t:.2f} s")
        elif k == pg.K_o and not ctrl:
            t = self.state.playback.time
            lo = self.recorder.punch[0] if self.recorder.punch else 0.0
            self.recorder.punch = (min(lo, t), t)
            self.say(f"punch out at {t:.2f} s")
        elif k == pg.K_p and not ctrl:
            self.recorder.punch = None
            self.say("punch range cleared")
        elif ctrl and k == pg.K_y:
            self.say("redone" if self.editor.redo() else "nothing to redo")
        elif ctrl and k == pg.K_s and (self.mesh_face is not None or self.character is not None):
            self.say("a mesh face is not edited here: nothing to save")
        elif ctrl and k == pg.K_s:
            self.editor.save(self.face_path)
            self.say(f"new face saved to {self.face_path}")
        elif ctrl and k == pg.K_o:
            self.load_face(self.face_path)

    def _scrub(self, x: float) -> None:
        pb = self.state.playback
        self.state.at_mean = False
        pb.seek(int(round(self.layout.timeline_fraction(x) * max(pb.n_frames - 1, 0))))

    def _draw_timeline(self) -> None:
        ov, t, pb = self.overlay, self.layout.timeline, self.state.playback
        ov.rect(t.x, t.y + 3, t.w, 4, (0.12, 0.13, 0.15, 0.85))
        frac = pb.frame / max(pb.n_frames - 1, 1)
        colour = (0.90, 0.25, 0.25, 1.0) if self.recorder.state == "recording" else FOLLOW
        ov.rect(t.x, t.y + 3, t.w * frac, 4, colour)
        if self.recorder.punch and pb.n_frames:
            total = pb.n_frames / pb.rate
            lo, hi = (min(max(v / total, 0.0), 1.0) for v in self.recorder.punch)
            ov.rect(t.x + lo * t.w, t.y, max((hi - lo) * t.w, 2), 10, (0.95, 0.62, 0.25, 0.45))
        ov.rect(t.x + t.w * frac - 2, t.y, 4, 10, TEXT)

    def _record_key(self) -> None:
        rec = self.recorder
        if rec.state == "idle":
            mask = self.rig.driven if self.rig is not None else None
            rec.toggle(mask)
            if rec.overdubbing and self.recorder.punch:
                self.state.playback.seek(int(self.recorder.punch[0] * self.state.playback.rate))
            what = "overdub of the mapped components" if rec.overdubbing else "a new take"
            self.say(f"count-in: {what}")
        else:
            take = rec.toggle()
            if take is not None:
                self._show_take(keep_time=False)
                saved = ""
                if self.library is not None and rec.stack.layers:
                    # the take with every pass applied, as a take of its own beside the passes' journals
                    from puppet.takes.journal import write_take

                    slate = self.library.next_slate()
                    take.metadata["slate"] = slate
                    write_take(take, self.library.path_for(slate))
                    saved = f", saved as {slate}"
                elif self.library is not None:
                    saved = f", saved as {take.slate}"
                self.say(
                    f"take: {take.n_frames} frames, {take.duration:.2f} s, {len(rec.stack.layers)} passes{saved}"
                )

    def _show_take(self, keep_time: bool) -> None:
        """Play the recorded take (all passes applied) instead of the capture."""
        take = self.recorder.take
        if take is None:
            return
        old = self.state.playback
        pb = Playback(take.coeffs, take.rate, loop=old.loop)
        pb.seek(old.frame if keep_time else 0)
        self.state.playback = pb
        self.state.release()
        self.state.at_mean = False

    def load_face(self, path: str | Path) -> None:
        """Replace the new face by a face file (an edited face or any model with the same markers)."""
        from puppet.face.faces import faces_match, is_mesh_face
        from puppet.face.model import ModelError

        if self.character is not None:
            self.say("the right side plays the character; open a new face with perform --face, not --character")
            return
        try:
            face = FaceModel.load(path)
            editor = FaceEditor(face)
        except (ModelError, OSError, ValueError) as exc:
            self.say(f"cannot load {path}: {exc}")
            return
        if not faces_match(face, self.model):
            self.say(f"{path}: its markers or components do not match the captured face")
            return
        self.editor = editor
        self.mesh_face = face if is_mesh_face(face) else None
        if self.mesh_face is not None:
            self.edit_mode = False
        self._revision = -1
        self.say(f"new face loaded from {path}")

    def _press(self, event) -> None:
        pg = self.pygame
        x, y = event.pos
        lay = self.layout
        if event.button == 1 and (lay.timeline.contains(x, y) or lay.timeline.contains(x, y + 3)):
            self.drag = Drag("scrub", last=(x, y))
            self._scrub(x)
            return
        slider = lay.slider_at(x, y)
        if slider is not None:
            if event.button == 1:
                self.drag = Drag("slider", slider, last=(x, y))
                self.state.set_slider(slider, lay.slider_value(slider, x, float(self.state.limits[slider])))
            elif event.button == 3:
                self.state.release(slider)
            return
        side = lay.face_at(x, y)
        if side is None or event.button != 1:
            return
        if self.edit_mode and side == "right":
            m = self.pick_marker(x, y)
            if m is not None:
                self.editor.begin_stroke()
                mirror = not (pg.key.get_mods() & pg.KMOD_SHIFT)
                self.drag = Drag("marker", m, side, (x, y), mirror)
                return
        self.drag = Drag("orbit", side=side, last=(x, y))

    def _motion(self, event) -> None:
        d = self.drag
        if d is None:
            return
        x, y = event.pos
        dx, dy = x - d.last[0], y - d.last[1]
        d.last = (x, y)
        if d.kind == "scrub":
            self._scrub(x)
        elif d.kind == "slider":
            self.state.set_slider(d.index, self.layout.slider_value(d.index, x, float(self.state.limits[d.index])))
        elif d.kind == "orbit":
            for cam in {id(c): c for c in self.cameras.values()}.values():
                cam.orbit(-dx * 0.4, dy * 0.4)
        elif d.kind == "marker":
            at = self.editor.markers(self.right_coefficients())[d.index]
            delta = self._screen_to_world("right", dx, dy, at)
            if self.edit_component is None:
                self.editor.move_marker(d.index, delta, mirror=d.mirror)
            else:
                self.editor.move_component(self.edit_component, d.index, delta / EDIT_SHOW_SIGMA, mirror=d.mirror)

    def _release(self, event) -> None:
        if self.drag is not None and self.drag.kind == "marker":
            self.editor.end_stroke()
        self.drag = None

    # ------------------------------------------------------------------ drawing
    def draw(self) -> None:
        """Draw one frame into the window's back buffer."""
        import moderngl

        from puppet.render.gl import gl_flush

        ctx = self.ctx
        w, h = self.size
        if self.editor.revision != self._revision:
            self.right.update_face(self._right_model())
            self._revision = self.editor.revision
        mode = DRAW_MODES[self.draw_mode]
        draw_as = "wire" if mode == "wire" else "surface"
        markers = self.show_markers or mode == "both"
        faces = (
            ("left", self.left, self.coefficients()),
            ("right", self.right, self.right_coefficients()),
        )
        poses = {"left": None, "right": self.right_pose()}
        for _, renderer, coeffs in faces:
            # the blend passes first: run mid-frame, they make a software rasteriser flush a half-drawn frame
            renderer.prepare(coeffs, draw_as, markers)
        scale = self.render_scale
        views = []
        if scale < 1.0:  # each view drawn into a framebuffer of its own, that view's size at this scale
            for side, _, _ in faces:
                _, _, vw, vh = self.viewport(side)
                views.append((max(1, round(vw * scale)), max(1, round(vh * scale))))
            targets, up, up_vao = self._scaled_target(views)
        else:
            self.target.use()
            ctx.viewport = (0, 0, w, h)
            ctx.clear(*VIEW_BG, 1.0, depth=1.0)
        for i, (side, renderer, coeffs) in enumerate(faces):
            vp = self.viewport(side)
            if scale < 1.0:
                targets[i][0].use()
                vp = (0, 0, *views[i])
                ctx.viewport = vp
                ctx.clear(*VIEW_BG, 1.0, depth=1.0)  # the whole framebuffer: a clear, not a draw
            renderer.draw(coeffs, vp, self.cameras[side], draw_as, markers, pose=poses[side])
        ctx.disable(moderngl.DEPTH_TEST)
        if self.overlap:
            # the heads go to the rasteriser's threads now, and the panel below is laid out while they draw
            gl_flush()
        self._draw_timeline()
        self._draw_panel()
        self._draw_status()
        if self.edit_mode:
            self._draw_edit_hints()
        if self.show_help:
            self._draw_help()
        if scale < 1.0:  # stretch the small views over the window's: only where a head is, the rest is cleared
            self.target.use()
            ctx.viewport = (0, 0, w, h)
            ctx.clear(*VIEW_BG, 1.0)
            for (side, renderer, _), (_, tex) in zip(faces, targets, strict=True):
                full = self.viewport(side)
                X, Y, W, H = full
                rect = self._head_rect(side, renderer, poses[side], scale) if draw_as == "surface" else full
                if rect[2] <= 0 or rect[3] <= 0:
                    continue
                rx, ry, rw, rh = rect
                ctx.viewport = rect
                tex.use(0)  # clamped to its edge: sampling stays inside the view with no test a pixel
                up["u_source"].value = ((rx - X) / W, (ry - Y) / H, rw / W, rh / H)
                up_vao.render(moderngl.TRIANGLES, vertices=3)
            ctx.viewport = (0, 0, w, h)
        self.overlay.flush(w, h)

    def _head_rect(self, side: str, renderer, pose: np.ndarray | None, scale: float) -> tuple[int, int, int, int]:
        """The window pixels (x, y, w, h, GL style) of ``side``'s view that its head can cover this frame: the
        box around the vertices it drew, projected, a few pixels wider and cut to the view (the whole view when
        the renderer knows no box or a corner is behind the camera). Stretching only that rectangle of a smaller
        view saves the software rasteriser most of the stretch: the head covers about a third of its view."""
        full = self.viewport(side)
        box = renderer.drawn_box
        if box is None:
            return full
        X, Y, W, H = full
        lo, hi = box
        corners = np.array(
            [[a, b, c, 1.0] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])]
        )
        cam = self.cameras[side]
        m = cam.projection(W / max(H, 1)) @ cam.view()
        if pose is not None:
            m = m @ np.asarray(pose, dtype=np.float64).reshape(4, 4)
        clip = corners @ m.T
        if np.any(clip[:, 3] <= 1e-9):
            return full
        ndc = clip[:, :2] / clip[:, 3:4]
        pad = 2.0 + 2.0 / scale  # a texel of the small view and the bilinear footprint, in window pixels
        x0 = max(X, int(np.floor(X + (ndc[:, 0].min() + 1.0) * 0.5 * W - pad)))
        x1 = min(X + W, int(np.ceil(X + (ndc[:, 0].max() + 1.0) * 0.5 * W + pad)))
        y0 = max(Y, int(np.floor(Y + (ndc[:, 1].min() + 1.0) * 0.5 * H - pad)))
        y1 = min(Y + H, int(np.ceil(Y + (ndc[:, 1].max() + 1.0) * 0.5 * H + pad)))
        return (x0, y0, max(0, x1 - x0), max(0, y1 - y0))

    def _scaled_target(self, views: list[tuple[int, int]]) -> tuple:
        """Below full resolution: a framebuffer per face view, ``views`` giving their sizes (its colour texture
        clamped to its edges, so the stretch needs no test a pixel, and cleared whole, which a software
        rasteriser does at once where it draws a partial clear), and the program that stretches a view over the
        window; made again when the sizes change (a new scale or window size)."""
        key = tuple(views)
        if self._scaled is None or self._scaled[0] != key:
            import moderngl

            self._release_scaled()
            objects, targets = [], []
            for size in views:
                tex = self.ctx.texture(size, 4)
                tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
                tex.repeat_x = tex.repeat_y = False
                depth = self.ctx.depth_renderbuffer(size)
                fbo = self.ctx.framebuffer(color_attachments=[tex], depth_attachment=depth)
                targets.append((fbo, tex))
                objects += [tex, depth, fbo]
            self._scaled = (key, targets, objects)
        if self._upscale is None:  # the program outlives the framebuffers: a new scale compiles nothing
            from puppet.render.shader_source import shader_source

            prog = self.ctx.program(
                vertex_shader=shader_source("background.vert.glsl"),  # one triangle over the viewport
                fragment_shader=shader_source("upscale.frag.glsl"),
            )
            prog["u_image"].value = 0
            self._upscale = (prog, self.ctx.vertex_array(prog, []))
        return self._scaled[1], *self._upscale

    def _release_scaled(self) -> None:
        if self._scaled is not None:
            for obj in reversed(self._scaled[2]):
                obj.release()
            self._scaled = None

    # ------------------------------------------------------------------ text
    def measure(self, text: str, small: bool = False) -> tuple[int, int]:
        """Width and height in pixels of a line of text in the overlay's fonts."""
        return self.overlay.text_size(text, small)

    def text_layout(self) -> list[TextBox]:
        """Every text row the window draws this frame, laid out in its box: the panel (sliders, devices), the
        status line, the edit hint over the new face in edit mode and the help overlay when shown. What
        :meth:`draw` draws, as data: each row is measured with the overlay's fonts and cut to fit its box."""
        boxes = [self._panel_text()[0], self._status_text()]
        if self.edit_mode:
            boxes.append(self._edit_text())
        if self.show_help:
            boxes.append(help_layout(self.size[0], self.size[1], self.measure))
        return boxes

    def _draw_rows(self, rows) -> None:
        for row in rows:
            self.overlay.text(row.text, row.rect.x, row.rect.y, row.color, row.small)

    def _panel_text(self) -> tuple[TextBox, list[tuple[float, float, tuple]]]:
        """The panel's text rows, and the devices' status dots (x, y, colour)."""
        lay, st, m = self.layout, self.state, self.measure
        p = lay.panel
        bottom = p.y + p.h - 4
        inner = p.w - 24

        def row(text: str, x: float, y: float, color, small: bool = False, width: float | None = None):
            return text_row(m, fit_text(text, inner if width is None else width, m, small), x, y, small, color)

        rows = [row("components (sigma)", 12, 8, DIM)]
        shown = st.coefficients()
        n = min(st.k, lay.rows_visible())
        for i in range(n):
            r, track = lay.row(i), lay.track(i)
            held = not np.isnan(st.overrides[i])
            selected = self.edit_mode and self.edit_component == i
            value = f"{shown[i]:+.2f}" + ("  held" if held else "")
            vw, _ = m(value, True)
            rows.append(row(value, track.x + track.w - vw, r.y + 4, HELD if held else DIM, True, vw))
            rows.append(row(f"PC{i + 1}", track.x, r.y + 2, SELECT if selected else TEXT, width=track.w - vw - 6))
        y = lay.row(n).y + 6
        right = "character" if self.character is not None else "new face"
        more = f"{st.k - n} more components: enlarge the window   " if n < st.k else ""
        for dy, text in (
            (0, f"{more}limits +-{float(st.limits.max()):g} sigma, norm <= {self.model.max_norm:.2f}"),
            (16, f"left: captured face   right: {right}"),
        ):
            if y + dy + m(text, True)[1] <= bottom:
                rows.append(row(text, 12, y + dy, DIM, True))
        dots: list[tuple[float, float, tuple]] = []
        if self.rig is not None and y + 44 + m("devices", False)[1] <= bottom:
            dev_rows, dots = self._device_text(y + 44, bottom, p.w)
            rows += dev_rows
        return TextBox("panel", Rect(p.x, p.y, p.w, p.h), tuple(rows)), dots

    def _device_text(self, y: float, bottom: float, width: float) -> tuple[list[TextRow], list]:
        """The devices' rows from ``y`` down to ``bottom``: for each device its name (a dot for its status) and
        one row per mapped control, ``control -> target`` and its value; what does not fit is counted in an
        "and N more" row, the room shared out between the devices."""
        m = self.measure
        colours = {"open": (0.45, 0.85, 0.45, 1.0), "disconnected": (0.95, 0.40, 0.35, 1.0)}
        rows = [text_row(m, "devices", 12, y, False, DIM)]
        line = 15
        top = y + 20
        cap = max(int((bottom - top - m("Ag", True)[1]) // line) + 1, 0)  # rows that fit
        devs = []
        for st in self.rig.status():
            detail = None
            if st.status == "disconnected" and st.error:
                detail = "disconnected: " + st.error
            elif st.status != "open":
                detail = st.status
            devs.append((st, detail, mapped_controls(self.rig.mapping, self.rig.engine.state, st.name)))
        if not devs:
            return [*rows, text_row(m, "none", 26, top, True, DIM)], []
        fixed = [1 + (detail is not None) for _, detail, _ in devs]
        shown_devs = len(devs)
        if sum(fixed) > cap:  # not even every device's name: as many as fit, and a row for the rest
            shown_devs, used = 0, 0
            while shown_devs < len(devs) and used + fixed[shown_devs] <= cap - 1:
                used += fixed[shown_devs]
                shown_devs += 1
        budget = max(cap - sum(fixed[:shown_devs]) - (shown_devs < len(devs)), 0)
        counts = [len(c) for _, _, c in devs[:shown_devs]]
        alloc = [0] * shown_devs
        while budget > 0 and any(a < c for a, c in zip(alloc, counts, strict=True)):
            for i in range(shown_devs):  # round robin: the room shared fairly between the devices
                if budget and alloc[i] < counts[i]:
                    alloc[i] += 1
                    budget -= 1
        dots = []
        yy = top
        inner = width - 12 - 26
        for (st, detail, controls), a in zip(devs[:shown_devs], alloc, strict=True):
            dots.append((12, yy + 2, colours.get(st.status, DIM)))
            rows.append(text_row(m, fit_text(st.name, inner, m, True), 26, yy, True, TEXT))
            yy += line
            if detail is not None:
                rows.append(text_row(m, fit_text(detail, inner, m, True), 26, yy, True, DIM))
                yy += line
            listed = controls if a >= len(controls) else controls[: max(a - 1, 0)]
            for c in listed:
                vw, _ = m(c.reading, True)
                rows.append(
                    text_row(m, c.reading, width - 12 - vw, yy, True, FOLLOW if c.value == c.value else DIM)
                )
                label = fit_text(c.label, inner - 8 - vw - 8, m, True)
                rows.append(text_row(m, label, 34, yy, True, DIM))
                yy += line
            if len(listed) < len(controls) and a > 0:
                more = fit_text(f"and {len(controls) - len(listed)} more", inner - 8, m, True)
                rows.append(text_row(m, more, 34, yy, True, DIM))
                yy += line
        if shown_devs < len(devs):
            more = fit_text(f"and {len(devs) - shown_devs} more devices", inner, m, True)
            rows.append(text_row(m, more, 26, yy, True, DIM))
        return rows, dots

    def _draw_panel(self) -> None:
        ov, lay, st = self.overlay, self.layout, self.state
        p = lay.panel
        ov.rect(p.x, p.y, p.w, p.h, PANEL_BG)
        raw, shown = st.raw(), st.coefficients()
        for i in range(min(st.k, lay.rows_visible())):
            row, track = lay.row(i), lay.track(i)
            lim = float(st.limits[i])
            held = not np.isnan(st.overrides[i])
            if self.edit_mode and self.edit_component == i:
                ov.rect(row.x + 2, row.y, row.w - 4, row.h - 2, (0.30, 0.27, 0.15, 1.0))
            ov.rect(track.x, track.y + 3, track.w, 4, TRACK)
            zx = lay.value_x(i, 0.0, lim)
            ov.rect(zx - 0.5, track.y, 1, 10, DIM)
            for v in (-lim, lim):
                x = lay.value_x(i, v, lim)
                ov.rect(x - 1, track.y - 1, 2, 12, (0.8, 0.35, 0.35, 1.0))
            x_raw = lay.value_x(i, float(raw[i]), lim)
            x_shown = lay.value_x(i, float(shown[i]), lim)
            if abs(x_raw - x_shown) > 1.0:
                ov.rect(x_raw - 1, track.y, 2, 10, (0.8, 0.35, 0.35, 0.9))  # where it was asked to go
            ov.rect(x_shown - 4, track.y - 1, 8, 12, HELD if held else FOLLOW)
        box, dots = self._panel_text()
        for x, y, colour in dots:
            ov.rect(x, y, 8, 8, colour)
        self._draw_rows(box.rows)

    def _status_text(self) -> TextBox:
        st, m = self.state, self.measure
        s = self.layout.status
        pb = st.playback
        play = "mean" if st.at_mean else ("playing" if pb.playing else "paused")
        parts = [
            (f"{self._fps:5.1f} fps" if self._fps else "-- fps")
            + (f" at {self.render_scale:.0%}" if self.render_scale < 1.0 else ""),
            f"frame {pb.frame + 1}/{pb.n_frames}  {pb.time:6.2f} s",
            play,
            DRAW_MODES[self.draw_mode],
        ]
        if self.edit_mode:
            what = "mean" if self.edit_component is None else f"PC{self.edit_component + 1}"
            parts.append(f"EDIT {what}")
        elif self.character is not None:
            ch = self.character
            shapes = f"{ch.k} of {ch.k + len(ch.missing)} ARKit shapes"
            parts.append(f"character {Path(ch.source).name}, {shapes} (no edit)")
        elif self.mesh_face is not None:
            parts.append(f"mesh face, {self.mesh_face.dim // 3} vertices (no edit)")
        if not st.clamp:
            parts.append("clamp off")
        rec = self.recorder
        if rec.state == "countin":
            parts.append(f"COUNT-IN {rec.beats_left()}")
        elif rec.state == "recording":
            parts.append("REC pass" if rec.overdubbing else "REC")
        elif rec.take is not None:
            parts.append(f"take {rec.take.duration:.1f} s, {len(rec.stack.layers)} passes")
        if rec.punch:
            parts.append(f"punch {rec.punch[0]:.1f}-{rec.punch[1]:.1f} s")
        if self.message and self.clock() < self._message_until:
            parts.append(self.message)
        hint = "H: keys"
        hw, _ = m(hint, False)
        rows = []
        if hw + 20 <= s.w:
            rows.append(text_row(m, hint, s.w - hw - 10, s.y + 6, False, DIM))
        text = fit_text("   |   ".join(parts), s.w - 10 - (hw + 30 if rows else 10), m)
        rows.insert(0, text_row(m, text, s.x + 10, s.y + 6, False, TEXT))
        return TextBox("status", s, tuple(rows))

    def _draw_status(self) -> None:
        s = self.layout.status
        self.overlay.rect(s.x, s.y, s.w, s.h, (0.09, 0.10, 0.11, 1.0))
        self._draw_rows(self._status_text().rows)

    def _edit_text(self) -> TextBox:
        r = self.layout.right_face
        what = (
            "the mean"
            if self.edit_component is None
            else f"PC{self.edit_component + 1} at +{EDIT_SHOW_SIGMA:g} sigma"
        )
        text = fit_text(f"editing {what}: drag a marker (Shift: no mirror), Tab: next", r.w - 20, self.measure)
        return TextBox("edit", r, (text_row(self.measure, text, r.x + 10, r.y + 8, False, SELECT),))

    def _draw_edit_hints(self) -> None:
        pix = self.marker_pixels("right")
        for x, y in pix:
            self.overlay.frame(x - 5, y - 5, 10, 10, SELECT, 1.5)
        self._draw_rows(self._edit_text().rows)

    def _draw_help(self) -> None:
        ov = self.overlay
        box = help_layout(self.size[0], self.size[1], self.measure)
        b = box.rect
        ov.rect(b.x, b.y, b.w, b.h, (0.05, 0.05, 0.06, 0.92))
        ov.frame(b.x, b.y, b.w, b.h, DIM)
        self._draw_rows(box.rows)

    # ------------------------------------------------------------------ loop
    def frame(self, events: Iterable = (), dt: float | None = None) -> None:
        """One frame: apply events, advance playback by ``dt`` (from the clock when None), draw and flip."""
        for event in events:
            self.handle(event)
        now = self.clock()
        if dt is None:
            dt = now - self._last
        self._last = now
        self.state.tick(dt)
        self._poll_rig()
        self._record_frame(dt)
        self._send_frame()
        self.draw()
        self._flip()
        self.frames_drawn += 1
        self._fps_n += 1
        if now - self._fps_t >= 0.5:
            self._fps = self._fps_n / (now - self._fps_t)
            self._fps_t, self._fps_n = now, 0
            if self.adaptive:
                self.render_scale = self._governor.step(self.render_scale, self._fps)

    def run(self, seconds: float | None = None, max_frames: int | None = None) -> int:
        """The interactive loop, until the window closes (or ``seconds`` / ``max_frames`` run out)."""
        start = self.clock()
        self._last = start
        while self.running:
            self.frame(self.pygame.event.get())
            if seconds is not None and self.clock() - start >= seconds:
                break
            if max_frames is not None and self.frames_drawn >= max_frames:
                break
        return self.frames_drawn

    def snapshot(self, events: Iterable = (), dt: float = 0.0) -> np.ndarray:
        """Like :meth:`frame`, but return what was drawn (read before the buffers swap)."""
        for event in events:
            self.handle(event)
        self.state.tick(dt)
        self._poll_rig()
        self._record_frame(dt)
        self._send_frame()
        self.draw()
        image = self.read_screen()
        self._flip()
        self.frames_drawn += 1
        return image

    def _flip(self) -> None:
        if not self.offscreen:
            self.pygame.display.flip()

    def read_screen(self) -> np.ndarray:
        """The window's back buffer as an (H, W, 3) uint8 image, top row first (for tests and screenshots)."""
        w, h = self.size
        data = self.target.read(viewport=(0, 0, w, h), components=3)
        return np.frombuffer(data, dtype=np.uint8).reshape(h, w, 3)[::-1].copy()

    def close(self) -> None:
        """Free the GL objects and close the window."""
        if self.rig is not None:
            self.rig.close()
        if self.senders is not None:
            self.senders.close()
        self.overlay.release()
        self._release_scaled()
        if self._upscale is not None:
            for obj in reversed(self._upscale):
                obj.release()
            self._upscale = None
        self.left.release()
        self.right.release()
        if self.offscreen:
            self.target.release()
            self.ctx.release()
        else:
            self.pygame.display.quit()
            if self.pads is not None:
                self.pads.release_window()
