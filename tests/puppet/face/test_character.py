"""The performer's own character: the shipped head written as a glTF avatar with ARKit-named morph targets (as
Ready Player Me and perfect-sync VRM avatars carry them), read back, and its targets driven by the rig weights."""

from __future__ import annotations

import json

import numpy as np
import pytest

from puppet.capture.arkit import ARKIT_NAMES, arkit_from_rig
from puppet.face.character import (
    DEFAULT_SHAPES,
    HEAD_PIVOT_CM,
    CharacterError,
    head_rotation,
    load_character,
    write_rig_character,
)
from puppet.face.model import FaceModel
from puppet.face.rig import load_rig

OFFSET = np.array([0.0, 1.6, 0.0])  # write_rig_character's default: the head at standing height, in metres


@pytest.fixture(scope="module")
def avatar(tmp_path_factory):
    return write_rig_character(tmp_path_factory.mktemp("avatar") / "avatar.glb")


@pytest.fixture(scope="module")
def character(avatar):
    return load_character(avatar)


def _kept(rig) -> np.ndarray:
    """The rig's vertices the avatar keeps, in its order (skin, mouth, teeth, eyes)."""
    from puppet.face.character import _PARTS

    return np.concatenate([rig.part(p) for _, parts, _ in _PARTS for p in parts])


def _rig_model(k: int = 3, seed: int = 0) -> FaceModel:
    """A small model holding its components as the shipped rig's weights (as one fitted from ARKit does)."""
    rig = load_rig()
    rng = np.random.default_rng(seed)
    r = rig.n_shapes
    return FaceModel(
        np.zeros(3), np.eye(k, 3), np.ones(k), np.full(k, 1 / k), {"rig": {"name": "ict_head", "shapes": rig.names}},
        rig_mean=rng.uniform(0.0, 0.4, r), rig_components=rng.normal(0.0, 0.3, (k, r)),
    )  # fmt: skip


def test_the_avatar_gives_its_targets_by_arkit_name_and_lists_the_missing_ones(character):
    # jawOpen, EyeBlink_L, eyeBlinkRight, mouthSmile_L, MouthSmileRight, browInnerUp: six spellings, one name each
    assert character.targets == [
        "EyeBlinkLeft", "EyeBlinkRight", "JawOpen", "MouthSmileLeft", "MouthSmileRight", "BrowInnerUp",
    ]  # fmt: skip
    assert len(DEFAULT_SHAPES) == character.k == character.face.k == 6
    assert "viseme_aa" not in character.targets  # a target no ARKit name matches is left out
    assert len(character.missing) == 46 and "TongueOut" in character.missing and "JawLeft" in character.missing
    text = character.missing_text()
    assert "\n" not in text and text.startswith(str(character.source)) and "46 of the 52" in text
    assert character.face.metadata["kind"] == "mesh" and np.all(character.face.stddev == 1.0)


def test_the_mesh_and_its_targets_are_the_heads_in_metres(character):
    rig = load_rig()
    keep = _kept(rig)
    verts = character.face.mean.reshape(-1, 3)
    np.testing.assert_allclose(verts, rig.neutral[keep] / 100.0 + OFFSET, atol=1e-6)  # the Avatar node's offset
    comps = character.face.components.reshape(character.k, -1, 3)
    jaw = rig.deltas[rig.index("jawOpen")][keep] / 100.0
    np.testing.assert_allclose(comps[character.targets.index("JawOpen")], jaw, atol=1e-7)
    brows = (rig.deltas[rig.index("browInnerUp_L")] + rig.deltas[rig.index("browInnerUp_R")])[keep] / 100.0
    np.testing.assert_allclose(comps[character.targets.index("BrowInnerUp")], brows, atol=1e-7)
    tris = np.asarray(character.face.metadata["mesh"]["faces"])
    assert tris.shape[1] == 3 and tris.min() >= 0 and tris.max() < character.n_vertices
    # the materials' colours per vertex: skin first, the dark eyes last
    albedo = character.face.albedo
    assert albedo.shape == (character.n_vertices, 3) and albedo[0, 0] > 150 and albedo[-1].max() < 100
    assert character.head_node == "Head"
    np.testing.assert_allclose(character.pivot, np.array(HEAD_PIVOT_CM) / 100.0 + OFFSET, atol=1e-9)
    lo, hi = (np.asarray(b) for b in character.face.metadata["mesh"]["frame_box"])
    assert np.all(lo >= verts.min(axis=0) - 1e-9) and np.all(hi <= verts.max(axis=0) + 1e-9)
    assert 0.15 < hi[1] - lo[1] < 0.35  # about a head's height: the camera frames the head, not the neck


def test_weights_are_the_rig_weights_read_as_arkit_shapes(character):
    model = _rig_model()
    character.bind(model)
    rng = np.random.default_rng(1)
    c = rng.normal(0.0, 1.5, (20, model.k))
    full = arkit_from_rig(model.rig_weights(c), model.rig_names)
    cols = [ARKIT_NAMES.index(t) for t in character.targets]
    np.testing.assert_allclose(character.weights(c), np.clip(full[:, cols], 0, 1), atol=1e-6)
    one = character.weights(c[0])
    assert one.shape == (6,) and one.dtype == np.float32 and np.all((one >= 0) & (one <= 1))


def test_a_model_without_rig_weights_cannot_play_a_character(character):
    markers = FaceModel(np.zeros(6), np.eye(1, 6), np.ones(1), np.ones(1))
    with pytest.raises(CharacterError, match="rig weights"):
        character.bind(markers)


def test_the_pose_turns_the_head_about_its_pivot(character):
    np.testing.assert_allclose(character.pose(), np.eye(4), atol=1e-12)
    m = character.pose(0.3, -0.1, 0.05)
    np.testing.assert_allclose(m[:3, :3] @ character.pivot + m[:3, 3], character.pivot, atol=1e-12)
    np.testing.assert_allclose(m[:3, :3].T @ m[:3, :3], np.eye(3), atol=1e-12)
    forward = head_rotation(0.3, 0.0, 0.0) @ [0.0, 0.0, 1.0]
    assert forward[0] > 0.29  # a positive yaw turns the face (+z) towards +x, the subject's left
    assert character.head_pose(None) is None
    np.testing.assert_allclose(character.head_pose([np.nan, 0.0, 0.0]), np.eye(4), atol=1e-12)


def test_a_gltf_with_every_shape_and_an_inline_buffer(tmp_path):
    path = write_rig_character(tmp_path / "all.gltf", shapes="all", head=False)
    ch = load_character(path)
    assert ch.missing == ["TongueOut"] and ch.k == 51  # the ICT head has every ARKit shape but the tongue
    assert ch.head_node is None  # no Head node: the pivot is guessed, at the chin's height inside the head
    verts = ch.face.mean.reshape(-1, 3)
    assert verts[:, 1].min() < ch.pivot[1] < verts[:, 1].max()


def test_a_vrm_expression_table_names_targets_named_otherwise(avatar, tmp_path):
    """A perfect-sync VRM 0.x avatar: targets with the app's own names, bound to ARKit-named expressions."""
    import pygltflib

    gltf = pygltflib.GLTF2.load_binary(str(avatar))
    names = gltf.meshes[0].extras["targetNames"]
    gltf.meshes[0].extras["targetNames"] = [f"Fcl_{i}" for i in range(len(names))]
    jaw = names.index("jawOpen")
    gltf.extensions = {
        "VRM": {
            "blendShapeMaster": {"blendShapeGroups": [
                {"name": "JawOpen", "presetName": "unknown", "binds": [{"mesh": 0, "index": jaw, "weight": 100}]},
                {"name": "A", "presetName": "a", "binds": [{"mesh": 0, "index": 0, "weight": 100}]},
            ]},
            "humanoid": {"humanBones": [{"bone": "head", "node": 2}]},
        }
    }  # fmt: skip
    gltf.save_binary(str(tmp_path / "avatar.vrm"))
    ch = load_character(tmp_path / "avatar.vrm")
    assert ch.targets == ["JawOpen"] and ch.head_node == "Head"
    # VRM 0.x faces -z: turned round to face +z (x and z negated)
    base = load_character(avatar)
    np.testing.assert_allclose(ch.face.mean.reshape(-1, 3), base.face.mean.reshape(-1, 3) * [-1, 1, -1], atol=1e-9)


def test_a_skinned_mesh_is_read_at_its_bind_pose(avatar, character, tmp_path):
    """Avatars are skinned: each vertex sits where its joints' rest transforms and inverse bind matrices put it
    (the mesh node's own transform does not count). Here one joint, the Head, binds the head where it was."""
    import pygltflib as g

    gltf = g.GLTF2.load_binary(str(avatar))
    blob = bytearray(gltf.binary_blob())

    def add(array: np.ndarray, kind: str, component: int) -> int:
        raw = np.ascontiguousarray(array).tobytes()
        gltf.bufferViews.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(raw)))
        blob.extend(raw + b"\0" * (-len(raw) % 4))
        gltf.accessors.append(
            g.Accessor(bufferView=len(gltf.bufferViews) - 1, componentType=component, count=len(array), type=kind)
        )
        return len(gltf.accessors) - 1

    for prim in gltf.meshes[0].primitives:
        n = gltf.accessors[prim.attributes.POSITION].count
        prim.attributes.JOINTS_0 = add(np.zeros((n, 4), np.uint8), "VEC4", g.UNSIGNED_BYTE)
        prim.attributes.WEIGHTS_0 = add(np.tile(np.float32([1, 0, 0, 0]), (n, 1)), "VEC4", g.FLOAT)
    head_world, offset = np.eye(4), np.eye(4)
    head_world[:3, 3] = OFFSET + np.array(HEAD_PIVOT_CM) / 100.0
    offset[:3, 3] = OFFSET
    ibm = np.linalg.inv(head_world) @ offset  # the joint's rest transform times it: the Avatar's offset
    gltf.skins = [
        g.Skin(joints=[2], inverseBindMatrices=add(ibm.T.reshape(1, 16).astype(np.float32), "MAT4", 5126))
    ]
    gltf.nodes[1].skin = 0
    gltf.nodes[1].translation = [5.0, 0.0, 0.0]  # ignored for a skinned mesh, as glTF says
    gltf.buffers[0].byteLength = len(blob)
    gltf.set_binary_blob(bytes(blob))
    gltf.save_binary(str(tmp_path / "skinned.glb"))
    skinned = load_character(tmp_path / "skinned.glb")
    np.testing.assert_allclose(skinned.face.mean, character.face.mean, atol=1e-6)
    np.testing.assert_allclose(skinned.face.components, character.face.components, atol=1e-7)


def test_a_file_with_no_arkit_target_is_a_one_line_error(avatar, tmp_path):
    path = write_rig_character(tmp_path / "plain.gltf")
    doc = json.loads(path.read_text())
    doc["meshes"][0]["extras"]["targetNames"] = [f"pc{i + 1}" for i in range(len(DEFAULT_SHAPES) + 1)]
    path.write_text(json.dumps(doc))
    with pytest.raises(CharacterError) as err:
        load_character(path)
    assert str(err.value).startswith(str(path)) and "ARKit" in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(
    "content, says",
    [
        (b"not a model at all", "not a glTF 2.0 file"),
        (b"glTF\x02\x00\x00\x00\x40\x00\x00\x00", "not a glTF 2.0 file"),
        (b'{"asset": {"version": "2.0"}, "meshes": []}', "no triangle mesh"),
        (None, "reaches past"),  # the avatar cut short: its buffer ends before its views do
        (b'{"asset": {"version": "2.0"}, "extensionsRequired": ["KHR_draco_mesh_compression"]}', "compressed"),
    ],
)
def test_an_unreadable_or_malformed_file_is_an_error_naming_it(avatar, tmp_path, content, says):
    path = tmp_path / "broken.glb"
    path.write_bytes(avatar.read_bytes()[:200_000] if content is None else content)
    with pytest.raises(CharacterError, match=says) as err:
        load_character(path)
    assert str(err.value).startswith(str(path)) and "\n" not in str(err.value)
    with pytest.raises(CharacterError, match="no such character file"):
        load_character(tmp_path / "absent.glb")


def test_our_own_glb_export_of_a_take_plays_back_as_a_character(tmp_path):
    # the shipped head exported with its expression shapes (named as the rig names them: browInnerUp_L ...),
    # then loaded back as a character: the halves of BrowInnerUp and CheekPuff make the whole shapes
    import numpy as np

    from puppet.export import export_take
    from puppet.face.character import load_character
    from puppet.live.stage import open_stage
    from puppet.takes.take import Take

    model = open_stage().model
    take = Take(np.arange(3) / 60.0, np.zeros((3, model.k), np.float32), metadata={"rate": 60.0, "k": model.k})
    path = export_take(take, tmp_path / "head.glb", model, progress=False)
    ch = load_character(path).bind(model)
    assert {"JawOpen", "BrowInnerUp", "CheekPuff", "EyeBlinkLeft"} <= set(ch.targets)
    assert len(ch.targets) >= 50 and "TongueOut" in ch.missing
    w = ch.weights(np.r_[2.0, np.zeros(model.k - 1)])
    assert w[ch.targets.index("JawOpen")] > 0.2  # PC1 opens the jaw
