"""Ray-traced rendering of 3D Gaussians with Mitsuba's ``ellipsoids`` shape (layer 6).

The Gaussians are handed to Mitsuba as a standard 3DGS PLY (our writer, a temporary file):
Mitsuba's own loader applies the activations, and passing tensors instead makes nanobind
print a warning per tensor. Rendering uses ``volprim_depth``, a small subclass of Mitsuba's
``volprim_rf_basic`` that composites exactly like it (front-to-back over the shells the ray
enters, each Gaussian evaluated at its peak along the ray) and also returns the opacity and
the expected and median depth as camera-space z.

Colours are not converted by default: SH colours of a 3DGS model (and of Gaussians bound to
a vertex-coloured mesh) are in the colour space of the images they were fit to, which is how
this project stores images. ``srgb=True`` applies Mitsuba's sRGB -> linear conversion.
"""

from __future__ import annotations

import logging
import os
import tempfile
from collections.abc import Sequence

import numpy as np

from .. import backend
from ..io.camera import Camera
from ..io.gaussian_ply import Gaussians, load_gaussians, save_gaussians
from .sensors import sensor_dict, sensor_to_world

log = logging.getLogger(__name__)

CHANNELS = ("rgb", "depth", "median_depth", "alpha")
_AOVS = ["z_sum", "z_median", "median_hit", "alpha"]


@backend.plugin("integrator", "volprim_depth")
def _volprim_depth_class():
    import drjit as dr
    import mitsuba as mi
    from mitsuba.ad.integrators.volprim_rf_basic import (
        BasicVolumetricPrimitiveRadianceFieldIntegrator as Base,
    )

    class VolprimDepthIntegrator(Base):
        r"""
        .. _integrator-volprim_depth:

        Volumetric primitives with depth and opacity (:monosp:`volprim_depth`)
        -----------------------------------------------------------------------

        .. pluginparameters::

         * - max_depth
           - |int|
           - Most primitives composited along one ray (-1 = no limit). (Default: 256)
         * - min_transmittance
           - |float|
           - A ray stops once its transmittance drops below this value. (Default: 0.01)
         * - srgb_primitives
           - |bool|
           - Convert the SH colour from sRGB to linear. (Default: False)
         * - spawn_offset
           - |float|
           - After a shell entry the ray continues from ``offset·(1 + max|p|)`` past it.
             (Default: 1e-6; Mitsuba's integrator uses a fixed 1e-4, which skips the
             entries of thin overlapping shells.)

        Primal-only renderer for ``ellipsoids`` shapes with the transmittance and SH
        emission model of :monosp:`volprim_rf_basic`. Besides the colour it writes four
        AOVs: ``z_sum`` (opacity-weighted sum of the camera-space z of the primitives'
        peaks), ``z_median`` and ``median_hit`` (z where the transmittance crosses 0.5, and
        1 where it does) and ``alpha`` (1 − final transmittance). Expected depth is
        ``z_sum / alpha`` and median depth ``z_median / median_hit`` after pixel filtering.
        Call its ``render`` directly (it needs the sensor to measure camera-space z).

        .. tabs::

            .. code-tab:: python

                'integrator': {'type': 'volprim_depth', 'min_transmittance': 0.001}
        """

        def __init__(self, props):
            if "max_depth" not in props:
                props["max_depth"] = 256
            if "srgb_primitives" not in props:
                props["srgb_primitives"] = False
            super().__init__(props)
            self.min_transmittance = float(props.get("min_transmittance", 0.01))
            if not 0.0 <= self.min_transmittance < 1.0:
                raise ValueError(
                    f"volprim_depth: 'min_transmittance' must lie in [0, 1), "
                    f"got {self.min_transmittance}"
                )
            self.spawn_offset = float(props.get("spawn_offset", 1e-6))
            self.cam_o = mi.Point3f(0.0)
            self.cam_f = mi.Vector3f(0.0, 0.0, 1.0)

        def aov_names(self):
            return list(_AOVS)

        def render(self, scene, sensor=0, seed=0, spp=0, develop=True, evaluate=True):
            if isinstance(sensor, int):
                sensor = scene.sensors()[sensor]
            to_world = sensor.world_transform()
            # JIT values (not Python scalars), so a new camera does not change the kernel
            self.cam_o = to_world @ mi.Point3f(0.0)
            self.cam_f = dr.normalize(to_world @ mi.Vector3f(0.0, 0.0, 1.0))
            return super().render(scene, sensor, seed, spp, develop, evaluate)

        def _peak(self, si, ray, active):
            """(transmittance, ray parameter of the Gaussian's peak) at a shell hit."""

            def gather(shape, prim_index, active):
                if shape is not None and shape.is_ellipsoids():
                    q = dr.zeros(mi.SurfaceInteraction3f)
                    q.prim_index = prim_index
                    data = shape.eval_attribute_x("ellipsoid", q, active)
                    center = mi.Point3f(data[0], data[1], data[2])
                    scale = mi.Vector3f(data[3], data[4], data[5])
                    quat = mi.Quaternion4f(data[6], data[7], data[8], data[9])
                    return center, scale, dr.quat_to_matrix(mi.Matrix3f, quat)
                return mi.Point3f(0), mi.Vector3f(1), mi.Matrix3f(0)

            center, scale, rot = dr.dispatch(si.shape, gather, si.prim_index, active)
            opacity = si.shape.eval_attribute_1("opacities", si, active)
            o = (rot.T @ (ray.o - center)) / scale
            d = (rot.T @ ray.d) / scale
            t_peak = -dr.dot(o, d) / dr.dot(d, d)
            m = o + t_peak * d  # Mahalanobis offset of the peak
            density = dr.exp(-0.5 * dr.squared_norm(m))
            return 1.0 - dr.minimum(opacity * density, 0.9999), t_peak

        def sample(self, mode, scene, sampler, ray, δL, state_in, active, **kwargs):
            if mode != dr.ADMode.Primal:
                raise NotImplementedError("volprim_depth renders primal images only")
            cam_o, cam_f = self.cam_o, self.cam_f
            min_t, max_depth = self.min_transmittance, self.max_depth
            spawn = self.spawn_offset

            def cond(ray, active, depth, last, L, T, z_sum, z_med, med_hit):
                return active

            def body(ray, active, depth, last, L, T, z_sum, z_med, med_hit):
                si = scene.ray_intersect(
                    ray, coherent=(depth == 0), ray_flags=mi.RayFlags.All, active=active
                )
                active &= si.is_valid() & si.shape.is_ellipsoids()
                # a shell re-entered right after itself (rounding) is composited once
                active_hit = active & (si.prim_index != last)
                last[active] = si.prim_index
                emission = self.eval_sh_emission(si, ray, active_hit)
                transmission, t_peak = self._peak(si, ray, active_hit)
                w = T * (1.0 - transmission)
                Le = w * emission
                Le[~dr.isfinite(Le)] = 0.0
                z = dr.dot(ray(t_peak) - cam_o, cam_f)
                L[active_hit] = L + Le
                z_sum[active_hit] = z_sum + w * z
                t_next = T * transmission
                crossed = active_hit & (T >= 0.5) & (t_next < 0.5)
                z_med[crossed] = z
                med_hit[crossed] = 1.0
                T[active_hit] = t_next
                # continue just past the shell entry: Mitsuba's fixed 1e-4 would skip the
                # entries of thin, overlapping shells (2DGS-like surfels) closer than that
                ray.o[active] = si.p + ray.d * (spawn * (1.0 + dr.max(dr.abs(si.p))))
                depth[active] += 1
                active &= (T > min_t) & (depth < max_depth)
                return ray, active, depth, last, L, T, z_sum, z_med, med_hit

            state = (
                mi.Ray3f(dr.detach(ray)), mi.Bool(active), mi.UInt32(0), mi.UInt32(0xFFFFFFFF),
                mi.Spectrum(0.0), mi.Float(1.0), mi.Float(0.0), mi.Float(0.0), mi.Float(0.0),
            )  # fmt: skip
            _, _, _, _, L, T, z_sum, z_med, med_hit = dr.while_loop(
                state, cond, body, labels=("ray", "active", "depth", "last", "L", "T",
                                            "z_sum", "z_med", "med_hit"), label="volprim_depth"
            )  # fmt: skip
            if self.srgb_primitives:
                L = mi.math.srgb_to_linear(L)
            return L, mi.Bool(True), [z_sum, z_med, med_hit, 1.0 - T], L

        def to_string(self):
            return f"VolprimDepthIntegrator[min_transmittance={self.min_transmittance}]"

    return VolprimDepthIntegrator


class GaussianRenderer:
    """A Mitsuba scene holding one Gaussian set, rendered from any number of cameras.

    Args:
        gaussians: the Gaussians, or the path of a 3DGS/2DGS PLY file.
        srgb: convert SH colours from sRGB to linear (default False, see module doc).
        extent: shell radius in standard deviations (Mitsuba's default 3).
        min_transmittance: rays stop below this transmittance.
        max_primitives: most Gaussians composited along one ray.
        variant: Mitsuba variant (default: ``backend.ensure``'s choice).
    """

    def __init__(
        self,
        gaussians: Gaussians | str | os.PathLike,
        srgb: bool = False,
        extent: float = 3.0,
        min_transmittance: float = 0.01,
        max_primitives: int = 256,
        variant: str | None = None,
    ) -> None:
        g = gaussians if isinstance(gaussians, Gaussians) else load_gaussians(gaussians)
        self.mi = backend.ensure(variant)
        backend.track(self)
        self.count = g.N
        self._sensors: dict[tuple, object] = {}
        integrator = {
            "type": "volprim_depth",
            "srgb_primitives": bool(srgb),
            "min_transmittance": float(min_transmittance),
            "max_depth": int(max_primitives),
        }
        scene = {"type": "scene", "integrator": integrator}
        with tempfile.TemporaryDirectory(prefix="mitremesh_gs_") as tmp:
            if g.N:
                path = os.path.join(tmp, "gaussians.ply")
                # Mitsuba's loader wants rot_3 last and clamps scales at 1e-6
                save_gaussians(path, Gaussians(g.means, g.scales, g.quats, g.opacities, g.sh))
                scene["gaussians"] = {
                    "type": "ellipsoids",
                    "filename": path,
                    "extent": float(extent),
                }
            self.scene = self.mi.load_dict(scene)

    def _sensor(self, cam: Camera, spp: int):
        mi = self.mi
        key = (cam.width, cam.height, int(spp))
        sensor = self._sensors.get(key)
        desc = sensor_dict(cam, spp=spp)
        if sensor is None:
            sensor = self._sensors[key] = mi.load_dict(desc)
            return sensor
        # reuse the sensor (and its compiled kernels): update the camera in place
        params = mi.traverse(sensor)
        params["to_world"] = mi.AffineTransform4f(sensor_to_world(cam).tolist())
        params["x_fov"] = desc["fov"]
        params["principal_point_offset_x"] = desc["principal_point_offset_x"]
        params["principal_point_offset_y"] = desc["principal_point_offset_y"]
        params["near_clip"] = desc["near_clip"]
        params["far_clip"] = desc["far_clip"]
        params.update()
        return sensor

    def render(
        self,
        camera: Camera,
        spp: int = 4,
        channels: Sequence[str] = ("rgb", "depth", "alpha"),
        seed: int = 0,
    ) -> dict[str, np.ndarray]:
        """Render one view.

        Returns:
            channel -> array: ``rgb`` (H, W, 3) float32 premultiplied over black,
            ``depth`` (H, W) expected camera-space z of the visible Gaussians (0 where
            alpha < 1e-4), ``median_depth`` (H, W) z where the transmittance reaches 0.5
            (0 where it never does), ``alpha`` (H, W) opacity in [0, 1].
        """
        bad = [c for c in channels if c not in CHANNELS]
        if bad:
            raise ValueError(f"unknown channel(s) {bad}; available: {list(CHANNELS)}")
        h, w = camera.height, camera.width
        if self.count == 0:
            empty = {"rgb": np.zeros((h, w, 3), np.float32)}
            return {c: empty.get(c, np.zeros((h, w), np.float32)) for c in channels}
        sensor = self._sensor(camera, spp)
        img = np.array(
            self.scene.integrator().render(self.scene, sensor, seed=seed, spp=spp)
        )  # sync
        rgb, z_sum, z_med, med_hit, alpha = (
            img[..., :3], img[..., 3], img[..., 4], img[..., 5], img[..., 6]
        )  # fmt: skip
        out = {
            "rgb": rgb.astype(np.float32),
            "alpha": np.clip(alpha, 0.0, 1.0).astype(np.float32),
            "depth": np.where(alpha > 1e-4, z_sum / np.maximum(alpha, 1e-4), 0).astype(np.float32),
            "median_depth": np.where(med_hit > 1e-6, z_med / np.maximum(med_hit, 1e-6), 0).astype(
                np.float32
            ),
        }
        return {c: out[c] for c in channels}


def render_gaussians(
    g: Gaussians | str | os.PathLike,
    camera: Camera | Sequence[Camera],
    spp: int = 4,
    channels: Sequence[str] = ("rgb", "depth", "alpha"),
    seed: int = 0,
    **kwargs,
) -> dict[str, np.ndarray] | list[dict[str, np.ndarray]]:
    """Render Gaussians with Mitsuba's ``ellipsoids`` shape from one camera or a list.

    Builds a :class:`GaussianRenderer` (BVH build included); keep one yourself to render the
    same set many times. ``kwargs`` go to :class:`GaussianRenderer`.

    Returns:
        For one camera the channel dict of :meth:`GaussianRenderer.render`; for a list of
        cameras a list of such dicts.
    """
    renderer = GaussianRenderer(g, **kwargs)
    if isinstance(camera, Camera):
        return renderer.render(camera, spp=spp, channels=channels, seed=seed)
    return [renderer.render(c, spp=spp, channels=channels, seed=seed) for c in camera]
