"""The stage: what the studio, the renderer and the exports open, the captured face, the new face and the
capture to play.

One place decides the defaults (the embedded capture, its model, the fox as the new face) so that
``facepuppet perform``, ``render`` and ``export`` show the same thing.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from puppet.face.character import Character
from puppet.face.faces import default_new_face, faces_match, is_mesh_face
from puppet.face.model import FaceModel, ModelError


@dataclass
class Stage:
    """A model, a new face with the same markers and components, and the capture's coefficients to play.

    The default new face (the fox) is made when it is first asked for: ``record`` needs only the model."""

    model: FaceModel
    given_face: FaceModel | None
    scores: np.ndarray  # (N, k) float32, in sigma
    rate: float
    source: str
    head: np.ndarray | None = None  # (N, 3) yaw, pitch, roll of the capture's head, where it has one
    character: Character | None = None  # the performer's own avatar, bound to the model, for the right side

    @functools.cached_property
    def new_face(self) -> FaceModel:
        """The face on the right: the one given, else the default for the model (:func:`default_new_face`)."""
        if self.given_face is not None:
            return self.given_face
        from puppet.live.fitcache import cached_face

        return cached_face(self.model, lambda: default_new_face(self.model))


def _fit(cap):
    """The model of a capture and its coefficients: the paper's marker PCA, or for a rig-weight capture (ARKit)
    the PCA of the shipped head's geometry."""
    from puppet.capture.weights import WeightCapture

    if isinstance(cap, WeightCapture):
        from puppet.face.fit import build_rig_model
        from puppet.face.rig import load_rig

        return build_rig_model(cap, load_rig())
    from puppet.face.fit import build_model, scores

    fm, result = build_model(cap)
    return fm, scores(fm, result.capture)


def _scores(fm: FaceModel, cap) -> np.ndarray:
    """A capture's coefficients under a given model (a rig capture needs a rig model, a marker capture one of
    the same markers)."""
    from puppet.capture.weights import WeightCapture

    if isinstance(cap, WeightCapture):
        if not fm.has_rig:
            raise ModelError(f"{cap.source}: a rig-weight capture plays on a rig model; this model has markers")
        from puppet.capture.arkit import rig_weights
        from puppet.face.fit import rig_scores
        from puppet.face.rig import load_rig

        rig = load_rig()
        W, _ = rig_weights(cap, fm.rig_names or list(rig.names))
        return rig_scores(fm, np.nan_to_num(W), rig.deltas, rig.gram)
    from puppet.capture.clean import clean
    from puppet.face.fit import scores

    return scores(fm, clean(cap).capture)


def open_stage(
    capture: str | Path | None = None,
    model: str | Path | None = None,
    face: str | Path | None = None,
    capture_format: str | None = None,
    character: str | Path | None = None,
) -> Stage:
    """Open a capture (default: the embedded real performance) and its model (fitted here unless ``model``
    names a file); the new face is ``face`` if given, else the shipped fox when it fits the model, else a copy
    of the model. ``character`` names a glTF or VRM avatar (:func:`puppet.face.character.load_character`) to
    play on the right instead, bound to the model (which must hold rig weights)."""
    from puppet.capture.formats import read_capture
    from puppet.resources import default_capture_path, resolve

    cap_path = resolve("capture", capture) if capture else (None if model else default_capture_path())
    model = resolve("model", model) if model else None
    face = resolve("face", face) if face else None
    avatar = None
    if character is not None:  # read first: a bad file is said before the model is fitted
        from puppet.face.character import load_character

        avatar = load_character(character)
    rate = 15.0
    head = None
    if model:
        fm = FaceModel.load(model, orthonormal=True)
        rate = float(fm.metadata.get("rate") or rate)
        if cap_path is not None:
            cap = read_capture(cap_path, capture_format)
            sc = _scores(fm, cap)
            rate, head = cap.rate, getattr(cap, "head", None)
        else:
            sc = np.zeros((1, fm.k))
    else:
        from puppet.live.fitcache import cached_fit

        def fit():
            cap = read_capture(cap_path, capture_format)
            fm, sc = _fit(cap)
            return fm, sc, cap.rate, getattr(cap, "head", None)

        fm, sc, rate, head = cached_fit(cap_path, capture_format, fit)
    if face:
        new = FaceModel.load(face, what="face")
        if is_mesh_face(new) and not faces_match(new, fm):
            raise ModelError(
                f"{face}: this mesh face was made from another model (or has {new.k} components, not {fm.k}); "
                "bind it again from this one: facepuppet retarget --target MESH -o FACE.npz"
            )
        if not faces_match(new, fm):
            raise ModelError(
                f"{face}: the new face has {new.k} components over {len(new.names)} markers, but the captured "
                f"face has {fm.k} over {len(fm.names)}; make it from this model (facepuppet perform, E to edit)"
            )
    else:
        new = None
    source = str(cap_path.name if cap_path else Path(model).name)
    if avatar is not None:
        avatar.bind(fm)
    return Stage(fm, new, np.asarray(sc, dtype=np.float32), rate, source, head, avatar)
