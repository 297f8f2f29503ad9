"""The shipped ICT-FaceKit head as a rig face: drawn with its own triangles and a material per part, framed on the
face, the mouth showing teeth and tongue when the jaw opens, the eyes iris and sclera, the helper layers hidden.

The face here is built from ``data/ict_head.npz`` the way a rig face is (a mesh face over every rig vertex,
``metadata["rig"]``, no triangles of its own): the mean is the neutral, component 1 the jawOpen shape, component 2
the two smiles, component 3 the two blinks, each unit-normalised with its stddev half the shape's norm, so +2
sigma is the full shape. ``python -m tests.puppet.render.test_render_rig`` redraws ``docs/head_neutral.png`` and
``docs/head_jaw.png`` (640 x 480) from it.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import pytest

from puppet.face.model import FaceModel
from puppet.render.mesh import FaceMesh
from puppet.render.paint import LAYERS, MATERIALS, rig_materials
from puppet.render.rig import eye_geometry, load_rig
from puppet.resources import data_path

SIZE = (640, 480)
DOCS = Path(__file__).resolve().parents[3] / "docs"
HELPERS = ("lacrimal_fluid", "eye_blend", "eye_occlusion")


@functools.lru_cache(maxsize=1)
def _rig_arrays() -> tuple[np.ndarray, np.ndarray, list[str], dict]:
    with np.load(data_path("ict_head.npz"), allow_pickle=False) as data:
        return (
            data["neutral"].astype(np.float64),
            data["deltas"].astype(np.float64),
            [str(n) for n in data["names"]],
            json.loads(str(data["parts"])),
        )


def rig_face(faces: np.ndarray | None = None, markers: dict[str, int] | None = None) -> FaceModel:
    """The test's rig face (see the module docstring); ``faces`` replaces the rig's triangles, ``markers``
    names some vertices as the rig's markers."""
    neutral, deltas, names, parts = _rig_arrays()

    def shape(*which: str) -> np.ndarray:
        return sum(deltas[names.index(n)] for n in which).ravel()

    dirs = [shape("jawOpen"), shape("mouthSmile_L", "mouthSmile_R"), shape("eyeBlink_L", "eyeBlink_R")]
    norms = np.array([np.linalg.norm(d) for d in dirs])
    rig = {"name": "ict_head", "shapes": names, "parts": parts, "units": "cm"}
    if markers is not None:
        rig["markers"] = markers
    mesh = {"n_vertices": len(neutral)}
    if faces is not None:
        mesh["faces"] = np.asarray(faces).tolist()
    meta = {"kind": "mesh", "mesh": mesh, "rig": rig}
    comps = np.array([d / n for d, n in zip(dirs, norms, strict=True)])
    return FaceModel(neutral.ravel(), comps, norms / 2.0, np.full(3, 1.0 / 3.0), meta)


def hsv(pixels: np.ndarray) -> np.ndarray:
    """(..., 3) hue (degrees), saturation and value of sRGB uint8 pixels."""
    x = np.asarray(pixels, dtype=np.float64) / 255.0
    hi, lo = x.max(axis=-1), x.min(axis=-1)
    d = np.maximum(hi - lo, 1e-9)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    h = np.where(hi == r, ((g - b) / d) % 6.0, np.where(hi == g, (b - r) / d + 2.0, (r - g) / d + 4.0)) * 60.0
    return np.stack([h, np.where(hi > 0, (hi - lo) / np.maximum(hi, 1e-9), 0.0), hi], axis=-1)


def material_hsv(name: str) -> np.ndarray:
    """Hue, saturation and value of a material's albedo in the table."""
    return hsv(np.round(np.array(MATERIALS[name].albedo) * 255.0))


def hue_near(h: np.ndarray, name: str, tol: float) -> np.ndarray:
    """Whether hues ``h`` lie within ``tol`` degrees of the material's."""
    return np.abs((h - material_hsv(name)[0] + 180.0) % 360.0 - 180.0) < tol


def _inside(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Whether 2-D points (N, 2) lie inside the closed polygon (even-odd rule)."""
    x, y = points[:, 0], points[:, 1]
    out = np.zeros(len(points), dtype=bool)
    for (x0, y0), (x1, y1) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        if y0 != y1:
            out ^= ((y0 > y) != (y1 > y)) & (x < x0 + (y - y0) * (x1 - x0) / (y1 - y0))
    return out


@pytest.fixture(scope="module")
def face() -> FaceModel:
    return rig_face()


@pytest.fixture(scope="module")
def studio(gl, face):
    from puppet.render.offscreen import OffscreenStudio

    s = OffscreenStudio(SIZE, left=face, samples=4)
    yield s
    s.release()


@pytest.fixture(scope="module")
def background(gl):
    """What the studio draws with no face at all: a rig face with no triangles."""
    from puppet.render.offscreen import OffscreenStudio

    with OffscreenStudio(SIZE, left=rig_face(faces=np.zeros((0, 3), np.int64)), samples=4) as s:
        return s.render()


def test_a_rig_face_takes_the_rigs_triangles_and_parts(face):
    mesh = FaceMesh.from_model(face)
    rig = load_rig("ict_head")
    assert mesh.is_mesh_face and mesh.rig is not None and mesh.units == "cm"
    assert mesh.n_vertices == rig.n_vertices == 26719 and len(mesh.triangles) == 52220
    assert mesh.rig.parts["face"] == (0, 9408) and len(mesh.rig.landmarks) == 68
    np.testing.assert_allclose(mesh.surface(np.zeros(3)), face.mean.reshape(-1, 3))
    # the materials: every part gets one from the table, the helper layers none that draws
    mats = rig_materials(mesh)
    for part, (a, b) in rig.parts.items():
        hidden = part.rsplit("_", 1)[0] in HELPERS
        assert np.all((mats.layer[a : b + 1] == LAYERS["hidden"]) == hidden), part
    tris, batches = mats.order(mesh.triangles)
    within = [np.all((mesh.triangles >= a) & (mesh.triangles <= b), axis=1) for a, b in rig.parts.values()]
    helper = sum(int(w.sum()) for p, w in zip(rig.parts, within, strict=True) if p.rsplit("_", 1)[0] in HELPERS)
    assert len(tris) == 52220 - helper and sum(n for _, n, *_ in batches) == len(tris)
    blended = [b[3] for b in batches]
    assert blended == sorted(blended) and {b[4] for b in batches} == {0, 1, 2, 3}  # opaque first; each pattern


def test_each_eyeball_is_a_cornea_shell_over_an_iris():
    neutral, _, _, _ = _rig_arrays()
    rig = load_rig()
    for side, sign in (("left", 1.0), ("right", -1.0)):
        a, b = rig.parts[f"eyeball_{side}"]
        eye = eye_geometry(neutral, rig.triangles, a, b)
        assert eye is not None and len(eye.outer) + len(eye.inner) == b - a + 1
        assert eye.outer.min() == a  # the kit lists the outer shell first
        assert np.sign(eye.centre[0]) == sign and eye.axis[2] > 0.95  # looking forward, towards the viewer
        assert 18.0 < eye.iris_deg < 32.0 and 0.2 * eye.iris_deg <= eye.pupil_deg <= 0.5 * eye.iris_deg


@pytest.mark.parametrize("cpu_blend", [False, True])
def test_both_blends_give_the_rig_face(studio, face, cpu_blend):
    from puppet.render.gl import FaceRenderer

    # the GPU pass blends every vertex first, then only those the components move; the numpy blend (the default
    # on software GL) blends the vertices the triangles draw: both give the model's surface there
    renderer = FaceRenderer(studio.ctx, face, cpu_blend=cpu_blend)
    try:
        drawn = np.unique(renderer._rig.order(renderer.mesh.triangles)[0])
        for c in (np.array([1.5, -0.7, 0.4]), np.array([-0.3, 2.0, 1.0]), np.zeros(3)):
            pos, normals = renderer.gpu_surface(c)
            want = face.reconstruct(c, dtype=np.float64).reshape(-1, 3)
            idx = drawn if cpu_blend else slice(None)
            np.testing.assert_allclose(pos[idx], want[idx], atol=1e-4)
            assert np.all(np.abs(np.linalg.norm(normals[drawn], axis=1) - 1.0) < 1e-6)
            if cpu_blend:  # the box the studio stretches a smaller view by holds every drawn vertex, snugly
                lo, hi = renderer.drawn_box
                extent = pos[drawn].max(axis=0) - pos[drawn].min(axis=0)
                assert np.all(pos[drawn] >= lo - 1e-5) and np.all(pos[drawn] <= hi + 1e-5)
                assert np.all(hi - lo <= extent + 1e-5)
            else:
                assert renderer.drawn_box is None
        if not cpu_blend:
            runs = renderer._surface_runs
            assert 0 < sum(n for _, n in runs) < renderer.mesh.n_vertices  # the skull is not blended again
    finally:
        renderer.release()


def test_the_camera_frames_the_head_above_the_chin(studio, background):
    img = studio.render(np.zeros(3)).astype(int)
    drawn = np.abs(img - background.astype(int)).max(axis=2) > 12
    assert drawn.mean() > 0.25  # the head fills much of the view
    mesh = studio.left.mesh
    lm = mesh.mean[mesh.rig.landmarks]
    cam, vp = studio.cameras[0], studio.viewports()[0]
    eyes = cam.project(lm[36:48], vp)
    chin = cam.project(lm[8:9], vp)[0]
    brows = cam.project(lm[17:27], vp)
    assert np.all((eyes >= 0) & (eyes < SIZE)) and 0 <= chin[1] < SIZE[1] and brows[:, 1].min() > 0
    assert (chin[1] - eyes[:, 1].mean()) / SIZE[1] > 0.3  # eyes to chin: a third of the height and more
    top = cam.project(mesh.mean[[int(np.argmax(mesh.mean[:, 1]))]], vp)[0]
    assert 0 < top[1] < 0.2 * SIZE[1]  # the whole head: the crown (a fox's ear tips) just inside the top edge
    ears = cam.project(mesh.mean[[int(np.argmin(mesh.mean[:, 0])), int(np.argmax(mesh.mean[:, 0]))]], vp)
    assert np.all((ears[:, 0] > 0) & (ears[:, 0] < SIZE[0]))  # and the ears inside the sides
    # orbit and zoom still move the view, and reset brings back the framing
    cam.orbit(35.0, 10.0)
    cam.zoom(0.8)
    moved = studio.render(np.zeros(3)).astype(int)
    cam.reset()
    assert np.abs(moved - img).mean() > 5.0
    assert np.abs(studio.render(np.zeros(3)).astype(int) - img).max() <= 1


def test_the_open_jaw_shows_teeth_and_tongue(studio):
    mesh = studio.left.mesh
    opened = np.array([2.0, 0.0, 0.0])
    # the pixels between the inner lips of the open mouth, at rest and open
    lips = studio.cameras[0].project(mesh.surface(opened)[mesh.rig.landmarks[60:68]], studio.viewports()[0])
    rows, cols = np.mgrid[0 : SIZE[1], 0 : SIZE[0]]
    mouth = _inside(np.c_[cols.ravel(), rows.ravel()], lips).reshape(SIZE[1], SIZE[0])
    assert mouth.sum() > 1500

    def colours(c: np.ndarray) -> tuple[float, float]:
        h, s, v = hsv(studio.render(c)[mouth]).T
        teeth = hue_near(h, "teeth", 30.0) & (s < 1.1 * material_hsv("teeth")[1]) & (v > 0.45)
        inside = (hue_near(h, "gums_and_tongue", 20.0) | hue_near(h, "mouth_socket", 20.0)) & (v < 0.6) & (s > 0.3)
        return float(teeth.mean()), float(inside.mean())

    teeth_rest, inside_rest = colours(np.zeros(3))
    teeth_open, inside_open = colours(opened)
    assert teeth_rest < 0.005 and inside_rest < 0.01  # closed: lips and skin
    assert teeth_open > 0.03 and inside_open > 0.3  # open: teeth, tongue and the dark mouth


def _on_eye(eye, theta: float, azimuth: float) -> np.ndarray:
    """The point of the eyeball's outer shell ``theta`` degrees from its axis at ``azimuth`` (0: the +x side)."""
    e1 = np.cross([0.0, 1.0, 0.0], eye.axis)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(eye.axis, e1)
    t = np.radians(theta)
    side = np.cos(azimuth) * e1 + np.sin(azimuth) * e2
    return eye.centre + eye.radius * (np.cos(t) * eye.axis + np.sin(t) * side)


def test_the_eyes_show_iris_pupil_and_sclera(studio):
    img = studio.render(np.zeros(3))
    mesh = studio.left.mesh
    for side in ("left", "right"):
        a, b = mesh.rig.parts[f"eyeball_{side}"]
        eye = eye_geometry(mesh.mean, mesh.rig.triangles, a, b)
        # points on the eyeball: in the iris below the pupil, the pupil, the sclera either side of the iris
        spots = np.array(
            [_on_eye(eye, 0.6 * eye.iris_deg, -np.pi / 2), _on_eye(eye, 0.0, 0.0)]
            + [_on_eye(eye, 1.45 * eye.iris_deg, azimuth) for azimuth in (0.0, np.pi)]
        )
        px = np.round(studio.cameras[0].project(spots, studio.viewports()[0])).astype(int)
        iris, pupil, *sclera = (hsv(img[y - 1 : y + 2, x - 1 : x + 2].reshape(-1, 3).mean(axis=0)) for x, y in px)
        assert hue_near(iris[0], "iris", 15.0) and iris[1] > 0.4, (side, iris)
        assert pupil[2] < 0.1, (side, pupil)
        assert all(s[1] < 0.25 and s[2] > 0.6 for s in sclera), (side, sclera)


def test_the_helper_layers_draw_nothing(gl, background):
    from puppet.render.offscreen import OffscreenStudio

    rig = load_rig()
    keep = np.zeros(len(rig.triangles), dtype=bool)
    for part, (a, b) in rig.parts.items():
        if part.rsplit("_", 1)[0] in HELPERS:
            keep |= np.all((rig.triangles >= a) & (rig.triangles <= b), axis=1)
    helpers = rig.triangles[keep]
    assert len(helpers) > 1000
    with OffscreenStudio(SIZE, left=rig_face(faces=helpers), samples=4) as s:
        s.cameras[0].zoom(0.3)  # close on the eyes, where the layers are
        s.cameras[0].target = s.left.mesh.mean[rig.parts["eyeball_left"][0]].copy()
        # the backdrop does not depend on the camera: an empty studio's image is the background of any view
        np.testing.assert_array_equal(s.render(np.array([1.0, 0.0, 0.0])), background)


def test_wire_and_markers_of_a_rig_face(gl, background):
    from puppet.render.offscreen import OffscreenStudio

    rig = load_rig()
    plain = rig_face()
    with OffscreenStudio(SIZE, left=plain, samples=4) as s:
        np.testing.assert_array_equal(s.render(mode="wire"), background)  # no markers: nothing to draw
        surface = s.render()
        np.testing.assert_array_equal(s.render(markers=True), surface)
    lm = rig.landmarks
    markers = {"CHIN": lm[8], "NOSE_TIP": lm[30], "MOUTH_CORNER_L": lm[54], "MOUTH_CORNER_R": lm[48]}
    markers = {name: int(v) for name, v in markers.items()}
    with OffscreenStudio(SIZE, left=rig_face(markers=markers), samples=4) as s:
        assert s.left.mesh.n_wire == 4
        at_markers = plain.mean.reshape(-1, 3)[list(markers.values())]
        np.testing.assert_allclose(s.left.gpu_reconstruct(np.zeros(3)), at_markers, atol=1e-5)
        wire = s.render(mode="wire").astype(int)
        assert (np.abs(wire - background.astype(int)).max(axis=2) > 40).sum() > 4 * 20  # four dots
        overlay = s.render(markers=True).astype(int)
        assert (np.abs(overlay - s.render().astype(int)).max(axis=2) > 40).sum() > 4 * 10  # the dots on the skin


def write_docs(folder: Path = DOCS) -> list[Path]:
    """Draw the README's pictures of the head: at rest and with the jaw at +2 sigma."""
    from puppet.render.offscreen import OffscreenStudio

    with OffscreenStudio(SIZE, left=rig_face(), samples=4) as s:
        return [
            s.save_png(folder / "head_neutral.png", np.zeros(3)),
            s.save_png(folder / "head_jaw.png", np.array([2.0, 0.0, 0.0])),
        ]


if __name__ == "__main__":
    for path in write_docs():
        print(path)


def test_the_vertex_lit_skin_takes_the_maps_mip_level_from_the_camera(studio, face):
    from puppet.render.camera import Camera
    from puppet.render.gl import FaceRenderer

    plain = FaceRenderer(studio.ctx, face)
    assert not plain.vertex_light  # pictures and videos: lit per pixel
    plain.release()
    renderer = FaceRenderer(studio.ctx, face, lod=True)
    try:
        assert renderer.vertex_light
        levels = [renderer._paint_lod(Camera(distance=d), 694) for d in (10.0, 40.0, 80.0, 160.0, 1e6)]
        assert levels[0] == 0.0  # close up: the full map
        assert levels[2] - levels[1] == 1.0 and levels[3] - levels[2] == 1.0  # twice as far: one level down
        assert levels[4] == int(np.log2(renderer._paint_tex.size[0]))  # never past the last level
        assert renderer._paint_lod(Camera(distance=80.0), 347) == levels[2] + 1  # half the pixels: one more
    finally:
        renderer.release()
