"""The orbit camera and its matrices (look-at view, OpenGL perspective): pure numpy, so it needs no OpenGL."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Camera", "look_at", "perspective"]


def _normalize(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


_UP = (0.0, 1.0, 0.0)


def look_at(eye: np.ndarray, target: np.ndarray, up: Sequence[float] = _UP) -> np.ndarray:
    """The (4, 4) view matrix (column-vector convention) of a camera at ``eye`` looking at ``target``."""
    f = _normalize(np.asarray(target, float) - np.asarray(eye, float))
    s = _normalize(np.cross(f, np.asarray(up, float)))
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ np.asarray(eye, float)
    return m


def perspective(fov_y: float, aspect: float, near: float, far: float) -> np.ndarray:
    """The (4, 4) OpenGL perspective projection for a vertical field of view ``fov_y`` in degrees."""
    f = 1.0 / math.tan(math.radians(fov_y) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0] = f / aspect
    m[1, 1] = f
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


@dataclass
class Camera:
    """An orbit camera around ``target``: ``yaw`` (degrees, about +y; 0 looks at the face from +z), ``pitch``
    (degrees, positive looks down from above), ``distance`` (mm) and vertical ``fov`` (degrees).

    :meth:`frame` fits a bounding box into the view and records that pose as the one :meth:`reset` restores.
    """

    target: np.ndarray = field(default_factory=lambda: np.zeros(3))
    distance: float = 400.0
    yaw: float = 0.0
    pitch: float = 0.0
    fov: float = 30.0
    radius: float = 100.0
    _home: tuple | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.target = np.asarray(self.target, dtype=np.float64).reshape(3)
        if self._home is None:
            self._home = (self.target.copy(), self.distance, self.yaw, self.pitch, self.fov)

    @classmethod
    def framing(
        cls,
        lo: Sequence[float],
        hi: Sequence[float],
        aspect: float = 1.0,
        yaw: float = 10.0,
        pitch: float = 4.0,
        fov: float = 30.0,
        margin: float = 1.12,
    ) -> Camera:
        """A camera that frames the box ``lo``..``hi`` for viewports of width/height ``aspect``, by default a
        little from the subject's left and above, so the nose and brows read in relief."""
        cam = cls(yaw=yaw, pitch=pitch, fov=fov)
        cam.frame(lo, hi, aspect, margin)
        return cam

    def frame(self, lo: Sequence[float], hi: Sequence[float], aspect: float = 1.0, margin: float = 1.12) -> None:
        """Aim at the centre of the box ``lo``..``hi`` from the distance that fits it; that is the home pose."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        half = np.maximum((hi - lo) / 2.0, 1e-6)
        t = math.tan(math.radians(self.fov) / 2.0)
        fit = max(half[1] / t, half[0] / (t * max(aspect, 1e-6)))
        self.target = (lo + hi) / 2.0
        self.radius = float(np.linalg.norm(half))
        self.distance = float(fit * margin + half[2])
        self._home = (self.target.copy(), self.distance, self.yaw, self.pitch, self.fov)

    def orbit(self, dx: float, dy: float) -> None:
        """Turn about the target by ``dx`` degrees of yaw and ``dy`` of pitch (pitch stays within +-85)."""
        self.yaw = (self.yaw + dx + 180.0) % 360.0 - 180.0
        self.pitch = float(np.clip(self.pitch + dy, -85.0, 85.0))

    def zoom(self, factor: float) -> None:
        """Move towards (factor < 1) or away from (factor > 1) the target, within sensible limits."""
        if factor <= 0:
            raise ValueError(f"zoom factor must be positive, got {factor}")
        self.distance = float(np.clip(self.distance * factor, 0.6 * self.radius, 40.0 * self.radius))

    def reset(self) -> None:
        """Return to the home pose (the last :meth:`frame`, or the pose the camera was made with)."""
        target, self.distance, self.yaw, self.pitch, self.fov = self._home
        self.target = target.copy()

    @property
    def eye(self) -> np.ndarray:
        """The camera's position (mm)."""
        y, p = math.radians(self.yaw), math.radians(self.pitch)
        d = np.array([math.cos(p) * math.sin(y), math.sin(p), math.cos(p) * math.cos(y)])
        return self.target + self.distance * d

    def view(self) -> np.ndarray:
        """The (4, 4) float64 view matrix."""
        return look_at(self.eye, self.target)

    def projection(self, aspect: float) -> np.ndarray:
        """The (4, 4) float64 projection for a viewport of width/height ``aspect``."""
        near = max(self.distance - 4.0 * self.radius, 0.02 * self.distance)
        far = self.distance + 4.0 * self.radius
        return perspective(self.fov, aspect, near, far)

    def project(self, points: np.ndarray, viewport: Sequence[int], height: int | None = None) -> np.ndarray:
        """Pixel positions (N, 2) as (column, row) of world points (N, 3) drawn in ``viewport`` (x, y, w, h, GL
        style: y from the bottom) of a framebuffer ``height`` pixels tall (default: the viewport's top)."""
        x0, y0, w, h = (float(v) for v in viewport)
        total = float(height) if height is not None else y0 + h
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        clip = np.c_[pts, np.ones(len(pts))] @ (self.projection(w / h) @ self.view()).T
        ndc = clip[:, :2] / clip[:, 3:4]
        col = x0 + (ndc[:, 0] + 1.0) * 0.5 * w
        row = total - (y0 + (ndc[:, 1] + 1.0) * 0.5 * h)
        return np.stack([col, row], axis=1)
