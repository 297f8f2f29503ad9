"""Commands on faces: retarget the model onto another face."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from puppet.cli.common import console
from puppet.errors import UsageError


def cmd_retarget(args: argparse.Namespace) -> int:
    """Carry the model onto another face: a capture's neutral frame (same markers) or a mesh bound to them."""
    from puppet.errors import check_output_path, check_user_file
    from puppet.face.meshbind import MESH_SUFFIXES, bind_mesh_file
    from puppet.face.retarget import capture_neutral, retarget
    from puppet.live.stage import open_stage

    out = check_output_path(args.output, "face")  # said before the model is fitted
    from puppet.resources import resolve, shipped

    target = Path(args.target)
    if target.suffix.lower() not in MESH_SUFFIXES:  # a shipped mesh or capture by name, as analyze takes one
        mesh = None if target.exists() else shipped("mesh", args.target)
        target = mesh or Path(resolve("capture", args.target))
    check_user_file(target, "target")
    if args.landmarks:
        args.landmarks = resolve("landmarks", args.landmarks)
    model = open_stage(None, args.model, None).model
    con = console()
    if target.suffix.lower() in MESH_SUFFIXES:
        face, binding, n_verts, n_tris = bind_mesh_file(model, target, args.correspondence, args.landmarks)
        face.save(out)
        rigid = int(np.sum(binding.falloff == 0.0))
        con.print(
            f"{out}: mesh face of {target.name}, {n_verts} vertices, {n_tris} triangles, "
            f"{len(binding.bound)} bound markers, {rigid} rigid vertices, k = {face.k}"
        )
        return 0
    from puppet.capture.formats import read_capture

    cap = read_capture(target, args.format)
    neutral = capture_neutral(model, cap, args.frame)
    try:
        face = retarget(model, neutral)
    except ValueError as exc:
        raise UsageError(f"cannot retarget: {exc}") from None
    face.save(out)
    con.print(f"{out}: {model.dim // 3} markers retargeted onto frame {args.frame} of {target.name}, k = {face.k}")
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
