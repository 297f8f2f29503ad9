"""Pictures of a face model: a scree plot and each leading component drawn as arrows on the mean face."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from puppet.face.model import FaceModel


def _scree(ax, model: FaceModel):
    """The variance explained per component and cumulated, on ``ax`` (returned)."""
    shown = min(model.k, 20)
    ratio = model.explained_variance_ratio[:shown] * 100
    ax.bar(np.arange(1, shown + 1), ratio, color="#4c72b0", label="per component")
    ax.plot(np.arange(1, shown + 1), np.cumsum(ratio), "o-", color="#dd8452", label="cumulative")
    ax.set_xlabel("component")
    ax.set_ylabel("variance explained (%)")
    ax.set_xticks(np.arange(1, shown + 1))
    ax.set_ylim(0, 105)
    ax.legend(loc="center right")
    return ax


VIEWS = (
    # (horizontal axis, vertical axis, what the view is, the horizontal axis's word)
    (0, 1, "front view: the face looks at you", "its left \u2192"),
    (2, 1, "side view: the face looks right \u2192", "forward \u2192"),
)
"""The two views of each component: front (x, y), the face's left (+x) on the right as when it faces you; side
(z, y), its front (+z) to the right. Both have y up."""
UP = "up \u2192"
"""The vertical axis's word: the label is turned a quarter, so its arrow points up."""
LIMIT_MARGIN = 0.08
"""The margin around every marker and arrow tip, a fraction of the view's larger span."""


def view_limits(points: np.ndarray, arrows: np.ndarray, margin: float = LIMIT_MARGIN):
    """Axis limits ``((x0, x1), (y0, y1))`` that hold every point (N, 2) and every arrow's tip (points +
    arrows), with ``margin`` times the larger span around them."""
    ends = np.concatenate([points, points + arrows])
    lo, hi = ends.min(axis=0), ends.max(axis=0)
    pad = margin * max(float((hi - lo).max()), 1e-9)
    return (float(lo[0] - pad), float(hi[0] + pad)), (float(lo[1] - pad), float(hi[1] + pad))


def model_figure(model: FaceModel, n_components: int = 4):
    """The figure :func:`plot_model` writes (a matplotlib Figure; close it when done)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from puppet.capture.landmarks import face_rotation
    from puppet.face.fit import layout_for

    n = min(n_components, model.k)
    names = model.names
    # a landmark capture (MediaPipe, OpenFace: y down, z away from the camera) is drawn upright, in the layout's
    # frame, as its reading is worded; a capture of the default layout is already in it (the identity)
    rot = face_rotation(layout_for(names), names, model.mean)
    mean = model.mean.reshape(-1, 3) @ rot.T
    if not np.allclose(rot, np.eye(3)):
        mean = mean - np.nanmean(mean, axis=0)  # the midline at x = 0, where the side view cuts the links
    links = [
        (names.index(a), names.index(b)) for a, b in model.metadata.get("links", []) if a in names and b in names
    ]
    fig = plt.figure(figsize=(4.0 * max(n, 2), 9.4), constrained_layout=True)
    grid = fig.add_gridspec(3, max(n, 2), height_ratios=[1.0, 1.35, 1.35])
    ax = _scree(fig.add_subplot(grid[0, :]), model)
    ax.set_title(f"{model.metadata.get('source') or 'face model'}: {model.k} components")
    try:
        from puppet.face.fit import describe

        readings = {r.index: r.reading for r in describe(model, n)}
    except Exception:  # noqa: BLE001 - a picture without words is still a picture
        readings = {}
    for i in range(n):
        disp = (model.components[i] * model.stddev[i]).reshape(-1, 3) @ rot.T
        height = float(np.ptp(mean[:, 1])) or 1.0
        gain = 0.15 * height / max(float(np.abs(disp).max()), 1e-12)
        disp = disp * gain
        for row, (h, v, label, across) in enumerate(VIEWS):
            a = fig.add_subplot(grid[1 + row, i])
            for p, q in links:
                if row == 1 and min(mean[p, 0], mean[q, 0]) < -1e-6:
                    continue  # the side view shows the midline and one half, so the halves do not overlap
                a.plot(mean[[p, q], h], mean[[p, q], v], color="0.75", lw=0.8, zorder=1)
            a.scatter(mean[:, h], mean[:, v], s=8, color="0.3", zorder=2)
            a.quiver(
                mean[:, h], mean[:, v], disp[:, h], disp[:, v],
                angles="xy", scale_units="xy", scale=1.0, color="#c44e52", width=0.006, zorder=3,
            )  # fmt: skip
            (x0, x1), (y0, y1) = view_limits(mean[:, [h, v]], disp[:, [h, v]])
            a.set_xlim(x0, x1)  # quiver leaves the limits to the points: the arrows' tips are put in too
            a.set_ylim(y0, y1)
            a.set_aspect("equal", adjustable="box")
            a.set_xticks([])
            a.set_yticks([])
            if row == 0:
                title = f"PC{i + 1} ({model.explained_variance_ratio[i] * 100:.1f}%)"
                if readings.get(i + 1):
                    title += "\n" + "\n".join(textwrap.wrap(readings[i + 1], 44))
                a.set_title(title, fontsize=9)
            a.set_xlabel(f"{across}\n{label}\narrows: +1 sigma x{gain:.0f}", fontsize=8)
            a.set_ylabel(UP, fontsize=8)
    return fig


def plot_model(model: FaceModel, path: str | Path, n_components: int = 4) -> Path:
    """Write a PNG: the variance explained per component, then for each of the leading ``n_components`` the mean
    face from the front and the side, with arrows showing the motion of +1 sigma (magnified to be seen), each
    view labelled with the way the face looks and its axes, its limits holding every arrow."""
    import matplotlib.pyplot as plt

    path = Path(path)
    fig = model_figure(model, n_components)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_rig_model(model: FaceModel, path: str | Path, n_components: int = 4, top: int = 8) -> Path:
    """Write a PNG for a model fitted on a rig: the variance explained per component, then for each leading
    component the rig weights it moves per sigma (largest first) with its reading in words."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from puppet.face.fit import describe_rig

    path = Path(path)
    n = min(n_components, model.k)
    readings = describe_rig(model, n, top=top)
    fig = plt.figure(figsize=(4.0 * max(n, 2), 7.0), constrained_layout=True)
    grid = fig.add_gridspec(2, max(n, 2), height_ratios=[1.0, 1.6])
    ax = _scree(fig.add_subplot(grid[0, :]), model)
    ax.set_title(f"{model.metadata.get('source') or 'rig model'}: {model.k} components of the head's geometry")
    for i, r in enumerate(readings):
        a = fig.add_subplot(grid[1, i])
        labels = [name for name, _ in r.top_shapes][::-1]
        values = [v for _, v in r.top_shapes][::-1]
        a.barh(labels, values, color=["#c44e52" if v > 0 else "#4c72b0" for v in values])
        a.axvline(0, color="0.3", lw=0.8)
        words = "\n".join(textwrap.wrap(r.reading, 38)) or "-"
        a.set_title(f"PC{r.index} ({r.variance_ratio * 100:.1f}%)\n{words}", fontsize=9)
        a.set_xlabel("rig weight per +1 sigma", fontsize=8)
        a.tick_params(axis="y", labelsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
