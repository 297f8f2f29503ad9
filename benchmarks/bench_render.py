"""Benchmark for the renderer: offscreen frames per second at 1280 x 720 for the 39-marker face and for the
subdivided surface up to about 50,000 vertices, with the CPU time each frame costs.

Run from the repository root with ``python benchmarks/bench_render.py``; ``--quick`` is a smoke run. ``--rig``
times the realistic head instead: the shipped ICT-FaceKit rig (26,719 vertices) as a rig face, alone and side by
side, drawn with its materials, back faces culled and the helper layers skipped; for comparison, the same head
with nothing culled (``--rig-k`` components, default 16). Every frame
gets new coefficients (so the blend pass runs each time) and ends with ``ctx.finish()``, so the wall time is the
GPU's too. The CPU time is ``time.process_time()`` over the frame: on a software rasteriser (llvmpipe) it
includes the rasteriser's worker threads, so it can exceed the wall time.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

try:
    import puppet.render.offscreen as off
except ImportError:  # a checkout that was not installed with ``pip install -e .``
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import puppet.render.offscreen as off

from puppet.capture.formats import read_capture  # noqa: E402
from puppet.face.fit import build_model  # noqa: E402
from puppet.render.mesh import levels_for_vertices, subdivided_counts  # noqa: E402
from puppet.resources import synthetic_capture_path  # noqa: E402

TARGET_VERTICES = 50_000
"""The "large face" of the benchmark: the subdivision level whose vertex count is closest to this."""


def cases(quick: bool) -> list[dict[str, Any]]:
    """What to time: (label, levels, mode, markers overlay, side by side)."""
    big = levels_for_vertices(TARGET_VERTICES)
    out = [
        {"label": "39 markers, wireframe", "levels": 0, "mode": "wire", "markers": False, "pair": False},
        {"label": "39-marker surface (level 0)", "levels": 0, "mode": "surface", "markers": False, "pair": False},
        {"label": "surface, level 2", "levels": 2, "mode": "surface", "markers": False, "pair": False},
        {"label": "surface + markers, level 3", "levels": 3, "mode": "surface", "markers": True, "pair": False},
        {"label": "side by side, level 3", "levels": 3, "mode": "surface", "markers": False, "pair": True},
        {
            "label": f"~{TARGET_VERTICES // 1000}k target: level {big}",
            "levels": big,
            "mode": "surface",
            "markers": False,
            "pair": False,
        },
    ]
    if not quick:
        out.append(
            {"label": f"level {big + 1}", "levels": big + 1, "mode": "surface", "markers": False, "pair": False}
        )
    return out


def rig_cases(quick: bool) -> list[dict[str, Any]]:
    """What to time with ``--rig``: the rig face alone (with and without back-face culling) and side by side."""
    out = [
        {"label": "rig face (ICT head)", "levels": 0, "mode": "surface", "markers": False, "pair": False},
        {"label": "rig face, nothing culled", "levels": 0, "mode": "surface", "markers": False, "pair": False},
        {"label": "rig face, side by side", "levels": 0, "mode": "surface", "markers": False, "pair": True},
    ]
    out[1]["cull"] = False
    return out[:1] + out[2:] if quick else out


def rig_model(k: int = 16):
    """A rig face over the shipped head, as a fitted one is: every rig vertex, the rig's triangles and parts
    (``metadata["rig"]``), and ``k`` orthonormal components, the leading principal directions of the rig's
    expression shapes (their stddev the shapes' spread along each)."""
    import json as _json

    from puppet.face.model import FaceModel
    from puppet.resources import data_path

    with np.load(data_path("ict_head.npz"), allow_pickle=False) as data:
        neutral = data["neutral"].astype(np.float64)
        deltas = data["deltas"].astype(np.float64).reshape(len(data["names"]), -1)
        names = [str(n) for n in data["names"]]
        parts = _json.loads(str(data["parts"]))
    k = int(min(max(k, 1), len(deltas)))
    _, sv, vt = np.linalg.svd(deltas, full_matrices=False)
    meta = {
        "kind": "mesh",
        "mesh": {"n_vertices": len(neutral)},
        "rig": {"name": "ict_head", "shapes": names, "parts": parts, "units": "cm"},
    }
    var = sv**2
    return FaceModel(neutral.ravel(), vt[:k], sv[:k] / np.sqrt(len(deltas)), var[:k] / var.sum(), meta)


def coefficient_walk(n: int, k: int, seed: int = 0) -> np.ndarray:
    """(n, k) smooth coefficients within about +-2 sigma: every frame differs, as when a performer plays."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None]
    freq = rng.uniform(0.02, 0.12, k)
    phase = rng.uniform(0, 2 * np.pi, k)
    return 2.0 * np.sin(freq * t + phase)


def time_case(case: dict[str, Any], model, size: tuple[int, int], samples: int, frames: int) -> dict[str, Any]:
    """Frames per second, wall and CPU time per frame for one case (after a short warm-up)."""
    studio = off.OffscreenStudio(
        size, left=model, right=model if case["pair"] else None, levels=case["levels"], samples=samples
    )
    for renderer in studio.studio.renderers:
        renderer.cull_back_faces = case.get("cull", True)
    try:
        coeffs = coefficient_walk(frames + 5, model.k)
        for c in coeffs[:5]:
            studio.draw(c, case["mode"], case["markers"])
        studio.finish()
        wall, cpu = [], []
        start = time.perf_counter()
        for c in coeffs[5:]:
            w0, c0 = time.perf_counter(), time.process_time()
            studio.draw(c, case["mode"], case["markers"])
            studio.finish()
            wall.append(time.perf_counter() - w0)
            cpu.append(time.process_time() - c0)
        total = time.perf_counter() - start
        # the same with the pixels read back, as a video render does
        n_read = max(frames // 4, 3)
        r0 = time.perf_counter()
        for c in coeffs[:n_read]:
            studio.render(c, case["mode"], case["markers"])
        read_fps = n_read / (time.perf_counter() - r0)
        mesh = studio.left.mesh
        faces = 2 if case["pair"] else 1
        surface = case["mode"] == "surface"
        return {
            **case,
            "vertices": (mesh.n_vertices if surface else mesh.n_markers) * faces,
            "triangles": (studio.left.n_triangles if surface else 0) * faces,
            "lines": (len(mesh.links) if (not surface or case["markers"]) else 0) * faces,
            "fps": frames / total,
            "wall_ms": 1e3 * statistics.median(wall),
            "p95_ms": 1e3 * float(np.percentile(wall, 95)),
            "cpu_ms": 1e3 * statistics.fmean(cpu),
            "cpu_over_wall": sum(cpu) / sum(wall),
            "read_fps": read_fps,
        }
    finally:
        studio.release()


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a smoke run: fewer frames, no level above 50k")
    parser.add_argument("--frames", type=int, default=None, help="frames timed per case (default 120, quick 20)")
    parser.add_argument("--size", default="1280x720", help="framebuffer size, WIDTHxHEIGHT (default 1280x720)")
    parser.add_argument("--samples", type=int, default=4, help="MSAA samples (default 4; 0 for none)")
    parser.add_argument("--json", type=Path, default=None, help="also write the numbers to this file")
    parser.add_argument("--rig", action="store_true", help="time the realistic head (the shipped rig) instead")
    parser.add_argument("--rig-k", type=int, default=16, help="components of the rig face (default 16)")
    args = parser.parse_args(argv)
    frames = args.frames or (20 if args.quick else 120)
    width, height = (int(v) for v in args.size.lower().split("x"))
    console = Console() if sys.stdout.isatty() else Console(width=160)

    try:
        probe = off.create_context()
    except off.RenderError as exc:
        console.print(f"[red]cannot benchmark the renderer:[/] {exc}")
        return 2
    renderer = probe.info.get("GL_RENDERER", "?")
    version = probe.info.get("GL_VERSION", "?")
    samples = min(args.samples, probe.max_samples)
    probe.release()

    model = rig_model(args.rig_k) if args.rig else build_model(read_capture(synthetic_capture_path()))[0]
    results = []
    for case in rig_cases(args.quick) if args.rig else cases(args.quick):
        r = time_case(case, model, (width, height), samples, frames)
        if samples:  # the same without multisampling, whose resolve is dear on a software rasteriser
            r["fps_no_msaa"] = time_case(case, model, (width, height), 0, frames)["fps"]
        results.append(r)

    table = Table(
        title=f"Offscreen rendering at {width} x {height}, MSAA {samples}x, {frames} frames a case "
        f"({renderer}, OpenGL {version})"
    )
    for col in ("case", "vertices", "triangles", "lines"):
        table.add_column(col, justify="left" if col == "case" else "right")
    table.add_column("fps", justify="right", style="bold")
    table.add_column("wall ms/frame\nmedian (p95)", justify="right")
    table.add_column("CPU ms/frame", justify="right")
    table.add_column("CPU / wall", justify="right")
    table.add_column("fps with\nread-back", justify="right")
    if samples:
        table.add_column("fps\nno MSAA", justify="right")
    for r in results:
        table.add_row(
            r["label"],
            f"{r['vertices']:,}",
            f"{r['triangles']:,}",
            f"{r['lines']:,}",
            f"{r['fps']:.1f}",
            f"{r['wall_ms']:.1f} ({r['p95_ms']:.1f})",
            f"{r['cpu_ms']:.1f}",
            f"{r['cpu_over_wall']:.2f}",
            f"{r['read_fps']:.1f}",
            *([f"{r['fps_no_msaa']:.1f}"] if samples else []),
        )
    console.print(table)
    if args.rig:
        console.print(
            f"The rig face: {model.dim // 3:,} vertices, k = {model.k}; triangles are those drawn (the helper"
            " layers left out). Each frame: new coefficients, the blend pass (transform feedback), the opaque"
            " parts (back faces culled but for the iris and lashes), the cornea and lashes blended over them, and"
            " an MSAA resolve; CPU time includes the software rasteriser's threads."
        )
    else:
        counts = subdivided_counts(model_triangles(model), model.dim // 3, 6)
        console.print(
            "Vertices per level (default face): "
            + ", ".join(f"L{i} {v:,}" for i, (v, _) in enumerate(counts))
            + f". The ~{TARGET_VERTICES:,}-vertex case is the level closest in ratio (levels quadruple the"
            " triangles). Each frame: new coefficients, the blend pass (transform feedback), the draw and an MSAA"
            " resolve; CPU time includes the software rasteriser's threads."
        )
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "size": [width, height],
                    "samples": samples,
                    "renderer": renderer,
                    "frames": frames,
                    "results": results,
                },
                indent=2,
            )
        )
    return 0


def model_triangles(model) -> np.ndarray:
    """The control triangles a model is drawn with (its layout's, in its marker order)."""
    from puppet.render.mesh import FaceMesh

    return FaceMesh.from_model(model, levels=0).control_triangles


if __name__ == "__main__":
    raise SystemExit(main())
