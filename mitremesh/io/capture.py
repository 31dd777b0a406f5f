"""Captures: calibrated photos (+ masks) of one object, in any supported layout (layer 3).

:func:`index_capture` detects the layout of a folder and lists its files as a
:class:`CaptureIndex`; :func:`read_capture` loads an index into a :class:`Capture` whose
views hold image, mask and :class:`~mitremesh.io.camera.Camera`. Users call
:func:`mitremesh.load_capture` (:func:`mitremesh.pipeline.load_capture`), which does both:

=========================================================  ==========================
folder content                                             format
=========================================================  ==========================
``transforms.json`` or ``transforms_train.json`` (+test)   ``nerf`` (alpha = mask)
``sparse/0/cameras.{txt,bin}`` or ``cameras.{txt,bin}``     ``colmap`` (``images/``)
``cameras*.npz`` (``world_mat_i``/``scale_mat_i``)         ``dtu`` (NeuS layout)
``images/CameraRig.json`` + ``images/rgb/rgbNNNNNNN.png``  ``dtc`` (:mod:`.dtc`)
a ``.xml`` file                                            ``mitsuba`` scene (see below)
=========================================================  ==========================

Masks: NeRF alpha channels or ``masks/<image stem>.png`` beside ``images/``; COLMAP ``masks/<image name>``, ``masks/<image name>.png`` or
``masks/<image stem>.png`` beside ``images/``; DTU ``mask/`` folder or ``mask_<i>.png``
files next to the images; DTC ``maskNNNNNNN.png``; Mitsuba see
:mod:`mitremesh.render.scene_xml`.

Distorted COLMAP cameras (SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV) are undistorted on
load, images and masks through the same map onto the same pinhole camera
(:mod:`.undistort`); ``meta["undistorted"]`` lists those views.

Units: ``meta["scene_scale"]`` is the median camera-to-object distance in the capture's own
units (:mod:`.units`); settings are relative to the scene size, so no rescaling is done.

Colour: ``meta["color_space"]`` says what the view pixels hold: ``"srgb"`` (8/16-bit
PNG/JPG photos are kept as stored, which is sRGB for real photos, and float EXR photos are
sRGB-encoded on load) or ``"linear"`` when the capture declares it (``"color_space":
"linear"`` in its ``scene.json`` or transforms file, as generated scenes do). Vertex colours
are fitted in this space, so for photos they are sRGB values that viewers show as the photos.

Every camera must have its image and, for DTU, every image its camera: a mismatch is an
:class:`InputError` unless ``skip_missing`` drops the cameras that have no image. A mask
that selects no pixel is an :class:`InputError` naming its file.

Split: a NeRF ``transforms_test.json`` or top-level ``"held_out"`` list gives ``test_ids``;
otherwise every 8th view (index % 8 == 0) is a test view, as in 3DGS.

Pixels are made square on load when ``fx != fy`` (DTU): the rows are resampled about the
principal point so that ``fy == fx`` (Mitsuba's sensor has square pixels), and the camera
is updated to match; ``meta["row_scale"]`` records the factor per view.

Mitsuba scenes are read by the render layer, which needs Mitsuba: this module only
recognizes a ``.xml`` path; :func:`mitremesh.render.scene_xml.index_scene` builds its
:class:`CaptureIndex`, and :func:`mitremesh.pipeline.load_capture` dispatches to it.
"""

from __future__ import annotations

import json
import logging
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import InputError
from . import cameras as camfmt
from . import colmap, dtc
from .camera import Camera
from .images import (
    IMAGE_SUFFIXES,
    image_size,
    linear_to_srgb,
    read_mask,
    read_rgba,
    resample_rows,
    resize_image,
)
from .undistort import undistort
from .units import scene_scale

log = logging.getLogger(__name__)

FORMATS = ("nerf", "colmap", "dtu", "dtc", "mitsuba")


@dataclass
class View:
    """One photo: ``image`` (H, W, 3) float32 linear-as-stored, ``mask`` (H, W) bool or None.

    ``alpha`` (H, W) float32 is the coverage of an RGBA photo (straight alpha); its
    ``image`` is then premultiplied, i.e. the photo over black (see
    :mod:`mitremesh.io.background`). None for photos without an alpha channel.
    """

    name: str
    camera: Camera
    image: np.ndarray
    mask: np.ndarray | None = None
    alpha: np.ndarray | None = None


@dataclass
class Capture:
    """Views plus the train/test split; ``meta["format"]`` names the source layout."""

    views: list[View]
    train_ids: list[int]
    test_ids: list[int]
    root: Path
    meta: dict = field(default_factory=dict)

    @property
    def cameras(self) -> list[Camera]:
        return [v.camera for v in self.views]

    @property
    def train_views(self) -> list[View]:
        return [self.views[i] for i in self.train_ids]

    @property
    def test_views(self) -> list[View]:
        return [self.views[i] for i in self.test_ids]


@dataclass
class CaptureIndex:
    """The files of a capture, checked but not loaded (what :func:`read_capture` reads)."""

    format: str
    root: Path
    cameras: list[Camera]
    image_paths: list[Path]
    mask_paths: list[Path | None]
    test_ids: list[int] | None = None
    meta: dict = field(default_factory=dict)


def detect_format(path: str | os.PathLike) -> str:
    """The capture format of a folder or file (see the module table)."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(2, "capture not found", str(p))
    if p.is_file():
        kind = {".xml": "mitsuba", ".json": "nerf", ".npz": "dtu"}.get(p.suffix.lower())
        if kind:
            return kind
        raise InputError(f"{p}: not a capture file (expected a .xml scene, .json or .npz)")
    if (p / "transforms.json").is_file() or (p / "transforms_train.json").is_file():
        return "nerf"
    if dtc.is_dtc(p):
        return "dtc"
    for d in (p / "sparse" / "0", p / "sparse", p):
        if (d / "cameras.txt").is_file() or (d / "cameras.bin").is_file():
            return "colmap"
    if sorted(p.glob("cameras*.npz")):
        return "dtu"
    raise InputError(
        f"{p}: no capture found: expected transforms.json or transforms_train.json (NeRF), "
        "sparse/0/cameras.txt or .bin (COLMAP text or binary), cameras*.npz (DTU/NeuS), "
        "images/CameraRig.json (DTC), or a Mitsuba scene .xml file"
    )


def drop_missing(idx: CaptureIndex, where: str, skip_missing: bool) -> CaptureIndex:
    have = [p.is_file() for p in idx.image_paths]
    if all(have):
        return idx
    missing = [p for p, h in zip(idx.image_paths, have) if not h]
    msg = f"{where}: {len(missing)} of {len(have)} cameras have no image file (first: {missing[0]})"
    if not skip_missing:
        raise InputError(msg + "; image count does not match the cameras")
    keep = [i for i, h in enumerate(have) if h]
    if not keep:
        raise InputError(f"{where}: none of the {len(have)} cameras has an image file")
    log.info("%s; skipping them", msg)
    new_id = {old: new for new, old in enumerate(keep)}
    test = None if idx.test_ids is None else [new_id[i] for i in idx.test_ids if i in new_id]
    return replace(
        idx,
        cameras=[idx.cameras[i] for i in keep],
        image_paths=[idx.image_paths[i] for i in keep],
        mask_paths=[idx.mask_paths[i] for i in keep],
        test_ids=test,
        meta={**idx.meta, "kept_views": keep},
    )


def mask_file(mask_dir: Path, name: str) -> Path | None:
    """The mask of image ``name`` in ``mask_dir``: ``name``, ``name.png`` or ``stem.png``."""
    m = mask_dir / name
    for cand in (m, m.with_name(m.name + ".png"), m.with_suffix(".png")):
        if cand.is_file():
            return cand
    return None


def _index_nerf(path: Path, skip_missing: bool) -> CaptureIndex:
    cs = camfmt.load_nerf(path)
    root = path if path.is_dir() else path.parent
    # photos without alpha (a real background) may have masks in masks/ beside images/
    masks = [mask_file(p.parent.parent / "masks", p.name) for p in cs.image_paths]
    idx = CaptureIndex("nerf", root, cs.cameras, cs.image_paths, masks, cs.test_ids, cs.meta)
    return drop_missing(idx, cs.meta["source"][0], skip_missing)


def _index_colmap(path: Path, skip_missing: bool) -> CaptureIndex:
    cs = colmap.load_colmap(path)
    masks = []
    for name in cs.meta["names"]:
        masks.append(mask_file(path / "masks", name))
    idx = CaptureIndex("colmap", path, cs.cameras, cs.image_paths, masks, None, cs.meta)
    where = cs.meta["source"][0] + ("/images.txt" if cs.meta["model"] == "text" else "/images.bin")
    return drop_missing(idx, where, skip_missing)


def _index_dtc(path: Path, skip_missing: bool) -> CaptureIndex:
    cs = dtc.load_dtc(path)
    masks = [cs.meta["mask_paths"].get(c.name) for c in cs.cameras]
    return CaptureIndex("dtc", path, cs.cameras, cs.image_paths, masks, None, cs.meta)


def _number(p: Path) -> int | None:
    m = re.findall(r"\d+", p.stem)
    return int(m[-1]) if m else None


def _match(files: list[Path], avail: list[int]) -> dict[int, Path] | None:
    """Camera index -> file, by order (equal counts) or by the last number in each name."""
    if len(files) == len(avail):
        return dict(zip(avail, files))
    nums = [_number(f) for f in files]
    if None in nums or len(set(nums)) != len(nums) or not set(nums) <= set(avail):
        return None
    return dict(zip(nums, files))


def _index_dtu(path: Path, skip_missing: bool) -> CaptureIndex:
    if path.is_file():
        npz, root = path, path.parent
    else:
        cands = sorted(path.glob("cameras*.npz"))
        pref = [c for c in cands if c.name == "cameras_sphere.npz"]
        npz, root = (pref or cands)[0], path
    img_dir = next((root / d for d in ("image", "images", "rgb") if (root / d).is_dir()), root)
    mask_dir = next((root / d for d in ("mask", "masks") if (root / d).is_dir()), root)

    def listing(d: Path, masks: bool) -> list[Path]:
        files = [f for f in d.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES and f.is_file()]
        if d == root:  # images and mask_*.png side by side
            files = [f for f in files if f.name.lower().startswith("mask") == masks]
        return sorted(files)

    images = listing(img_dir, masks=False)
    if not images:
        raise InputError(f"{img_dir}: no images for the DTU cameras in {npz.name}")
    try:
        avail = camfmt.dtu_indices(list(np.load(npz).keys()))
    except Exception as e:
        raise InputError(f"{npz}: not a readable .npz file ({e})") from e
    if len(images) != len(avail) and not skip_missing:
        raise InputError(
            f"{npz}: {len(avail)} cameras but {len(images)} images in {img_dir}; "
            "image count does not match the cameras"
        )
    img_of = _match(images, avail)
    if img_of is None:
        raise InputError(
            f"{npz}: cannot match {len(images)} images in {img_dir} to {len(avail)} cameras "
            "(names need the camera number, e.g. 000012.png)"
        )
    views = sorted(img_of)
    if len(views) < len(avail):
        log.info(
            "%s: %d of %d cameras have no image; skipping them",
            npz,
            len(avail) - len(views),
            len(avail),
        )
    masks = listing(mask_dir, masks=True)
    if len(masks) == len(views):
        mask_of = dict(zip(views, masks))
    else:
        mask_of = (_match(masks, avail) or {}) if masks else {}
    w, h = image_size(images[0])
    cs = camfmt.load_dtu(npz, w, h, indices=views)
    cams = [replace(c, name=img_of[i].stem) for c, i in zip(cs.cameras, views)]
    mask_paths = [mask_of.get(i) for i in views]
    return CaptureIndex("dtu", root, cams, [img_of[i] for i in views], mask_paths, None, cs.meta)


def index_capture(path: str | os.PathLike, skip_missing: bool = False) -> CaptureIndex:
    """Detect the format of ``path`` and list its cameras, images and masks (no pixels).

    A Mitsuba scene ``.xml`` is indexed by :func:`mitremesh.render.scene_xml.index_scene`
    (it needs Mitsuba); :func:`mitremesh.load_capture` dispatches there.
    """
    path = Path(path)
    fmt = detect_format(path)
    fn = {"nerf": _index_nerf, "colmap": _index_colmap, "dtu": _index_dtu, "dtc": _index_dtc}.get(
        fmt
    )
    if fn is None:
        raise InputError(
            f"{path}: a {fmt} scene is indexed by mitremesh.render.scene_xml.index_scene; "
            "load it with mitremesh.load_capture"
        )
    return with_format(fn(path, skip_missing), fmt)


def with_format(idx: CaptureIndex, fmt: str) -> CaptureIndex:
    """``idx`` with ``meta["format"] = fmt`` (every indexer's result carries its format)."""
    idx.meta = {**idx.meta, "format": fmt}
    return idx


def default_split(n: int, every: int = 8) -> tuple[list[int], list[int]]:
    """(train_ids, test_ids): every ``every``-th view is a test view (none when n < 2)."""
    if n < 2:
        return list(range(n)), []
    test = list(range(0, n, every))
    return [i for i in range(n) if i % every], test


def square_pixels(cam: Camera, image: np.ndarray, mask: np.ndarray | None, tol: float = 0.01):
    """Resample rows so that ``fy == fx``; returns (camera, image, mask, row_scale).

    ``row_scale = fy / fx`` input rows per output row about ``cy``; nothing is done (scale
    1.0) when the largest vertical error it would fix is below ``tol`` pixels.
    """
    scale = cam.fy / cam.fx
    if abs(scale - 1.0) * 0.5 * cam.height / scale <= tol:
        return cam, image, mask, 1.0
    image = resample_rows(image, scale, cam.cy)
    if mask is not None:
        mask = resample_rows(mask.astype(np.float32), scale, cam.cy) > 0.5
    return replace(cam, fy=cam.fx), image, mask, scale


def color_space(idx: CaptureIndex) -> str:
    """``"linear"`` when the capture declares linear pixels, else ``"srgb"`` (module doc)."""
    declared = idx.meta.get("color_space")
    meta_file = idx.root / "scene.json"
    if declared is None and meta_file.is_file():
        try:
            declared = json.loads(meta_file.read_text()).get("color_space")
        except (json.JSONDecodeError, AttributeError) as e:
            raise InputError(f"{meta_file}: not a JSON object ({e})") from None
    if declared not in (None, "srgb", "linear"):
        raise InputError(f"{idx.root}: color_space must be 'srgb' or 'linear', got {declared!r}")
    return declared or "srgb"


def _read_view(idx: CaptureIndex, cam: Camera, ip: Path, mp: Path | None, space: str):
    """(image, mask, has_alpha) of one view: size checks, undistortion, EXR -> sRGB when
    needed; an RGBA photo's image is premultiplied (H, W, 4) with its alpha last."""
    if image_size(ip) != (cam.width, cam.height):
        raise InputError(
            f"{ip}: image is {'x'.join(map(str, image_size(ip)))} but its camera says "
            f"{cam.width}x{cam.height}"
        )
    image, alpha = read_rgba(ip)
    mask = None if alpha is None else alpha > 0.5
    if mp is not None:
        mask = read_mask(mp)
        if mask.shape != image.shape[:2]:
            raise InputError(f"{mp}: mask is {mask.shape[::-1]}, image {image.shape[1::-1]}")
    if space == "srgb" and ip.suffix.lower() == ".exr":  # linear HDR photo -> display values
        image = linear_to_srgb(image).astype(np.float32)
    if alpha is not None:  # alpha rides along as a 4th channel through the resampling
        image = np.concatenate([image, alpha[..., None]], axis=2)
    coeffs = idx.meta.get("distortion", {}).get(cam.name)
    if coeffs is not None:
        image, mask = undistort(cam, coeffs, image, mask)
    return image, mask, alpha is not None


def check_downscale(downscale) -> None:
    """Raise :class:`InputError` unless ``downscale`` is a number >= 1."""
    if not (isinstance(downscale, int | float) and downscale >= 1):
        raise InputError(f"downscale must be a number >= 1, got {downscale!r}")


def _downscaled(cam: Camera, image: np.ndarray, mask: np.ndarray | None, downscale: float):
    """(camera, image, mask) for images divided by ``downscale``: the camera follows the
    size, the image is area-averaged, the mask is its area average > 0.5."""
    cam = cam.scaled(1.0 / float(downscale))
    image = resize_image(image, cam.width, cam.height)
    if mask is not None:
        mask = resize_image(mask.astype(np.float32), cam.width, cam.height) > 0.5
    return cam, image, mask


def downscale_view(view: View, downscale: float) -> View:
    """``view`` with its photo, mask and alpha divided in size by ``downscale`` (>= 1), as
    :func:`read_capture` would have loaded it with that ``downscale``."""
    check_downscale(downscale)
    if downscale == 1:
        return view
    cam, image, mask = _downscaled(view.camera, view.image, view.mask, downscale)
    alpha = None
    if view.alpha is not None:
        alpha = np.ascontiguousarray(resize_image(view.alpha, cam.width, cam.height), np.float32)
    return View(view.name, cam, np.ascontiguousarray(image, np.float32), mask, alpha)


def read_capture(idx: CaptureIndex, downscale: float = 1, square: bool = True) -> Capture:
    """Load every view of an indexed capture (see the module doc for layouts and rules).

    Args:
        idx: the capture's files (:func:`index_capture`, or ``scene_xml.index_scene``).
        downscale: divide image sizes by this factor (area averaging; cameras follow).
        square: make pixels square when ``fx != fy`` (see :func:`square_pixels`).
    """
    check_downscale(downscale)
    space = color_space(idx)
    views, row_scale = [], {}
    for cam, ip, mp in zip(idx.cameras, idx.image_paths, idx.mask_paths):
        image, mask, has_alpha = _read_view(idx, cam, ip, mp, space)
        if downscale != 1:
            cam, image, mask = _downscaled(cam, image, mask, downscale)
        if square:
            cam, image, mask, s = square_pixels(cam, image, mask)
            if s != 1.0:
                row_scale[cam.name] = s
        if mask is not None and not mask.any():
            raise InputError(
                f"{mp or ip}: the mask selects no pixel"
                + (f" at --downscale {downscale}" if downscale != 1 else "")
                + "; expected the object to cover part of every view"
            )
        alpha = None
        if has_alpha:
            image, alpha = image[..., :3], np.ascontiguousarray(image[..., 3], np.float32)
        image = np.ascontiguousarray(image, np.float32)
        views.append(View(cam.name, cam, image, mask, alpha))
    if idx.test_ids is not None:
        test = sorted(idx.test_ids)
        train = [i for i in range(len(views)) if i not in set(test)]
    else:
        train, test = default_split(len(views))
    c2w = np.array([c.c2w for c in idx.cameras])  # (N, 4, 4)
    _, scale = scene_scale(c2w[:, :3, 3], idx.meta.get("points"), c2w[:, :3, 2])
    meta = {**idx.meta, "downscale": downscale, "row_scale": row_scale, "color_space": space}
    meta.update(scene_scale=scale, undistorted=sorted(idx.meta.get("distortion", {})))
    return Capture(views, train, test, idx.root, meta)
