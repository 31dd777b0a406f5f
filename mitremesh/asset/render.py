"""Rendering a textured mesh with the project's integrator, and texture gradients.

The mesh is a Mitsuba mesh with ``vertex_texcoords`` and a ``diffuse`` BSDF whose
reflectance is a ``bitmap`` texture (``raw``: the texels are used as stored, in the photos'
colour space, like vertex colours; bilinear lookups; clamped at the border). The
``vcolor_projective`` integrator returns a BSDF's diffuse reflectance at the first hit, so
the textured mesh renders exactly as a vertex-coloured one does: unlit, box-filtered,
``rgb`` = alpha·colour + (1 - alpha)·background. Positions stay fixed, so the gradients
are the interior terms only (no silhouette pass) and reach only the texels.

UVs are handed to Mitsuba as ``(u, 1 - v)``: its bitmap lookup has row 0 at ``v = 0``,
while :class:`~mitremesh.io.textured.TexturedMesh` uses the OBJ convention (measured on a
quad: texture row 0 appears at the bottom of the image for Mitsuba's ``v = 0`` edge).
"""

from __future__ import annotations

import numpy as np

from .. import backend
from ..backend import keys
from ..io.camera import Camera
from ..io.textured import TexturedMesh
from ..render import integrator as _integrator
from ..render.sensors import load_sensor

SHAPE_ID = "mesh"
TEXTURE_KEY = f"{SHAPE_ID}.bsdf.reflectance.data"


def _mitsuba_mesh(mi, asset: TexturedMesh):
    mesh = mi.Mesh(SHAPE_ID, asset.V, asset.F, has_vertex_normals=False, has_vertex_texcoords=True)
    params = mi.traverse(mesh)
    uv = np.column_stack([asset.uv[:, 0], 1.0 - asset.uv[:, 1]])
    params[keys.VERTEX_POSITIONS] = mi.Float(asset.positions.astype(np.float32).ravel())
    params[keys.FACES] = mi.UInt32(asset.faces.astype(np.uint32).ravel())
    params[keys.VERTEX_TEXCOORDS] = mi.Float(uv.astype(np.float32).ravel())
    params.update()
    return mesh


class TexturedRenderer:
    """Render one textured mesh from a fixed camera list; differentiate w.r.t. the texels.

    Args:
        cameras: the views (index = ``view`` argument of the methods).
        asset: the mesh, its UVs and the initial texture.
        spp: default samples per pixel.
        variant: Mitsuba variant (None = the project default).
    """

    def __init__(
        self, cameras: list[Camera], asset: TexturedMesh, spp: int = 4, variant: str | None = None
    ):
        if not cameras:
            raise ValueError("TexturedRenderer: expected at least one camera")
        self.mi = mi = backend.ensure(variant)
        self.cameras = list(cameras)
        self.spp = int(spp)
        mesh = _mitsuba_mesh(mi, asset)
        bitmap = {
            "type": "bitmap",
            "data": mi.TensorXf(np.clip(asset.texture, 0.0, 1.0)),
            "raw": True,
            "filter_type": "bilinear",
            "wrap_mode": "clamp",
        }
        mesh.set_bsdf(mi.load_dict({"type": "diffuse", "reflectance": bitmap}))
        self.scene = mi.load_dict({"type": "scene", SHAPE_ID: mesh})
        self.params = mi.traverse(self.scene)
        self.params.keep([TEXTURE_KEY])
        self.integrator = mi.load_dict({"type": "vcolor_projective"})
        self._sensors = [load_sensor(c, spp=self.spp) for c in self.cameras]
        self._hits: dict[int, tuple] = {}  # view -> (seed, spp, intersections)

    def set_background(self, rgb) -> None:
        """Composite renders onto the colour ``rgb`` (3 floats) from now on."""
        self.integrator.background = _integrator.as_rgb(rgb, "background")

    @property
    def texture(self) -> np.ndarray:
        """(H, W, 3) float32 current texels (row 0 on top)."""
        return np.array(self.params[TEXTURE_KEY].numpy(), dtype=np.float32)

    def set_texture(self, texture: np.ndarray) -> None:
        """Replace the texels ((H, W, 3) float in [0, 1]; the size may change)."""
        self.params[TEXTURE_KEY] = self.mi.TensorXf(np.clip(texture, 0.0, 1.0).astype(np.float32))
        self.params.update()

    def _check(self, view: int) -> int:
        if not 0 <= int(view) < len(self.cameras):
            raise ValueError(f"view {view} out of range [0, {len(self.cameras)})")
        return int(view)

    def render(self, view: int, spp: int | None = None, seed: int = 0) -> dict[str, np.ndarray]:
        """``{"rgb": (H, W, 3), "alpha": (H, W)}`` float32 of one view."""
        import drjit as dr

        v = self._check(view)
        spp = int(spp or self.spp)
        imgs, hits = self.integrator.render_channels(
            self.scene, self._sensors[v], seed=int(seed), spp=spp
        )
        dr.eval(imgs[:4], hits)  # sync
        self._hits = {v: (int(seed), spp, hits)}
        cam = self.cameras[v]
        rgb = np.stack([imgs[i].numpy() for i in range(3)], axis=-1)
        return {
            "rgb": rgb.reshape(cam.height, cam.width, 3),
            "alpha": imgs[3].numpy().reshape(cam.height, cam.width),
        }

    def backward(self, view: int, grad_rgb: np.ndarray) -> None:
        """Accumulate dL/dtexels for the image gradient ``grad_rgb`` (H, W, 3) of the last
        ``render`` of ``view`` (same samples)."""

        mi = self.mi
        v = self._check(view)
        seed, spp, hits = self._hits.get(v, (0, self.spp, None))
        cam = self.cameras[v]
        g = np.asarray(grad_rgb, dtype=np.float32)
        if g.shape != (cam.height, cam.width, 3):
            raise ValueError(f"grad_rgb: expected {(cam.height, cam.width, 3)}, got {g.shape}")
        grads = [None] * _integrator.NUM_CHANNELS
        for c in range(3):
            grads[c] = mi.Float(np.ascontiguousarray(g[..., c]).ravel())
        self.integrator.backward_channels(
            self.scene, self._sensors[v], grads, seed=seed, spp=spp, spp_sil=0, hits=hits
        )
