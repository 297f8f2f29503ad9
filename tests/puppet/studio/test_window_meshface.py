"""The studio with a mesh face on the right (a bound mesh, not the markers): drawn as is, moved by the
components, and not editable."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module")
def mesh_face():
    """A small mesh (the default face's surface at level 2, 492 vertices) bound by correspondence."""
    from puppet.face.meshbind import bind_markers, mesh_model
    from puppet.live.stage import open_stage
    from puppet.render.mesh import FaceMesh
    from puppet.resources import synthetic_capture_path

    ses = open_stage(synthetic_capture_path())
    surf = FaceMesh.from_model(ses.model, levels=2)
    verts = surf.S @ surf.mean  # its first 39 vertices are the markers themselves
    corr = {n: i for i, n in enumerate(ses.model.names)}
    binding = bind_markers(verts, surf.triangles, ses.model.mean.reshape(-1, 3), corr, ses.model.names)
    return ses, mesh_model(ses.model, binding)


@pytest.fixture(scope="module")
def win(xvfb, mesh_face, tmp_path_factory):
    pygame = pytest.importorskip("pygame")
    from puppet.studio.window import StudioWindow

    ses, face = mesh_face
    ticks = iter(np.arange(0, 10_000, 1 / 60))
    w = StudioWindow(
        ses.model, face, ses.scores, ses.rate, face_path=tmp_path_factory.mktemp("face") / "f.npz",
        clock=lambda: float(next(ticks)), vsync=False,
    )  # fmt: skip
    w.pg = pygame
    yield w
    w.close()


def test_load_session_takes_a_mesh_face(mesh_face, tmp_path):
    from puppet.live.stage import open_stage
    from puppet.resources import synthetic_capture_path

    ses, face = mesh_face
    face.save(tmp_path / "mesh.npz")
    again = open_stage(synthetic_capture_path(), face=tmp_path / "mesh.npz")
    assert again.new_face.metadata["kind"] == "mesh" and again.new_face.dim == face.dim
    other = face.metadata["derived_from"] | {"model_sha256": "0" * 64}
    face.metadata["derived_from"] = other
    face.save(tmp_path / "other.npz")
    with pytest.raises(ValueError, match="another model"):
        open_stage(synthetic_capture_path(), face=tmp_path / "other.npz")


def test_both_faces_drawn_and_the_mesh_moves_with_pc1(win):
    pg = win.pg
    assert win.mesh_face is not None and win.right.mesh.is_mesh_face
    win.state.set_slider(0, 0.0)
    rest = win.snapshot().astype(int)
    for rect in (win.layout.left_face, win.layout.right_face):
        x, y = rect.center
        region = rest[int(y) - 120 : int(y) + 120, int(x) - 80 : int(x) + 80]
        assert ((region[..., 0] - region[..., 2]) > 40).mean() > 0.3  # skin, not the blue-grey backdrop
    win.state.set_slider(0, 2.5)
    moved = win.snapshot().astype(int)
    r = win.layout.right_face
    right = np.abs(moved - rest)[int(r.y) : int(r.y + r.h), int(r.x) : int(r.x + r.w)]
    assert right.mean() > 0.3 and right.max() > 60
    # edit mode stays off for a mesh face
    win.snapshot([pg.event.Event(pg.KEYDOWN, key=pg.K_e, mod=0, unicode="", scancode=0)])
    assert not win.edit_mode and "mesh face" in win.message
