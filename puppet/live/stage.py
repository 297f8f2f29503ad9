"""What the studio and the render command open: the captured face, the new face and the capture to play.

One place decides the defaults (the embedded capture, its model, the fox as the new face) so that
``facepuppet perform`` and ``facepuppet render`` show the same thing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from puppet.face.model import FaceModel


@dataclass
class Session:
    """A model, a new face with the same markers and components, and the capture's coefficients to play."""

    model: FaceModel
    new_face: FaceModel
    scores: np.ndarray  # (N, k) float32, in sigma
    rate: float
    source: str


def is_mesh_face(face: FaceModel) -> bool:
    """Whether a face is a bound mesh's (:func:`puppet.meshbind.mesh_model`): its points are mesh vertices."""
    return (face.metadata or {}).get("kind") == "mesh"


def _matches(a: FaceModel, b: FaceModel) -> bool:
    """Whether face ``a`` plays from model ``b``'s coefficients: the same k and markers, or for a mesh face the
    same k and made from ``b`` (its ``derived_from`` hash is ``b``'s, or the one ``b`` itself derives from)."""
    if a.k != b.k:
        return False
    if is_mesh_face(a):
        made_from = (a.metadata.get("derived_from") or {}).get("model_sha256")
        own = (b.metadata.get("derived_from") or {}).get("model_sha256")
        return made_from is not None and made_from in (b.hash(), own)
    return a.names == b.names


face_matches = _matches


def default_new_face(model: FaceModel) -> FaceModel:
    """The face shown beside ``model`` when none is given: the shipped fox when it fits the model, else a copy
    of the model itself."""
    from puppet.resources import FOX_FACE, data_path

    fox = data_path(FOX_FACE)
    if fox.is_file():
        candidate = FaceModel.load(fox)
        if _matches(candidate, model):
            return candidate
    return FaceModel(
        model.mean, model.components, model.stddev, model.explained_variance_ratio, dict(model.metadata)
    )


def load_session(
    capture: str | Path | None = None,
    model: str | Path | None = None,
    face: str | Path | None = None,
    capture_format: str | None = None,
) -> Session:
    """Open a capture (default: the embedded one) and its model (fitted here unless ``model`` names a file);
    the new face is ``face`` if given, else the shipped fox when it fits the model, else a copy of the model."""
    from puppet.capture.clean import clean
    from puppet.capture.formats import read_capture
    from puppet.face.fit import build_model, scores
    from puppet.resources import default_capture_path

    cap_path = Path(capture) if capture else (None if model else default_capture_path())
    rate = 15.0
    if model:
        fm = FaceModel.load(model)
        rate = float(fm.metadata.get("rate") or rate)
        if cap_path is not None:
            cap = read_capture(cap_path, capture_format)
            cleaned = clean(cap).capture
            sc = scores(fm, cleaned)
            rate = cap.rate
        else:
            sc = np.zeros((1, fm.k))
    else:
        cap = read_capture(cap_path, capture_format)
        fm, result = build_model(cap)
        sc = scores(fm, result.capture)
        rate = cap.rate
    if face:
        new = FaceModel.load(face)
        if is_mesh_face(new) and not _matches(new, fm):
            raise ValueError(
                f"{face}: this mesh face was made from another model (or has {new.k} components, not {fm.k}); "
                "bind it again from this one: facepuppet retarget --target MESH -o FACE.npz"
            )
        if not _matches(new, fm):
            raise ValueError(
                f"{face}: the new face has {new.k} components over {len(new.names)} markers, but the captured "
                f"face has {fm.k} over {len(fm.names)}; make it from this model (facepuppet perform, E to edit)"
            )
    else:
        new = default_new_face(fm)
    source = str(cap_path.name if cap_path else Path(model).name)
    return Session(fm, new, np.asarray(sc, dtype=np.float32), rate, source)


def playback_frames(scores: np.ndarray, rate: float, fps: float, seconds: float | None = None) -> np.ndarray:
    """The coefficients a window at ``fps`` shows while playing ``scores`` (at ``rate``) for ``seconds``
    (default: the whole capture once), frame by frame as :class:`puppet.studio.state.Playback` steps."""
    from puppet.studio.state import Playback

    n_src = len(scores)
    total = seconds if seconds is not None else n_src / rate
    n = max(1, int(round(total * fps)))
    pb = Playback(np.asarray(scores, dtype=np.float32), rate, playing=True)
    out = np.empty((n, scores.shape[1]), dtype=np.float32)
    for i in range(n):
        out[i] = pb.current()
        pb.tick(1.0 / fps)
    return out
