"""The project's one camera representation (numpy only).

Conventions (all loaders convert to these):

- ``c2w`` is a 4x4 camera-to-world matrix in **OpenCV axes**: +x right, +y down, +z forward.
- Intrinsics ``fx, fy, cx, cy`` are in pixels on continuous image coordinates whose origin
  is the **top-left corner** of the top-left pixel, so that pixel (i, j) has its centre at
  (i + 0.5, j + 0.5). OpenCV/DTU matrices use pixel-centre origin (add 0.5 to cx, cy);
  COLMAP already uses ours; NeRF's ``cx = W/2`` is the image centre in ours.
- ``near``/``far`` bound the depth range used by the renderer.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class Camera:
    """A pinhole camera.

    Attributes:
        fx, fy: focal lengths in pixels.
        cx, cy: principal point in pixels (corner-origin coordinates, see module doc).
        width, height: image size in pixels.
        c2w: (4, 4) camera-to-world, OpenCV axes.
        near, far: clip distances along the view axis.
        name: an identifier (usually the image file stem).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    c2w: np.ndarray
    near: float = 0.01
    far: float = 1000.0
    name: str = ""

    def __post_init__(self) -> None:
        c2w = np.asarray(self.c2w, dtype=np.float64)
        if c2w.shape != (4, 4) or not np.isfinite(c2w).all():
            raise ValueError(f"camera {self.name!r}: c2w must be a finite 4x4 matrix")
        object.__setattr__(self, "c2w", c2w)
        for f in ("fx", "fy", "cx", "cy", "near", "far"):
            v = float(getattr(self, f))
            if not np.isfinite(v):
                raise ValueError(f"camera {self.name!r}: {f} is not finite")
            object.__setattr__(self, f, v)
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"camera {self.name!r}: focal lengths must be > 0")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError(f"camera {self.name!r}: width/height must be > 0")
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    # -- matrices -------------------------------------------------------------------
    @property
    def K(self) -> np.ndarray:  # noqa: N802
        """(3, 3) intrinsics in corner-origin pixel coordinates."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def w2c(self) -> np.ndarray:
        return np.linalg.inv(self.c2w)

    @property
    def center(self) -> np.ndarray:
        return self.c2w[:3, 3].copy()

    @property
    def forward(self) -> np.ndarray:
        return self.c2w[:3, 2].copy()

    # -- projection -----------------------------------------------------------------
    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world points -> (N, 3) camera-space points (z = depth along the view axis)."""
        w2c = self.w2c
        return points @ w2c[:3, :3].T + w2c[:3, 3]

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project (N, 3) world points.

        Returns:
            uv: (N, 2) pixel coordinates (corner origin); depth: (N,) camera-space z.
        """
        pc = self.to_camera(np.asarray(points, dtype=np.float64))
        z = pc[:, 2]
        zs = np.where(np.abs(z) > 1e-12, z, 1e-12)
        u = self.fx * pc[:, 0] / zs + self.cx
        v = self.fy * pc[:, 1] / zs + self.cy
        return np.stack([u, v], axis=1), z

    def in_view(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: the (N, 3) world points lie in front of ``near`` and inside the image."""
        uv, z = self.project(points)
        return (
            (z > self.near)
            & (uv[:, 0] >= 0)
            & (uv[:, 0] < self.width)
            & (uv[:, 1] >= 0)
            & (uv[:, 1] < self.height)
        )

    def pixel_rays(self) -> tuple[np.ndarray, np.ndarray]:
        """World-space rays through every pixel centre.

        Returns:
            origins: (H*W, 3); directions: (H*W, 3) unit, row-major (y then x).
        """
        j, i = np.mgrid[0 : self.height, 0 : self.width]
        x = (i.ravel() + 0.5 - self.cx) / self.fx
        y = (j.ravel() + 0.5 - self.cy) / self.fy
        d = np.stack([x, y, np.ones_like(x)], axis=1) @ self.c2w[:3, :3].T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = np.broadcast_to(self.center, d.shape).copy()
        return o, d

    # -- transforms -----------------------------------------------------------------
    def scaled(self, factor: float) -> Camera:
        """The same camera for an image resized by ``factor`` (e.g. 0.5 = half size)."""
        w = int(round(self.width * factor))
        h = int(round(self.height * factor))
        sx, sy = w / self.width, h / self.height
        return replace(
            self,
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=self.cx * sx,
            cy=self.cy * sy,
            width=w,
            height=h,
        )

    def with_c2w(self, c2w: np.ndarray) -> Camera:
        return replace(self, c2w=np.asarray(c2w, dtype=np.float64))

    def in_units(self, s: float) -> Camera:
        """The same camera for the scene in world units × ``s``: its centre and clip
        distances scale, its orientation and intrinsics do not."""
        c2w = self.c2w.copy()
        c2w[:3, 3] *= s
        return replace(self, c2w=c2w, near=self.near * s, far=self.far * s)


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 1.0, 0.0)) -> np.ndarray:
    """(4, 4) OpenCV-axes camera-to-world looking from ``eye`` at ``target``."""
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)  # right = forward × up (OpenCV: x right, y down)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0, 0, 1.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, z, eye
    return m


def orbit_cameras(
    count: int,
    radius: float,
    width: int,
    height: int,
    fov_deg: float = 40.0,
    center: np.ndarray = (0.0, 0.0, 0.0),
    elevations_deg: tuple[float, ...] = (-20.0, 15.0, 45.0),
    seed: int = 0,
) -> list[Camera]:
    """``count`` cameras on a sphere around ``center`` (rings at the given elevations, y up)."""
    rng = np.random.default_rng(seed)
    center = np.asarray(center, dtype=np.float64)
    f = 0.5 * width / np.tan(np.radians(fov_deg) / 2)
    cams = []
    for k in range(count):
        elev = np.radians(elevations_deg[k % len(elevations_deg)])
        azim = 2 * np.pi * k / count + rng.uniform(-0.05, 0.05)
        eye = center + radius * np.array(
            [np.cos(elev) * np.sin(azim), np.sin(elev), np.cos(elev) * np.cos(azim)]
        )
        cams.append(
            Camera(
                f,
                f,
                width / 2,
                height / 2,
                width,
                height,
                look_at(eye, center),
                near=radius * 0.05,
                far=radius * 4,
                name=f"view_{k:03d}",
            )
        )
    return cams


def require_in_view(points: np.ndarray, cameras: list[Camera], source: str) -> None:
    """Raise InputError unless some of the (N, 3) ``points`` lie in some camera's view.

    A mesh outside every frustum gets no gradient at all: refining it would silently return
    the input (typically a mesh in another coordinate frame than the cameras).
    """
    pts = np.asarray(points, dtype=np.float64)
    if any(c.in_view(pts).any() for c in cameras):
        return
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centers = np.array([c.center for c in cameras])
    raise InputError(
        f"{source}: no vertex lies inside any of the {len(cameras)} camera views (mesh box "
        f"{np.round(lo, 3).tolist()} to {np.round(hi, 3).tolist()}, cameras around "
        f"{np.round(centers.mean(axis=0), 3).tolist()}); expected the mesh in the capture's "
        "world frame"
    )
