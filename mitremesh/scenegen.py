"""Render procedural objects into NeRF-format scene folders (layer 8).

Folder layout (the cross-module contract)::

    OUT/transforms.json   w, h, fl_x, fl_y, cx, cy, camera_angle_x, held_out, frames[]
    OUT/scene.json        metadata: meshes, bbox diagonal, Chamfer of the initial mesh, ...
    OUT/gt.ply            ground truth (uchar colours; lit: base_color_0..2, roughness, metallic)
    OUT/init.ply          coarse initial mesh (uchar colours)
    OUT/images/view_000.png ...  black background: RGBA, straight alpha (linear colour, coverage)
                                 other backgrounds: RGB photo on the background, plus
    OUT/masks/view_000.png ...   (other backgrounds only) coverage > 0.5
    OUT/materials/view_000_albedo.png, view_000_roughness.png   (lit scene only)
    OUT/envmap.exr        (lit scene only) the light the images were rendered under

Unlit images are what the vertex-colour renderer shows: the interpolated vertex colour at
the first hit, no shading. They come from :func:`reference_render`, a small primal renderer
independent of the differentiable one (stratified n×n samples per pixel, box filter). On
the default black background they are RGBA with straight alpha (the mean colour of the
samples that hit, alpha = coverage), as NeRF-synthetic images are; a loader compositing
them onto black gets exactly what the renderer produces. Any other background
(``SceneConfig.background``: an RGB triple, ``"white"`` or ``"noise"``, a smooth random
colour texture different in every view) is baked into RGB photos the way a camera sees it,
``coverage·colour + (1 - coverage)·B``, with binary masks in ``masks/``, as in a studio or
DTU capture. The lit scene uses a ``principled`` BSDF reading per-vertex base colour,
roughness and metallic, an ``envmap`` emitter and the ``path`` integrator.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from . import backend
from .atomic import write_text_atomic
from .backend import keys
from .config import SceneConfig
from .errors import InputError
from .geometry import bbox_diagonal, bounding_box
from .io.background import parse_background
from .io.camera import Camera, orbit_cameras
from .io.cameras import save_nerf
from .io.images import write_image, write_mask
from .io.meshes import save_mesh
from .mesh import Mesh
from .procedural import build_object
from .procedural.sky import sky_envmap
from .render.sensors import load_sensor, sensor_dict

log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[1]
SHARED_ENVMAP = Path(os.environ.get("MITREMESH_SHARED_DATA", ROOT.parent / "shared" / "data")) / (
    "envmaps/envmap3.exr"
)
#: Per-vertex material columns of the lit scene and the Mitsuba attributes they become.
MATERIALS = {"base_color": 3, "roughness": 1, "metallic": 1}
_MAX_RAYS = 1 << 21  # rays per reference-render pass (bounds memory)


# ---------------------------------------------------------------------------------------
# Mitsuba scene assembly and the reference renderer
# ---------------------------------------------------------------------------------------


def mitsuba_mesh(mesh: Mesh, bsdf: dict | None = None, name: str = "mesh"):
    """A ``mi.Mesh`` of ``mesh`` with every attribute column as a ``vertex_<name>`` attribute.

    ``color`` becomes ``vertex_color`` (the name Mitsuba gives PLY colours).
    """
    mi = backend.ensure()
    props = mi.Properties()
    if bsdf is not None:
        props["bsdf"] = mi.load_dict(bsdf)
    m = mi.Mesh(name, mesh.V, mesh.F, props=props, has_vertex_normals=True)
    params = mi.traverse(m)
    params[keys.VERTEX_POSITIONS] = mi.Float(mesh.positions.astype(np.float32).ravel())
    params[keys.FACES] = mi.UInt32(mesh.faces.astype(np.uint32).ravel())
    params.update()  # also recomputes the smooth vertex normals
    for col, values in mesh.attrs.items():
        attr = keys.VERTEX_COLOR if col == "color" else f"vertex_{col}"
        m.add_attribute(attr, values.shape[1], mi.Float(values.astype(np.float32).ravel()))
    return m


def reference_render(
    scene, cam: Camera, attributes: dict[str, int], spp: int = 16
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """First-hit mesh attributes of ``scene`` seen by ``cam``, box-filtered.

    Args:
        scene: a loaded ``mi.Scene`` whose shapes carry the attributes.
        cam: the camera.
        attributes: Mitsuba attribute name -> channel count (1 or 3).
        spp: samples per pixel; a stratified n×n grid with n = ceil(sqrt(spp)).

    Returns:
        (images, alpha): name -> (H, W, k) float32 mean over the samples that hit (straight
        colour, 0 where nothing was hit), and (H, W) float32 coverage.
    """
    mi = backend.ensure()
    import drjit as dr

    n = max(1, math.ceil(math.sqrt(spp)))
    w, h = cam.width, cam.height
    sensor = load_sensor(cam)
    rows = max(1, _MAX_RAYS // (w * n * n))
    sums = {a: np.zeros((h, w, k), np.float64) for a, k in attributes.items()}
    hits = np.zeros((h, w), np.float64)
    sub = (np.arange(n) + 0.5) / n
    for r0 in range(0, h, rows):
        r1 = min(h, r0 + rows)
        jj, ii, sy, sx = np.meshgrid(
            np.arange(r0, r1), np.arange(w), sub, sub, indexing="ij"
        )  # (rows, W, n, n)
        uv = mi.Point2f(((ii + sx) / w).ravel(), ((jj + sy) / h).ravel())
        ray, _ = sensor.sample_ray(0.0, 0.5, uv, mi.Point2f(0.5, 0.5))
        si = scene.ray_intersect(ray)
        valid = si.is_valid()
        shape = (r1 - r0, w, n * n)
        hit = np.array(valid).reshape(shape)  # sync
        hits[r0:r1] = hit.sum(axis=2)
        for a, k in attributes.items():
            if k == 1:
                val = np.array(dr.select(valid, si.shape.eval_attribute_1(a, si, valid), 0.0))
                val = val.reshape(*shape, 1)
            else:
                val = np.array(dr.select(valid, si.shape.eval_attribute_3(a, si, valid), 0.0))
                val = val.T.reshape(*shape, 3)
            sums[a][r0:r1] = (val * hit[..., None]).sum(axis=2)
    denom = np.maximum(hits, 1.0)[..., None]
    images = {a: (s / denom).astype(np.float32) for a, s in sums.items()}
    return images, (hits / (n * n)).astype(np.float32)


def _render_lit(scene, cam: Camera, spp: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Path-traced (H, W, 3) radiance (black where the envmap is seen) and (H, W) coverage."""
    mi = backend.ensure()
    # multi-jittered samples: at 32 spp about half the error of independent 64 spp
    desc = sensor_dict(cam, spp=spp, film={"pixel_format": "rgba"}, sampler="multijitter")
    img = np.array(mi.render(scene, sensor=mi.load_dict(desc), spp=spp, seed=seed))  # sync
    return img[..., :3].astype(np.float32), img[..., 3].astype(np.float32)


# ---------------------------------------------------------------------------------------
# Cameras, light, views
# ---------------------------------------------------------------------------------------


def scene_cameras(mesh: Mesh, cfg: SceneConfig) -> list[Camera]:
    """``cfg.views`` upright orbit cameras (y up) whose view fits ``mesh``'s bounding sphere."""
    lo, hi = bounding_box(mesh.positions)
    center = 0.5 * (lo + hi)
    radius = float(np.linalg.norm(mesh.positions - center, axis=1).max())
    dist = radius / math.sin(math.radians(cfg.fov_deg) / 2) * 1.1
    return orbit_cameras(
        cfg.views, dist, cfg.resolution, cfg.resolution, cfg.fov_deg, center, seed=cfg.seed
    )


def load_envmap(path: str | os.PathLike | None) -> tuple[np.ndarray, str]:
    """(H, W, 3) float32 lat-long light and a description of where it came from.

    ``path`` None: the shared ``envmap3.exr`` when present, else :func:`sky_envmap`.
    """
    mi = backend.ensure()
    src = Path(path) if path else SHARED_ENVMAP
    if src.is_file():
        return np.array(mi.Bitmap(str(src)), dtype=np.float32)[..., :3], str(src)
    if path:
        raise FileNotFoundError(2, "environment map not found", str(src))
    log.info("%s not found: lighting the scene with a generated sky", src)
    return sky_envmap(512), "generated sky (procedural.sky.sky_envmap)"


def _lit_scene(gt: Mesh, envmap_file: Path, cfg: SceneConfig):
    mi = backend.ensure()
    bsdf = {"type": "principled"}
    bsdf.update({m: {"type": "mesh_attribute", "name": f"vertex_{m}"} for m in MATERIALS})
    return mi.load_dict(
        {
            "type": "scene",
            "integrator": {"type": "path", "max_depth": cfg.max_depth, "hide_emitters": True},
            "mesh": mitsuba_mesh(gt, bsdf),
            "light": {"type": "envmap", "filename": str(envmap_file)},
        }
    )


def scene_background(spec) -> tuple[float, float, float] | str:
    """``SceneConfig.background`` as an RGB triple or ``"noise"`` (names: black, white).

    Raises:
        InputError: for anything else.
    """
    if isinstance(spec, str) and spec.strip().lower() == "noise":
        return "noise"
    parsed = parse_background(spec)
    if isinstance(parsed, str):
        raise InputError(f"background: expected black, white, noise or R,G,B, got {spec!r}")
    return parsed


def noise_background(height: int, width: int, seed: int) -> np.ndarray:
    """(H, W, 3) float32 smooth random colour texture in [0.05, 0.95] (a cluttered backdrop).

    Octaves of uniform random colour grids (cells of 1/4 down to 1/32 of the image),
    bilinearly upsampled and summed with halving weights, then stretched per channel.
    """
    rng = np.random.default_rng(seed)
    out = np.zeros((height, width, 3), np.float32)
    for k, cells in enumerate((4, 8, 16, 32)):
        grid = rng.random((cells + 1, cells + 1, 3)).astype(np.float32)
        out += 0.5**k * cv2.resize(grid, (width, height), interpolation=cv2.INTER_LINEAR)
    lo, hi = out.min(axis=(0, 1)), out.max(axis=(0, 1))
    return (0.05 + 0.9 * (out - lo) / np.maximum(hi - lo, 1e-6)).astype(np.float32)


def _write_photo(out: Path, name: str, rgb: np.ndarray, alpha: np.ndarray, bg) -> None:
    """Write a view: straight-alpha RGBA on black, else the photo on ``bg`` plus its mask.

    Args:
        rgb: (H, W, 3) straight colour (mean over the samples that hit).
        alpha: (H, W) coverage. bg: (3,) colour or (H, W, 3) image.
    """
    a = alpha[..., None]
    if isinstance(bg, np.ndarray) and bg.ndim == 1 and not bg.any():
        write_image(out / "images" / f"{name}.png", np.concatenate([rgb, a], axis=2))
        return
    write_image(out / "images" / f"{name}.png", rgb * a + bg * (1 - a))
    write_mask(out / "masks" / f"{name}.png", alpha > 0.5)


def _render_views(scene, cams: list[Camera], out: Path, cfg: SceneConfig, lit: bool) -> None:
    spec = scene_background(cfg.background)
    n_lit = math.ceil(math.sqrt(cfg.lit_spp)) ** 2
    attrs = {"vertex_base_color": 3, "vertex_roughness": 1} if lit else {keys.VERTEX_COLOR: 3}
    for k, cam in enumerate(tqdm(cams, desc="render views", leave=False, disable=None)):
        if spec == "noise":
            bg = noise_background(cam.height, cam.width, seed=cfg.seed * 1000 + k)
        else:
            bg = np.asarray(spec, dtype=np.float32)
        images, alpha = reference_render(scene, cam, attrs, cfg.spp)
        if lit:
            stem = out / "materials" / cam.name
            albedo = np.concatenate([images["vertex_base_color"], alpha[..., None]], axis=2)
            write_image(f"{stem}_albedo.png", albedo)
            write_image(f"{stem}_roughness.png", images["vertex_roughness"][..., 0])
            # the photo's coverage is that of the path tracer's own samples; its radiance is
            # black where the env map is seen, i.e. premultiplied
            radiance, alpha = _render_lit(scene, cam, n_lit, seed=cfg.seed * 1000 + k)
            rgb = radiance / np.maximum(alpha, 1e-6)[..., None]
        else:
            rgb = images[keys.VERTEX_COLOR]
        _write_photo(out, cam.name, rgb, alpha, bg)


# ---------------------------------------------------------------------------------------
# The folder
# ---------------------------------------------------------------------------------------


def make_scene(name: str, out: str | os.PathLike, cfg: SceneConfig | None = None) -> dict:
    """Build object ``name``, render its views and write the scene folder ``out``.

    Args:
        name: a scene of :data:`mitremesh.procedural.OBJECTS`.
        out: output folder (created; existing files of the same names are replaced).
        cfg: options (default :class:`SceneConfig`).

    Returns:
        The scene.json metadata.
    """
    cfg = cfg or SceneConfig()
    if cfg.views < 1 or cfg.resolution < 8 or cfg.spp < 1 or cfg.lit_spp < 1:
        raise ValueError(
            f"make-scene: need views >= 1, resolution >= 8, spp >= 1, lit_spp >= 1 (got "
            f"views={cfg.views}, resolution={cfg.resolution}, spp={cfg.spp}, "
            f"lit_spp={cfg.lit_spp})"
        )
    scene_background(cfg.background)  # validate before any work
    t0 = time.perf_counter()
    out = Path(out)
    obj = build_object(name, gt_faces=cfg.gt_faces, seed=cfg.seed)
    gt, init = obj.gt, obj.init
    cams = scene_cameras(gt, cfg)
    every = cfg.held_out_every
    held_out = list(range(0, cfg.views, every)) if every > 0 and cfg.views > 1 else []
    lit = obj.spec.materials is not None
    extra: dict = {}
    mi = backend.ensure()
    if lit:
        env, source = load_envmap(cfg.envmap)
        out.mkdir(parents=True, exist_ok=True)
        mi.Bitmap(np.ascontiguousarray(env)).write(str(out / "envmap.exr"))
        scene = _lit_scene(gt, out / "envmap.exr", cfg)
        extra = {
            "envmap": "envmap.exr",
            "envmap_source": source,
            "envmap_to_world": np.eye(4).tolist(),
            "materials": {
                m: [m] if k == 1 else [f"{m}_{i}" for i in range(k)] for m, k in MATERIALS.items()
            },
            "material_images": ["materials/{view}_albedo.png", "materials/{view}_roughness.png"],
            "renderer": f"path (max_depth {cfg.max_depth}, "
            f"{math.ceil(math.sqrt(cfg.lit_spp)) ** 2} spp multijitter), principled BSDF",
        }
    else:
        scene = mi.load_dict({"type": "scene", "mesh": mitsuba_mesh(gt.with_attrs(["color"]))})
        extra = {"renderer": "first-hit vertex colour, unlit (scenegen.reference_render)"}
    _render_views(scene, cams, out, cfg, lit)
    save_nerf(out / "transforms.json", cams, [f"images/{c.name}.png" for c in cams], held_out)
    save_mesh(out / "gt.ply", gt)
    save_mesh(out / "init.ply", init)
    meta = _metadata(name, obj, cfg, held_out, extra)
    meta["seconds"] = round(time.perf_counter() - t0, 2)
    write_text_atomic(out / "scene.json", json.dumps(meta, indent=1))
    log.info("wrote %s (%d views, %.1f s)", out, len(cams), meta["seconds"])
    return meta


def _metadata(name: str, obj, cfg: SceneConfig, held_out: list[int], extra: dict) -> dict:
    gt, init, cd = obj.gt, obj.init, obj.init_info["chamfer"]
    lo, hi = bounding_box(gt.positions)
    ref_spp = math.ceil(math.sqrt(cfg.spp)) ** 2
    bg = scene_background(cfg.background)
    return {
        "name": name,
        "kind": name,
        "description": obj.spec.description,
        "seed": cfg.seed,
        "config": asdict(cfg),
        "gt_mesh": "gt.ply",
        "init_mesh": "init.ply",
        "gt_vertices": gt.V,
        "gt_faces": gt.F,
        "init_vertices": init.V,
        "init_faces": init.F,
        "bbox_min": lo.tolist(),
        "bbox_max": hi.tolist(),
        "bbox_diagonal": bbox_diagonal(gt.positions),
        "cd_init": cd["mean"],
        "cd_init_fraction": obj.init_info["cd_fraction"],
        "cd_init_accuracy": cd["accuracy"],
        "cd_init_completeness": cd["completeness"],
        "fscore_init": cd["fscore"],
        "fscore_threshold": cd["threshold"],
        "held_out": held_out,
        "images": (
            "RGBA PNG, straight alpha: linear colour, alpha = coverage"
            if bg == (0.0, 0.0, 0.0)
            else "RGB PNG: linear colour over the background; masks/ hold coverage > 0.5"
        ),
        "background": bg if isinstance(bg, str) else list(bg),
        "color_space": "linear",
        "coverage_spp": ref_spp,
        **extra,
    }
