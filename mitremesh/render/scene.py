"""Scene assembly from numpy mesh arrays, padded to capacity buckets (render layer).

Mitsuba compiles new kernels whenever the vertex or face count of a mesh changes. The mesh
buffers are therefore padded to capacities from a fixed geometric sequence: padding
vertices sit on the first real vertex and are referenced by no real face; padding faces
(one at least) are degenerate triangles on the last padding vertex, the *sink*, which no
ray can hit and which have no silhouette length. Updates go through ``mi.traverse`` and
``params.update()`` with the key strings of :mod:`mitremesh.backend.keys`.

A refinement step moves the vertices by a small fraction of a pixel, and rebuilding the
BVH for each step costs about as much as rendering its four views once the mesh has a few
hundred thousand faces. With ``MeshScene.bvh_slack`` > 0 (``RenderConfig.bvh_slack_pixels``
in refinement) the BVH of the last build serves until a vertex has moved farther than the
slack: the BVH finds the face a ray hit there, the ray is intersected with that face's
current plane and, where that point has left the face, with the faces across the edges
it crossed (``integrator._follow_faces``), and silhouette visibility is traced from the
silhouette points on the BVH's positions.

The sink lies far outside the mesh (:data:`SINK_DISTANCE` bounding-box diagonals), which
halves the time of the BVH rebuild of every update. Mitsuba 3.9.1 builds Embree scenes at
``RTC_BUILD_QUALITY_HIGH`` with no option to change it; that builder searches spatial
splits in every node whose two child boxes overlap by at least 5e-6 of the surface of the
root box (Embree's ``SPATIAL_ASPLIT_AREA_THRESHOLD``), and these searches took 2/3 of the
rebuild. The sink's triangles stretch the root box so that no node of the mesh qualifies:
the BVH becomes a binned-SAH object-split BVH. Hits are the same; measured on the cup
scene's 45k faces: rebuild 80 -> 36 ms, a 64k-ray cast 16.0 ms either way. The Mitsuba
bounding box of the mesh includes the sink (nothing of ours reads it).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from .. import backend
from ..backend import keys
from ..geometry import EdgeTable, bounding_box, edge_table, nonfinite_rows

log = logging.getLogger(__name__)

SHAPE_ID = "mesh"
MIN_CAPACITY = 1024
ALIGN = 256
#: Distance of the sink vertex beyond the mesh's bounding box, in diagonals (module doc):
#: far enough that the root box's surface is >= 1e8 times the mesh's, small enough that
#: squared distances stay finite in float32 for any mesh diagonal below 1e14.
SINK_DISTANCE = 1e4


def bucket_index(n: int, growth: float, minimum: int = MIN_CAPACITY) -> int:
    """Index k of the smallest capacity ``bucket_capacity(k) >= n``."""
    if growth <= 1.0:
        raise ValueError(f"capacity growth must be > 1, got {growth}")
    k = max(0, math.ceil(math.log(max(n, 1) / minimum) / math.log(growth) - 1e-9))
    while bucket_capacity(k, growth, minimum) < n:
        k += 1
    while k > 0 and bucket_capacity(k - 1, growth, minimum) >= n:
        k -= 1
    return k


def bucket_capacity(k: int, growth: float, minimum: int = MIN_CAPACITY) -> int:
    """Capacity of bucket k: ``minimum * growth**k`` rounded up to a multiple of 256."""
    return int(math.ceil(minimum * growth**k / ALIGN) * ALIGN)


def choose_capacity(n: int, current: int | None, growth: float) -> int:
    """Capacity for ``n`` elements; keeps ``current`` if it fits and is at most one bucket
    too large (hysteresis: sizes oscillating around a bucket border do not switch).

    ``growth == 1`` disables padding: the capacity is ``n`` itself, so every size change
    compiles new kernels (for benchmarks that show what padding saves).
    """
    if growth == 1.0:
        return int(n)
    k = bucket_index(n, growth)
    if current is not None and current >= n:
        if current <= bucket_capacity(k + 1, growth):
            return current
    return bucket_capacity(k, growth)


def pad_mesh(
    positions: np.ndarray,
    faces: np.ndarray | None,
    colors: np.ndarray,
    vertex_capacity: int,
    face_capacity: int,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Flat float32/uint32 buffers of the padded mesh.

    Args:
        positions: (V, 3), V > 0; faces: (F, 3), or None to pad the vertices only;
            colors: (V, 3).
        vertex_capacity: > V (one padding vertex at least, the sink of padding faces).
        face_capacity: > F (one padding face at least, see the module docstring).

    Returns:
        (Vc*3,) float32 positions, (Fc*3,) uint32 faces (None without ``faces``), (Vc*3,)
        float32 colours.
    """
    n_v, n_f = len(positions), 0 if faces is None else len(faces)
    if vertex_capacity <= n_v or face_capacity <= n_f or n_v == 0:
        raise ValueError(
            f"capacities ({vertex_capacity}, {face_capacity}) too small for V={n_v}, F={n_f}"
        )
    pos = np.empty((vertex_capacity, 3), np.float32)
    pos[:n_v] = positions
    pos[n_v:] = positions[0]
    lo, hi = bounding_box(positions)
    diag = float(np.linalg.norm(hi - lo)) or 1.0
    pos[-1] = hi + SINK_DISTANCE * diag  # the sink
    col = np.zeros((vertex_capacity, 3), np.float32)
    col[:n_v] = colors
    if faces is None:
        return pos.ravel(), None, col.ravel()
    fac = np.full((face_capacity, 3), vertex_capacity - 1, np.uint32)
    fac[:n_f] = faces
    return pos.ravel(), fac.ravel(), col.ravel()


#: Marks a boundary edge (no second face) in the silhouette edge table.
NO_FACE = 0xFFFFFFFF


def silhouette_edge_table(faces: np.ndarray, table: EdgeTable | None = None) -> np.ndarray:
    """Undirected edges with their two faces, for silhouette detection.

    Args:
        faces: (F, 3) int.
        table: the :func:`~mitremesh.geometry.edge_table` of ``faces`` when the caller has
            it already.

    Returns:
        (5, E) uint32 rows: v0, v1 (the edge, oriented as in its first face f0), o0 (the
        vertex of f0 opposite the edge), o1 (the opposite vertex of the second face, or
        NO_FACE on boundary and non-manifold edges) and 3 * f0 + (corner of v0 in f0).
    """
    f = np.asarray(faces, dtype=np.int64)
    edges = table if table is not None else edge_table(f, int(f.max()) + 1 if f.size else 1)
    n_e = len(edges.count)
    h0, h1 = edges.halves[:, 0], np.maximum(edges.halves[:, 1], 0)
    f0, c0 = np.divmod(h0, 3)
    f1, c1 = np.divmod(h1, 3)
    rows = np.empty((5, n_e), np.uint32)
    rows[0] = f[f0, c0]
    rows[1] = f[f0, (c0 + 1) % 3]
    rows[2] = f[f0, (c0 + 2) % 3]
    rows[3] = np.where(edges.count == 2, f[f1, (c1 + 2) % 3], NO_FACE)
    rows[4] = h0
    return rows


def face_across(table: EdgeTable, face_capacity: int) -> np.ndarray:
    """(face_capacity * 3,) uint32: the face across half-edge ``3 f + i`` (corner i to
    i + 1 of face f) of a manifold edge, else f itself (boundary, non-manifold and padding
    faces)."""
    out = (np.arange(3 * face_capacity, dtype=np.int64) // 3).astype(np.uint32)
    two = table.count == 2
    h0, h1 = table.halves[two, 0], table.halves[two, 1]
    out[h0] = h1 // 3
    out[h1] = h0 // 3
    return out


#: Vertices an update may move past ``MeshScene.bvh_slack`` and still keep the BVH: at most
#: this share of them, none farther than BVH_OUTLIER_FACTOR times the slack. At 307k
#: vertices a step's fastest vertex crossed the slack two or three steps before the
#: 99.9th percentile was half-way there, and one vertex past it rebuilt the BVH.
BVH_OUTLIER_SHARE = 1e-3
BVH_OUTLIER_FACTOR = 2.0


def to_drjit(cls, array: np.ndarray, dtype) -> object:
    """Copy ``array`` (flattened, as ``dtype``) into a 64-byte aligned buffer and wrap it
    as the Dr.Jit type ``cls``.

    Dr.Jit maps numpy memory without copying and specializes kernels on the pointer
    alignment, so arrays of varying alignment would compile new kernels; the copy also
    keeps the caller's array from aliasing renderer state.
    """
    a = np.asarray(array)
    if a.ndim != 1:
        a = a.ravel()
    itemsize = np.dtype(dtype).itemsize
    slack = 64 // itemsize
    buf = np.empty(a.size + slack, dtype=dtype)
    off = (-buf.ctypes.data % 64) // itemsize
    out = buf[off : off + a.size]
    out[...] = a  # one pass: the cast and a strided source (a column) included
    return cls(out)


def mesh_vertex_normals(mi, positions, faces, n_vertices: int):
    """Mitsuba's ``Mesh::recompute_vertex_normals`` (3.9, JIT variants) in Dr.Jit: angle-
    weighted face normals (Thürmer and Wüthrich 1998), normalized, as a flat (3 V,) buffer.
    On AD-tracked ``positions`` it carries the graph back to them (:meth:`MeshScene.
    _flush_normals`); the values are those Mitsuba renders with (a test checks)."""
    import drjit as dr

    fi = [
        dr.gather(mi.UInt32, faces, dr.arange(mi.UInt32, dr.width(faces) // 3) * 3 + k)
        for k in range(3)
    ]
    v = [dr.gather(mi.Point3f, positions, f) for f in fi]
    n = dr.normalize(dr.cross(v[1] - v[0], v[2] - v[0]))
    normals = dr.zeros(mi.Vector3f, n_vertices)
    for i in range(3):
        d0 = dr.normalize(v[(i + 1) % 3] - v[i])
        d1 = dr.normalize(v[(i + 2) % 3] - v[i])
        nn = n * dr.safe_acos(dr.dot(d0, d1))
        for j in range(3):
            dr.scatter_reduce(dr.ReduceOp.Add, normals[j], nn[j], fi[i])
    normals = dr.normalize(normals)
    flat = dr.zeros(mi.Float, 3 * n_vertices)
    ni = dr.arange(mi.UInt32, n_vertices) * 3
    for j in range(3):
        dr.scatter(flat, normals[j], ni + j)
    return flat


def check_mesh_arrays(
    positions: np.ndarray, faces: np.ndarray, colors: np.ndarray | None, check_faces: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate and normalize (V,3) positions, (F,3) faces, (V,3) colours (default grey).

    ``check_faces`` False: ``faces`` are known valid int64 faces for this V (returned as
    they are)."""
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) == 0:
        raise ValueError(f"positions: expected a (V, 3) array with V > 0, got {positions.shape}")
    if not np.isfinite(positions).all():
        raise ValueError("positions: contains NaN or infinite values")
    if not check_faces:
        return positions, faces, _check_colors(colors, positions)
    faces = np.asarray(faces)
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise ValueError(f"faces: expected an (F, 3) integer array with F > 0, got {faces.shape}")
    if not np.issubdtype(faces.dtype, np.integer):
        raise ValueError(f"faces: expected integer indices, got dtype {faces.dtype}")
    if faces.min() < 0 or faces.max() >= len(positions):
        raise ValueError(
            f"faces: indices must lie in [0, {len(positions)}), got [{faces.min()}, {faces.max()}]"
        )
    return positions, faces.astype(np.int64), _check_colors(colors, positions)


def _check_colors(colors: np.ndarray | None, positions: np.ndarray) -> np.ndarray:
    if colors is None:
        return np.full_like(positions, 0.5)
    colors = np.asarray(colors, dtype=np.float64)
    if colors.shape != positions.shape:
        raise ValueError(f"colors: expected shape {positions.shape}, got {colors.shape}")
    return colors


class MeshScene:
    """A Mitsuba scene holding one vertex-coloured mesh that can change size in place.

    Args:
        growth: capacity bucket growth factor (RenderConfig.capacity_growth).
        variant: Mitsuba variant (None = default, see ``backend.ensure``).
        bsdf: optional ``mi.load_dict`` description of the mesh BSDF; the default is
            ``diffuse`` with a ``mesh_attribute`` reflectance named ``vertex_color``.

    Attributes:
        scene: the ``mi.Scene``; params: its ``mi.SceneParameters``.
        n_vertices, n_faces: real sizes; vertex_capacity, face_capacity: buffer sizes.
    """

    def __init__(self, growth: float = 1.25, variant: str | None = None, bsdf: dict | None = None):
        self.mi = backend.ensure(variant)
        backend.track(self)
        self.growth = float(growth)
        self.bsdf = bsdf or {
            "type": "diffuse",
            "reflectance": {"type": "mesh_attribute", "name": keys.VERTEX_COLOR},
        }
        self.scene = None
        self.params = None
        self.n_vertices = 0
        self.n_faces = 0
        self.vertex_capacity = 0
        self.face_capacity = 0
        self.requires_grad = False
        self.edges = None  # 5 UInt32 rows of silhouette_edge_table, see update()
        self.across = None  # (Fc*3,) UInt32 face across each half-edge, see face_across()
        self.edge_capacity = 0
        self._edge_key: tuple | None = None
        self._faces: np.ndarray | None = None  # (F, 3) faces of the last update
        #: rows of (position, colour) gradients dropped as non-finite since construction
        self.nonfinite_rows = [0, 0]
        self._k_pos = keys.shape_key(SHAPE_ID, keys.VERTEX_POSITIONS)
        self._k_faces = keys.shape_key(SHAPE_ID, keys.FACES)
        self._k_color = keys.attribute_key(SHAPE_ID, keys.VERTEX_COLOR)
        self._k_normals = keys.shape_key(SHAPE_ID, keys.VERTEX_NORMALS)
        #: the AD leaf of vertex normals the mesh renders with, None without gradients
        #: (_detach_normals)
        self._normals: tuple | None = None
        #: how far (world units) a vertex may move from where the BVH was last built
        #: before an update builds it again; 0 builds it on every update (see update())
        self.bvh_slack = 0.0
        #: meshes with fewer faces rebuild the BVH on every update, whatever the slack
        self.bvh_min_faces = 0
        #: BVH builds, and updates that kept the BVH, since construction
        self.bvh_builds = 0
        self.bvh_kept = 0
        #: the farthest a vertex is from where the BVH was built (0 right after a build)
        self.bvh_offset = 0.0
        self._bvh_at: np.ndarray | None = None  # (V, 3) positions of the last build
        self._bvh_buffer = None  # the positions buffer Embree was built from (kept alive)

    def _build(self, vertex_capacity: int, face_capacity: int) -> None:
        mi = self.mi
        props = mi.Properties()
        props["bsdf"] = mi.load_dict(self.bsdf)
        mesh = mi.Mesh(SHAPE_ID, vertex_capacity, face_capacity, props, has_vertex_normals=True)
        mesh.add_attribute(keys.VERTEX_COLOR, 3, [0.0] * (3 * vertex_capacity))
        self.scene = mi.load_dict({"type": "scene", SHAPE_ID: mesh})
        self.params = mi.traverse(self.scene)
        self.params.keep([self._k_pos, self._k_faces, self._k_color, self._k_normals])
        self._normals = None

    def update(
        self,
        positions: np.ndarray,
        faces: np.ndarray,
        colors: np.ndarray | None = None,
        *,
        requires_grad: bool = True,
        table: EdgeTable | None = None,
    ) -> None:
        """Replace the mesh (any V, F); rebuilds the BVH, or with ``bvh_slack`` > 0 keeps it.

        A differentiable update of the last differentiable update's topology that moves
        no vertex farther than ``bvh_slack`` from where the BVH was last built keeps the
        BVH (:meth:`_move`; Mitsuba's update rebuilds it from scratch: at 615k faces 0.14 s
        of a 0.54 s refinement step). The renders then follow the moved faces
        (``lag``, ``edge_source``; the integrator's ``lagging`` argument); where the mesh
        has moved across a ray, within ``bvh_slack`` of a visibility boundary, they show
        the boundary where the BVH has it.

        Args:
            positions: (V, 3) float; faces: (F, 3) int; colors: (V, 3) in [0, 1] or None.
            requires_grad: enable gradients on positions and colours (after Mitsuba's
                update, see below, and with the silhouette edge table of ``faces``).
            table: the edge table of ``faces`` when the caller has it (saves building
                the silhouette edges' table after a topology change).
        """
        import drjit as dr

        mi = self.mi
        # The faces of most updates are the last ones (a step moves vertices only): then
        # they are neither checked nor padded again (at 307k vertices ~0.1 s a step).
        known = (
            self._faces is not None
            and len(positions) == self.n_vertices
            and np.shape(faces) == self._faces.shape
            and np.array_equal(self._faces, faces)
        )
        positions, faces, colors = check_mesh_arrays(
            positions, self._faces if known else faces, colors, check_faces=not known
        )
        n_v, n_f = len(positions), len(faces)
        vcap = choose_capacity(n_v + 1, self.vertex_capacity or None, self.growth)
        fcap = choose_capacity(n_f + 1, self.face_capacity or None, self.growth)
        if self.scene is None:
            self._build(vcap, fcap)
        if (vcap, fcap) != (self.vertex_capacity, self.face_capacity):
            log.debug("mesh capacity -> %d vertices, %d faces", vcap, fcap)
        same_topology = known and (vcap, fcap) == (self.vertex_capacity, self.face_capacity)
        lag = requires_grad and self.requires_grad and same_topology  # a refinement step
        if lag and self._bvh_holds(positions):
            self._move(positions, colors, requires_grad)
            return
        pos, fac, col = pad_mesh(positions, None if same_topology else faces, colors, vcap, fcap)
        p = self.params
        p[self._k_pos] = to_drjit(mi.Float, pos, np.float32)
        if not same_topology:  # unchanged faces: Mitsuba skips its edge rebuild
            p[self._k_faces] = to_drjit(mi.UInt32, fac, np.uint32)
            self._faces = faces.copy()
        p[self._k_color] = to_drjit(mi.Float, col, np.float32)
        # Gradients are enabled after the update: with them on, Mitsuba would also redo
        # its indirect-silhouette edge distribution (and, on a topology change, its
        # directed-edge table), which the MeshRenderer's own edge table makes unused, and
        # record its normals' computation (redone in _flush_normals, once a step).
        # Measured at 307k vertices: one 3F-wide kernel, ~0.15 s of each update.
        p.update()
        self.bvh_builds += 1
        self.bvh_offset = 0.0
        self._bvh_at = positions.copy() if self.bvh_slack > 0 else None
        self._bvh_buffer = dr.detach(self._get(self._k_pos))  # the memory Embree points to
        if requires_grad:
            dr.enable_grad(self._get(self._k_pos))
            dr.enable_grad(self._get(self._k_color))
        self._detach_normals(requires_grad)
        self.n_vertices, self.n_faces = n_v, n_f
        self.vertex_capacity, self.face_capacity = vcap, fcap
        self.requires_grad = requires_grad
        if requires_grad:
            self._update_edges(faces, table)

    def _get(self, key: str):
        """The mesh's member behind ``key`` (without SceneParameters' change tracking)."""
        ref, value_type, node, _ = self.params.properties[key]
        return self.params.get_property(ref, value_type, node)

    def _put(self, key: str, value) -> None:
        """Write ``value`` into the mesh's member behind ``key`` without marking it dirty:
        the next ``params.update()`` does not see it (no BVH build, no normals)."""
        ref, value_type, _, _ = self.params.properties[key]
        self.params.set_property(ref, value_type, value)

    @property
    def lag(self) -> tuple | None:
        """(mesh shape, ``bvh_offset``, ``across``) while the BVH lags the positions,
        else None (the integrator's ``lagging`` argument)."""
        if not self.bvh_offset > 0:
            return None
        return self.scene.shapes()[0], self.bvh_offset, self.across

    def edge_source(self) -> tuple:
        """The ``edges`` argument of the integrator's silhouette sampling: (mesh, positions,
        edge table rows), and the positions the BVH was built from while it lags them."""
        out = (self.scene.shapes()[0], self.positions_var, self.edges)
        return out + (self._bvh_buffer,) if self.bvh_offset > 0 else out

    def bvh_anchor(self, faces: np.ndarray) -> np.ndarray | None:
        """The (V, 3) positions the BVH was built from, when the next differentiable
        update of ``faces`` may keep it (:meth:`update`), else None. A checkpoint keeps
        them, and a resumed run builds its BVH there (``set_mesh`` of these positions)
        so that its next step renders as the interrupted run's would have."""
        if self._bvh_at is None or not self.requires_grad or self._faces is None:
            return None
        if self._faces.shape != np.shape(faces) or not np.array_equal(self._faces, faces):
            return None
        return self._bvh_at

    def _bvh_holds(self, positions: np.ndarray) -> bool:
        """Whether the BVH of the last build still serves ``positions`` (same topology):
        no vertex is farther than ``BVH_OUTLIER_FACTOR`` times ``bvh_slack`` from where
        the BVH was built, and at most a ``BVH_OUTLIER_SHARE`` of them farther than
        ``bvh_slack``."""
        at = self._bvh_at
        if not self.bvh_slack > 0 or at is None or at.shape != positions.shape:
            return False
        if self.n_faces < self.bvh_min_faces:
            return False
        d = positions - at
        d2 = np.einsum("ij,ij->i", d, d)
        offset = math.sqrt(float(d2.max()))
        if offset > BVH_OUTLIER_FACTOR * self.bvh_slack:
            return False
        if np.count_nonzero(d2 > self.bvh_slack**2) > BVH_OUTLIER_SHARE * len(d2):
            return False
        self.bvh_offset = offset
        return True

    def _move(self, positions: np.ndarray, colors: np.ndarray, requires_grad: bool) -> None:
        """A same-topology update that keeps the BVH of the last build (see :meth:`update`).

        The mesh gets the new positions, colours and vertex normals (those of Mitsuba's
        update, :func:`mesh_vertex_normals`) without Mitsuba's update, which would build
        the BVH again. Embree keeps its own copy of the triangles of the last build, so
        rays find the faces they hit there, and the integrator moves each hit onto the
        current triangles (its ``lagging`` argument, :attr:`lag`).
        """
        import drjit as dr

        mi = self.mi
        pos, _, col = pad_mesh(positions, None, colors, self.vertex_capacity, self.face_capacity)
        pos_var = to_drjit(mi.Float, pos, np.float32)
        col_var = to_drjit(mi.Float, col, np.float32)
        normals = mesh_vertex_normals(mi, pos_var, self._get(self._k_faces), self.vertex_capacity)
        dr.eval(normals)
        if requires_grad:
            dr.enable_grad(pos_var)
            dr.enable_grad(col_var)
        self._put(self._k_pos, pos_var)
        self._put(self._k_color, col_var)
        self._put(self._k_normals, normals)
        self._detach_normals(requires_grad)
        self.bvh_kept += 1

    def _detach_normals(self, requires_grad: bool) -> None:
        """Let the mesh render with a copy of its vertex normals that is an AD leaf.

        Mitsuba computes the normals from the positions in ``params.update()`` (without
        gradients, see :meth:`update`). The views of one update accumulate dL/dnormals on
        the leaf and :meth:`_flush_normals` back-propagates it through the same
        computation once (attached normals in every view's graph would traverse all faces
        in each backward pass: on the cup scene, 45k faces 128^2, 2.1 ms of a view's
        9.5 ms interior backward).

        The leaf is written into the mesh's buffer without marking the parameter dirty:
        an update whose keys include ``vertex_normals`` makes Mitsuba keep the given
        normals instead of recomputing them from the new positions.
        """
        import drjit as dr

        self._normals = None
        if not requires_grad:
            return
        buffer = self._get(self._k_normals)  # a view of the mesh's member
        leaf = dr.detach(type(buffer)(buffer))  # a handle of its own
        dr.enable_grad(leaf)
        self._put(self._k_normals, leaf)
        self._normals = leaf

    def _flush_normals(self) -> None:
        """Add dL/dnormals (accumulated on the normals leaf) to dL/dpositions, once."""
        import drjit as dr

        if self._normals is None:
            return
        leaf = self._normals
        with dr.resume_grad():
            attached = mesh_vertex_normals(
                self.mi, self.positions_var, self._get(self._k_faces), self.vertex_capacity
            )
            dr.set_grad(attached, dr.grad(leaf))
            dr.enqueue(dr.ADMode.Backward, attached)
            dr.traverse(dr.ADMode.Backward, flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput)
        dr.clear_grad(leaf)

    def grad_vars(self) -> list:
        """The AD leaves that accumulate gradients (positions, colours, normals if any)."""
        extra = [] if self._normals is None else [self._normals]
        return [self.positions_var, self.colors_var, *extra]

    def _update_edges(self, faces: np.ndarray, table: EdgeTable | None = None) -> None:
        """Rebuild the silhouette edge table when the topology or the capacities change.

        Padding edges are zero-length edges on the sink vertex (never silhouettes).
        """
        mi = self.mi
        key = (self.vertex_capacity, self.face_capacity, len(faces))
        if self._edge_key is not None and self._edge_key[0] == key:
            if np.array_equal(self._edge_key[1], faces):
                return
        if table is None:
            table = edge_table(np.asarray(faces, dtype=np.int64), self.vertex_capacity)
        rows = silhouette_edge_table(faces, table)
        self.across = to_drjit(mi.UInt32, face_across(table, self.face_capacity), np.uint32)
        ecap = choose_capacity(rows.shape[1], self.edge_capacity or None, self.growth)
        table = np.empty((5, ecap), np.uint32)
        table[:4] = self.vertex_capacity - 1
        table[4] = 3 * (self.face_capacity - 1)
        table[:, : rows.shape[1]] = rows
        self.edges = [to_drjit(mi.UInt32, row, np.uint32) for row in table]
        self.edge_capacity = ecap
        self._edge_key = (key, faces.copy())

    def update_colors(self, colors: np.ndarray) -> None:
        """Replace only the vertex colours (same V; no BVH rebuild)."""
        import drjit as dr

        colors = np.asarray(colors, dtype=np.float64)
        if colors.shape != (self.n_vertices, 3):
            raise ValueError(f"colors: expected shape ({self.n_vertices}, 3), got {colors.shape}")
        col = np.zeros((self.vertex_capacity, 3), np.float32)
        col[: self.n_vertices] = colors
        var = to_drjit(self.mi.Float, col, np.float32)
        if self.requires_grad:
            dr.enable_grad(var)
        self._put(self._k_color, var)  # Mitsuba's update has nothing to redo for colours

    @property
    def positions_var(self):
        """The (Vc*3,) Dr.Jit buffer of vertex positions (AD leaf when requires_grad)."""
        return self._get(self._k_pos)

    @property
    def colors_var(self):
        """The (Vc*3,) Dr.Jit buffer of vertex colours (AD leaf when requires_grad)."""
        return self._get(self._k_color)

    def gradients(self, reset: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Accumulated (V, 3) dL/dpositions and (V, 3) dL/dcolors as float64 numpy."""
        import drjit as dr

        if self.scene is None:
            raise RuntimeError("MeshScene.gradients(): no mesh was set")
        self._flush_normals()
        out = []
        for var in (self.positions_var, self.colors_var):
            if dr.grad_enabled(var):
                g = dr.grad(var).numpy().reshape(-1, 3)[: self.n_vertices].astype(np.float64)
                if reset:
                    dr.clear_grad(var)
            else:
                g = np.zeros((self.n_vertices, 3))
            out.append(g)
        # Coincident vertices (zero-length edges) make the smooth-normal derivative 0/0 at
        # the vertices of that face; such rows carry no usable direction and are dropped.
        for k, g in enumerate(out):
            bad = nonfinite_rows(g)
            if bad.any():
                g[bad] = 0.0
                self.nonfinite_rows[k] += int(bad.sum())
        return out[0], out[1]
