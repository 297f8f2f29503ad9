"""Commands on faces: retarget the model onto another face."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from puppet.cli.common import console
from puppet.errors import UsageError

MESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf", ".stl", ".off")
"""Target file suffixes read as a mesh by ``facepuppet retarget`` (anything else is a capture)."""


def _json_map(path: str, what: str) -> dict:
    """A JSON object from ``path`` (a correspondence or landmarks file), as a UsageError when it is not one."""
    import json

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UsageError(f"{path}: no such {what} file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UsageError(f"{path}: not a JSON {what} file: {exc}") from None
    if not isinstance(data, dict) or not data:
        raise UsageError(f'{path}: a {what} file is a JSON object {{"MARKER": ...}}, one entry a marker')
    return data


def cmd_retarget(args: argparse.Namespace) -> int:
    """Carry the model onto another face: a capture's neutral frame (same markers) or a mesh bound to them."""
    from puppet.face.meshbind import bind_markers, load_mesh, mesh_model
    from puppet.face.retarget import retarget
    from puppet.live.stage import open_stage

    model = open_stage(None, args.model, None).model
    target = Path(args.target)
    out = Path(args.output)
    con = console()
    names = model.names
    m = model.dim // 3
    if target.suffix.lower() in MESH_SUFFIXES:
        try:
            verts, faces = load_mesh(target)
        except FileNotFoundError:
            raise UsageError(f"{target}: no such mesh file") from None
        except Exception as exc:  # trimesh raises many kinds on a bad file
            raise UsageError(f"{target}: cannot read the mesh: {exc}") from None
        corr = _json_map(args.correspondence, "correspondence") if args.correspondence else None
        lms = _json_map(args.landmarks, "landmarks") if args.landmarks else None
        if corr is None and lms is None:
            raise UsageError(
                f"{target}: a mesh needs --correspondence FILE.json (every marker's vertex index, "
                '{"NOSE_TIP": 4, ...}) or --landmarks FILE.json (three or more markers, each a vertex index or '
                f"an [x, y, z] point on the mesh) to be bound; the model's markers are {', '.join(names[:6])}, ..."
            )
        try:
            if corr is not None:
                corr = {str(k): int(v) for k, v in corr.items()}
            binding = bind_markers(
                verts, faces, model.mean.reshape(m, 3), correspondence=corr, names=names, landmarks=lms
            )
            face = mesh_model(model, binding)
        except (KeyError, TypeError, ValueError) as exc:
            raise UsageError(f"{target}: cannot bind the markers: {exc.args[0] if exc.args else exc}") from None
        face.metadata["source_mesh"] = target.name
        face.save(out)
        rigid = int(np.sum(binding.falloff == 0.0))
        con.print(
            f"{out}: mesh face of {target.name}, {len(verts)} vertices, {len(faces)} triangles, "
            f"{len(binding.bound)} bound markers, {rigid} rigid vertices, k = {face.k}"
        )
        return 0
    from puppet.capture.formats import read_capture

    cap = read_capture(target, args.format)
    if not 0 <= args.frame < cap.n_frames:
        raise UsageError(f"--frame {args.frame} is outside {target.name} (0..{cap.n_frames - 1})")
    where = {n: i for i, n in enumerate(cap.names)}
    missing = [n for n in names if n not in where]
    if missing:
        raise UsageError(f"{target}: lacks the model's markers {', '.join(missing)}")
    neutral = cap.frames[args.frame][[where[n] for n in names]]
    gaps = [n for n, p in zip(names, neutral, strict=True) if not np.all(np.isfinite(p))]
    if gaps:
        raise UsageError(f"{target}: frame {args.frame} lacks {', '.join(gaps)}; choose another --frame")
    try:
        face = retarget(model, neutral)
    except ValueError as exc:
        raise UsageError(f"cannot retarget: {exc}") from None
    face.save(out)
    con.print(f"{out}: {m} markers retargeted onto frame {args.frame} of {target.name}, k = {face.k}")
    return 0


def add_commands(sub) -> None:
    """Register this group's subcommands."""
    rt = sub.add_parser("retarget", help="carry the model onto another face: a capture's neutral or a mesh")
    rt.add_argument("--model", metavar="MODEL.npz", help="face model (default: the session model)")
    rt.add_argument("--target", required=True, metavar="NEUTRAL.trc|MESH.obj", help="a capture or a mesh")
    rt.add_argument("-o", "--output", required=True, metavar="FACE.npz", help="the face file to write")
    rt.add_argument("--frame", type=int, default=0, help="the capture frame that is the neutral (default 0)")
    rt.add_argument("--format", help="capture format when the extension does not say")
    rt.add_argument("--correspondence", metavar="FILE.json", help='a mesh: {"MARKER": vertex_index}, every marker')
    rt.add_argument(
        "--landmarks", metavar="FILE.json", help='a mesh: {"MARKER": vertex_index or [x, y, z]}, three or more'
    )
    rt.set_defaults(func=cmd_retarget)
