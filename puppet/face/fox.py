"""A fox: the paper's "new face" (section 5, Figure 6), made by hand-editing a captured face model.

:func:`make_fox` moves the 39 markers of a captured mean into a fox head and carries every component onto it with
:class:`~puppet.edit.FaceEditor` operations, so the fox plays from the same coefficients as the captured face:

* the mean: a long, tapering muzzle (nose tip, nostrils, lips, chin and mouth corners far forward, the mouth
  narrow and running back along the muzzle), a flatter and wider-set face, higher, slanted brows and eyes, cheeks
  swept back and out into a ruff, and a broad, flat skull top with high, wide temples where the ears would sit
  (ears are not markers);
* the jaw-opening component: the source's jaw motion is read as a rotation about a lateral hinge plus what is
  left over (lip protrusion, glide); each marker's share of the rotation is kept, but the rotation is now about
  the fox's own hinge, behind the mouth corners, so +c opens the fox's long lower jaw;
* the lateral-jaw component: the same sideways slide of the lower jaw;
* the others (lips, brows, eyes, cheeks): carried over, their lateral motion scaled to the fox's proportions.

``python -m puppet.face.fox [-o data/fox.npz] [--plot PNG]`` builds it from the synthetic capture's model.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from puppet.capture.layout import DEFAULT_LAYOUT, FaceLayout
from puppet.face.editor import FaceEditor
from puppet.face.model import FaceModel
from puppet.resources import FOX_FACE, data_path

FOX_FILE = FOX_FACE
"""Name of the shipped fox face in the data folder."""

# The fox at rest, for the midline and left markers of the default layout (mm, the layout's frame: x to the
# subject's left, y up, z forward). Right markers are their mirrors. The captured mean's own departure from the
# layout's neutral face (e.g. a mouth a little open on average) is added on top, so the fox rests as the capture
# does.
FOX_NEUTRAL: dict[str, tuple[float, float, float]] = {
    "FOREHEAD_C": (0.0, 72.0, 100.0),
    "FOREHEAD_L": (38.0, 72.0, 84.0),
    "TEMPLE_L": (70.0, 64.0, 54.0),
    "BROW_IN_L": (12.0, 48.0, 112.0),
    "BROW_MID_L": (28.0, 54.0, 106.0),
    "BROW_OUT_L": (46.0, 62.0, 92.0),
    "EYE_UPPER_L": (34.0, 44.0, 106.0),
    "EYE_LOWER_L": (27.0, 35.0, 110.0),
    "NOSE_BRIDGE": (0.0, 38.0, 118.0),
    "NOSE_TIP": (0.0, 6.0, 198.0),
    "NOSTRIL_L": (7.0, 1.0, 192.0),
    "CHEEK_L": (60.0, 4.0, 78.0),
    "CHEEK_LOW_L": (68.0, -22.0, 68.0),
    "MOUTH_CORNER_L": (16.0, -18.0, 130.0),
    "LIP_UPPER_C": (0.0, -8.0, 192.0),
    "LIP_UPPER_L1": (5.0, -10.0, 180.0),
    "LIP_UPPER_L2": (10.0, -14.0, 160.0),
    "LIP_LOWER_C": (0.0, -24.0, 184.0),
    "LIP_LOWER_L1": (5.0, -25.0, 174.0),
    "LIP_LOWER_L2": (10.0, -24.0, 156.0),
    "CHIN_UPPER": (0.0, -30.0, 172.0),
    "CHIN": (0.0, -37.0, 152.0),
    "JAW_L": (26.0, -30.0, 108.0),
}

FOX_HINGE_YZ: tuple[float, float] = (-12.0, 62.0)
"""(y, z) mm of the fox's jaw hinge (a lateral axis): below the temples, well behind the mouth corners."""

_LATERAL_SCALE_RANGE = (0.4, 2.0)


def _sym_field(editor: FaceEditor, field: np.ndarray, sign: int) -> np.ndarray:
    """The part of an (M, 3) field that is symmetric (sign +1) or antisymmetric (-1) under the mirror."""
    mirror = np.array([editor.mirror_of(i) for i in range(editor.n_markers)])
    axis = editor.layout.symmetry_axis if editor.layout is not None else 0
    mirrored = field[mirror].copy()
    mirrored[:, axis] *= -1.0
    return 0.5 * (field + sign * mirrored)


def _jaw_rotation(pos: np.ndarray, disp: np.ndarray, jaw: np.ndarray) -> tuple[float, float, float]:
    """Fit ``disp`` at the jaw markers as a small rotation about a lateral axis: (angle per sigma, hinge y, z).

    A rotation by ``theta`` about the axis through (y_h, z_h) moves a point by ``dy = -theta (z - z_h)``,
    ``dz = theta (y - y_h)``, linear in (theta, theta z_h, -theta y_h); a glide folds into the hinge place.
    """
    p, d = pos[jaw], disp[jaw]
    n = len(jaw)
    a = np.zeros((2 * n, 3))
    a[:n, 0], a[:n, 1] = -p[:, 2], 1.0
    a[n:, 0], a[n:, 2] = p[:, 1], 1.0
    b = np.concatenate([d[:, 1], d[:, 2]])
    theta, u, v = np.linalg.lstsq(a, b, rcond=None)[0]
    if abs(theta) < 1e-12:
        raise ValueError("the jaw-opening component does not rotate the jaw")
    return float(theta), float(-v / theta), float(u / theta)


def _rotation_field(pos: np.ndarray, theta: float, hinge_y: float, hinge_z: float) -> np.ndarray:
    """(M, 3) displacement of a small rotation ``theta`` about the lateral axis through (hinge_y, hinge_z)."""
    out = np.zeros_like(pos)
    out[:, 1] = -theta * (pos[:, 2] - hinge_z)
    out[:, 2] = theta * (pos[:, 1] - hinge_y)
    return out


def _jaw_components(model: FaceModel, layout: FaceLayout) -> tuple[int, int]:
    """Indices of the jaw-opening (jaw moves down) and lateral-jaw (jaw moves along x) components."""
    names = model.names
    jaw = [names.index(n) for n in layout.regions["jaw"]]
    disp = (model.components * model.stddev[:, None]).reshape(model.k, -1, 3)[:, jaw].mean(axis=1)
    opening = int(np.argmin(disp[:, 1]))
    if disp[opening, 1] >= 0:
        raise ValueError("no component opens the jaw (moves the jaw markers down)")
    lateral = np.abs(disp[:, 0])
    lateral[opening] = -1.0
    side = int(np.argmax(lateral))
    if model.k < 2 or lateral[side] <= 0:
        raise ValueError("no component moves the jaw sideways")
    return opening, side


def make_fox(model: FaceModel, layout: FaceLayout | None = None) -> FaceModel:
    """A fox new face from a captured model on the default 39-marker layout, driven by the model's coefficients.

    Made with :class:`FaceEditor` edits (mirrored, so the fox is left/right symmetric); see the module docstring
    for what each part of it is.
    """
    editor = FaceEditor(model, layout)
    lay = editor.layout
    if lay is None or set(FOX_NEUTRAL) - set(editor.names) or set(editor.names) != set(DEFAULT_LAYOUT.names):
        raise ValueError("make_fox needs a model on the default 39-marker layout (puppet.layout.DEFAULT_LAYOUT)")
    idx = {n: i for i, n in enumerate(editor.names)}
    neutral = np.array([DEFAULT_LAYOUT.neutral[DEFAULT_LAYOUT.index(n)] for n in editor.names])
    fox_neutral = neutral.copy()
    for name, xyz in FOX_NEUTRAL.items():
        fox_neutral[idx[name]] = xyz
        fox_neutral[editor.mirror_of(idx[name])] = (-xyz[0], xyz[1], xyz[2])
    src_mean = _sym_field(editor, editor.mean, 1)
    src_disp = editor.displacements
    opening, side = _jaw_components(model, lay)
    edited = [idx[n] for n in FOX_NEUTRAL]  # the midline and left markers; the right ones follow as mirrors

    # The mean: first made exactly symmetric, then moved marker by marker into the fox.
    with editor.stroke():
        for m in edited:
            editor.set_marker(m, src_mean[m])
    with editor.stroke():
        for m in edited:
            editor.move_marker(m, fox_neutral[m] - neutral[m])
    fox_mean = editor.mean

    # Lateral motion scales with how much wider or narrower the fox is at each marker.
    wide = np.abs(src_mean[:, 0]) > 2.0
    ratio = np.ones(editor.n_markers)
    ratio[wide] = np.clip(np.abs(fox_mean[wide, 0]) / np.abs(src_mean[wide, 0]), *_LATERAL_SCALE_RANGE)

    jaw = np.array([idx[n] for n in (*lay.regions["jaw"], *lay.regions["lower_lip"])])
    targets: dict[int, np.ndarray] = {}
    for i in range(editor.k):
        d = _sym_field(editor, src_disp[i], int(editor.symmetry[i]))
        if i == opening:
            theta, hy, hz = _jaw_rotation(src_mean, d, jaw)
            rot_src = _rotation_field(src_mean, theta, hy, hz)
            share = np.sum(d * rot_src, axis=1) / np.maximum(np.sum(rot_src * rot_src, axis=1), 1e-12)
            share = np.clip(share, 0.0, 1.0)
            rest = d - share[:, None] * rot_src
            rest[:, 0] *= ratio
            targets[i] = share[:, None] * _rotation_field(fox_mean, theta, *FOX_HINGE_YZ) + rest
        elif i == side:
            targets[i] = d
        else:
            targets[i] = d * np.stack([ratio, np.ones_like(ratio), np.ones_like(ratio)], axis=1)
    for i, target in targets.items():
        with editor.stroke():
            for m in edited:
                editor.set_component(i, m, target[m])

    fox = editor.to_model()
    fox.metadata["name"] = "fox"
    fox.metadata["skin"] = [0.80, 0.45, 0.22]  # russet fur, drawn by the renderer in place of skin
    fox.metadata["description"] = (
        "A fox new face hand-edited from the captured model: long tapering muzzle, flat wide-set face, high "
        "slanted brows and eyes, swept-back cheeks; its jaw opens about its own hinge from the same coefficients."
    )
    fox.metadata["jaw_components"] = {"open": opening, "lateral": side}
    fox.metadata["fox_hinge_yz"] = list(FOX_HINGE_YZ)
    return fox


def load_fox() -> FaceModel:
    """The shipped fox face (``data/fox.npz``), made by ``python -m puppet.face.fox``."""
    return FaceModel.load(data_path(FOX_FILE))


def plot_fox(fox: FaceModel, path: str | Path, source: FaceModel | None = None) -> Path:
    """Write a PNG of the fox: its mean from the front and the side (the source face faint behind, if given),
    and its mouth from the side at c1 = -2, 0 and +2 (the jaw-opening component)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    names = fox.names
    links = [(names.index(a), names.index(b)) for a, b in fox.metadata.get("links", [])]
    opening = int(fox.metadata.get("jaw_components", {}).get("open", 0))

    def draw(ax, pts, h, v, half, color, lw=1.2, s=10, alpha=1.0):
        for p, q in links:
            if half and min(pts[p, 0], pts[q, 0]) < -1e-6:
                continue
            ax.plot(pts[[p, q], h], pts[[p, q], v], color=color, lw=lw, alpha=alpha, zorder=1)
        sel = pts[:, 0] >= -1e-6 if half else np.ones(len(pts), bool)
        ax.scatter(pts[sel, h], pts[sel, v], s=s, color=color, alpha=alpha, zorder=2)

    fig, axes = plt.subplots(2, 3, figsize=(14, 9), constrained_layout=True)
    mean = fox.mean.reshape(-1, 3)
    src = source.mean.reshape(-1, 3) if source is not None else None
    for ax, (h, v, label, half) in zip(
        axes[0, :2], [(0, 1, "front (x, y)", False), (2, 1, "side (z, y)", True)], strict=True
    ):
        if src is not None:
            draw(ax, src, h, v, half, "0.6", lw=0.8, s=5, alpha=0.6)
        draw(ax, mean, h, v, half, "#d2691e")
        ax.set_title(f"fox mean, {label}" + (" (grey: source face)" if src is not None else ""))
        ax.set_aspect("equal")
    ax = axes[0, 2]
    draw(ax, mean, 0, 2, False, "#d2691e")
    ax.set_title("fox mean, top (x, z)")
    ax.set_aspect("equal")
    for ax, c1 in zip(axes[1], (-2.0, 0.0, 2.0), strict=True):
        c = np.zeros(fox.k)
        c[opening] = c1
        draw(ax, mean, 2, 1, True, "0.75", lw=0.8, s=5)
        draw(ax, fox.markers(c), 2, 1, True, "#d2691e")
        ax.set_title(f"side, c{opening + 1} = {c1:+.0f} (grey: c = 0)")
        ax.set_aspect("equal")
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    """Build the fox from the synthetic capture's model and write it (and optionally a picture of it)."""
    from puppet.capture.formats import read_capture
    from puppet.face.fit import build_model
    from puppet.resources import synthetic_capture_path

    parser = argparse.ArgumentParser(prog="python -m puppet.face.fox", description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", type=Path, default=data_path(FOX_FILE), help="face file to write")
    parser.add_argument("--plot", type=Path, help="also write a PNG of the fox here")
    args = parser.parse_args(argv)
    model, _ = build_model(read_capture(synthetic_capture_path()))
    fox = make_fox(model)
    fox.save(args.output)
    print(f"wrote {args.output}: fox face, {len(fox.names)} markers, {fox.k} components")
    if args.plot:
        plot_fox(fox, args.plot, model)
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
