"""A procedural lat-long sky, the fallback light when no environment map file exists."""

from __future__ import annotations

import numpy as np


def sky_envmap(width: int = 256, sun_elevation_deg: float = 35.0, sun_power: float = 40.0):
    """(H, W, 3) float32 procedural sky in Mitsuba's lat-long layout (row 0 = up).

    A blue-to-white gradient above the horizon, a brown ground below and a small warm sun
    disk, so shading has both soft and directional cues. Used when the shared env maps
    are absent.
    """
    h = width // 2
    theta = (np.arange(h) + 0.5) / h * np.pi  # polar angle from up
    phi = (np.arange(width) + 0.5) / width * 2 * np.pi
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    elev = np.pi / 2 - th
    sky = np.where(
        (elev > 0)[..., None],
        np.array([0.35, 0.55, 1.0]) * (1 - np.sin(np.clip(elev, 0, None)))[..., None]
        + np.array([0.9, 0.95, 1.0]) * np.sin(np.clip(elev, 0, None))[..., None] * 0.6,
        np.array([0.25, 0.2, 0.15]) * (0.6 + 0.4 * np.cos(elev))[..., None],
    )
    d = np.stack([np.sin(th) * np.cos(ph), np.cos(th), np.sin(th) * np.sin(ph)], axis=-1)
    se = np.radians(sun_elevation_deg)
    sun = np.array([np.cos(se), np.sin(se), 0.0])
    cosang = d @ sun
    sky = (
        sky + sun_power * np.array([1.0, 0.9, 0.75]) * (cosang > np.cos(np.radians(4.0)))[..., None]
    )
    return sky.astype(np.float32)
