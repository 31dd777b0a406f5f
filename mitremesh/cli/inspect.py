"""``mitremesh inspect``: summarize a capture, a mesh file or a Mitsuba scene XML.

Examples::

    mitremesh inspect --capture data/lego --downscale 4 --skip-missing
    mitremesh inspect --mesh init.ply
    mitremesh inspect --scene scene.xml

Every input is fully read and validated (images decoded, mesh checked), so a summary means
the refinement will be able to load it. Bad input prints one line naming the file and the
problem and exits with code 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..errors import InputError

NAME = "inspect"
HELP = "summarize a capture, a mesh or a Mitsuba scene (and check that it loads)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--capture", type=Path, help="capture folder, transforms .json, .npz or .xml")
    p.add_argument("--mesh", type=Path, help="mesh file (.ply or .obj)")
    p.add_argument("--scene", type=Path, help="Mitsuba scene .xml")
    p.add_argument("--downscale", type=float, default=1.0, help="image downscale on load")
    p.add_argument(
        "--skip-missing", action="store_true", help="ignore cameras that have no image file"
    )
    p.add_argument(
        "--no-repair",
        action="store_true",
        help="fail on degenerate/duplicate faces instead of removing them",
    )


def _range(values, fmt: str = "%.2f") -> str:
    lo, hi = float(np.min(values)), float(np.max(values))
    return fmt % lo if np.isclose(lo, hi) else f"{fmt % lo} .. {fmt % hi}"


def camera_lines(cams) -> list[str]:
    sizes = sorted({(c.width, c.height) for c in cams})
    centers = np.array([c.center for c in cams])
    return [
        f"  image size   {', '.join(f'{w}x{h}' for w, h in sizes)}",
        f"  fx           {_range([c.fx for c in cams])}",
        f"  fy           {_range([c.fy for c in cams])}",
        f"  cx, cy       {_range([c.cx for c in cams])}, {_range([c.cy for c in cams])}",
        f"  centres      {_bbox(centers)}",
    ]


def _bbox(points: np.ndarray) -> str:
    lo, hi = points.min(axis=0), points.max(axis=0)
    diag = float(np.linalg.norm(hi - lo))
    return f"min {np.round(lo, 4).tolist()} max {np.round(hi, 4).tolist()} diagonal {diag:.4g}"


def mesh_lines(mesh, report: list[str]) -> list[str]:
    from ..geometry import euler_characteristic, mean_edge_length, unique_edges

    edges, face_edges = unique_edges(mesh.faces)
    counts = np.bincount(face_edges.ravel(), minlength=len(edges))  # faces per edge
    out = [
        f"  vertices     {mesh.V}",
        f"  faces        {mesh.F}",
        f"  edges        {len(edges)} ({int((counts == 1).sum())} boundary)",
        f"  euler char.  {euler_characteristic(mesh.V, mesh.faces)}",
        f"  bbox         {_bbox(mesh.positions)}",
        f"  mean edge    {mean_edge_length(mesh.positions, mesh.faces):.4g}",
    ]
    for name, col in mesh.attrs.items():
        out.append(f"  attr {name:<8s}({col.shape[1]}) range {_range(col, '%.4g')}")
    out += [f"  note: {line}" for line in report]
    return out


def run(args: argparse.Namespace) -> int:
    if not (args.capture or args.mesh or args.scene):
        raise InputError("give --capture, --mesh and/or --scene")
    lines: list[str] = []
    if args.capture:
        from ..pipeline import load_capture

        cap = load_capture(args.capture, downscale=args.downscale, skip_missing=args.skip_missing)
        masks = sum(v.mask is not None for v in cap.views)
        cover = [float(v.mask.mean()) for v in cap.views if v.mask is not None]
        lines += [
            f"capture {args.capture}",
            f"  format       {cap.meta['format']}",
            f"  views        {len(cap.views)} ({len(cap.train_ids)} train, "
            f"{len(cap.test_ids)} test)",
            f"  masks        {masks} of {len(cap.views)}"
            + (f" (foreground {_range(cover, '%.3f')})" if cover else ""),
        ]
        lines += camera_lines(cap.cameras)
        lines += [
            f"  scale        {cap.meta['scene_scale']:.4g} scene units (median camera-object "
            "distance; settings are relative to the mesh size, no rescaling)",
            f"  colour       {cap.meta['color_space']} (vertex colours are fitted in this space)",
        ]
        if cap.meta.get("undistorted"):
            lines.append(f"  undistorted  {len(cap.meta['undistorted'])} views (COLMAP distortion)")
        if cap.meta.get("row_scale"):
            lines.append(
                f"  row resample {_range(list(cap.meta['row_scale'].values()), '%.5f')} "
                "(fx != fy made square)"
            )
        if "kept_views" in cap.meta:
            lines.append("  skipped      cameras without images (--skip-missing)")
    if args.mesh:
        from ..io.meshes import read_mesh

        mesh, report = read_mesh(args.mesh, repair=not args.no_repair)
        lines += [f"mesh {args.mesh}"] + mesh_lines(mesh, report)
    if args.scene:
        from ..render.scene_xml import load_scene

        sc = load_scene(args.scene)
        have = sum(p is not None for p in sc.image_paths)
        lines += [
            f"scene {args.scene}",
            f"  sensors      {len(sc.cameras)} perspective ({have} with images)",
        ]
        lines += camera_lines(sc.cameras)
        lines.append(f"  shapes       {len(sc.meta['shapes'])}")
        if sc.mesh is not None:
            lines += mesh_lines(sc.mesh, sc.meta["mesh_report"])
    print("\n".join(lines))
    return 0
