"""The disk cache of built arrays: built once, read back the same after; other inputs or other code, another
entry; a damaged entry is built again; off, or unwritable, it only builds. And the two things the studio keeps in
it as it opens, a head's tangent operators and its painted map, come back exactly as built."""

from __future__ import annotations

import numpy as np
import pytest

from puppet.diskcache import cached_arrays
from puppet.render.mesh import FaceMesh, cached_tangent_operators, tangent_operators
from puppet.render.paint import cached_paint_map, paint_map
from tests.puppet.render.test_render_rig import rig_face


class Builder:
    """Counts its builds and returns fresh arrays from its inputs."""

    def __init__(self, x: np.ndarray) -> None:
        self.x, self.calls = x, 0

    def __call__(self) -> dict[str, np.ndarray]:
        self.calls += 1
        return {"twice": self.x * 2.0, "ints": np.arange(len(self.x))}


def test_built_once_then_read_back(tmp_path, monkeypatch):
    monkeypatch.setenv("FACEPUPPET_CACHE", str(tmp_path))
    x = np.linspace(0, 1, 7)
    b = Builder(x)
    first = cached_arrays("demo", [x, "a", 3], ("puppet/diskcache.py",), b)
    again = cached_arrays("demo", [x.copy(), "a", 3], ("puppet/diskcache.py",), b)
    assert b.calls == 1 and set(again) == {"twice", "ints"}
    np.testing.assert_array_equal(again["twice"], first["twice"])
    np.testing.assert_array_equal(again["ints"], first["ints"])
    # another input value, another dtype of the same numbers, other code: each built anew
    cached_arrays("demo", [x, "a", 4], ("puppet/diskcache.py",), b)
    cached_arrays("demo", [x.astype(np.float32), "a", 3], ("puppet/diskcache.py",), b)
    cached_arrays("demo", [x, "a", 3], ("puppet/errors.py",), b)
    assert b.calls == 4 and len(list(tmp_path.glob("demo.*.npz"))) == 4
    # a damaged entry is built again and rewritten
    for entry in tmp_path.glob("demo.*.npz"):
        entry.write_bytes(b"torn")
    again = cached_arrays("demo", [x, "a", 3], ("puppet/diskcache.py",), b)
    assert b.calls == 5
    np.testing.assert_array_equal(again["twice"], x * 2.0)
    cached_arrays("demo", [x, "a", 3], ("puppet/diskcache.py",), b)
    assert b.calls == 5


@pytest.mark.parametrize("setting", ["off", "unwritable"])
def test_off_or_unwritable_it_only_builds(tmp_path, monkeypatch, setting):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("FACEPUPPET_CACHE", "off" if setting == "off" else str(blocker / "cache"))
    b = Builder(np.ones(3))
    for _ in range(2):
        np.testing.assert_array_equal(cached_arrays("demo", [1], ("puppet/diskcache.py",), b)["twice"], 2.0)
    assert b.calls == 2


@pytest.fixture(scope="module")
def head() -> FaceMesh:
    """The realistic head as the studio draws it (a mesh face of the shipped rig)."""
    return FaceMesh.from_model(rig_face())


def test_a_heads_tangent_operators_and_paint_come_back_exactly(tmp_path, monkeypatch, head):
    monkeypatch.setenv("FACEPUPPET_CACHE", str(tmp_path))
    rest = head.S @ head.mean
    tris = head.triangles if head.shading_triangles is None else head.shading_triangles
    want = tangent_operators(rest, tris)
    for _ in range(2):  # built, then read back
        got = cached_tangent_operators(rest, tris)
        for g, w in zip(got, want, strict=True):
            assert g.shape == w.shape and (g != w).nnz == 0
    assert len(list(tmp_path.glob("tangents.*.npz"))) == 1
    assert head.rig is not None
    rgba, box = paint_map(head, skin=(0.8, 0.5, 0.3))
    for _ in range(2):
        r, b = cached_paint_map(head, skin=(0.8, 0.5, 0.3))
        np.testing.assert_array_equal(r, rgba)
        assert b == box
    assert len(list(tmp_path.glob("paint.*.npz"))) == 1
    cached_paint_map(head)  # another skin, another map
    assert len(list(tmp_path.glob("paint.*.npz"))) == 2


def test_a_mesh_keeps_its_tangent_frames_only_when_asked(tmp_path, monkeypatch):
    """The faces a renderer opens on are kept; a face rebuilt for an edit is not (no entry per stroke)."""
    monkeypatch.setenv("FACEPUPPET_CACHE", str(tmp_path))
    face = rig_face()
    FaceMesh.from_model(face)
    assert not list(tmp_path.glob("tangents.*.npz"))
    kept = FaceMesh.from_model(face, cache=True)
    assert len(list(tmp_path.glob("tangents.*.npz"))) == 1
    again = FaceMesh.from_model(face, cache=True)
    assert (again.G_u != kept.G_u).nnz == 0 and len(list(tmp_path.glob("tangents.*.npz"))) == 1
