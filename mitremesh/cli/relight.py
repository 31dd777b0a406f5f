"""``mitremesh relight``: per-vertex materials from R3DG / bound Gaussians / photos, rendered
under new environment maps, exported as a self-contained Mitsuba scene."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

NAME = "relight"
HELP = (
    "transfer (or estimate) per-vertex materials and render the mesh under new env maps "
    "(writes materials.ply, relit images, scene/scene.xml)"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mesh", type=Path, required=True, help="mesh (PLY/OBJ), e.g. refined.ply")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--materials", type=Path, help="R3DG point cloud PLY (materials as logits)")
    src.add_argument(
        "--gaussians", type=Path, help="bound Gaussians PLY with base_color/roughness columns"
    )
    p.add_argument(
        "--envmap",
        action="append",
        required=True,
        help="new light: EXR/HDR lat-long file or 'sky' (repeat for several)",
    )
    p.add_argument("--out", type=Path, required=True, help="output folder")
    fit = p.add_argument_group("fitting against photos (optional with a cloud)")
    fit.add_argument(
        "--capture", type=Path, help="photos (NeRF/COLMAP/DTU folder) for fine-tuning/estimation"
    )
    fit.add_argument(
        "--train-envmap",
        help="light of the photos (default: the capture's scene.json 'envmap')",
    )
    fit.add_argument("--iterations", type=int, help="fine-tuning iterations (100)")
    fit.add_argument("--estimate-iterations", type=int, help="estimation iterations (300)")
    fit.add_argument("--downscale", type=float, default=1.0, help="photo downscale on load")
    fit.add_argument("--srgb", action="store_true", help="photos are sRGB-encoded")
    view = p.add_argument_group("views and lights")
    view.add_argument(
        "--views",
        default="auto",
        help="'test' / 'train' capture views, or a number of orbit cameras (auto: test "
        "views with a capture, else 8 orbit cameras)",
    )
    view.add_argument("--res", type=int, default=256, help="orbit camera resolution (256)")
    view.add_argument("--rotation", type=float, help="env-map rotation about the up axis, deg")
    view.add_argument(
        "--convention",
        choices=["r3dg", "mitsuba"],
        help="env-map orientation: r3dg (z up, R3DG's lookup) or mitsuba (y up); default: "
        "the capture's scene.json envmap_to_world, else r3dg",
    )
    view.add_argument("--spp", type=int, help="samples per pixel of the relit renders (64)")
    p.add_argument("--config", type=Path, help="TOML file of RelightConfig")
    p.add_argument("--no-export", action="store_true", help="do not write scene/scene.xml")


def _orbit(mesh, count: int, res: int, up: str):
    import numpy as np

    from ..geometry import bounding_box
    from ..io.camera import orbit_cameras

    lo, hi = bounding_box(mesh.positions)
    center = 0.5 * (lo + hi)
    radius = float(np.linalg.norm(mesh.positions - center, axis=1).max())
    cams = orbit_cameras(count, radius / np.sin(np.radians(20.0)) * 1.1, res, res, 40.0, center)
    if up == "z":  # orbit_cameras is y-up; turn the rig so that +z is up
        swap = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]])
        t = np.eye(4)
        t[:3, 3] = center
        ti = np.eye(4)
        ti[:3, 3] = -center
        cams = [c.with_c2w(t @ swap @ ti @ c.c2w) for c in cams]
    return cams


def run(args) -> int:
    import numpy as np

    from ..atomic import write_text_atomic
    from ..config import RelightConfig, load
    from ..errors import InputError
    from ..io.meshes import load_mesh, save_mesh
    from ..relight import Envmap, load_materials, relight
    from ..relight.pipeline import save_relit

    cfg = load(RelightConfig, args.config) if args.config else RelightConfig()
    for name in ("iterations", "estimate_iterations"):
        if getattr(args, name) is not None:
            setattr(cfg, name, getattr(args, name))
    if args.spp is not None:
        cfg.spp_render = args.spp
    if args.rotation is not None:
        cfg.envmap_rotation = args.rotation
    if args.srgb:
        cfg.photo_srgb = True
    mesh = load_mesh(args.mesh)
    cloud = None
    if args.materials is not None:
        cloud = load_materials(args.materials, "r3dg")
    elif args.gaussians is not None:
        cloud = load_materials(args.gaussians, "gaussians")

    capture, meta = None, {}
    if args.capture is not None:
        from ..pipeline import load_capture

        capture = load_capture(args.capture, downscale=args.downscale)
        meta_file = Path(capture.root) / "scene.json"
        if meta_file.is_file():
            meta = json.loads(meta_file.read_text())
    base = None
    if args.convention is not None:
        cfg.envmap_convention = args.convention
    elif "envmap_to_world" in meta:
        base = np.asarray(meta["envmap_to_world"], dtype=np.float64)

    def env(source: str) -> Envmap:
        return Envmap.load(source, cfg.envmap_convention, cfg.envmap_rotation, base=base)

    views = train_env = None
    if capture is not None:
        views = capture.train_views
        source = args.train_envmap or (
            str(Path(capture.root) / meta["envmap"]) if "envmap" in meta else None
        )
        if source is None:
            raise InputError(
                f"{args.capture}: no training light: pass --train-envmap (the capture's "
                "scene.json has no 'envmap')"
            )
        train_env = env(source)
    if cloud is None and capture is None:
        raise InputError("give --materials, --gaussians, or --capture to estimate materials")

    if args.views in ("test", "train") or (args.views == "auto" and capture is not None):
        if capture is None:
            raise InputError(f"--views {args.views} needs --capture")
        ids = capture.train_ids if args.views == "train" else capture.test_ids
        cameras = [capture.views[i].camera for i in ids] or capture.cameras
    else:
        try:
            count = 8 if args.views == "auto" else int(args.views)
        except ValueError:
            raise InputError(
                f"--views must be test, train, auto or a number, got {args.views!r}"
            ) from None
        up = "z" if (base is None and cfg.envmap_convention == "r3dg") else "y"
        cameras = _orbit(mesh, count, args.res, up)

    envmaps = [env(e) for e in args.envmap]
    out = Path(args.out)
    result = relight(
        mesh,
        envmaps,
        cameras,
        cloud=cloud,
        views=views,
        train_envmap=train_env,
        cfg=cfg,
        export_dir=None if args.no_export else out / "scene",
    )
    save_mesh(out / "materials.ply", result.mesh)
    pngs = save_relit(out / "relit", result.images, cameras)
    summary = {
        "mesh": str(args.mesh),
        "vertices": result.mesh.V,
        "material_source": cloud.source if cloud is not None else "estimated from photos",
        "transfer": vars(result.transfer) if result.transfer else None,
        "fit_iterations": result.fit.iterations if result.fit else 0,
        "fit_final_loss": result.fit.losses[-1] if result.fit and result.fit.losses else None,
        "envmaps": [e.name for e in envmaps],
        "views": len(cameras),
        "scene_xml": str(result.scene_xml) if result.scene_xml else None,
        "seconds": {k: round(v, 2) for k, v in result.seconds.items()},
    }
    write_text_atomic(out / "relight.json", json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))
    print(f"wrote {out}/materials.ply, {len(pngs)} relit images in {out}/relit/")
    if result.scene_xml:
        print(f"render the exported scene with: mitsuba {result.scene_xml}")
    return 0
