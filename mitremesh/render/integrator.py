"""The ``vcolor_projective`` integrator: unlit vertex colours, depth, normal and coverage of
the first hit, with projective-sampling (silhouette) derivatives.

The class is built lazily per Mitsuba variant by :func:`integrator_class`, which
``backend.ensure()`` calls through the ``@backend.plugin`` registration; importing this
module does not import mitsuba. Every pass works on the same eight channels
(:data:`CHANNELS`): RGB, alpha, depth, normal.
"""

from __future__ import annotations

from .. import backend
from . import silhouette

#: Channel layout of every internal pass (each channel is a flat (H*W,) array).
CHANNELS = ("r", "g", "b", "alpha", "depth", "nx", "ny", "nz")
NUM_CHANNELS = len(CHANNELS)
AOV_NAMES = {"depth": ["depth.T"], "normal": ["normal.X", "normal.Y", "normal.Z"]}
AOV_CHANNELS = {"depth": [4], "normal": [5, 6, 7]}
#: Values of the ``silhouette_sampling`` property (see ``silhouette``).
SILHOUETTE_SAMPLING = ("stratified", "independent")

# Seed offset of the silhouette pass so that it decorrelates from the interior pass.
_SILHOUETTE_SEED = 0x6A09E667
_CLASSES: dict[str, type] = {}
#: How far outside its face's current triangle (in barycentrics) the hit of a lagging BVH
#: may move and still follow the face (see ``_follow_faces``).
LAG_BARYCENTRIC_TOL = 0.5
#: Faces a hit of a lagging BVH may walk across to reach the one the ray hits now.
LAG_WALK_STEPS = 2


@backend.plugin("integrator", "vcolor_projective")
def integrator_class() -> type:
    """The ``VColorProjectiveIntegrator`` class of the active variant (built once)."""
    import mitsuba as mi

    variant = mi.variant()
    if variant not in _CLASSES:
        _CLASSES[variant] = _define_class()
    return _CLASSES[variant]


def as_rgb(value, name: str) -> tuple[float, float, float]:
    """A float or 3-vector property as three floats."""
    try:
        if isinstance(value, (int, float)):
            return (float(value),) * 3
        vals = [float(v) for v in value]
    except (TypeError, ValueError):
        vals = []
    if len(vals) != 3:
        raise ValueError(f"vcolor_projective: property {name!r} must be a float or an RGB triple")
    return tuple(vals)  # type: ignore[return-value]


def _define_class() -> type:  # noqa: C901 - one class body
    import drjit as dr
    import mitsuba as mi

    if not mi.is_rgb:
        raise backend.BackendError(
            f"vcolor_projective supports RGB variants only, not {mi.variant()!r}"
        )

    PSIntegrator = mi.ad.integrators.common.PSIntegrator  # noqa: N806
    # Rays need the barycentrics (attribute lookup) and the shading frame (normal).
    flags = mi.RayFlags.Minimal | mi.RayFlags.UV | mi.RayFlags.ShadingFrame

    def _plane_hit(mesh, face, ray, active):
        """(u, v, t) of ``ray`` against the current plane of ``face`` (Möller–Trumbore;
        u, v the barycentrics of the face's 2nd and 3rd vertex, as Mitsuba's prim_uv)."""
        fi = mesh.face_indices(face, active)
        p0, p1, p2 = (mesh.vertex_position(fi[k], active) for k in range(3))
        e1, e2 = p1 - p0, p2 - p0
        pv = dr.cross(ray.d, e2)
        inv = dr.rcp(dr.dot(e1, pv))
        tv = ray.o - p0
        qv = dr.cross(tv, e1)
        return dr.dot(tv, pv) * inv, dr.dot(ray.d, qv) * inv, dr.dot(e2, qv) * inv

    def _outside(u, v):
        """How far (u, v) lies outside its triangle (the most negative barycentric, >= 0)
        and the half-edge (0, 1, 2: corner i to i + 1) it lies beyond."""
        b0 = 1.0 - u - v
        side = dr.select(b0 < u, mi.UInt32(1), mi.UInt32(2))  # b0 < 0: beyond 1 -> 2
        low = dr.minimum(b0, u)
        side = dr.select(v < low, mi.UInt32(0), side)  # v < 0: beyond 0 -> 1
        return dr.maximum(-dr.minimum(low, v), 0.0), side

    def _follow_faces(lagging, ray, hits, walk: bool = True):
        """Move the hits of a lagging BVH onto the mesh's current triangles, in place;
        returns the mask of the hits that followed.

        ``lagging``: (mesh, offset, across) while the BVH lags the positions by up to
        ``offset`` (``MeshScene.update``; ``across``: the face across each half-edge).
        The BVH finds the face each ray hit where the triangles were at its build. The ray
        is intersected with that face's current plane (Möller–Trumbore, which Mitsuba also
        does for the derivatives); a point outside the face moves on to the face across
        the edge it lies beyond, when the ray's point on that face's plane lies nearer to
        it (at most ``LAG_WALK_STEPS`` faces). A hit still more than
        ``LAG_BARYCENTRIC_TOL`` (in barycentrics) outside its face, where the mesh has
        moved across a ray that grazes it, stays where the BVH put it, on the current
        vertices, and loses its derivatives. ``walk=False``: the hits have followed
        already (a render's, replayed by its backward pass); only the mask is made.
        """
        mesh, _, across = lagging
        with dr.suspend_grad():
            hit = hits.is_valid()
            u, v, t = _plane_hit(mesh, hits.prim_index, ray, hit)
            face = hits.prim_index
            out, side = _outside(u, v)
            for _ in range(LAG_WALK_STEPS if walk else 0):  # across the edges crossed
                go = hit & (out > 0)
                face2 = dr.gather(mi.UInt32, across, face * 3 + side, go)
                go &= face2 != face
                u2, v2, t2 = _plane_hit(mesh, face2, ray, go)
                out2, side2 = _outside(u2, v2)
                go &= (out2 < out) & (t2 > 0)
                face = dr.select(go, face2, face)
                u, v, t = dr.select(go, u2, u), dr.select(go, v2, v), dr.select(go, t2, t)
                out, side = dr.select(go, out2, out), dr.select(go, side2, side)
            on = hit & (out <= LAG_BARYCENTRIC_TOL) & (t > 0) & dr.isfinite(t)
            hits.prim_index = dr.select(on, face, hits.prim_index)
            hits.prim_uv = dr.select(on, mi.Point2f(u, v), hits.prim_uv)
            hits.t = dr.select(on, t, hits.t)
            return on

    class VColorProjectiveIntegrator(PSIntegrator):
        r"""
        .. _integrator-vcolor_projective:

        Vertex-colour projective integrator (:monosp:`vcolor_projective`)
        -----------------------------------------------------------------

        .. pluginparameters::

         * - sppc
           - |int|
           - Samples per pixel of the interior pass (colours, depth, normals and their
             continuous derivatives). A non-zero ``spp`` argument of ``render()`` takes
             precedence. (Default: the sampler's sample count)
         * - sppp
           - |int|
           - Samples per pixel of the primary silhouette pass that produces the
             visibility derivatives with respect to vertex positions; 0 disables it
             (interior derivatives only). (Default: same as the interior pass)
         * - silhouette_sampling
           - |string|
           - ``stratified``: the silhouette samples are spread evenly along the
             concatenated silhouette (one jittered sample per equal share of its
             subtended angle; much lower variance); ``independent``: independent draws.
             (Default: "stratified")
         * - background
           - |float| or |rgb|
           - Colour returned where the camera ray hits nothing. (Default: 0)
         * - aovs
           - |string|
           - Comma-separated extra film channels returned by ``render()`` after the
             colour (and alpha, when the film has one): ``depth`` (camera-space z,
             0 where nothing is hit) and/or ``normal`` (3 channels). (Default: "")
         * - normal_space
           - |string|
           - ``world`` or ``camera`` (the sensor's local frame: x left, y up, z
             forward). (Default: "world")

        The first surface hit by each camera ray returns its BSDF's diffuse reflectance
        (for a ``diffuse`` BSDF with a ``mesh_attribute`` texture named ``vertex_color``
        this is the interpolated vertex colour), unlit and two-sided, so that photometric
        losses drive both colours and geometry. No emitter is needed. Derivatives with
        respect to vertex positions include the visibility (silhouette) terms, sampled on
        the primary silhouette edges by projective sampling; indirect visibility does not
        exist for this first-hit integrator. Differentiable rendering (``render_backward``,
        i.e. ``mi.render`` + ``dr.backward``) requires a ``box`` reconstruction filter and
        a perspective sensor; the plain primal ``render()`` works with any filter.
        Forward-mode differentiation (``render_forward``) is not supported.

        Besides the standard interface, ``render_channels`` and ``backward_channels`` work
        on the eight channels r, g, b, alpha, depth, nx, ny, nz at once (flat ``(H*W,)``
        arrays, no film involved); ``mitremesh.render.renderer`` uses them.

        .. tabs::

            .. code-tab:: python

                'type': 'vcolor_projective',
                'sppc': 4,
                'sppp': 1,
                'background': [1.0, 1.0, 1.0],
                'aovs': 'depth,normal'
        """

        def __init__(self, props):
            super().__init__(props)
            self.radiative_backprop = False
            self.sppi = 0  # first-hit only: there are no indirect discontinuities
            for name in ("sppc", "sppp"):
                v = getattr(self, name)
                if v is not None and (int(v) != v or v < 0):
                    raise ValueError(f"vcolor_projective: {name!r} must be an integer >= 0")
            self.background = as_rgb(props.get("background", 0.0), "background")
            aovs = [a.strip() for a in str(props.get("aovs", "")).split(",") if a.strip()]
            for a in aovs:
                if a not in AOV_NAMES:
                    raise ValueError(
                        f"vcolor_projective: unknown entry {a!r} in property 'aovs'; "
                        f"expected a comma-separated subset of {sorted(AOV_NAMES)}"
                    )
            self.aovs = aovs
            self.silhouette_sampling = str(props.get("silhouette_sampling", "stratified"))
            if self.silhouette_sampling not in SILHOUETTE_SAMPLING:
                raise ValueError(
                    "vcolor_projective: property 'silhouette_sampling' must be one of "
                    f"{SILHOUETTE_SAMPLING}, got {self.silhouette_sampling!r}"
                )
            self.normal_space = str(props.get("normal_space", "world"))
            if self.normal_space not in ("world", "camera"):
                raise ValueError(
                    "vcolor_projective: property 'normal_space' must be 'world' or "
                    f"'camera', got {self.normal_space!r}"
                )

        def aov_names(self):
            return [n for a in self.aovs for n in AOV_NAMES[a]]

        def to_string(self):
            return (
                f"VColorProjectiveIntegrator[sppc={self.sppc}, sppp={self.sppp}, "
                f"silhouette_sampling={self.silhouette_sampling}, "
                f"background={self.background}, aovs={self.aovs}]"
            )

        # ------------------------------------------------------------------ helpers
        def _spp(self, sensor, spp: int) -> tuple[int, int]:
            """(interior, silhouette) samples per pixel after the usual overrides."""
            sampler_spp = sensor.sampler().sample_count()
            sppc = self.override_spp(self.sppc, spp, sampler_spp)
            sppp = self.override_spp(self.sppp, spp, sampler_spp)
            return int(sppc), int(sppp)

        @staticmethod
        def _sampler(sensor, seed, spp: int):
            film = sensor.film()
            size = film.crop_size()
            if film.sample_border():
                size += 2 * film.rfilter().border_size()
            sampler = sensor.sampler().clone()
            sampler.set_sample_count(spp)
            sampler.set_samples_per_wavefront(spp)
            sampler.seed(seed, int(size[0]) * int(size[1]) * spp)
            return sampler

        @staticmethod
        def _check_differentiable(sensor):
            film = sensor.film()
            if not film.rfilter().is_box_filter():
                raise ValueError(
                    "vcolor_projective: differentiable rendering needs a box pixel filter "
                    "(film rfilter type='box')"
                )

        def shade(self, si, active, sensor):
            """The eight channels at surface interaction ``si`` (background where invalid).

            Returns:
                list of 8 Float: r, g, b, alpha, depth, nx, ny, nz.
            """
            to_world = sensor.world_transform()
            origin = to_world @ mi.Point3f(0.0)
            axis = dr.normalize(to_world @ mi.Vector3f(0.0, 0.0, 1.0))
            hit = active & si.is_valid()
            rgb = si.bsdf().eval_diffuse_reflectance(si, hit)
            bg = self.background
            out = [dr.select(hit, rgb[i], bg[i]) for i in range(3)]
            out.append(dr.select(hit, mi.Float(1.0), mi.Float(0.0)))
            out.append(dr.select(hit, dr.dot(si.p - origin, axis), 0.0))
            n = si.sh_frame.n
            if self.normal_space == "camera":
                n = to_world.inverse() @ mi.Vector3f(n)
            out.extend(dr.select(hit, n[i], 0.0) for i in range(3))
            return out

        def trace_interior(
            self, scene, sensor, seed, spp: int, attached: bool, hits=None, lagging=None
        ):
            """Shade one ray per sample; samples of a pixel are contiguous.

            Args:
                hits: the ``PreliminaryIntersection3f`` of an earlier call with the same
                    scene geometry, sensor, seed and spp; reusing it skips the ray cast
                    (the surface interaction is re-attached to the vertex positions).
                lagging: (mesh, offset, across) when the BVH lags the mesh's positions
                    (``MeshScene.update``): the hits move onto the current triangles
                    (``_follow_faces``).

            Returns:
                (values, pixel, hits): 8 Float of width H*W*spp, their pixel index
                (UInt32) and the preliminary intersections.
            """
            sampler = self._sampler(sensor, seed, spp)
            with dr.suspend_grad():
                ray, _, pos = self.sample_rays(scene, sensor, sampler)
                width = sensor.film().crop_size()[0]
                pixel = mi.UInt32(dr.floor(pos.y)) * width + mi.UInt32(dr.floor(pos.x))
                followed = hits is not None
                if hits is None:
                    hits = scene.ray_intersect_preliminary(ray, coherent=True)
                on = None
                if lagging is not None:
                    on = _follow_faces(lagging, ray, hits, walk=not followed)
            with dr.resume_grad(when=attached):
                si = hits.compute_surface_interaction(ray, flags)
                values = self.shade(si, mi.Bool(True), sensor)
            if attached and on is not None:
                values = [dr.select(on, v, dr.detach(v)) for v in values]
            return values, pixel, hits

        def sample_silhouette(
            self, scene, sensor, seed, spp=None, density=None, px_per_rad=None, edges=None
        ):
            """Projective samples on the primary silhouette with their channel jumps.

            Args: see ``silhouette.sample_points`` (sample count and edge sources).

            Returns:
                None when nothing is differentiated or no silhouette is in view, else
                (delta, weight, pixel, motion, valid): ``delta`` the 8 channel jumps
                (foreground - background), ``weight`` = Jacobian / pdf / samples per
                pixel, ``pixel`` the film pixel, ``motion`` the AD-attached normal
                velocity of the silhouette point, ``valid`` the usable samples.
            """
            points = silhouette.sample_points(
                scene,
                sensor,
                seed ^ _SILHOUETTE_SEED,
                spp,
                density,
                px_per_rad,
                edges,
                stratified=self.silhouette_sampling == "stratified",
            )
            if points is None:
                return None
            ss, count, p_bvh = points
            film_size = sensor.film().crop_size()
            npix = int(film_size[0]) * int(film_size[1])
            with dr.suspend_grad():
                origin = sensor.world_transform() @ mi.Point3f(0.0)
                valid = ss.is_valid() & (ss.pdf > 0)
                jac = self.proj_detail.sensor_jacobian(sensor, ss)

                # Unoccluded from the sensor and inside the frustum? The visibility rays
                # start from the point on the positions of the BVH's triangles (which
                # may lag the mesh, MeshScene.update): against the triangles around it
                # there, the point is on the silhouette as it is here.
                vis = mi.SilhouetteSample3f(ss)
                vis.p = p_bvh
                vis.d = dr.normalize(p_bvh - origin)
                back = mi.SilhouetteSample3f(vis)
                back.d = -vis.d
                ray_vis = back.spawn_ray()
                ray_vis.maxt = dr.norm(origin - ray_vis.o) * (1.0 - mi.math.ShadowEpsilon)
                valid &= ~scene.ray_test(ray_vis, valid)
                it = dr.zeros(mi.Interaction3f)
                it.p = ss.p
                ds, _ = sensor.sample_direction(it, mi.Point2f(0.0), valid)
                valid &= ds.pdf != 0

                # Background: continue the camera ray past the silhouette point.
                si_bg = scene.ray_intersect(vis.spawn_ray(), flags, False, valid)
                bg = self.shade(si_bg, valid, sensor)
                # Foreground: the silhouette point itself.
                pi = dr.zeros(mi.PreliminaryIntersection3f)
                pi.t = 1.0
                pi.valid = valid
                pi.prim_index = ss.prim_index
                pi.prim_uv = ss.uv
                pi.shape = ss.shape
                si_fg = pi.compute_surface_interaction(mi.Ray3f(ss.p - ss.d, ss.d), flags, valid)
                si_fg.p = ss.p
                fg = self.shade(si_fg, valid, sensor)
                delta = [f - b for f, b in zip(fg, bg)]
                weight = dr.select(valid, jac * dr.rcp(ss.pdf) * (npix / count), 0.0)
                px = dr.clip(mi.Int32(dr.floor(ds.uv.x)), 0, int(film_size[0]) - 1)
                py = dr.clip(mi.Int32(dr.floor(ds.uv.y)), 0, int(film_size[1]) - 1)
                pixel = mi.UInt32(py) * int(film_size[0]) + mi.UInt32(px)

            si = dr.zeros(mi.SurfaceInteraction3f)
            si.p = ss.p
            si.prim_index = ss.prim_index
            si.uv = ss.uv
            with dr.resume_grad():
                p = ss.shape.differential_motion(si, valid)
                motion = dr.dot(p, ss.n)
            return delta, weight, pixel, motion, valid

        # ----------------------------------------------------- eight-channel passes
        def render_channels(self, scene, sensor, seed=0, spp: int = 1, lagging=None):
            """Primal image (box filter assumed).

            ``lagging``: (mesh, offset, across) when the scene's BVH lags the mesh's
            positions (see ``trace_interior``).

            Returns:
                (images, hits): 8 Float of width H*W, and the preliminary intersections
                of the samples (pass them to ``backward_channels`` to skip its ray cast).
            """
            self._check_differentiable(sensor)
            with dr.suspend_grad():
                values, _, hits = self.trace_interior(
                    scene, sensor, seed, spp, attached=False, lagging=lagging
                )
                if spp > 1:
                    # One kernel traces and shades all channels; the per-channel block
                    # sums then read evaluated samples (otherwise each sum re-traces).
                    dr.eval(values, hits)
                return [dr.block_sum(v, spp) * (1.0 / spp) for v in values], hits

        def backward_channels(
            self,
            scene,
            sensor,
            grads,
            seed=0,
            spp: int = 1,
            spp_sil: float = 1,
            sil_seed=None,
            px_per_rad=None,
            hits=None,
            edges=None,
            lagging=None,
        ):
            """Accumulate parameter gradients for image gradients ``grads``.

            Args:
                grads: 8 entries (see CHANNELS), each a Float of width H*W or None
                    (no gradient for that channel).
                spp, spp_sil: interior and silhouette samples per pixel (0 = skip).
                sil_seed: seed of the silhouette samples (default: ``seed``).
                px_per_rad: when given, ``spp_sil`` counts silhouette samples per pixel
                    of silhouette length instead of per image pixel (see
                    ``sample_silhouette``); the focal length in pixels.
                lagging: see ``trace_interior``.

            The AD graph between the scene parameters and the mesh buffers (e.g. vertex
            normals) is kept, so several views can be differentiated per scene update.
            """
            self._check_differentiable(sensor)
            if len(grads) != NUM_CHANNELS:
                raise ValueError(f"backward_channels: expected {NUM_CHANNELS} gradient entries")
            used = [c for c in range(NUM_CHANNELS) if grads[c] is not None]
            if not used:
                return
            outputs = []
            if spp > 0:
                values, pixel, _ = self.trace_interior(
                    scene, sensor, seed, spp, attached=True, hits=hits, lagging=lagging
                )
                with dr.resume_grad():
                    loss = None
                    for c in used:
                        term = values[c] * dr.gather(mi.Float, grads[c], pixel) * (1.0 / spp)
                        loss = term if loss is None else loss + term
                outputs.append(loss)
            if spp_sil > 0:
                res = self._silhouette(scene, sensor, sil_seed, seed, spp_sil, px_per_rad, edges)
                if res is not None:
                    delta, weight, pixel, motion, valid = res
                    with dr.suspend_grad():
                        w = mi.Float(0.0)
                        for c in used:
                            w += dr.gather(mi.Float, grads[c], pixel, valid) * delta[c]
                        w *= weight
                    with dr.resume_grad():
                        outputs.append(motion * w)
            with dr.resume_grad():
                for out in outputs:
                    if dr.grad_enabled(out):
                        dr.set_grad(out, 1.0)
                        dr.enqueue(dr.ADMode.Backward, out)
                dr.traverse(
                    dr.ADMode.Backward, flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput
                )

        def _silhouette(self, scene, sensor, sil_seed, seed, spp_sil, px_per_rad, edges):
            sil_seed = seed if sil_seed is None else sil_seed
            if px_per_rad is None:
                return self.sample_silhouette(scene, sensor, sil_seed, spp=spp_sil, edges=edges)
            return self.sample_silhouette(
                scene, sensor, sil_seed, density=spp_sil, px_per_rad=px_per_rad, edges=edges
            )

        # ------------------------------------------------- standard film interface
        def _film_map(self, film):
            """Internal channel feeding each film channel after develop()."""
            alpha = mi.has_flag(film.flags(), mi.FilmFlags.Alpha)
            if mi.has_flag(film.flags(), mi.FilmFlags.Special):
                raise ValueError("vcolor_projective: special (spectral) films are not supported")
            mapping = [0, 1, 2] + ([3] if alpha else [])
            for a in self.aovs:
                mapping += AOV_CHANNELS[a]
            return mapping, alpha

        def render(self, scene, sensor=0, seed=0, spp=0, develop=True, evaluate=True):
            if not develop:
                raise ValueError("vcolor_projective: render(develop=False) is not supported")
            if isinstance(sensor, int):
                sensor = scene.sensors()[sensor]
            film = sensor.film()
            _, alpha = self._film_map(film)
            sppc, _ = self._spp(sensor, spp)
            with dr.suspend_grad():
                sampler = self._sampler(sensor, seed, sppc)
                ray, _, pos = self.sample_rays(scene, sensor, sampler)
                si = scene.ray_intersect(ray, ray_flags=flags, coherent=True)
                v = self.shade(si, mi.Bool(True), sensor)
                film.prepare(self.aov_names())
                block = film.create_block()
                block.set_coalesce(block.coalesce() and sppc >= 4)
                channels = v[:3] + ([v[3]] if alpha else []) + [mi.Float(1.0)]
                for a in self.aovs:
                    channels += [v[c] for c in AOV_CHANNELS[a]]
                block.put(pos, channels)
                film.put_block(block)
                return film.develop()

        def _grad_list(self, film, grad_in):
            mapping, _ = self._film_map(film)
            size = film.crop_size()
            npix = int(size[0]) * int(size[1])
            nch = len(mapping)
            base = dr.arange(mi.UInt32, npix) * nch
            grads = [None] * NUM_CHANNELS
            flat = grad_in.array
            for k, c in enumerate(mapping):
                grads[c] = dr.gather(mi.Float, flat, base + k)
            return grads

        def render_backward(self, scene, params, grad_in, sensor=0, seed=0, spp=0):
            if isinstance(sensor, int):
                sensor = scene.sensors()[sensor]
            sppc, sppp = self._spp(sensor, spp)
            grads = self._grad_list(sensor.film(), grad_in)
            self.backward_channels(scene, sensor, grads, seed, sppc, sppp)

        def render_forward(self, scene, params, sensor=0, seed=0, spp=0):
            # The BSDF lookup is a virtual call; Dr.Jit cannot forward-propagate into it
            # from the mesh buffers that it reads implicitly.
            raise NotImplementedError(
                "vcolor_projective: forward-mode differentiation is not supported; "
                "use render_backward (mi.render + dr.backward)"
            )

        def sample(self, *args, **kwargs):
            raise NotImplementedError(
                "vcolor_projective renders through render()/render_channels(); "
                "it has no per-ray sample() entry point"
            )

    return VColorProjectiveIntegrator
