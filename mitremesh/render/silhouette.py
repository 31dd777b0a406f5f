"""Primary silhouette sampling for the projective pass of ``vcolor_projective``.

Two edge sources give the same ``mi.SilhouetteSample3f`` fields as Mitsuba's mesh
``sample_precomputed_silhouette`` (point, direction, normal, pdf per unit length,
barycentrics, face):

- Mitsuba's shape API (``precompute_silhouette``) for every differentiated shape of any
  scene, e.g. one loaded from XML; its viewpoint is a kernel literal, so each new camera
  compiles kernels once;
- the edge table of one mesh (``scene.silhouette_edge_table``), with an opaque viewpoint
  and about a tenth of the work, used by the MeshRenderer.

Edges are chosen with probability proportional to the angle they subtend at the camera,
points uniformly along them. With ``stratified`` sampling (the default) sample i of N
takes its first dimension from the stratum [i/N, (i+1)/N) and reuses it (the remainder
within the chosen edge's CDF interval) as the position along that edge: the points are
spread evenly along the concatenated silhouette, one jittered point per 1/N of its
subtended angle, instead of N independent draws. Every sample keeps its marginal density,
so the estimator stays unbiased with the same weights. Measured on the bench's bumpy
sphere (10k faces, 256^2, one sample per pixel of silhouette length): cosine of one call's
position gradient to a 64-spp reference 0.963 (independent) -> 0.996 (stratified).
"""

from __future__ import annotations

import math

from .scene import NO_FACE

#: Fewest silhouette samples per view when the count follows the silhouette length.
MIN_SAMPLES = 256


def shape_distributions(scene, sensor):
    """Silhouette edges of the differentiated shapes through Mitsuba's shape API.

    Returns:
        None, or (parts, shape distribution, total subtended angle in rad) with parts a
        list of (shape, dedge indices, DiscreteDistribution).
    """
    import drjit as dr
    import mitsuba as mi

    shapes = scene.silhouette_shapes()
    if len(shapes) == 0:
        return None
    viewpoint = mi.ScalarPoint3f(dr.slice(sensor.world_transform() @ mi.Point3f(0.0)))
    parts, shape_weights, angle = [], [], 0.0
    for shape in shapes:
        indices, weights = shape.precompute_silhouette(viewpoint)
        total = dr.sum(weights)[0] if dr.width(weights) > 0 else 0.0  # sync
        if total > 0:
            parts.append((shape, indices, mi.DiscreteDistribution(weights)))
            shape_weights.append(shape.silhouette_sampling_weight())
            angle += float(total)
    if not parts:
        return None
    return parts, mi.DiscreteDistribution(mi.Float(shape_weights)), angle


def edge_distribution(sensor, edges):
    """Silhouette edges of one mesh from its edge table.

    Args:
        edges: (shape, vertex position buffer (Vc*3,), 5 UInt32 rows of the edge table).

    Returns:
        None, or (edge ids (UInt32), DiscreteDistribution over them, angle in rad).
    """
    import drjit as dr
    import mitsuba as mi

    pos, rows = edges[1], edges[2]
    vp = dr.slice(sensor.world_transform() @ mi.Point3f(0.0))
    vp = mi.Point3f(*[dr.opaque(mi.Float, float(vp[i])) for i in range(3)])
    with dr.suspend_grad():
        pos = dr.detach(pos)
        p0 = dr.gather(mi.Point3f, pos, rows[0])
        p1 = dr.gather(mi.Point3f, pos, rows[1])
        q0 = dr.gather(mi.Point3f, pos, rows[2])
        boundary = rows[3] == NO_FACE
        q1 = dr.gather(mi.Point3f, pos, dr.select(boundary, rows[2], rows[3]))
        to_p0 = p0 - vp
        # Facing of the two faces (v0, v1, o0) and (v1, v0, o1); a silhouette edge
        # separates a front from a back face, or bounds the mesh.
        s0 = dr.dot(dr.cross(p1 - p0, q0 - p0), to_p0)
        s1 = dr.dot(dr.cross(p0 - p1, q1 - p1), to_p0)
        weight = dr.unit_angle(dr.normalize(to_p0), dr.normalize(p1 - vp))
        weight = dr.select(boundary | (s0 * s1 <= 0), weight, 0.0)
        dr.eval(weight)
        ids = dr.compress(weight > 0)  # sync
        if dr.width(ids) == 0:
            return None
        distr = mi.DiscreteDistribution(dr.gather(mi.Float, weight, ids))
        return ids, distr, float(distr.sum()[0])


def sample_edges(edges, ids, distr, origin, sample, stratified: bool = False):
    """``mi.SilhouetteSample3f`` on the table edges ``ids`` for 2-D samples ``sample``,
    and the same points on the positions of the BVH (``edges[3]``, see ``sample_points``).

    Args:
        stratified: take the position along the edge from the reused first dimension
            (``sample.y`` is ignored), see the module docstring.
    """
    import drjit as dr
    import mitsuba as mi

    shape, pos, rows = edges[:3]
    lag = edges[3] if len(edges) > 3 else None
    pos = dr.detach(pos)
    k, t, pmf = _pick(distr, sample, stratified)
    e = dr.gather(mi.UInt32, ids, k)
    i0, i1 = dr.gather(mi.UInt32, rows[0], e), dr.gather(mi.UInt32, rows[1], e)
    p0, p1 = dr.gather(mi.Point3f, pos, i0), dr.gather(mi.Point3f, pos, i1)
    q0 = dr.gather(mi.Point3f, pos, dr.gather(mi.UInt32, rows[2], e))
    dedge = dr.gather(mi.UInt32, rows[4], e)
    ss = dr.zeros(mi.SilhouetteSample3f, dr.width(t))
    ss.p = dr.lerp(p0, p1, t)
    ss.d = dr.normalize(ss.p - origin)
    ss.silhouette_d = dr.normalize(p1 - p0)
    ss.pdf = pmf * dr.rsqrt(dr.squared_norm(p1 - p0))
    n = dr.normalize(dr.cross(ss.d, ss.silhouette_d))
    ss.n = dr.select(dr.dot(n, q0 - ss.p) > 0, -n, n)  # away from the face interior
    face, corner = dedge // 3, dedge % 3
    ss.prim_index = face
    # Barycentrics (of the face's 2nd and 3rd vertex) of the point on edge `corner`.
    uv = dr.select(corner == 0, mi.Point2f(t, 0.0), mi.Point2f(1.0 - t, t))
    ss.uv = dr.select(corner == 2, mi.Point2f(0.0, 1.0 - t), uv)
    ss.shape = mi.ShapePtr(shape)
    ss.discontinuity_type = mi.UInt32(int(mi.DiscontinuityFlags.PerimeterType))
    if lag is None:
        return ss, ss.p
    return ss, dr.lerp(dr.gather(mi.Point3f, lag, i0), dr.gather(mi.Point3f, lag, i1), t)


def _pick(distr, sample, stratified: bool, active=True):
    """(index, position in [0, 1] along the chosen item, pmf) from a 2-D sample."""
    import drjit as dr

    if not stratified:
        k, pmf = distr.sample_pmf(sample.x, active)
        return k, sample.y, pmf
    k, t, pmf = distr.sample_reuse_pmf(sample.x, active)
    return k, dr.clip(t, 0.0, 1.0), pmf  # float32 rounding of the CDF


def _unit_samples(sampler, count: int, stratified: bool):
    """2-D samples (width ``count``); stratified: x of sample i jittered in [i, i+1)/count."""
    import drjit as dr
    import mitsuba as mi

    sample = sampler.next_2d()
    if not stratified:
        return sample
    x = (mi.Float(dr.arange(mi.UInt32, count)) + sample.x) * (1.0 / count)
    return mi.Point2f(dr.minimum(x, dr.one_minus_epsilon(mi.Float)), sample.y)


def sample_points(
    scene,
    sensor,
    seed,
    spp=None,
    density=None,
    px_per_rad=None,
    edges=None,
    stratified: bool = True,
):
    """Sample points on the primary silhouette of the view of ``sensor``.

    Args:
        seed: sampler seed.
        spp: samples per image pixel (Mitsuba's convention), used when ``density`` is
            None.
        density: samples per pixel of silhouette length (subtended angle times
            ``px_per_rad``, the focal length in pixels), rounded up to a power of two
            (>= MIN_SAMPLES, <= 64 per image pixel) so that few kernel sizes occur.
        edges: (mesh shape, its vertex position buffer, its edge table rows[, the
            positions the scene's BVH was built from when it lags the buffer]) to use the
            table instead of Mitsuba's shape API.
        stratified: stratify the samples along the silhouette (module docstring);
            False = independent samples.

    Returns:
        None when nothing is differentiated or no silhouette is in view, else
        (ss, count, p_bvh): the ``mi.SilhouetteSample3f`` (width count), the sample count
        and the sample points on the BVH's positions (``ss.p`` when it does not lag),
        from which visibility is traced consistently with the BVH's triangles.
    """
    import drjit as dr
    import mitsuba as mi

    if edges is None:
        dists = shape_distributions(scene, sensor)
    elif not dr.grad_enabled(edges[1]):  # positions not differentiated (MeshScene.update)
        dists = None
    else:
        dists = edge_distribution(sensor, edges)
    if dists is None:
        return None
    angle = dists[-1]
    size = sensor.film().crop_size()
    npix = int(size[0]) * int(size[1])
    if density is None:
        count = npix * int(spp)
    else:
        want = max(float(MIN_SAMPLES), float(density) * angle * float(px_per_rad))
        count = min(1 << math.ceil(math.log2(want)), npix * 64)
    sampler = sensor.sampler().clone()
    sampler.set_sample_count(1)
    sampler.set_samples_per_wavefront(1)
    sampler.seed(seed, count)
    with dr.suspend_grad():
        origin = sensor.world_transform() @ mi.Point3f(0.0)
        sample = _unit_samples(sampler, count, stratified)
        if edges is not None:
            ids, distr, _ = dists
            ss, p_bvh = sample_edges(edges, ids, distr, origin, sample, stratified)
            return ss, count, p_bvh
        parts, shape_distr, _ = dists
        shape_idx, sx, shape_pmf = shape_distr.sample_reuse_pmf(sample.x)

        def sample_part(k, sx, sy, shape_pmf, active):
            shape, indices, distr = parts[k]
            idx, sy, pmf = _pick(distr, mi.Point2f(sx, sy), stratified, active)
            dedge = dr.gather(mi.UInt32, indices, idx, active)
            ss = shape.sample_precomputed_silhouette(origin, dedge, sy, active)
            ss.pdf *= pmf * shape_pmf
            return ss

        if len(parts) == 1:
            ss = sample_part(0, sx, sample.y, shape_pmf, mi.Bool(True))
        else:
            funcs = [(lambda *a, _k=k: sample_part(_k, *a)) for k in range(len(parts))]
            ss = dr.switch(shape_idx, funcs, sx, sample.y, shape_pmf, mi.Bool(True))
        return ss, count, ss.p
