"""``mitremesh relight``: per-vertex materials from R3DG / bound Gaussians / photos, rendered
under new environment maps, exported as a self-contained Mitsuba scene."""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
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
    enc = fit.add_mutually_exclusive_group()
    enc.add_argument("--srgb", action="store_true", help="photos are sRGB-encoded")
    enc.add_argument("--linear", action="store_true", help="photos hold linear values")
    p.add_argument(
        "--transfer",
        choices=["auto", "index", "knn"],
        help="material transfer: auto (one-to-one for our binding or an R3DG model trained "
        "from it with the same count and order, else k-NN), index, knn",
    )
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
        "--up",
        choices=["auto", "y", "z"],
        default="auto",
        help="world up axis of orbit cameras and env maps (auto: from the capture's "
        "cameras, else y, the axis of the generated scenes)",
    )
    view.add_argument(
        "--convention",
        choices=["r3dg", "mitsuba"],
        help="env-map orientation: r3dg (z up, R3DG's lookup) or mitsuba (y up); default: "
        "the capture's scene.json envmap_to_world, else the one of the up axis",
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


def capture_up_axis(cameras) -> str:
    """ "y" or "z": the world axis nearest the cameras' mean image-up direction.

    Raises:
        InputError: the cameras are held upright about another axis (pass ``--up``).
    """
    import numpy as np

    from ..errors import InputError

    up = -np.mean([c.c2w[:3, 1] for c in cameras], axis=0)  # OpenCV: image y points down
    k = int(np.argmax(np.abs(up)))
    if up[k] <= 0 or k == 0:
        axis = ("-" if up[k] < 0 else "+") + "xyz"[k]
        raise InputError(f"the capture's cameras are upright about {axis}; pass --up y or z")
    return "xyz"[k]


def resolve_up(args, capture) -> tuple[str, str]:
    """(up axis, where it came from) for ``--up`` (see its help)."""
    if args.up != "auto":
        return args.up, "--up"
    if capture is not None:
        return capture_up_axis(capture.cameras), "the capture's cameras"
    return "y", "default without --capture"


@dataclass
class _Job:
    """What ``run`` gathers from the arguments before relighting.

    Attributes:
        cfg: RelightConfig with the command-line overrides applied.
        mesh: the mesh to relight.
        cloud: material cloud (R3DG or bound Gaussians), or None.
        capture: the photos, or None.
        meta: the capture's ``scene.json`` (empty when there is none).
        base: (4, 4) env-map ``to_world`` from ``scene.json``, or None (use the convention).
        up: world up axis of orbit cameras and env maps ("y" or "z"; see ``--up``).
        up_source: where ``up`` came from (printed).
    """

    cfg: object
    mesh: object
    cloud: object = None
    capture: object = None
    meta: dict = field(default_factory=dict)
    base: object = None
    up: str = "y"
    up_source: str = ""

    def envmap(self, source: str):
        from ..relight import Envmap

        c = self.cfg
        return Envmap.load(source, c.envmap_convention, c.envmap_rotation, base=self.base)


def _config(args):
    from ..config import RelightConfig, load
    from ._options import apply_overrides

    cfg = load(RelightConfig, args.config) if args.config else RelightConfig()
    apply_overrides(cfg, args, [
        ("iterations", "iterations"),
        ("estimate_iterations", "estimate_iterations"),
        ("spp", "spp_render"),
        ("rotation", "envmap_rotation"),
        ("convention", "envmap_convention"),
        ("transfer", "transfer"),
    ])  # fmt: skip
    return cfg


def _load_job(args) -> _Job:
    import numpy as np

    from ..errors import InputError
    from ..io.meshes import load_mesh
    from ..relight import load_materials

    job = _Job(_config(args), load_mesh(args.mesh))
    if args.materials is not None:
        job.cloud = load_materials(args.materials, "r3dg")
    elif args.gaussians is not None:
        job.cloud = load_materials(args.gaussians, "gaussians")
    if args.capture is not None:
        from ..pipeline import load_capture

        job.capture = load_capture(args.capture, downscale=args.downscale)
        if args.srgb or args.linear:
            job.cfg.photo_srgb = bool(args.srgb)
        elif args.config is None:  # photos are decoded to linear albedo unless declared linear
            job.cfg.photo_srgb = job.capture.meta["color_space"] == "srgb"
        meta_file = Path(job.capture.root) / "scene.json"
        if meta_file.is_file():
            job.meta = json.loads(meta_file.read_text())
    job.up, job.up_source = resolve_up(args, job.capture)
    if args.convention is None and "envmap_to_world" in job.meta:
        job.base = np.asarray(job.meta["envmap_to_world"], dtype=np.float64)
    elif args.convention is None:
        job.cfg.envmap_convention = "r3dg" if job.up == "z" else "mitsuba"
    if job.cloud is None and job.capture is None:
        raise InputError("give --materials, --gaussians, or --capture to estimate materials")
    return job


def _train_envmap(job: _Job, args):
    """The light of the photos (None without a capture)."""
    from ..errors import InputError

    if job.capture is None:
        return None
    source = args.train_envmap or (
        str(Path(job.capture.root) / job.meta["envmap"]) if "envmap" in job.meta else None
    )
    if source is None:
        raise InputError(
            f"{args.capture}: no training light: pass --train-envmap (the capture's "
            "scene.json has no 'envmap')"
        )
    return job.envmap(source)


def _cameras(job: _Job, args) -> list:
    """Capture test/train cameras, or an orbit (see ``--views``)."""
    from ..errors import InputError

    capture = job.capture
    if args.views in ("test", "train") or (args.views == "auto" and capture is not None):
        if capture is None:
            raise InputError(f"--views {args.views} needs --capture")
        ids = capture.train_ids if args.views == "train" else capture.test_ids
        return [capture.views[i].camera for i in ids] or capture.cameras
    try:
        count = 8 if args.views == "auto" else int(args.views)
    except ValueError:
        raise InputError(
            f"--views must be test, train, auto or a number, got {args.views!r}"
        ) from None
    return _orbit(job.mesh, count, args.res, job.up)


def _summary(args, job: _Job, result, envmaps, cameras) -> dict:
    fit = result.fit
    return {
        "mesh": str(args.mesh),
        "vertices": result.mesh.V,
        "material_source": job.cloud.source if job.cloud is not None else "estimated from photos",
        "photo_encoding": ("srgb" if job.cfg.photo_srgb else "linear") if job.capture else None,
        "transfer": vars(result.transfer) if result.transfer else None,
        "fit_iterations": fit.iterations if fit else 0,
        "fit_final_loss": fit.losses[-1] if fit and fit.losses else None,
        "envmaps": [e.name for e in envmaps],
        "up": job.up,
        "envmap_orientation": "scene.json envmap_to_world"
        if job.base is not None
        else job.cfg.envmap_convention,
        "views": len(cameras),
        "scene_xml": str(result.scene_xml) if result.scene_xml else None,
        "seconds": {k: round(v, 2) for k, v in result.seconds.items()},
    }


def run(args) -> int:
    from ..atomic import check_output_path
    from ..lock import folder_lock

    check_output_path(args.out, [args.mesh, args.materials, args.gaussians, args.capture])
    with folder_lock(args.out):  # one command per output folder, as refine
        return _relight(args)


def _relight(args) -> int:
    from ..atomic import write_text_atomic
    from ..io.meshes import save_mesh
    from ..relight import Envmap, relight
    from ..relight.pipeline import save_relit

    for source in [*args.envmap, args.train_envmap]:  # decode every light before any work
        if source is not None:
            Envmap.load(source)
    job = _load_job(args)
    train_env = _train_envmap(job, args)
    cameras = _cameras(job, args)
    envmaps = [job.envmap(e) for e in args.envmap]
    out = Path(args.out)
    result = relight(
        job.mesh,
        envmaps,
        cameras,
        cloud=job.cloud,
        views=job.capture.train_views if job.capture is not None else None,
        train_envmap=train_env,
        cfg=job.cfg,
        export_dir=None if args.no_export else out / "scene",
    )
    save_mesh(out / "materials.ply", result.mesh)
    pngs = save_relit(out / "relit", result.images, cameras)
    summary = _summary(args, job, result, envmaps, cameras)
    write_text_atomic(out / "relight.json", json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))
    print(
        f"up axis {job.up} ({job.up_source}); env-map orientation {summary['envmap_orientation']}"
    )
    if not summary["fit_iterations"]:
        print(
            "materials transferred as they are, not fitted (fit_iterations: 0): pass "
            "--capture DIR (photos + their light) to fine-tune them"
        )
    print(f"wrote {out}/materials.ply, {len(pngs)} relit images in {out}/relit/")
    if result.scene_xml:
        print(f"render the exported scene with: mitsuba {result.scene_xml}")
    return 0
