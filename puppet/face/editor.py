"""Editing a face by hand: the paper's "new face" (section 5, Figure 6), driven by the captured coefficients.

A :class:`FaceEditor` holds an editable copy of a face model's mean and of each component's displacement field, so
that a window can drag markers of the mean (the new face at rest) or of a component (what +1 sigma of that
component does to the new face), with left/right mirroring, undo and redo, and then hand back a
:class:`~puppet.model.FaceModel` that plays from the same coefficients as the captured face.

Mirroring. A left/right pair of markers ``m`` and ``mirror(m)`` (from the layout's ``mirror_index``) is edited
together unless ``mirror=False``. Reflection ``R`` negates the layout's symmetry axis (x in the default layout).

* The mean, and a *symmetric* component (its field equals its own mirror image, like jaw opening: the left mouth
  corner moves to +x as the right one moves to -x), mirror a change ``d`` at ``m`` to ``R d`` at ``mirror(m)``:
  ``(dx, dy, dz)`` becomes ``(-dx, dy, dz)``.
* An *antisymmetric* component (its field is minus its own mirror image, like lateral jaw: both sides move to +x)
  mirrors ``d`` to ``-R d``: ``(dx, dy, dz)`` becomes ``(dx, -dy, -dz)``. The x motion is copied, not negated, so
  both sides keep sliding the same way, and a forward motion on one side is a backward one on the other, as a
  jaw turning about a vertical axis does.

Which rule a component follows is detected once, when the editor is made, from the sign of the correlation
between the component's field and its mirror image (see :attr:`FaceEditor.symmetry`); it can be overridden with
:meth:`FaceEditor.set_symmetry`. A midline marker is its own mirror, so a mirrored edit there keeps only the part
that respects the symmetry: for the mean and symmetric components the x part of the change is dropped (a marker on
the plane x = 0 stays on it; only y and z move), for antisymmetric components only the x part is kept. With
``mirror=False`` every marker moves exactly as asked.
"""

from __future__ import annotations

import copy
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from puppet.capture.layout import DEFAULT_LAYOUT, FaceLayout, layout_from_json
from puppet.face.model import FaceModel

HISTORY_LIMIT = 200
"""Default number of undo steps kept (a stroke counts as one)."""

MEAN = -1
"""Target code of the mean in the history (components are 0 .. k-1)."""

# One change: (target, marker, value before, value after); target MEAN or a component index. Component values
# are stored in the model's own terms (components[i] at the marker, i.e. displacement / stddev[i]), so undo, redo
# and a saved file reproduce the arrays bit for bit.
_Change = tuple[int, int, np.ndarray, np.ndarray]


def _resolve_layout(model: FaceModel, layout: FaceLayout | None) -> FaceLayout | None:
    """The layout to mirror with: the one given, else the model's own (metadata), else the default if it fits."""
    if layout is not None:
        return layout
    data = model.metadata.get("layout")
    if isinstance(data, dict):
        try:
            found = layout_from_json(data)
        except (KeyError, TypeError, ValueError):
            found = None
        if found is not None and set(found.names) == set(model.names):
            return found
    if set(model.names) == set(DEFAULT_LAYOUT.names):
        return DEFAULT_LAYOUT
    return None


class FaceEditor:
    """An editable new face made from a face model: its mean (M, 3) and each component's displacement of +1 sigma
    (M, 3) in mm, edited marker by marker with left/right mirroring and bounded undo/redo.

    Without a layout (none given, none in the model's metadata and the markers are not the default layout's) the
    editor still works but never mirrors: ``mirror=True`` is then the same as ``mirror=False``.
    """

    def __init__(self, model: FaceModel, layout: FaceLayout | None = None, history: int = HISTORY_LIMIT) -> None:
        if model.dim % 3:
            raise ValueError(f"a face has 3 values per marker, but the model has {model.dim}")
        self._source_metadata = copy.deepcopy(model.metadata)
        self._source_hash = model.hash()
        self._names = model.names
        m = model.dim // 3
        self._mean = model.mean.reshape(m, 3).copy()
        self._comp = model.components.reshape(model.k, m, 3).copy()
        self._stddev = model.stddev.copy()
        self._evr = model.explained_variance_ratio.copy()
        self._limits = np.array(model.limits, dtype=np.float64)
        self._max_norm = float(model.max_norm)
        self.layout = _resolve_layout(model, layout)
        if self.layout is not None:
            if set(self.layout.names) != set(self._names):
                raise ValueError("the layout's markers are not the model's markers")
            pos = {n: i for i, n in enumerate(self._names)}
            lm = self.layout.mirror_index()
            self._mirror = np.array([pos[self.layout.names[lm[self.layout.index(n)]]] for n in self._names])
            self._axis = int(self.layout.symmetry_axis)
        else:
            self._mirror = None
            self._axis = 0
        stored = self._source_metadata.get("component_symmetry")
        if isinstance(stored, list) and len(stored) == model.k and all(s in (1, -1) for s in stored):
            self._symmetry = np.array(stored, dtype=np.int64)
        else:
            self._symmetry = np.array([self._detect_symmetry(i) for i in range(model.k)], dtype=np.int64)
        self._undo: deque[tuple[_Change, ...]] = deque(maxlen=max(1, int(history)))
        self._redo: deque[tuple[_Change, ...]] = deque(maxlen=max(1, int(history)))
        self._depth = 0
        self._pending: dict[tuple[int, int], list[np.ndarray]] = {}
        self.revision = 0
        """Increases on every change (edits, undo, redo), so a view can tell when to redraw."""

    # ------------------------------------------------------------------ reading
    @property
    def names(self) -> list[str]:
        """Marker names, in the model's order (the order of indices and arrays here)."""
        return list(self._names)

    @property
    def n_markers(self) -> int:
        """M, the number of markers."""
        return int(self._mean.shape[0])

    @property
    def k(self) -> int:
        """Number of components."""
        return int(self._comp.shape[0])

    @property
    def mean(self) -> np.ndarray:
        """The new face at rest, (M, 3) mm (a copy)."""
        return self._mean.copy()

    @property
    def stddev(self) -> np.ndarray:
        """The source model's standard deviations (k,), kept unchanged so coefficients keep their meaning."""
        return self._stddev.copy()

    def displacement(self, component: int) -> np.ndarray:
        """What +1 sigma of a component does to the new face: (M, 3) mm, ``s_i e_i`` per marker."""
        i = self._component(component)
        return self._comp[i] * self._stddev[i]

    @property
    def displacements(self) -> np.ndarray:
        """Every component's displacement of +1 sigma, (k, M, 3) mm."""
        return self._comp * self._stddev[:, None, None]

    @property
    def symmetry(self) -> np.ndarray:
        """Per component +1 (symmetric, mirrored like the mean) or -1 (antisymmetric, like lateral jaw)."""
        return self._symmetry.copy()

    @property
    def has_mirror(self) -> bool:
        """Whether the editor knows the left/right pairs (a layout was found)."""
        return self._mirror is not None

    def mirror_of(self, index: int | str) -> int:
        """The index of a marker's left/right mirror (itself on the midline or without a layout)."""
        m = self._marker(index)
        return m if self._mirror is None else int(self._mirror[m])

    def markers(self, c: np.ndarray) -> np.ndarray:
        """The new face for coefficients ``c`` in sigma: (k,) gives (M, 3), (B, k) gives (B, M, 3), float64."""
        c = np.asarray(c, dtype=np.float64)
        if c.shape[-1:] != (self.k,):
            raise ValueError(f"expected {self.k} coefficients, got shape {c.shape}")
        return self._mean + np.einsum("...k,kmj->...mj", c * self._stddev, self._comp)

    # ------------------------------------------------------------------ symmetry
    def _reflect(self, v: np.ndarray) -> np.ndarray:
        out = np.array(v, dtype=np.float64)
        out[..., self._axis] = -out[..., self._axis]
        return out

    def _detect_symmetry(self, i: int) -> int:
        """+1 when component i's field correlates positively with its mirror image, else -1."""
        if self._mirror is None:
            return 1
        d = self._comp[i]
        mirrored = self._reflect(d[self._mirror])
        return 1 if float(np.sum(d * mirrored)) >= 0.0 else -1

    def set_symmetry(self, component: int, sign: int) -> None:
        """Override how a component mirrors: +1 symmetric, ``(-dx, dy, dz)``, or -1 antisymmetric,
        ``(dx, -dy, -dz)``."""
        if sign not in (1, -1):
            raise ValueError(f"symmetry must be +1 or -1, got {sign}")
        self._symmetry[self._component(component)] = sign

    def _mirror_value(self, v: np.ndarray, sign: int) -> np.ndarray:
        """The mirror image of a position or change ``v`` under the rule of ``sign``."""
        r = self._reflect(v)
        return r if sign > 0 else -r

    def _on_plane(self, v: np.ndarray, sign: int) -> np.ndarray:
        """The part of ``v`` a midline marker may take under the rule of ``sign`` (its own mirror image)."""
        out = np.array(v, dtype=np.float64)
        if sign > 0:
            out[self._axis] = 0.0
        else:
            keep = out[self._axis]
            out[:] = 0.0
            out[self._axis] = keep
        return out

    # ------------------------------------------------------------------ checks
    def _marker(self, index: int | str) -> int:
        if isinstance(index, str):
            try:
                return self._names.index(index)
            except ValueError:
                raise KeyError(f"no marker {index!r}") from None
        m = int(index)
        if not 0 <= m < self.n_markers:
            raise IndexError(f"marker index {index} out of range 0..{self.n_markers - 1}")
        return m

    def _component(self, component: int) -> int:
        i = int(component)
        if not 0 <= i < self.k:
            raise IndexError(f"component {component} out of range 0..{self.k - 1} (components count from 0)")
        return i

    @staticmethod
    def _vec(v: np.ndarray | tuple[float, float, float] | list[float]) -> np.ndarray:
        out = np.asarray(v, dtype=np.float64)
        if out.shape != (3,) or not np.isfinite(out).all():
            raise ValueError(f"expected 3 finite numbers (x, y, z), got {v!r}")
        return out

    # ------------------------------------------------------------------ edits
    def _store(self, target: int) -> np.ndarray:
        return self._mean if target == MEAN else self._comp[target]

    def _write(self, target: int, values: dict[int, np.ndarray]) -> None:
        """Write new values (in storage terms) at markers of a target, recording the change for undo."""
        store = self._store(target)
        if self._redo:
            self._redo.clear()
        changes = []
        for m, new in values.items():
            old = store[m].copy()
            store[m] = new
            changes.append((target, m, old, store[m].copy()))
        self.revision += 1
        if self._depth > 0:
            for t, m, old, new in changes:
                entry = self._pending.get((t, m))
                if entry is None:
                    self._pending[(t, m)] = [old, new]
                else:
                    entry[1] = new
        else:
            self._commit(changes)

    def _commit(self, changes: list[_Change]) -> None:
        kept = tuple(c for c in changes if not np.array_equal(c[2], c[3]))
        if kept:
            self._undo.append(kept)

    def _edit(self, target: int, index: int | str, value: np.ndarray, mirror: bool, relative: bool) -> None:
        m = self._marker(index)
        sign = 1 if target == MEAN else int(self._symmetry[target])
        store = self._store(target)
        mm = m if self._mirror is None else int(self._mirror[m])
        if not mirror or self._mirror is None:
            self._write(target, {m: store[m] + value if relative else value})
        elif mm == m:
            part = self._on_plane(value, sign)
            if relative:
                self._write(target, {m: store[m] + part})
            else:
                # on the midline only the part the rule allows is set; the rest becomes 0 (x = 0 for the mean)
                self._write(target, {m: part})
        else:
            other = self._mirror_value(value, sign)
            if relative:
                self._write(target, {m: store[m] + value, mm: store[mm] + other})
            else:
                self._write(target, {m: value, mm: other})

    def move_marker(self, index: int | str, delta_xyz: np.ndarray, mirror: bool = True) -> None:
        """Move a marker of the mean by ``delta_xyz`` mm; its mirror moves by the mirrored delta unless
        ``mirror=False``, and a midline marker then moves only in y and z (its x is left unchanged)."""
        self._edit(MEAN, index, self._vec(delta_xyz), mirror, relative=True)

    def set_marker(self, index: int | str, xyz: np.ndarray, mirror: bool = True) -> None:
        """Put a marker of the mean at ``xyz`` mm (for dragging); its mirror goes to the mirrored place unless
        ``mirror=False``, and a midline marker is put on the plane (x = 0)."""
        self._edit(MEAN, index, self._vec(xyz), mirror, relative=False)

    def _per_sigma(self, i: int, v: np.ndarray) -> np.ndarray:
        s = self._stddev[i]
        if not s > 0:
            raise ValueError(f"component {i} has standard deviation {s}; its displacement cannot be edited")
        return v / s

    def move_component(self, component: int, index: int | str, delta_xyz: np.ndarray, mirror: bool = True) -> None:
        """Change what +1 sigma of ``component`` does at a marker by ``delta_xyz`` mm, mirrored by the
        component's symmetry (see the module docstring) unless ``mirror=False``."""
        i = self._component(component)
        self._edit(i, index, self._per_sigma(i, self._vec(delta_xyz)), mirror, relative=True)

    def set_component(self, component: int, index: int | str, xyz: np.ndarray, mirror: bool = True) -> None:
        """Set what +1 sigma of ``component`` does at a marker to the displacement ``xyz`` mm, mirrored by the
        component's symmetry unless ``mirror=False``."""
        i = self._component(component)
        self._edit(i, index, self._per_sigma(i, self._vec(xyz)), mirror, relative=False)

    # ------------------------------------------------------------------ history
    def begin_stroke(self) -> None:
        """Start grouping edits (a mouse drag) so that they undo in one step; strokes may nest."""
        if self._depth == 0:
            self._pending = {}
        self._depth += 1

    def end_stroke(self) -> None:
        """Finish the stroke begun last; the outermost one becomes a single undo step (none if nothing changed)."""
        if self._depth == 0:
            raise RuntimeError("end_stroke without begin_stroke")
        self._depth -= 1
        if self._depth == 0:
            pending, self._pending = self._pending, {}
            self._commit([(t, m, old, new) for (t, m), (old, new) in pending.items()])

    @contextmanager
    def stroke(self) -> Iterator[FaceEditor]:
        """``with editor.stroke(): ...``: the edits inside undo in one step, even if the block raises."""
        self.begin_stroke()
        try:
            yield self
        finally:
            self.end_stroke()

    def _close_strokes(self) -> None:
        while self._depth:
            self.end_stroke()

    @property
    def can_undo(self) -> bool:
        """Whether there is a step to undo (an open stroke with changes counts)."""
        return bool(self._undo) or any(not np.array_equal(o, n) for o, n in self._pending.values())

    @property
    def can_redo(self) -> bool:
        """Whether there is an undone step to redo."""
        return bool(self._redo)

    def undo(self) -> bool:
        """Undo the last step (closing an open stroke first); the values return exactly. False if none."""
        self._close_strokes()
        if not self._undo:
            return False
        step = self._undo.pop()
        for target, m, old, _new in reversed(step):
            self._store(target)[m] = old
        self._redo.append(step)
        self.revision += 1
        return True

    def redo(self) -> bool:
        """Re-apply the last undone step exactly; any new edit clears what can be redone. False if none."""
        self._close_strokes()
        if not self._redo:
            return False
        step = self._redo.pop()
        for target, m, _old, new in step:
            self._store(target)[m] = new
        self._undo.append(step)
        self.revision += 1
        return True

    def clear_history(self) -> None:
        """Forget every undo and redo step (the face stays as it is)."""
        self._close_strokes()
        self._undo.clear()
        self._redo.clear()

    # ------------------------------------------------------------------ output
    def derived_from(self) -> dict:
        """Which captured model the new face comes from: its source, the model's SHA-256 and the marker names.

        An editor opened on a new face keeps that face's own ``derived_from``, so it still names the capture.
        """
        kept = self._source_metadata.get("derived_from")
        if isinstance(kept, dict):
            return copy.deepcopy(kept)
        return {
            "source": self._source_metadata.get("source"),
            "model_sha256": self._source_hash,
            "names": list(self._names),
        }

    def to_model(self) -> FaceModel:
        """The new face as a :class:`FaceModel` that plays from the same coefficients as the source.

        ``components[i] * stddev[i]`` is the edited displacement of +1 sigma: the source's stddev,
        explained-variance ratios and valid space are kept, and each edited component is stored as its
        displacement over that stddev. The components are therefore no longer orthonormal, as expected of a
        hand-made face: ``reconstruct`` and ``markers`` are exact, while ``project`` is no longer a true
        least-squares fit. The metadata is the source's plus ``derived_from``, ``edited``, ``kind: "new_face"``
        and each component's mirror rule.
        """
        meta = copy.deepcopy(self._source_metadata)
        meta["derived_from"] = self.derived_from()
        meta["edited"] = True
        meta["kind"] = "new_face"
        meta["component_symmetry"] = [int(s) for s in self._symmetry]
        return FaceModel(
            self._mean.reshape(-1).copy(),
            self._comp.reshape(self.k, -1).copy(),
            self._stddev.copy(),
            self._evr.copy(),
            meta,
            self._limits.copy(),
            self._max_norm,
        )

    def save(self, path: str | Path) -> Path:
        """Write the new face as a face file (a model ``.npz``, see :meth:`FaceModel.save`); returns its path.

        Loading it back with :meth:`load` gives bit-identical arrays.
        """
        path = Path(path)
        self.to_model().save(path)
        return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")

    @classmethod
    def load(cls, path: str | Path, layout: FaceLayout | None = None) -> FaceEditor:
        """Open a face file (a new face or a captured model) for editing."""
        return cls(FaceModel.load(path), layout)
