"""Benchmark for mesh faces: binding the 26,719-vertex ICT-FaceKit head to the markers, and each frame's cost of
the bound face with k = 20 components, on the CPU (``FaceModel.reconstruct``) and on the GPU (the
:class:`~puppet.render.gl.FaceRenderer` blend and draw, then ``ctx.finish``, offscreen at 640 x 640).

Run from the repository root with ``python benchmarks/bench_retarget.py``; the mesh is read from
``../shared/data/mesh`` (or ``--mesh``). ``--frames`` sets how many frames each timing averages.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parents[1]
try:
    import puppet.face.meshbind as meshbind
except ImportError:  # a checkout that was not installed with ``pip install -e .``
    sys.path.insert(0, str(ROOT))
    import puppet.face.meshbind as meshbind

from puppet.capture.formats import read_capture  # noqa: E402
from puppet.face.fit import build_model  # noqa: E402
from puppet.resources import synthetic_capture_path  # noqa: E402

sys.path.insert(0, str(ROOT))
from tests.shared_data import ICT, ict_landmarks  # noqa: E402


def main() -> int:
    """Time the binding and the per-frame blends, and print a table."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--mesh", type=Path, default=ICT, help="the mesh (default: the ICT-FaceKit generic head)")
    p.add_argument("-k", type=int, default=20, help="components (default 20)")
    p.add_argument("--frames", type=int, default=200, help="frames per timing (default 200)")
    p.add_argument("--save", type=Path, metavar="DIR", help="also write model.npz and face.npz (for bench_window)")
    args = p.parse_args()
    con = Console()
    if not args.mesh.is_file():
        con.print(f"{args.mesh}: no such mesh")
        return 2
    model = build_model(read_capture(synthetic_capture_path()), k=args.k)[0]
    verts, faces = meshbind.load_mesh(args.mesh)
    t0 = time.perf_counter()
    lm = ict_landmarks(verts, faces)
    binding = meshbind.bind_markers(verts, faces, model.mean.reshape(-1, 3), names=model.names, landmarks=lm)
    t_bind = time.perf_counter() - t0
    t0 = time.perf_counter()
    face = meshbind.mesh_model(model, binding)
    t_model = time.perf_counter() - t0
    if args.save:
        args.save.mkdir(parents=True, exist_ok=True)
        model.save(args.save / "model.npz")
        face.save(args.save / "face.npz")
    rng = np.random.default_rng(0)
    coeffs = rng.normal(0.0, 1.0, (args.frames, model.k)).astype(np.float32)
    face.reconstruct(coeffs[0])
    t0 = time.perf_counter()
    for c in coeffs:
        face.reconstruct(c)
    t_cpu = (time.perf_counter() - t0) / args.frames
    rows = [
        ("bind (landmarks, KD-tree, TPS operator)", f"{t_bind * 1e3:.1f} ms"),
        ("mesh_model (k components onto the mesh)", f"{t_model * 1e3:.1f} ms"),
        ("CPU frame: FaceModel.reconstruct", f"{t_cpu * 1e3:.3f} ms"),
    ]
    try:
        from puppet.render.offscreen import OffscreenStudio

        t0 = time.perf_counter()
        studio = OffscreenStudio((640, 640), left=face, samples=0)
        t_up = time.perf_counter() - t0
        renderer, ctx = studio.left, studio.ctx
        vp = studio.viewports()[0]
        studio.use()
        studio._resolved.use()
        renderer.draw(coeffs[0], vp)
        ctx.finish()
        t0 = time.perf_counter()
        for c in coeffs:
            renderer.draw(c, vp)
            ctx.finish()
        t_gpu = (time.perf_counter() - t0) / args.frames
        gl = f"{ctx.info.get('GL_RENDERER', '?')}"
        rows += [
            ("GPU upload (mesh, tangent operators, basis)", f"{t_up * 1e3:.1f} ms"),
            (f"GPU frame: blend + draw + finish ({gl})", f"{t_gpu * 1e3:.3f} ms"),
        ]
        studio.release()
    except Exception as exc:  # no GL here: report the CPU side only
        rows.append(("GPU frame", f"not run: {exc}"))
    table = Table(title=f"{args.mesh.name}: {len(verts)} vertices, {len(faces)} triangles, k = {model.k}")
    table.add_column("step")
    table.add_column("time", justify="right")
    for r in rows:
        table.add_row(*r)
    con.print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
