"""Camera -> Mitsuba sensor conversion that projects exactly like :meth:`Camera.project`."""

from __future__ import annotations

import logging

import numpy as np

from ..io.camera import Camera

log = logging.getLogger(__name__)

# OpenCV camera axes (x right, y down) -> Mitsuba camera axes (x left, y up), z forward.
_CV_TO_MI = np.diag([-1.0, -1.0, 1.0, 1.0])


def sensor_to_world(cam: Camera) -> np.ndarray:
    """(4, 4) Mitsuba ``to_world`` of ``cam``."""
    return cam.c2w @ _CV_TO_MI


def sensor_dict(
    cam: Camera,
    spp: int = 1,
    film: dict | None = None,
    sampler: str = "independent",
) -> dict:
    """A ``mi.load_dict`` description of a perspective sensor equal to ``cam``.

    Mitsuba's perspective sensor has square pixels; when ``fx != fy`` the vertical focal
    length is approximated by ``fx`` (a warning gives the resulting error at the image edge).
    The principal point maps to ``principal_point_offset_x/y`` (fractions of the film size,
    measured: an offset of +0.1 moves the principal point 0.1·W to the left).
    """
    import mitsuba as mi

    if abs(cam.fx - cam.fy) > 1e-6 * cam.fx:
        err = abs(cam.fy - cam.fx) / cam.fy * 0.5 * cam.height
        if err > 0.05:
            log.warning(
                "camera %s: fx=%.3f != fy=%.3f; Mitsuba uses square pixels, up to %.2f px "
                "vertical error at the image border",
                cam.name,
                cam.fx,
                cam.fy,
                err,
            )
    fov = float(np.degrees(2.0 * np.arctan(0.5 * cam.width / cam.fx)))
    film_desc = {
        "type": "hdrfilm",
        "width": cam.width,
        "height": cam.height,
        "rfilter": {"type": "box"},
        "pixel_format": "rgb",
        "sample_border": True,
    }
    if film:
        film_desc.update(film)
    return {
        "type": "perspective",
        "fov": fov,
        "fov_axis": "x",
        "principal_point_offset_x": (0.5 * cam.width - cam.cx) / cam.width,
        "principal_point_offset_y": (0.5 * cam.height - cam.cy) / cam.height,
        "near_clip": cam.near,
        "far_clip": cam.far,
        "to_world": mi.ScalarTransform4f(sensor_to_world(cam).tolist()),
        "sampler": {"type": sampler, "sample_count": int(spp)},
        "film": film_desc,
    }


def load_sensor(cam: Camera, spp: int = 1, film: dict | None = None):
    """A loaded ``mi.Sensor`` for ``cam`` (needs a variant set, see ``backend.ensure``)."""
    import mitsuba as mi

    return mi.load_dict(sensor_dict(cam, spp=spp, film=film))
