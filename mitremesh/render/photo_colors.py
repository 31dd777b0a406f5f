"""Vertex colours from photos under one visibility rule (layer 6, numpy out).

**The visibility rule.** A vertex takes colour from a view when it

- projects inside the image and lies beyond the camera's ``near`` plane,
- faces the camera (cosine between its normal and the direction to the camera above
  :data:`FACING_MIN`),
- lies inside the view's mask, where there is one (mask signed distance > 0 pixels), and
- is not occluded by the mesh (the caller's ray test: a renderer's
  :meth:`~mitremesh.render.renderer.MeshRenderer.visibility` or a
  :class:`~mitremesh.render.raycast.MeshRaycaster`).

It is weighted by that cosine (head-on observations count more) times
``clip(signed distance - 0.5, 1e-3, 1)`` (within a pixel of the silhouette a bilinear lookup
mixes in the background). Colours are weighted means of bilinear photo lookups.
:func:`photo_colors` returns the colours and, per vertex, the number of views that saw it;
what a vertex seen by none gets is the caller's choice (:func:`fill_unseen`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..density import sample_bilinear_xy
from ..errors import InputError
from ..geometry import vertex_normals
from ..io.camera import Camera
from ..io.images import mask_signed_distance

#: Smallest cosine between a vertex normal and the direction to the camera that counts as
#: seen (grazing views smear the photo along the surface).
FACING_MIN = 0.05


def view_weights(
    positions: np.ndarray,
    normals: np.ndarray,
    camera: Camera,
    mask: np.ndarray | None,
    visible: Callable[[np.ndarray], np.ndarray],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The visibility rule of the module doc for one view.

    Args:
        positions: (V, 3) vertices; normals: (V, 3) unit vertex normals.
        camera: the view's camera; mask: (H, W) bool or None.
        visible: ``visible(idx) -> (len(idx),) bool``, the occlusion test of the candidate
            vertices ``idx``.

    Returns:
        idx: (N,) int64 vertices that see the view; uv: (N, 2) their pixel coordinates;
        weight: (N,) float64 > 0.
    """
    uv, z = camera.project(positions)
    to_cam = camera.center - positions
    cos = np.einsum("ij,ij->i", normals, to_cam) / np.maximum(np.linalg.norm(to_cam, axis=1), 1e-12)
    ok = (z > camera.near) & (cos > FACING_MIN)
    ok &= (uv[:, 0] >= 0) & (uv[:, 0] < camera.width) & (uv[:, 1] >= 0)
    ok &= uv[:, 1] < camera.height
    idx = np.flatnonzero(ok)
    w = cos[idx]
    if mask is not None and idx.size:
        sd = sample_bilinear_xy(mask_signed_distance(mask), uv[idx, 0], uv[idx, 1])
        keep = sd > 0
        idx, w = idx[keep], w[keep] * np.clip(sd[keep] - 0.5, 1e-3, 1.0)
    if idx.size:
        seen = np.asarray(visible(idx), dtype=bool)
        idx, w = idx[seen], w[seen]
    return idx, uv[idx], w.astype(np.float64)


def photo_colors(
    positions: np.ndarray,
    faces: np.ndarray,
    cameras: Sequence[Camera],
    images: Sequence[np.ndarray],
    masks: Sequence[np.ndarray | None] | None,
    visible: Callable[[int, np.ndarray], np.ndarray],
    transfer: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean photo colour of each vertex over the views that see it.

    Args:
        positions: (V, 3); faces: (F, 3) (for the vertex normals).
        cameras, images, masks: per view; images (H, W, >=3) float, masks (H, W) bool or
            None (``masks`` None = no masks).
        visible: ``visible(k, idx) -> (len(idx),) bool``, the occlusion test of candidate
            vertices ``idx`` in view ``k``.
        transfer: applied to each image's RGB first (e.g. sRGB -> linear), or None.

    Returns:
        colors: (V, 3) float64 in [0, 1], NaN where no view sees the vertex;
        seen: (V,) int64 number of views that saw each vertex.
    """
    pos = np.asarray(positions, dtype=np.float64)
    nrm = vertex_normals(pos, np.asarray(faces, dtype=np.int64))
    return point_colors(pos, nrm, cameras, images, masks, visible, transfer)


def point_colors(
    points: np.ndarray,
    normals: np.ndarray,
    cameras: Sequence[Camera],
    images: Sequence[np.ndarray],
    masks: Sequence[np.ndarray | None] | None,
    visible: Callable[[int, np.ndarray], np.ndarray],
    transfer: Callable[[np.ndarray], np.ndarray] | None = None,
    resolution_weight: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`photo_colors` of surface points with given unit normals (e.g. texels).

    Args:
        points: (N, 3); normals: (N, 3) unit normals; other arguments as
            :func:`photo_colors` (``visible(k, idx)`` tests points ``idx``).
        resolution_weight: also weight each view by ``(fx / z)²``, the photo pixels per
            unit area at the point (closer and longer-lens views resolve more detail).

    Returns:
        colors: (N, 3) float64 in [0, 1], NaN where no view sees the point;
        seen: (N,) int64 number of views that saw each point.
    """
    if len(cameras) != len(images):
        raise InputError(f"colours: {len(images)} images for {len(cameras)} cameras")
    masks = [None] * len(cameras) if masks is None else list(masks)
    pos = np.asarray(points, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    acc = np.zeros((len(pos), 3))
    wsum = np.zeros(len(pos))
    seen = np.zeros(len(pos), dtype=np.int64)
    for k, (cam, img, mask) in enumerate(zip(cameras, images, masks)):
        img = np.asarray(img)
        if img.shape[:2] != (cam.height, cam.width):
            raise InputError(
                f"colours: image of view {cam.name!r} has shape {img.shape}, "
                f"expected {(cam.height, cam.width)}"
            )
        idx, uv, w = view_weights(pos, nrm, cam, mask, lambda i, k=k: visible(k, i))
        if idx.size == 0:
            continue
        if resolution_weight:
            w = w * (cam.fx / cam.to_camera(pos[idx])[:, 2]) ** 2
        rgb = img[..., :3] if transfer is None else transfer(img[..., :3])
        col = sample_bilinear_xy(np.asarray(rgb, dtype=np.float32), uv[:, 0], uv[:, 1])
        acc[idx] += w[:, None] * col
        wsum[idx] += w
        seen[idx] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        colors = np.where(wsum[:, None] > 0, acc / wsum[:, None], np.nan)
    return np.clip(colors, 0.0, 1.0), seen


def fill_unseen(colors: np.ndarray, seen: np.ndarray, default: float | None = None) -> np.ndarray:
    """``colors`` (V, 3) with the rows of vertices seen by no view (``seen`` (V,) == 0) set
    to ``default`` (grey level), or to the mean colour of the seen vertices when None."""
    out = np.array(colors, dtype=np.float64)
    unseen = seen == 0
    if not unseen.any():
        return out
    if default is None:
        if unseen.all():
            raise ValueError("colours: no vertex is visible in any photo")
        default = out[~unseen].mean(axis=0)
    out[unseen] = default
    return out


def coverage(seen: np.ndarray) -> dict[str, float]:
    """Vertices seen by no view and by fewer than two, from ``seen`` (V,) view counts.

    Returns:
        ``vertices``, ``unseen``, ``seen_once`` (counts), ``unseen_fraction`` and
        ``below_two_fraction`` (fractions of all vertices), JSON-ready.
    """
    n = max(len(seen), 1)
    unseen = int((seen == 0).sum())
    once = int((seen == 1).sum())
    return {
        "vertices": int(len(seen)),
        "unseen": unseen,
        "seen_once": once,
        "unseen_fraction": unseen / n,
        "below_two_fraction": (unseen + once) / n,
    }
