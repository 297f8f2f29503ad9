"""The performer's own character: a glTF 2.0 or VRM avatar whose ARKit-named morph targets the performance drives.

A character is read from a ``.glb``, ``.gltf`` or ``.vrm`` file (a VRM is a glb with extensions): every triangle
primitive of the scene, placed by its node's world transform (a skinned mesh at its bind pose), becomes one mesh,
and the morph targets whose names are ARKit blendshapes in any spelling (``jawOpen``, ``JawOpen``,
``eyeBlink_L``, ``EyeBlinkLeft``; :func:`puppet.capture.arkit.canonical`) become its components. Names come from
``mesh.extras.targetNames`` (or a primitive's ``extras.targetNames``); a VRM's expression table (VRM 0.x
``blendShapeGroups``, VRM 1.0 ``expressions``) adds the ARKit-named expressions of a perfect-sync avatar whose
targets are named otherwise.

The mesh is held as a :class:`~puppet.face.model.FaceModel` *in weight space*: the mean is the base mesh, each
component one target's displacement and its stddev 1, so the renderer draws it with the target weights as its
coefficients. :meth:`Character.weights` turns a model's coefficients into those weights exactly:
``rig_weights(c)`` (clipped to [0, 1]) through :func:`~puppet.capture.arkit.arkit_from_rig`, one linear map.
:meth:`Character.pose` turns the head (yaw, pitch, roll) into a model matrix about the head's pivot, the head bone
where the file has one. Lengths stay in the file's metres; +y is up and the character faces +z (a VRM 0.x avatar,
which faces -z, is turned round when it is read).

:func:`write_rig_character` writes the shipped head as such an avatar (ARKit-named targets, a ``Head`` node),
which the tests load back.
"""

from __future__ import annotations

import base64
import json
import re
import struct
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from puppet.capture.arkit import APPLE_NAMES, ARKIT_NAMES, arkit_from_rig, canonical, rig_targets
from puppet.errors import FacepuppetError
from puppet.face.model import FaceModel

__all__ = [
    "CHARACTER_SUFFIXES",
    "Character",
    "CharacterError",
    "head_rotation",
    "load_character",
    "write_rig_character",
]

CHARACTER_SUFFIXES = (".glb", ".gltf", ".vrm")
"""The files a character is read from."""

DEFAULT_SHAPES: tuple[str, ...] = (
    "jawOpen",
    "EyeBlink_L",
    "eyeBlinkRight",
    "mouthSmile_L",
    "MouthSmileRight",
    "browInnerUp",
)
"""The targets :func:`write_rig_character` writes by default, spelled as different avatars spell them."""

_SKIN = (204, 158, 136)
"""sRGB colour of a primitive with no material colour."""

_COMPONENTS = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_COMPRESSIONS = ("KHR_draco_mesh_compression", "EXT_meshopt_compression")
"""Required extensions that pack the mesh data where this reader cannot see it."""
_NORMALISED = {np.int8: 127.0, np.uint8: 255.0, np.int16: 32767.0, np.uint16: 65535.0}


class CharacterError(FacepuppetError, ValueError):
    """A character file could not be read or used: the message names the file and says what to give instead."""


@dataclass(eq=False)
class Character:
    """An avatar ready to play: ``face`` its mesh in weight space (mean the base mesh in metres, one component
    per target, stddev 1; ``metadata["kind"]`` is ``"mesh"``, so it draws as a mesh face), ``targets`` the
    ARKit names of the components in order, ``missing`` the ARKit names it has no target for, ``pivot`` (3,)
    the point the head turns about and ``head_node`` the node it came from (None when guessed).

    :meth:`bind` ties it to a model with rig weights; then :meth:`weights` maps that model's coefficients to
    the targets' weights."""

    face: FaceModel
    targets: list[str]
    missing: list[str]
    source: str
    pivot: np.ndarray
    head_node: str | None = None
    _map: np.ndarray | None = field(default=None, repr=False)
    _model: FaceModel | None = field(default=None, repr=False)

    @property
    def k(self) -> int:
        """Number of the character's targets (its components)."""
        return self.face.k

    @property
    def n_vertices(self) -> int:
        """Vertices of the character's mesh (every primitive together)."""
        return self.face.dim // 3

    def bind(self, model: FaceModel) -> Character:
        """Play from ``model``'s coefficients: it must hold its components as rig weights (a model fitted from an
        ARKit capture). Returns the character itself."""
        if not model.has_rig:
            raise CharacterError(
                "a character plays from rig weights, and this face model has markers only",
                file=self.source,
                fix="play an ARKit capture (the default, or --capture a Live Link Face CSV)",
            )
        rig = model.rig_names
        full = arkit_from_rig(np.eye(len(rig)), rig)  # (R, 52): the linear map from rig weights to ARKit's
        index = {n: i for i, n in enumerate(ARKIT_NAMES)}
        self._map = np.ascontiguousarray(full[:, [index[t] for t in self.targets]])
        self._model = model
        return self

    @property
    def model(self) -> FaceModel | None:
        """The model the character plays from (None before :meth:`bind`)."""
        return self._model

    def weights(self, c: np.ndarray) -> np.ndarray:
        """The targets' weights (k_char,), or (B, k_char) for (B, k), for the bound model's coefficients ``c``:
        the rig weights (clipped to [0, 1]) mapped to ARKit's shapes, clipped again."""
        if self._model is None or self._map is None:
            raise CharacterError("the character is not bound to a face model yet", file=self.source)
        w = self._model.rig_weights(np.asarray(c, dtype=np.float64)) @ self._map
        return np.clip(w, 0.0, 1.0).astype(np.float32)

    def pose(self, yaw: float = 0.0, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
        """The (4, 4) model matrix turning the character's head by yaw, pitch, roll (radians) about its pivot:
        ``T(pivot) R T(-pivot)``, ``R`` from :func:`head_rotation`."""
        m = np.eye(4)
        m[:3, :3] = head_rotation(yaw, pitch, roll)
        m[:3, 3] = self.pivot - m[:3, :3] @ self.pivot
        return m

    def head_pose(self, head: np.ndarray | Sequence[float] | None) -> np.ndarray | None:
        """:meth:`pose` for one capture frame's (yaw, pitch, roll), NaN read as 0; None for no head rotation."""
        if head is None:
            return None
        yaw, pitch, roll = np.nan_to_num(np.asarray(head, dtype=np.float64).reshape(3))
        return self.pose(float(yaw), float(pitch), float(roll))

    def missing_text(self) -> str:
        """The one-line warning naming the ARKit shapes the character lacks (empty when it has them all)."""
        if not self.missing:
            return ""
        return (
            f"{self.source}: no morph target for {len(self.missing)} of the {len(ARKIT_NAMES)} ARKit shapes "
            f"(they stay still): {', '.join(self.missing)}"
        )


def head_rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """The (3, 3) rotation of a head turned by yaw (about +y), pitch (about +x) and roll (about +z), radians,
    right-handed, applied roll first: ``R = Ry(yaw) Rx(pitch) Rz(roll)``, as ARKit's head angles are read."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    rz = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])
    return ry @ rx @ rz


# ------------------------------------------------------------------------------------------------------ reading
class _Doc:
    """A parsed glTF document with its buffers, read through one accessor decoder; every failure says where."""

    def __init__(self, path: Path) -> None:
        import pygltflib

        self.path = path
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise CharacterError(f"cannot read: {exc.strerror or exc}", file=path) from None
        try:
            with warnings.catch_warnings():  # pygltflib warns of chunks and versions it skips: not ours to say
                warnings.simplefilter("ignore")
                if data[:4] == b"glTF":
                    gltf = pygltflib.GLTF2.load_from_bytes(data)
                else:
                    gltf = pygltflib.GLTF2.gltf_from_json(data.decode("utf-8-sig"))
        except Exception as exc:  # pygltflib raises many kinds (struct, JSON, type errors) on a bad file
            raise CharacterError(
                f"not a glTF 2.0 file ({type(exc).__name__}: {_first_line(exc)})",
                file=path,
                fix="give a .glb, .gltf or .vrm avatar",
            ) from None
        if gltf is None or not isinstance(getattr(gltf, "meshes", None), list):
            raise CharacterError("not a glTF 2.0 file", file=path, fix="give a .glb, .gltf or .vrm avatar")
        packed = sorted(set(gltf.extensionsRequired or []) & set(_COMPRESSIONS))
        if packed:
            raise CharacterError(
                f"its meshes are compressed ({', '.join(packed)}), which facepuppet does not read",
                file=path,
                fix="export the avatar again without mesh compression",
            )
        self.gltf = gltf
        self._buffers: dict[int, bytes] = {}

    def fail(self, message: str) -> CharacterError:
        return CharacterError(message, file=self.path)

    def _item(self, kind: str, index: object):
        items = getattr(self.gltf, kind, None) or []
        if not isinstance(index, int) or not 0 <= index < len(items):
            raise self.fail(f"refers to {kind[:-1]} {index}, which the file does not have")
        return items[index]

    def buffer(self, index: int) -> bytes:
        """The bytes of buffer ``index``: the glb's binary chunk, a data URI, or a file beside the document."""
        if index not in self._buffers:
            buf = self._item("buffers", index)
            uri = getattr(buf, "uri", None)
            if uri is None:
                data = self.gltf.binary_blob()
                if data is None:
                    raise self.fail(f"buffer {index} has no data (no binary chunk and no uri)")
            elif uri.startswith("data:"):
                try:
                    data = base64.b64decode(uri.split(",", 1)[1])
                except (IndexError, ValueError):
                    raise self.fail(f"buffer {index}'s data URI is not base64") from None
            else:
                where = self.path.parent / unquote(uri)
                try:
                    data = where.read_bytes()
                except OSError:
                    raise CharacterError(
                        f"cannot read buffer {index}'s file {uri}", file=self.path, fix="keep it beside the file"
                    ) from None
            self._buffers[index] = bytes(data)
        return self._buffers[index]

    def view(self, index: int) -> tuple[bytes, int, int, int | None]:
        """A buffer view's buffer, offset, length and stride."""
        v = self._item("bufferViews", index)
        data = self.buffer(v.buffer)
        start, length = int(v.byteOffset or 0), int(v.byteLength or 0)
        if start + length > len(data):
            raise self.fail(f"buffer view {index} reaches past the end of its buffer")
        return data, start, length, (int(v.byteStride) if v.byteStride else None)

    def _strided(
        self, view: int, offset: int, dtype: np.dtype, width: int, count: int, stride: int | None = None
    ) -> np.ndarray:
        data, start, length, view_stride = self.view(view)
        item = dtype.itemsize * width
        step = stride or view_stride or item
        need = offset + step * (count - 1) + item if count else 0
        if offset < 0 or need > length:
            raise self.fail(f"an accessor on buffer view {view} reaches past the view's end")
        if not count:
            return np.zeros((0, width), dtype=dtype)
        arr = np.ndarray(
            (count, width), dtype=dtype, buffer=data, offset=start + offset, strides=(step, dtype.itemsize)
        )
        return arr.copy()

    def accessor(self, index: int, as_float: bool = True) -> np.ndarray:
        """An accessor's elements as (count, width): floats (normalised integers scaled, as the spec says) or,
        with ``as_float`` False, the stored integers (indices, joints). Sparse accessors are applied."""
        acc = self._item("accessors", index)
        kind = _COMPONENTS.get(acc.componentType)
        width = _WIDTHS.get(acc.type)
        if kind is None or width is None or not isinstance(acc.count, int) or acc.count < 0:
            raise self.fail(f"accessor {index} has an unknown component type or element type")
        dtype = np.dtype(kind).newbyteorder("<")
        if acc.bufferView is None:
            out = np.zeros((acc.count, width), dtype=dtype)
        else:
            out = self._strided(acc.bufferView, int(acc.byteOffset or 0), dtype, width, acc.count)
        sparse = acc.sparse
        if sparse is not None and sparse.count:
            ind_t = _COMPONENTS.get(sparse.indices.componentType)
            if ind_t is None:
                raise self.fail(f"accessor {index}'s sparse indices have an unknown type")
            idx = self._strided(
                sparse.indices.bufferView, int(sparse.indices.byteOffset or 0), np.dtype(ind_t).newbyteorder("<"),
                1, sparse.count,
            )[:, 0].astype(np.int64)  # fmt: skip
            vals = self._strided(
                sparse.values.bufferView, int(sparse.values.byteOffset or 0), dtype, width, sparse.count
            )
            if len(idx) and (idx.min() < 0 or idx.max() >= acc.count):
                raise self.fail(f"accessor {index}'s sparse indices lie outside its {acc.count} elements")
            out[idx] = vals
        if not as_float:
            return out
        if acc.normalized and kind in _NORMALISED:
            return np.maximum(out.astype(np.float64) / _NORMALISED[kind], -1.0)
        return out.astype(np.float64)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0][:160] if text else type(exc).__name__


def _get(obj: object, key: str) -> object:
    """A field of a parsed glTF object or of a plain dict (pygltflib keeps some, such as targets, as dicts)."""
    if isinstance(obj, dict):
        return obj.get(key)
    return getattr(obj, key, None)


def _local_matrix(node) -> np.ndarray:
    """A node's local transform (4, 4): its ``matrix`` (column-major), else translation, rotation, scale."""
    if node.matrix:
        return np.asarray(node.matrix, dtype=np.float64).reshape(4, 4).T
    m = np.eye(4)
    if node.scale:
        m = np.diag([*np.asarray(node.scale, dtype=np.float64)[:3], 1.0])
    if node.rotation:
        x, y, z, w = np.asarray(node.rotation, dtype=np.float64)[:4]
        r = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        rot = np.eye(4)
        rot[:3, :3] = r
        m = rot @ m
    if node.translation:
        t = np.eye(4)
        t[:3, 3] = np.asarray(node.translation, dtype=np.float64)[:3]
        m = t @ m
    return m


def _world_matrices(doc: _Doc) -> dict[int, np.ndarray]:
    """Every node of the default scene (all root nodes when the file has no scene) and its world matrix."""
    nodes = doc.gltf.nodes or []
    scenes = doc.gltf.scenes or []
    if scenes:
        scene = doc.gltf.scene if isinstance(doc.gltf.scene, int) and 0 <= doc.gltf.scene < len(scenes) else 0
        roots = list(scenes[scene].nodes or [])
    else:
        children = {c for n in nodes for c in (n.children or [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    out: dict[int, np.ndarray] = {}
    stack = [(int(i), np.eye(4)) for i in roots]
    while stack:
        i, parent = stack.pop()
        if i in out:
            continue  # a node reached twice (a malformed graph): its first placement holds
        node = doc._item("nodes", i)
        out[i] = parent @ _local_matrix(node)
        stack.extend((int(c), out[i]) for c in (node.children or []))
    return out


def _triangles(mode: int, idx: np.ndarray) -> np.ndarray:
    """Triangles (T, 3) from a primitive's indices in triangle, strip or fan order."""
    if mode == 4:
        return idx[: len(idx) // 3 * 3].reshape(-1, 3)
    if len(idx) < 3:
        return np.zeros((0, 3), dtype=np.int64)
    i = np.arange(len(idx) - 2)
    if mode == 5:  # strip: every other triangle reversed, so the winding holds
        tris = np.stack([idx[i], idx[i + 1], idx[i + 2]], axis=1)
        odd = i % 2 == 1
        tris[odd] = tris[odd][:, [1, 0, 2]]
        return tris
    return np.stack([np.full(len(i), idx[0]), idx[i + 1], idx[i + 2]], axis=1)  # fan


def _target_names(mesh, prim) -> list[str]:
    for holder in (prim, mesh):
        extras = _get(holder, "extras")
        names = extras.get("targetNames") if isinstance(extras, dict) else None
        if isinstance(names, list):
            return [str(n) for n in names]
    return []


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _linear_to_srgb(c: np.ndarray) -> np.ndarray:
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1 / 2.4) - 0.055)


def _texture_colours(doc: _Doc, texture: object, uv: np.ndarray) -> np.ndarray | None:
    """Linear colours (V, 3) sampled (nearest, repeating) from a base-colour texture at texture coordinates ``uv``
    (V, 2), or None when the image cannot be had."""
    import io

    from PIL import Image

    try:
        tex = doc._item("textures", _get(texture, "index"))
        image = doc._item("images", tex.source)
        if image.bufferView is not None:
            data, start, length, _ = doc.view(image.bufferView)
            raw = data[start : start + length]
        elif image.uri and image.uri.startswith("data:"):
            raw = base64.b64decode(image.uri.split(",", 1)[1])
        elif image.uri:
            raw = (doc.path.parent / unquote(image.uri)).read_bytes()
        else:
            return None
        with Image.open(io.BytesIO(raw)) as im:
            rgb = np.asarray(im.convert("RGB").reduce(4) if min(im.size) >= 1024 else im.convert("RGB"))
    except (CharacterError, OSError, ValueError, IndexError):
        return None  # a texture is a nicety: without it the material's colour holds
    h, w = rgb.shape[:2]
    col = np.floor(np.mod(uv[:, 0], 1.0) * w).astype(np.int64).clip(0, w - 1)
    row = np.floor(np.mod(uv[:, 1], 1.0) * h).astype(np.int64).clip(0, h - 1)
    return _srgb_to_linear(rgb[row, col].astype(np.float64) / 255.0)


def _colours(doc: _Doc, prim, n: int) -> np.ndarray:
    """A primitive's sRGB vertex colours (n, 3) uint8: COLOR_0 times the material's base colour (factor and
    texture); the default skin where the file gives no colour."""
    attrs = prim.attributes
    linear = np.ones((n, 3))
    coloured = False
    col = _get(attrs, "COLOR_0")
    if isinstance(col, int):
        c = doc.accessor(col)
        if len(c) == n:
            linear = linear * c[:, :3]
            coloured = True
    if isinstance(prim.material, int):
        mat = doc._item("materials", prim.material)
        pbr = _get(mat, "pbrMetallicRoughness")
        factor = _get(pbr, "baseColorFactor") if pbr is not None else None
        if factor:
            linear = linear * np.asarray(factor, dtype=np.float64)[:3]
            coloured = True
        texture = _get(pbr, "baseColorTexture") if pbr is not None else None
        uv_index = _get(attrs, f"TEXCOORD_{int(_get(texture, 'texCoord') or 0)}") if texture is not None else None
        if isinstance(uv_index, int):
            uv = doc.accessor(uv_index)
            sampled = _texture_colours(doc, texture, uv) if len(uv) == n else None
            if sampled is not None:
                linear = linear * sampled
                coloured = True
    if not coloured:
        return np.tile(np.array(_SKIN, dtype=np.uint8), (n, 1))
    return np.round(_linear_to_srgb(linear) * 255.0).astype(np.uint8)


def _skin_matrices(doc: _Doc, node, prim, world: dict[int, np.ndarray], n: int) -> np.ndarray | None:
    """Per vertex the (4, 4) bind-pose matrix of a skinned primitive, ``sum_j w_j G_j IBM_j`` (the skin's
    joints at their rest transforms), or None when the primitive is not skinned."""
    if node.skin is None:
        return None
    skin = doc._item("skins", node.skin)
    joints_at, weights_at = _get(prim.attributes, "JOINTS_0"), _get(prim.attributes, "WEIGHTS_0")
    if not isinstance(joints_at, int) or not isinstance(weights_at, int) or not skin.joints:
        return None
    joints = doc.accessor(joints_at, as_float=False).astype(np.int64)
    weights = doc.accessor(weights_at)
    if len(joints) != n or len(weights) != n:
        raise doc.fail(f"mesh {node.mesh}'s JOINTS_0 or WEIGHTS_0 has another count than its POSITION")
    if joints.size and (joints.min() < 0 or joints.max() >= len(skin.joints)):
        raise doc.fail(f"skin {node.skin}: a vertex names a joint the skin does not have")
    if skin.inverseBindMatrices is not None:
        ibm = doc.accessor(skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
    else:
        ibm = np.tile(np.eye(4), (len(skin.joints), 1, 1))
    if len(ibm) < len(skin.joints):
        raise doc.fail(f"skin {node.skin} has fewer inverse bind matrices than joints")
    joint_m = np.stack([world.get(int(j), np.eye(4)) @ ibm[i] for i, j in enumerate(skin.joints)])
    total = weights.sum(axis=1, keepdims=True)
    weights = np.divide(weights, total, out=np.full_like(weights, 0.25), where=total > 0)
    return np.einsum("vk,vkij->vij", weights, joint_m[joints])


def _apply(m: np.ndarray, points: np.ndarray, direction: bool = False) -> np.ndarray:
    """Points (or, with ``direction``, displacements) through one (4, 4) matrix or one per point (n, 4, 4)."""
    if m.ndim == 2:
        out = points @ m[:3, :3].T
        return out if direction else out + m[:3, 3]
    out = np.einsum("vij,vj->vi", m[:, :3, :3], points)
    return out if direction else out + m[:, :3, 3]


def _vrm_binds(doc: _Doc, node_meshes: dict[int, int]) -> dict[str, list[tuple[int, int, float]]]:
    """ARKit name -> (mesh, target, weight) binds from a VRM's expression table (0.x blendShapeGroups, whose
    weights run 0..100, or 1.0 expressions, whose binds name nodes)."""
    ext = doc.gltf.extensions or {}
    out: dict[str, list[tuple[int, int, float]]] = {}
    vrm0 = (ext.get("VRM") or {}).get("blendShapeMaster") if isinstance(ext.get("VRM"), dict) else None
    for group in (vrm0 or {}).get("blendShapeGroups") or []:
        if not isinstance(group, dict):
            continue
        name = canonical(str(group.get("name") or "")) or canonical(str(group.get("presetName") or ""))
        for b in group.get("binds") or []:
            if name and isinstance(b, dict) and isinstance(b.get("mesh"), int) and isinstance(b.get("index"), int):
                out.setdefault(name, []).append((b["mesh"], b["index"], float(b.get("weight", 100.0)) / 100.0))
    vrm1 = ext.get("VRMC_vrm") if isinstance(ext.get("VRMC_vrm"), dict) else {}
    expressions = vrm1.get("expressions") if isinstance(vrm1.get("expressions"), dict) else {}
    for table in (expressions.get("preset"), expressions.get("custom")):
        for key, expr in (table or {}).items() if isinstance(table, dict) else ():
            name = canonical(str(key))
            for b in (expr or {}).get("morphTargetBinds") or [] if isinstance(expr, dict) else []:
                mesh = node_meshes.get(b.get("node")) if isinstance(b, dict) else None
                if name and mesh is not None and isinstance(b.get("index"), int):
                    out.setdefault(name, []).append((mesh, b["index"], float(b.get("weight", 1.0))))
    return out


_HEAD_NAME = re.compile(r"(^|[^a-z])head$")


def _head_node(doc: _Doc, world: dict[int, np.ndarray]) -> int | None:
    """The node of the head bone: a VRM's humanoid ``head``, else the node named ``Head`` (any case, any prefix
    such as ``mixamorig:`` or ``J_Bip_C_``), else None."""
    ext = doc.gltf.extensions or {}
    vrm1 = ext.get("VRMC_vrm") if isinstance(ext.get("VRMC_vrm"), dict) else {}
    bones = (vrm1.get("humanoid") or {}).get("humanBones") if isinstance(vrm1.get("humanoid"), dict) else None
    if isinstance(bones, dict) and isinstance((bones.get("head") or {}).get("node"), int):
        return int(bones["head"]["node"])
    vrm0 = ext.get("VRM") if isinstance(ext.get("VRM"), dict) else {}
    for bone in (
        (vrm0.get("humanoid") or {}).get("humanBones") or [] if isinstance(vrm0.get("humanoid"), dict) else []
    ):
        if isinstance(bone, dict) and bone.get("bone") == "head" and isinstance(bone.get("node"), int):
            return int(bone["node"])
    names = {i: str(doc.gltf.nodes[i].name or "").strip().lower() for i in world}
    exact = [i for i, n in names.items() if n == "head"]
    if exact:
        return exact[0]
    found = [i for i, n in names.items() if _HEAD_NAME.search(n) and doc.gltf.nodes[i].mesh is None]
    return found[0] if found else None


@dataclass
class _Piece:
    """One primitive's share of the character: vertices, triangles, colours and its targets by ARKit name."""

    vertices: np.ndarray
    triangles: np.ndarray
    colours: np.ndarray
    targets: dict[str, np.ndarray]


def _target_delta(doc: _Doc, prim, j: int, n: int, cache: dict[int, np.ndarray]) -> np.ndarray:
    """Morph target ``j``'s POSITION displacement (n, 3) of a primitive (zero when it has none), read once."""
    if j not in cache:
        targets = prim.targets or []
        at = _get(targets[j], "POSITION") if 0 <= j < len(targets) else None
        d = doc.accessor(at)[:, :3] if isinstance(at, int) else np.zeros((n, 3))
        if len(d) != n:
            raise doc.fail(f"morph target {j} of a primitive has {len(d)} displacements for {n} vertices")
        cache[j] = d
    return cache[j]


def _pieces(doc: _Doc) -> tuple[list[_Piece], dict[int, np.ndarray]]:
    """Every triangle primitive of the scene, placed in the world, with its ARKit-named targets."""
    world = _world_matrices(doc)
    node_meshes = {i: int(doc.gltf.nodes[i].mesh) for i in world if isinstance(doc.gltf.nodes[i].mesh, int)}
    vrm = _vrm_binds(doc, node_meshes)
    pieces: list[_Piece] = []
    for i, mesh_index in node_meshes.items():
        node = doc.gltf.nodes[i]
        mesh = doc._item("meshes", mesh_index)
        defaults = list(_get(node, "weights") or mesh.weights or [])
        for prim in mesh.primitives or []:
            mode = 4 if prim.mode is None else int(prim.mode)
            pos_at = _get(prim.attributes, "POSITION")
            if mode not in (4, 5, 6) or not isinstance(pos_at, int):
                continue  # points and lines draw no surface
            base = doc.accessor(pos_at)[:, :3]
            n = len(base)
            idx = (
                doc.accessor(prim.indices, as_float=False)[:, 0].astype(np.int64)
                if prim.indices is not None
                else np.arange(n)
            )
            if len(idx) and (idx.min() < 0 or idx.max() >= n):
                raise doc.fail(f"mesh {mesh_index}: a triangle names a vertex past its {n} vertices")
            tris = _triangles(mode, idx)
            names = _target_names(mesh, prim)
            cache: dict[int, np.ndarray] = {}

            def delta(j: int, prim=prim, n=n, cache=cache) -> np.ndarray:
                return _target_delta(doc, prim, j, n, cache)

            found: dict[str, np.ndarray] = {}
            halves: dict[str, list[np.ndarray]] = {}
            for j, name in enumerate(names[: len(prim.targets or [])]):
                arkit = canonical(name)
                if arkit is not None and arkit not in found:
                    found[arkit] = delta(j)
                elif arkit is None and (whole := _unsplit(name)) is not None:
                    halves.setdefault(whole, []).append(delta(j))  # e.g. browInnerUp_L: half of BrowInnerUp
            for whole, parts in halves.items():
                if whole not in found:
                    found[whole] = np.sum(parts, axis=0)
            for arkit, binds in vrm.items():
                if arkit in found:
                    continue
                parts = [w * delta(j) for m, j, w in binds if m == mesh_index and 0 <= j < len(prim.targets or [])]
                if parts:
                    found[arkit] = np.sum(parts, axis=0)
            driven = {j for j, name in enumerate(names) if canonical(name) is not None}
            for j, w in enumerate(defaults[: len(prim.targets or [])]):
                if w and j not in driven:  # a target the file leaves on at rest is part of the base mesh
                    base = base + float(w) * delta(j)
            skin = _skin_matrices(doc, node, prim, world, n)
            m = skin if skin is not None else world[i]
            pieces.append(
                _Piece(
                    vertices=_apply(m, base),
                    triangles=tris,
                    colours=_colours(doc, prim, n),
                    targets={a: _apply(m, d, direction=True) for a, d in found.items()},
                )
            )
    return pieces, world


def _face_box(vertices: np.ndarray, comps: np.ndarray) -> tuple[np.ndarray, ...]:
    """The box of the face (the vertices some target moves by a tenth of the largest move: brows to chin, not the
    neck the jaw drags a little) and the box a camera frames the head by: that box widened by a quarter, raised
    by two fifths of its height to take in the crown, inside the whole mesh's box."""
    lo_all, hi_all = vertices.min(axis=0), vertices.max(axis=0)
    reach = np.linalg.norm(comps, axis=2).max(axis=0) if len(comps) else np.zeros(len(vertices))
    moving = reach > 0.1 * reach.max() if reach.max() > 0 else np.ones(len(vertices), dtype=bool)
    lo, hi = vertices[moving].min(axis=0), vertices[moving].max(axis=0)
    size = hi - lo
    grow_lo = np.array([0.25 * size[0], 0.05 * size[1], 0.0])
    grow_hi = np.array([0.25 * size[0], 0.40 * size[1], 0.0])
    return lo, hi, np.maximum(lo - grow_lo, lo_all), np.minimum(hi + grow_hi, hi_all)


def _unsplit(name: str) -> str | None:
    """The ARKit shape a one-sided target is half of, where ARKit has one shape for both sides (a rig's
    ``browInnerUp_L``, ``cheekPuff_R``: ARKit's BrowInnerUp, CheekPuff); None for any other name."""
    for side in ("_L", "_R", "Left", "Right", "_l", "_r"):
        if name.endswith(side) and len(name) > len(side):
            whole = canonical(name[: -len(side)])
            if whole is not None and not whole.endswith(("Left", "Right")):
                return whole
    return None


def load_character(path: str | Path) -> Character:
    """Read a character from a glTF 2.0 file (``.glb``, ``.gltf``) or a VRM avatar: its mesh, its morph targets of
    ARKit shapes and its head's pivot. A missing, unreadable or malformed file, or one with no target of an
    ARKit name, is a :class:`CharacterError` naming it."""
    p = Path(path)
    if not p.exists():
        raise CharacterError("no such character file", file=p, fix="give a .glb, .gltf or .vrm avatar")
    if not p.is_file():
        raise CharacterError("is not a file", file=p, fix="give a .glb, .gltf or .vrm avatar")
    doc = _Doc(p)
    try:
        pieces, world = _pieces(doc)
    except CharacterError:
        raise
    except (
        AttributeError,
        IndexError,
        KeyError,
        TypeError,
        ValueError,
        struct.error,
        json.JSONDecodeError,
    ) as exc:
        raise CharacterError(f"malformed glTF ({type(exc).__name__}: {_first_line(exc)})", file=p) from None
    if not pieces or not sum(len(pc.triangles) for pc in pieces):
        raise CharacterError("has no triangle mesh to draw", file=p, fix="give an avatar with a mesh")
    names = [a for a in ARKIT_NAMES if any(a in pc.targets for pc in pieces)]
    if not names:
        raise CharacterError(
            "has no morph target named after an ARKit blendshape (jawOpen, eyeBlinkLeft, ... in any spelling)",
            file=p,
            fix="export the avatar with its ARKit (perfect-sync) blendshapes",
        )
    vertices = np.concatenate([pc.vertices for pc in pieces])
    offsets = np.cumsum([0] + [len(pc.vertices) for pc in pieces])
    triangles = np.concatenate([pc.triangles + o for pc, o in zip(pieces, offsets, strict=False)])
    colours = np.concatenate([pc.colours for pc in pieces])
    comps = np.zeros((len(names), len(vertices), 3))
    for pc, o in zip(pieces, offsets, strict=False):
        for a, d in pc.targets.items():
            comps[names.index(a), o : o + len(pc.vertices)] = d
    ext = doc.gltf.extensions or {}
    if "VRM" in ext:  # VRM 0.x avatars face -z: turn them round to face +z, as glTF asks
        flip = np.diag([-1.0, 1.0, -1.0])
        vertices, comps = vertices @ flip, comps @ flip
    else:
        flip = np.eye(3)
    lo_all, hi_all = vertices.min(axis=0), vertices.max(axis=0)
    lo, hi, box_lo, box_hi = _face_box(vertices, comps)
    head = _head_node(doc, world)
    if head is not None and head in world:
        pivot = flip @ world[head][:3, 3]
        head_name = str(doc.gltf.nodes[head].name or f"node {head}")
    else:  # no head bone: about the middle of the head at the chin's height, roughly where the neck meets it
        pivot = np.array([(lo[0] + hi[0]) / 2, lo[1], (lo_all[2] + hi_all[2]) / 2])
        head_name = None
    meta = {
        "kind": "mesh",
        "source": p.name,
        "units": "m",
        "mesh": {
            "n_vertices": len(vertices),
            "faces": triangles.astype(np.int64),
            "bound": [],
            "markers": [],
            "frame_box": [box_lo.tolist(), box_hi.tolist()],
        },
        "character": {"targets": names, "file": p.name, "head": head_name},
    }
    k = len(names)
    face_model = FaceModel(
        vertices.reshape(-1),
        comps.reshape(k, -1),
        np.ones(k),
        np.zeros(k),
        meta,
        limits=np.ones(k),
        max_norm=float(np.sqrt(k)),
        albedo=colours,
    )
    missing = [a for a in ARKIT_NAMES if a not in names]
    return Character(face_model, names, missing, str(p), np.asarray(pivot, dtype=np.float64), head_name)


# ------------------------------------------------------------------------------------------------------ writing
_PARTS: tuple[tuple[str, tuple[str, ...], tuple[float, float, float]], ...] = (
    ("skin", ("face", "head_and_neck", "eye_socket_left", "eye_socket_right"), (0.62, 0.36, 0.27)),
    ("mouth", ("mouth_socket", "gums_and_tongue"), (0.20, 0.03, 0.03)),
    ("teeth", ("teeth",), (0.80, 0.76, 0.66)),
    ("eyes", ("eyeball_left", "eyeball_right"), (0.05, 0.04, 0.035)),
)
"""The shipped head's parts :func:`write_rig_character` keeps, as primitives, and their linear base colours (the
lashes and the transparent helper layers are left out)."""

HEAD_PIVOT_CM = (0.0, -7.0, -1.5)
"""Where the ``Head`` node of :func:`write_rig_character` sits on the shipped head (cm): the top of the neck."""


def write_rig_character(
    path: str | Path,
    shapes: Sequence[str] | str | None = None,
    head: bool = True,
    offset: Sequence[float] = (0.0, 1.6, 0.0),
) -> Path:
    """Write the shipped head as a glTF avatar (``.glb``, or ``.gltf`` with the buffer inline) whose morph targets
    carry ARKit names: the rig in metres, the parts of :data:`_PARTS` as primitives of one mesh, each target the
    head's displacement for that ARKit shape (both halves of a shape the rig splits), stored sparse.

    ``shapes`` names the targets as written (any ARKit spelling; default :data:`DEFAULT_SHAPES`; ``"all"``: every
    ARKit shape the rig has, in Apple's spelling); a ``viseme_aa`` target (half the jaw) that no ARKit name
    matches is added, as avatars carry such. The mesh hangs under an ``Avatar`` node at ``offset`` (metres),
    with a ``Head`` node at the top of the neck when ``head``. For tests and demonstrations: a small file that
    :func:`load_character` reads back."""
    import pygltflib as g

    from puppet.face.rig import load_rig

    path = Path(path)
    rig = load_rig()
    rig_names = list(rig.names)
    if shapes is None:
        shapes = DEFAULT_SHAPES
    elif shapes == "all":
        shapes = [a for a, c in zip(APPLE_NAMES, ARKIT_NAMES, strict=True) if rig_targets(c, rig_names)]
    names = [str(s) for s in shapes]
    unknown = [s for s in names if canonical(s) is None or not rig_targets(canonical(s), rig_names)]
    if unknown:
        raise CharacterError(f"no ARKit shape of the rig is named {', '.join(unknown)}")
    neutral = np.asarray(rig.neutral, dtype=np.float64) / 100.0
    deltas = []
    for s in names:
        idx = [rig.index(t) for t in rig_targets(canonical(s), rig_names)]
        deltas.append(np.asarray(rig.deltas, dtype=np.float64)[idx].sum(axis=0) / 100.0)
    names.append("viseme_aa")
    deltas.append(0.5 * np.asarray(rig.deltas[rig.index("jawOpen")], dtype=np.float64) / 100.0)

    blob = bytearray()
    views: list = []
    accessors: list = []

    def put(data: np.ndarray, target: int | None = None) -> int:
        raw = np.ascontiguousarray(data).tobytes()
        views.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(raw), target=target))
        blob.extend(raw + b"\0" * (-len(raw) % 4))
        return len(views) - 1

    def accessor(**kw) -> int:
        accessors.append(g.Accessor(**kw))
        return len(accessors) - 1

    primitives, materials = [], []
    tris_all = np.asarray(rig.triangles, dtype=np.int64)
    for name, parts, colour in _PARTS:
        keep = np.concatenate([rig.part(part) for part in parts])
        remap = np.full(rig.n_vertices, -1, dtype=np.int64)
        remap[keep] = np.arange(len(keep))
        tris = remap[tris_all]
        tris = tris[(tris >= 0).all(axis=1)]
        pos = neutral[keep].astype(np.float32)
        position = accessor(
            bufferView=put(pos, g.ARRAY_BUFFER), componentType=g.FLOAT, count=len(pos), type=g.VEC3,
            min=pos.min(axis=0).tolist(), max=pos.max(axis=0).tolist(),
        )  # fmt: skip
        indices = accessor(
            bufferView=put(tris.astype(np.uint32).ravel(), g.ELEMENT_ARRAY_BUFFER),
            componentType=g.UNSIGNED_INT, count=tris.size, type=g.SCALAR,
        )  # fmt: skip
        targets = []
        for d in deltas:
            dk = d[keep].astype(np.float32)
            moved = np.flatnonzero(np.abs(dk).max(axis=1) > 0)
            acc = dict(componentType=g.FLOAT, count=len(pos), type=g.VEC3)
            if len(moved):
                acc["sparse"] = g.Sparse(
                    count=len(moved),
                    indices=g.AccessorSparseIndices(
                        bufferView=put(moved.astype(np.uint32)), componentType=g.UNSIGNED_INT
                    ),
                    values=g.AccessorSparseValues(bufferView=put(dk[moved])),
                )
            acc["min"] = np.minimum(dk.min(axis=0), 0).tolist()
            acc["max"] = np.maximum(dk.max(axis=0), 0).tolist()
            targets.append({"POSITION": accessor(**acc)})
        materials.append(
            g.Material(
                name=name,
                pbrMetallicRoughness=g.PbrMetallicRoughness(
                    baseColorFactor=[*colour, 1.0], metallicFactor=0.0, roughnessFactor=0.6
                ),
                doubleSided=True,
            )
        )
        primitives.append(
            g.Primitive(
                attributes=g.Attributes(POSITION=position),
                indices=indices,
                mode=g.TRIANGLES,
                material=len(materials) - 1,
                targets=targets,
            )  # fmt: skip
        )
    nodes = [
        g.Node(name="Avatar", translation=[float(v) for v in offset], children=[1, 2] if head else [1]),
        g.Node(name="Wolf3D_Head", mesh=0),
    ]
    if head:
        nodes.append(g.Node(name="Head", translation=[v / 100.0 for v in HEAD_PIVOT_CM]))
    gltf = g.GLTF2(
        asset=g.Asset(version="2.0", generator="facepuppet write_rig_character"),
        scene=0,
        scenes=[g.Scene(nodes=[0])],
        nodes=nodes,
        meshes=[
            g.Mesh(name="head", primitives=primitives, weights=[0.0] * len(names), extras={"targetNames": names})
        ],
        materials=materials,
        accessors=accessors,
        bufferViews=views,
        buffers=[g.Buffer(byteLength=len(blob))],
    )
    if path.suffix.lower() == ".gltf":
        gltf.buffers[0].uri = "data:application/octet-stream;base64," + base64.b64encode(bytes(blob)).decode()
        gltf.save_json(str(path))
    else:
        gltf.set_binary_blob(bytes(blob))
        gltf.save_binary(str(path))
    return path
