"""One Gaussian per mesh vertex (DESIGN.md §9), numpy only (layer 4).

Frame of vertex i (columns of its rotation matrix):

- v1 = the unit vertex normal (area-weighted),
- v2 = the unit projection onto the tangent plane of the longest incident edge (its
  "anchor" edge; ties go to the smaller neighbour index),
- v3 = v1 × v2 (so the frame is right-handed).

Scales: s2 = the length of that projection (along v2), s3 = the mean projected length of
all incident edges (along v3), s1 = (s2 + s3) / 2; the standard deviations written are
``scale_factor`` times these.

**Normal-axis convention.** Giving s1 to the normal axis (``normal_scale="mean"``) makes
round blobs that reach ~3·s1 off the surface: silhouettes swell by about an edge length and
colours bleed through thin parts. The default gives the normal axis a fraction of s3
(``normal_scale=0.1``: surfels 10x thinner than wide), which renders a closed, thin shell
that follows the mesh; ``scripts/check_binding.py`` measures both conventions.

**Scale factor (our deviation from DESIGN §9).** With standard deviations equal to the
edge lengths (``scale_factor=1``) each Gaussian's half-maximum footprint spans about two
edge rings: renders are blurred and silhouettes get a halo. Measured with
``scripts/check_binding.py`` on the generated scenes (GT meshes, 8 views, 256², PSNR of the
Gaussian render against the mesh render; band / bumpy / cup): DESIGN's literal setting
(s1 on the normal, factor 1) 14.2 / 14.7 / 14.5 dB; thin normal, factor 1: 22.5 / 20.2 /
17.5 dB; factor 0.6: 28.8 / 26.7 / 23.1 dB; factor 0.5 (default): 31.0 / 29.2 / 25.3 dB,
mean alpha inside the silhouette 0.993 in all cases (the renderer stops rays at
transmittance 0.01). Smaller factors open holes on coarse meshes: on a 162-vertex
icosphere the coverage is 0.994 / 0.989 / 0.947 at 0.6 / 0.5 / 0.4.

Appearance: opacity 0.9, SH DC = (colour − 0.5) / C0 with colour the vertex ``color``
(0.5 grey without one), all higher SH coefficients zero; material columns
(``base_color``, ``roughness``, ``metallic``) ride along as extra PLY fields. Vertices that
no face references get opacity 0 (they are not on the surface) so the binding stays
one-to-one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import unique_edges, vertex_normals
from ..io.gaussian_ply import SH_C0, Gaussians, matrix_to_quat
from ..mesh import Mesh

DEFAULT_OPACITY = 0.9
DEFAULT_NORMAL_SCALE = 0.1
DEFAULT_SCALE_FACTOR = 0.5
MATERIAL_ATTRS = ("base_color", "roughness", "metallic")


@dataclass
class VertexFrames:
    """Per-vertex binding frames of a mesh.

    Attributes:
        rotations: (V, 3, 3) columns (normal, anchor tangent, normal × tangent).
        s2: (V,) projected length of the anchor edge.
        s3: (V,) mean projected length of the incident edges.
        anchors: (V,) int64 neighbour vertex of the anchor edge (-1: no incident edge).
    """

    rotations: np.ndarray
    s2: np.ndarray
    s3: np.ndarray
    anchors: np.ndarray

    def scales(
        self, normal_scale: float | str = DEFAULT_NORMAL_SCALE, scale_factor: float = 1.0
    ) -> np.ndarray:
        """(V, 3) standard deviations along (normal, v2, v3) for a normal-axis convention.

        Args:
            normal_scale: ``"mean"`` puts s1 = (s2 + s3)/2 on the normal axis; a float f
                puts f·s3 there.
            scale_factor: multiplies all three.
        """
        if not float(scale_factor) > 0:
            raise ValueError(f"scale_factor must be > 0, got {scale_factor}")
        if isinstance(normal_scale, str):
            if normal_scale != "mean":
                raise ValueError(f"normal_scale must be 'mean' or a number, got {normal_scale!r}")
            sn = 0.5 * (self.s2 + self.s3)
        else:
            if not float(normal_scale) > 0:
                raise ValueError(f"normal_scale must be > 0, got {normal_scale}")
            sn = float(normal_scale) * self.s3
        return float(scale_factor) * np.stack([sn, self.s2, self.s3], axis=1)


def _any_perpendicular(n: np.ndarray) -> np.ndarray:
    """(K, 3) unit vectors perpendicular to the unit rows of ``n``."""
    axis = np.eye(3)[np.argmin(np.abs(n), axis=1)]  # least aligned coordinate axis
    t = axis - (axis * n).sum(1, keepdims=True) * n
    return t / np.linalg.norm(t, axis=1, keepdims=True)


def vertex_frames(
    positions: np.ndarray, faces: np.ndarray, anchors: np.ndarray | None = None
) -> VertexFrames:
    """Binding frames and edge-length scales of every vertex.

    Args:
        positions: (V, 3) vertex positions.
        faces: (F, 3) int64 triangles.
        anchors: (V,) neighbour vertex to take v2 from; None picks the longest projected
            incident edge. Deformation passes the rest pose's anchors so the frames follow
            the same edges (and a rigid motion moves them rigidly, ties included).

    Returns:
        The frames; vertices without a normal get (0, 0, 1), vertices without a usable
        edge the mesh's mean projected edge length as s2 and s3.
    """
    positions = np.asarray(positions, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    V = len(positions)
    normals = vertex_normals(positions, faces) if len(faces) else np.zeros((V, 3))
    no_normal = np.linalg.norm(normals, axis=1) < 0.5
    normals[no_normal] = (0.0, 0.0, 1.0)

    edges, _ = unique_edges(faces) if len(faces) else (np.zeros((0, 2), np.int64), None)
    src = np.concatenate([edges[:, 0], edges[:, 1]])  # (2E,) half-edges src -> dst
    dst = np.concatenate([edges[:, 1], edges[:, 0]])
    vec = positions[dst] - positions[src]
    n_src = normals[src]
    proj = vec - (vec * n_src).sum(1, keepdims=True) * n_src  # (2E, 3) tangent projection
    plen = np.linalg.norm(proj, axis=1)
    count = np.bincount(src, minlength=V)
    s3 = np.bincount(src, weights=plen, minlength=V) / np.maximum(count, 1)

    if anchors is None:
        order = np.lexsort((dst, -plen, src))  # by vertex, longest first, then index
        first = np.searchsorted(src[order], np.arange(V))
        has = count > 0
        anchors = np.full(V, -1, dtype=np.int64)
        anchors[has] = dst[order[first[has]]]
    else:
        anchors = np.asarray(anchors, dtype=np.int64)
        if anchors.shape != (V,):
            raise ValueError(f"anchors must have shape (V={V},), got {anchors.shape}")
    has = anchors >= 0
    tangent = np.zeros((V, 3))
    a_vec = positions[anchors[has]] - positions[has]
    tangent[has] = a_vec - (a_vec * normals[has]).sum(1, keepdims=True) * normals[has]
    s2 = np.linalg.norm(tangent, axis=1)
    ok = s2 > 1e-12 * max(1.0, float(np.abs(positions).max(initial=0.0)))
    tangent[ok] /= s2[ok, None]
    tangent[~ok] = _any_perpendicular(normals[~ok])

    fallback = float(plen.mean()) if len(plen) else 1.0
    lonely = (count == 0) | ~ok  # no edge, or all edges along the normal
    s2 = np.where(lonely, fallback, s2)
    s3 = np.where(lonely, fallback, s3)
    rotations = np.stack([normals, tangent, np.cross(normals, tangent)], axis=2)
    return VertexFrames(rotations, s2, s3, anchors)


def bind_gaussians(
    mesh: Mesh,
    opacity: float = DEFAULT_OPACITY,
    normal_scale: float | str = DEFAULT_NORMAL_SCALE,
    scale_factor: float = DEFAULT_SCALE_FACTOR,
    sh_degree: int = 3,
    extra_attrs: tuple[str, ...] = MATERIAL_ATTRS,
) -> Gaussians:
    """One Gaussian per vertex of ``mesh`` (Gaussian i belongs to vertex i).

    Args:
        mesh: the mesh; ``attrs["color"]`` (V, 3) gives the SH DC colour.
        opacity: opacity of every Gaussian on the surface.
        normal_scale: normal-axis convention, see :meth:`VertexFrames.scales`.
        scale_factor: standard deviation / edge length (1 = DESIGN §9 literally; see the
            module doc for the measured default).
        sh_degree: SH degree of the output (higher coefficients are zero).
        extra_attrs: mesh attribute columns copied to ``Gaussians.extra`` when present.

    Returns:
        Gaussians with N = mesh.V.
    """
    if not 0.0 <= opacity <= 1.0:
        raise ValueError(f"opacity must lie in [0, 1], got {opacity}")
    if sh_degree < 0:
        raise ValueError(f"sh_degree must be >= 0, got {sh_degree}")
    frames = vertex_frames(mesh.positions, mesh.faces)
    V = mesh.V
    color = mesh.attrs.get("color")
    color = np.full((V, 3), 0.5) if color is None else np.clip(color[:, :3], 0.0, 1.0)
    sh = np.zeros((V, (sh_degree + 1) ** 2, 3))
    sh[:, 0] = (color - 0.5) / SH_C0
    used = np.zeros(V, dtype=bool)
    used[mesh.faces.ravel()] = True
    return Gaussians(
        means=mesh.positions.copy(),
        scales=frames.scales(normal_scale, scale_factor),
        quats=matrix_to_quat(frames.rotations),
        opacities=np.where(used, float(opacity), 0.0),
        sh=sh,
        extra={k: mesh.attrs[k].copy() for k in extra_attrs if k in mesh.attrs},
        normals=frames.rotations[:, :, 0].copy(),
    )
