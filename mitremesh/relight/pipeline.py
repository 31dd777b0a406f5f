"""The relighting pipeline: material source -> vertices -> (fit) -> env-map renders -> export.

:func:`relight` is the whole job behind ``mitremesh relight``:

1. materials: transfer from an R3DG cloud or bound Gaussians (:mod:`.transfer`), then
   fine-tune against photos under the known training light when photos are given; with
   no cloud, estimate from the photos (:mod:`.finetune`);
2. render every camera under every new env map (``path`` + ``principled``);
3. optionally export a self-contained Mitsuba scene (:mod:`.export`).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import RelightConfig
from ..io.camera import Camera
from ..mesh import Mesh
from .export import export_scene
from .finetune import FitReport, estimate_materials, fit_materials
from .r3dg import MaterialCloud, load_material_gaussians, load_r3dg
from .scene import Envmap, MaterialScene
from .transfer import TransferReport, transfer_materials

log = logging.getLogger(__name__)


@dataclass
class RelightResult:
    """What :func:`relight` produced.

    Attributes:
        mesh: the mesh with ``base_color`` (V,3), ``roughness`` (V,1), ``metallic`` (V,1).
        images: env-map name -> one (H, W, 3) float32 linear render per camera.
        transfer: the transfer report (None when materials were estimated).
        fit: the fine-tuning / estimation report (None when no photos were used).
        scene_xml: the exported scene, or None.
        seconds: wall time per phase ("transfer", "fit", "render", "export").
    """

    mesh: Mesh
    images: dict[str, list[np.ndarray]] = field(default_factory=dict)
    transfer: TransferReport | None = None
    fit: FitReport | None = None
    scene_xml: Path | None = None
    seconds: dict[str, float] = field(default_factory=dict)


def load_materials(path: str | os.PathLike, kind: str = "r3dg") -> MaterialCloud:
    """Read a material cloud: ``kind`` "r3dg" (logits) or "gaussians" (plain values)."""
    if kind == "r3dg":
        return load_r3dg(path)
    if kind == "gaussians":
        return load_material_gaussians(path)
    raise ValueError(f"load_materials: kind must be 'r3dg' or 'gaussians', got {kind!r}")


def material_mesh(
    mesh: Mesh,
    cloud: MaterialCloud | None = None,
    views: Sequence | None = None,
    train_envmap: Envmap | None = None,
    cfg: RelightConfig | None = None,
) -> tuple[Mesh, TransferReport | None, FitReport | None, dict[str, float]]:
    """Per-vertex materials from a cloud and/or photos (step 1 of :func:`relight`).

    Returns:
        (mesh with materials, transfer report or None, fit report or None, seconds).
    """
    cfg = cfg or RelightConfig()
    seconds: dict[str, float] = {}
    has_photos = bool(views) and train_envmap is not None
    if cloud is None and not has_photos:
        raise ValueError(
            "relight: no material source: give an R3DG cloud / bound Gaussians, or photos "
            "with their training light to estimate materials from"
        )
    transfer = fit = None
    if cloud is not None:
        t0 = time.perf_counter()
        mesh, transfer = transfer_materials(mesh, cloud, cfg.knn, cfg.normal_cos, mode=cfg.transfer)
        seconds["transfer"] = time.perf_counter() - t0
        if has_photos and cfg.iterations > 0:
            t0 = time.perf_counter()
            mesh, fit = fit_materials(mesh, views, train_envmap, cfg)
            seconds["fit"] = time.perf_counter() - t0
    else:
        t0 = time.perf_counter()
        mesh, fit = estimate_materials(mesh, views, train_envmap, cfg)
        seconds["fit"] = time.perf_counter() - t0
    return mesh, transfer, fit, seconds


def render_relit(
    mesh: Mesh,
    cameras: Sequence[Camera],
    envmaps: Sequence[Envmap],
    spp: int = 64,
    max_depth: int = 4,
    seed: int = 0,
) -> dict[str, list[np.ndarray]]:
    """env-map name -> (H, W, 3) float32 renders of ``mesh`` for every camera."""
    out: dict[str, list[np.ndarray]] = {}
    scene = None
    for env in envmaps:
        if scene is None:
            scene = MaterialScene(mesh, env, max_depth)
        else:
            scene.set_envmap(env)
        name = env.name
        while name in out:
            name += "_"
        out[name] = [
            scene.render(cam, spp=spp, seed=seed + 7919 * i) for i, cam in enumerate(cameras)
        ]
    return out


def relight(
    mesh: Mesh,
    envmaps: Sequence[Envmap],
    cameras: Sequence[Camera],
    cloud: MaterialCloud | None = None,
    views: Sequence | None = None,
    train_envmap: Envmap | None = None,
    cfg: RelightConfig | None = None,
    export_dir: str | os.PathLike | None = None,
) -> RelightResult:
    """Materials onto ``mesh``, renders under ``envmaps`` for ``cameras``, optional export.

    Args:
        mesh: the (refined) mesh.
        envmaps: new lights to render under (at least one).
        cameras: novel views.
        cloud: R3DG cloud or bound Gaussians; None = estimate from ``views``.
        views: training photos (``camera``, ``image``, ``mask``) for fine-tuning or
            estimation; None = transfer only.
        train_envmap: the light of ``views``.
        cfg: settings.
        export_dir: when given, a Mitsuba scene holding every env map is written there
            (the first is its default light).
    """
    cfg = cfg or RelightConfig()
    if not envmaps:
        raise ValueError("relight: at least one environment map is needed")
    if not cameras:
        raise ValueError("relight: at least one camera is needed")
    mesh, transfer, fit, seconds = material_mesh(mesh, cloud, views, train_envmap, cfg)
    t0 = time.perf_counter()
    images = render_relit(mesh, cameras, envmaps, cfg.spp_render, cfg.max_depth, cfg.seed)
    seconds["render"] = time.perf_counter() - t0
    xml = None
    if export_dir is not None:
        t0 = time.perf_counter()
        xml = export_scene(export_dir, mesh, envmaps, cameras, cfg.spp_render, cfg.max_depth)
        seconds["export"] = time.perf_counter() - t0
    return RelightResult(mesh, images, transfer, fit, xml, seconds)


def save_relit(
    out_dir: str | os.PathLike, images: dict[str, list[np.ndarray]], cameras: Sequence[Camera]
) -> list[Path]:
    """Write ``OUT/<envmap>/<view>.exr`` (linear HDR) and ``.png`` (sRGB-encoded, 8-bit).

    Returns:
        the written PNG paths.
    """
    from .. import backend
    from ..io.images import linear_to_srgb, write_image

    mi = backend.ensure()
    written = []
    for env_name, imgs in images.items():
        folder = Path(out_dir) / env_name
        folder.mkdir(parents=True, exist_ok=True)
        for i, (img, cam) in enumerate(zip(imgs, cameras)):
            stem = cam.name or f"view_{i:03d}"
            tmp = folder / f".{stem}.tmp.exr"
            mi.Bitmap(np.ascontiguousarray(img, dtype=np.float32)).write(str(tmp))
            os.replace(tmp, folder / f"{stem}.exr")
            write_image(folder / f"{stem}.png", linear_to_srgb(img))  # display encoding
            written.append(folder / f"{stem}.png")
    return written
