"""Which faces play from which model: the new face beside a captured face, and the default one (the fox).

A new face plays from a model's coefficients when it has the same components over the same markers, or, for a
bound mesh, when it was made from that model.
"""

from __future__ import annotations

from puppet.face.model import FaceModel


def is_mesh_face(face: FaceModel) -> bool:
    """Whether a face is a bound mesh's (:func:`puppet.face.meshbind.mesh_model`): its points are mesh vertices."""
    return (face.metadata or {}).get("kind") == "mesh"


def faces_match(a: FaceModel, b: FaceModel) -> bool:
    """Whether face ``a`` plays from model ``b``'s coefficients: the same k and markers, or for a mesh face the
    same k and made from ``b`` (its ``derived_from`` hash is ``b``'s, or the one ``b`` itself derives from)."""
    if a.k != b.k:
        return False
    if is_mesh_face(a):
        made_from = (a.metadata.get("derived_from") or {}).get("model_sha256")
        own = (b.metadata.get("derived_from") or {}).get("model_sha256")
        return made_from is not None and made_from in (b.hash(), own)
    return a.names == b.names


def default_new_face(model: FaceModel) -> FaceModel:
    """The face shown beside ``model`` when none is given: for a model of the realistic head, the fox made from
    it (:func:`puppet.face.rig_fox.make_rig_fox`); else the shipped marker fox when it fits the model, else a
    copy of the model itself."""
    if model.has_rig:
        from puppet.face.rig_fox import make_rig_fox

        return make_rig_fox(model)
    from puppet.resources import FOX_FACE, data_path

    fox = data_path(FOX_FACE)
    if fox.is_file():
        candidate = FaceModel.load(fox)
        if faces_match(candidate, model):
            return candidate
    return FaceModel(
        model.mean, model.components, model.stddev, model.explained_variance_ratio, dict(model.metadata),
        model.limits, model.max_norm, model.rig_mean, model.rig_components, model.albedo,
    )  # fmt: skip
