"""``MeshRenderer``: numpy in, numpy out differentiable rendering of vertex-coloured meshes.

    r = MeshRenderer(cameras, RenderConfig())
    r.set_mesh(positions, faces, colors)          # (V,3), (F,3), (V,3); any size, in place
    out = r.render(0)                             # {"rgb","depth","normal","alpha"}
    r.backward(0, {"rgb": dL_drgb})               # image-space gradients of that render
    dV, dC = r.gradients()                        # (V,3), (V,3)

Several views can be rendered and differentiated per ``set_mesh`` (one BVH build). The
images are pixel averages over the samples: ``rgb`` = alpha*colour + (1-alpha)*background,
and ``depth``/``normal`` are premultiplied by coverage (0 where nothing is hit).
"""

from __future__ import annotations

import logging

import numpy as np

from .. import backend
from ..config import RenderConfig
from ..io.camera import Camera
from . import integrator as _integrator
from .scene import MeshScene, to_drjit
from .sensors import sensor_dict

log = logging.getLogger(__name__)

#: channel name -> indices into integrator.CHANNELS
CHANNEL_SLICES = {"rgb": [0, 1, 2], "alpha": [3], "depth": [4], "normal": [5, 6, 7]}
ALL_CHANNELS = ("rgb", "depth", "normal", "alpha")
#: Renders whose ray intersections are kept for the backward pass (most recent views).
MAX_CACHED_VIEWS = 8
# OpenCV camera axes from Mitsuba's sensor frame (x left, y up, z forward).
_MI_TO_CV = np.array([-1.0, -1.0, 1.0])


class MeshRenderer:
    """Differentiable renderer of one vertex-coloured mesh seen by a fixed camera list.

    Args:
        cameras: the views (index = ``view`` argument of the methods).
        cfg: RenderConfig (spp, spp_silhouette, silhouette_sampling, background,
            capacity_growth, variant, normal_space).
    """

    def __init__(self, cameras: list[Camera], cfg: RenderConfig | None = None):
        cfg = cfg or RenderConfig()
        if not cameras:
            raise ValueError("MeshRenderer: expected at least one camera")
        for i, c in enumerate(cameras):
            if not isinstance(c, Camera):
                raise ValueError(f"MeshRenderer: cameras[{i}] is {type(c).__name__}, not Camera")
        if cfg.spp < 1 or cfg.spp_silhouette < 0:
            raise ValueError("RenderConfig: spp must be >= 1 and spp_silhouette >= 0")
        if cfg.normal_space not in ("world", "camera"):
            raise ValueError("RenderConfig.normal_space: expected 'world' or 'camera'")
        if cfg.silhouette_sampling not in _integrator.SILHOUETTE_SAMPLING:
            raise ValueError(
                f"RenderConfig.silhouette_sampling: expected one of "
                f"{_integrator.SILHOUETTE_SAMPLING}, got {cfg.silhouette_sampling!r}"
            )
        self.cfg = cfg
        self.cameras = list(cameras)
        self.mi = mi = backend.ensure(cfg.variant)
        self._scene = MeshScene(cfg.capacity_growth, cfg.variant)
        self._sensors = [mi.load_dict(sensor_dict(c, spp=cfg.spp)) for c in self.cameras]
        self.integrator = mi.load_dict(
            {
                "type": "vcolor_projective",
                "background": [float(b) for b in cfg.background],
                "normal_space": cfg.normal_space,
                "silhouette_sampling": cfg.silhouette_sampling,
            }
        )
        if not isinstance(self.integrator, _integrator.integrator_class()):
            raise backend.BackendError("vcolor_projective did not load as our integrator")
        self._last: dict[int, tuple] = {}  # view -> (seed, spp, intersections or None)

    # ------------------------------------------------------------------ mesh state
    @property
    def scene(self) -> MeshScene:
        return self._scene

    def sensor(self, view: int):
        """The ``mi.Sensor`` of ``view`` (box filter, sample_border, cfg.spp)."""
        return self._sensors[self._view_index(view)]

    @property
    def n_vertices(self) -> int:
        return self._scene.n_vertices

    def set_mesh(
        self,
        positions: np.ndarray,
        faces: np.ndarray,
        colors: np.ndarray | None = None,
        *,
        requires_grad: bool = True,
        table=None,
    ) -> None:
        """Replace the mesh in place (sizes may change; rebuilds the BVH once).

        Args:
            positions: (V, 3); faces: (F, 3) int; colors: (V, 3) in [0, 1] (None = grey).
            requires_grad: False for primal-only use (pseudo-GT renders, visibility).
            table: the :func:`~mitremesh.geometry.edge_table` of ``faces``, when the
                caller has it (saves a second build after a topology change).
        """
        self._scene.update(positions, faces, colors, requires_grad=requires_grad, table=table)
        self._last.clear()

    def set_background(self, rgb) -> None:
        """Composite renders onto the colour ``rgb`` (3 floats) from now on.

        Each distinct colour compiles its kernels once (it is a constant in them).
        """
        self.integrator.background = _integrator.as_rgb(rgb, "background")

    @property
    def background(self) -> tuple[float, float, float]:
        """The colour renders are composited onto (RenderConfig.background at first)."""
        return tuple(self.integrator.background)

    def set_colors(self, colors: np.ndarray) -> None:
        """Replace only the colours (no BVH rebuild)."""
        self._scene.update_colors(colors)

    def _view_index(self, view: int) -> int:
        if not 0 <= int(view) < len(self.cameras):
            raise ValueError(f"view {view} out of range [0, {len(self.cameras)})")
        return int(view)

    def _view(self, view: int) -> int:
        self._view_index(view)
        if self._scene.scene is None:
            raise RuntimeError("MeshRenderer: call set_mesh() before rendering")
        return int(view)

    # ------------------------------------------------------------------ rendering
    def render(
        self,
        view: int,
        channels: tuple[str, ...] = ALL_CHANNELS,
        spp: int | None = None,
        seed: int = 0,
    ) -> dict[str, np.ndarray]:
        """Render one view.

        Returns:
            {"rgb": (H,W,3), "depth": (H,W), "normal": (H,W,3), "alpha": (H,W)} float32,
            restricted to ``channels``. Depth is camera-space z; normals are world-space
            (or OpenCV camera axes with ``normal_space="camera"``).
        """
        import drjit as dr

        v = self._view(view)
        for c in channels:
            if c not in CHANNEL_SLICES:
                raise ValueError(f"unknown channel {c!r}; expected some of {ALL_CHANNELS}")
        spp = int(spp or self.cfg.spp)
        cam = self.cameras[v]
        imgs, hits = self.integrator.render_channels(
            self._scene.scene, self._sensors[v], seed=int(seed), spp=spp, lagging=self._scene.lag
        )
        wanted = sorted({i for c in channels for i in CHANNEL_SLICES[c]})
        keep = self._scene.requires_grad
        if keep:  # the backward pass of this view reuses the intersections
            dr.eval([imgs[i] for i in wanted], hits)  # sync
        else:
            dr.eval([imgs[i] for i in wanted])  # sync
        flat = {i: imgs[i].numpy() for i in wanted}
        out = {}
        for c in channels:
            arr = np.stack([flat[i] for i in CHANNEL_SLICES[c]], axis=-1)
            arr = arr.reshape(cam.height, cam.width, -1)
            if c == "normal" and self.integrator.normal_space == "camera":
                arr = arr * _MI_TO_CV.astype(np.float32)
            out[c] = arr[..., 0] if arr.shape[-1] == 1 else arr
        self._last.pop(v, None)
        self._last[v] = (int(seed), spp, hits if keep else None)
        while len(self._last) > MAX_CACHED_VIEWS:
            self._last.pop(next(iter(self._last)))
        return out

    def backward(self, view: int, grads: dict[str, np.ndarray], seed: int = 0) -> None:
        """Accumulate dL/dpositions and dL/dcolors for image gradients of one view.

        Args:
            view: the view of the last ``render`` whose samples are replayed (its seed
                and spp), so the gradient belongs to exactly that image.
            grads: {channel: dL/dimage} with the shapes ``render`` returns.
            seed: extra seed of the silhouette samples (decorrelates repeated calls).
        """
        import drjit as dr

        mi = self.mi
        v = self._view(view)
        if not self._scene.requires_grad:
            raise RuntimeError("MeshRenderer.backward(): set_mesh(..., requires_grad=False)")
        cam = self.cameras[v]
        h, w = cam.height, cam.width
        rseed, spp, hits = self._last.get(v, (0, self.cfg.spp, None))
        per_channel: list = [None] * _integrator.NUM_CHANNELS
        for name, g in grads.items():
            if name not in CHANNEL_SLICES:
                raise ValueError(f"unknown channel {name!r}; expected some of {ALL_CHANNELS}")
            idx = CHANNEL_SLICES[name]
            g = np.asarray(g, dtype=np.float32)
            want = (h, w) if len(idx) == 1 else (h, w, len(idx))
            if g.shape != want:
                raise ValueError(f"grads[{name!r}]: expected shape {want}, got {g.shape}")
            g = g.reshape(h, w, len(idx))
            if name == "normal" and self.integrator.normal_space == "camera":
                g = g * _MI_TO_CV.astype(np.float32)
            for k, i in enumerate(idx):
                per_channel[i] = to_drjit(mi.Float, g[..., k], np.float32)
        sil_seed = (rseed * 1_000_003 + int(seed)) & 0xFFFFFFFF
        self.integrator.backward_channels(
            self._scene.scene,
            self._sensors[v],
            per_channel,
            seed=rseed,
            spp=spp,
            spp_sil=self.cfg.spp_silhouette,
            sil_seed=sil_seed,
            px_per_rad=cam.fx,
            hits=hits,
            edges=self._scene.edge_source(),
            lagging=self._scene.lag,
        )
        dr.eval([dr.grad(v) for v in self._scene.grad_vars()])  # sync

    def gradients(self, reset: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(V, 3) dL/dpositions and (V, 3) dL/dcolors accumulated since the last reset."""
        return self._scene.gradients(reset=reset)

    # ------------------------------------------------------------------ visibility
    def triangle_ids(self, view: int) -> tuple[np.ndarray, np.ndarray]:
        """Per-pixel face index ((H,W) int64, -1 = background) and barycentrics (H,W,2)
        (weights of the face's 2nd and 3rd vertex) of the ray through each pixel centre."""
        from .visibility import triangle_ids

        self._check_bvh("triangle_ids")
        v = self._view(view)
        return triangle_ids(self._scene.scene, self._sensors[v], self.cameras[v])

    def visibility(self, view: int) -> np.ndarray:
        """(V,) bool: vertex in the image, in front of the camera and not occluded."""
        from .visibility import vertex_visibility

        self._check_bvh("visibility")
        v = self._view(view)
        return vertex_visibility(self._scene, self.cameras[v])

    def _check_bvh(self, what: str) -> None:
        """Ray casts of our own need the BVH of the current positions."""
        if self._scene.bvh_offset > 0:
            raise RuntimeError(
                f"MeshRenderer.{what}(): the BVH lags the mesh (MeshScene.bvh_slack); "
                "set_mesh(..., requires_grad=False) first"
            )
