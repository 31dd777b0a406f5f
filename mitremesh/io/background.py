"""The background behind the object in a capture's photos (layer 3, numpy only).

A pixel on the silhouette is a blend of the object and whatever is behind it, so renders
are compared with the photos as ``alpha·render + (1 - alpha)·B`` (DESIGN §4 Backgrounds).
``B`` is one of:

- ``constant``: one RGB colour for every view, given (``black``, ``white``, ``R,G,B``) or
  detected (``auto``): the per-channel median of the photo pixels outside the masks
  dilated by :data:`DILATE` pixels. When those pixels spread too far from their median
  (the 90th percentile of the per-pixel largest channel deviation exceeds
  :data:`SPREAD_TOL`) the background is not constant and ``auto`` picks ``photo``.
- ``photo``: per view, the photo itself outside the mask dilated by :data:`FILL_DILATE`
  pixel and, inside it, the surrounding background smeared in by normalized convolution
  (σ :data:`FILL_SIGMA` px; where no background pixel is near, the median colour). Uncovered pixels then match the photo exactly and carry no
  colour gradient; the mask term alone moves the silhouette outwards, while rendered
  coverage over the background is still penalised by the colour difference.

Photos with an alpha channel are taken as *straight* (unassociated) alpha, as PNG defines
it and as NeRF's Blender renders store it: the photo over ``B`` is ``α·RGB + (1-α)·B``. The
loader keeps them premultiplied (``α·RGB``, i.e. over black) with their ``alpha``, so
:meth:`Background.photo` composites them exactly onto any constant colour.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..errors import InputError

log = logging.getLogger(__name__)

#: Pixels by which masks are dilated before background pixels are taken from a photo.
DILATE = 3
#: Dilation (px) of the mask inside which a ``photo`` background is filled in, and the
#: Gaussian σ (px) of that fill: only pixels touching the mask hold object colour.
FILL_DILATE = 1
FILL_SIGMA = 3.0
#: Largest 90th-percentile channel deviation from the median of a constant background.
SPREAD_TOL = 0.06
#: Names accepted by :func:`parse_background` besides ``R,G,B``.
NAMED = {"black": (0.0, 0.0, 0.0), "white": (1.0, 1.0, 1.0)}
_MAX_SAMPLES = 200_000  # background pixels used for the median (subsampled, seeded)


@dataclass
class Background:
    """What the renders are composited onto (see the module doc).

    Attributes:
        mode: ``"constant"`` or ``"photo"``.
        color: (3,) RGB of a constant background (for ``photo``: the median estimate).
        source: how it was chosen, for logs and stats.json.
        spread: 90th-percentile deviation of the detected background pixels (None if given).
        images: view index -> (H, W, 3) float32 per-pixel background (``photo`` only).
    """

    mode: str
    color: tuple[float, float, float]
    source: str
    spread: float | None = None
    images: dict[int, np.ndarray] = field(default_factory=dict)

    @property
    def render_color(self) -> tuple[float, float, float]:
        """The renderer's own background: the colour, or black for a per-pixel one."""
        return self.color if self.mode == "constant" else (0.0, 0.0, 0.0)

    def image(self, view: int) -> np.ndarray | None:
        """(H, W, 3) background of ``view`` to composite in numpy, None when constant."""
        return self.images[view] if self.mode == "photo" else None

    def photo(self, view) -> np.ndarray:
        """(H, W, 3) photo of a :class:`~mitremesh.io.capture.View` as seen over this
        background: RGBA photos composited onto the constant colour, others unchanged."""
        alpha = getattr(view, "alpha", None)
        if alpha is None or self.mode != "constant":
            return view.image
        return composite(view.image, alpha, np.asarray(self.color, np.float32))

    def summary(self) -> dict:
        """JSON-ready description (stats.json)."""
        out = {"mode": self.mode, "color": [float(c) for c in self.color], "source": self.source}
        if self.spread is not None:
            out["spread"] = float(self.spread)
        return out


def parse_background(spec) -> str | tuple[float, float, float]:
    """``auto``, ``photo``, a colour name or ``R,G,B`` (floats in [0, 1]) -> spec or RGB.

    Raises:
        InputError: naming the field and what is expected.
    """
    if isinstance(spec, (list, tuple)):
        parts = list(spec)
    else:
        s = str(spec).strip().lower()
        if s in ("auto", "photo"):
            return s
        if s in NAMED:
            return NAMED[s]
        parts = s.replace(" ", ",").split(",")
    try:
        rgb = tuple(float(p) for p in parts if str(p).strip() != "")
    except ValueError:
        rgb = ()
    if len(rgb) != 3 or not all(0.0 <= c <= 1.0 for c in rgb):
        raise InputError(
            f"background: expected auto, photo, black, white or R,G,B with values in "
            f"[0, 1], got {spec!r}"
        )
    return rgb  # type: ignore[return-value]


def composite(rgb: np.ndarray, alpha: np.ndarray, background: np.ndarray) -> np.ndarray:
    """``rgb + (1 - alpha)·background`` for an image premultiplied by ``alpha``.

    Args:
        rgb: (H, W, 3) colour over black (a render with background 0, or an RGBA photo).
        alpha: (H, W) or (H, W, 1) coverage in [0, 1].
        background: (3,) colour or (H, W, 3) image.
    """
    a = np.asarray(alpha, np.float32).reshape(rgb.shape[0], rgb.shape[1], 1)
    return (rgb + (1.0 - a) * background).astype(np.float32)


def outside_masks(masks, dilate: int = DILATE) -> list[np.ndarray]:
    """Per mask, the (H, W) bool pixels farther than ``dilate`` px from it."""
    k = np.ones((2 * dilate + 1, 2 * dilate + 1), np.uint8)
    return [~cv2.dilate(np.asarray(m, np.uint8), k).astype(bool) for m in masks]


def detect_background(images, masks, dilate: int = DILATE, seed: int = 0):
    """Median colour of the photo pixels outside the dilated masks and its spread.

    Args:
        images: (H, W, 3) float photos. masks: matching (H, W) bool object masks.

    Returns:
        (color (3,), spread, pixel count); spread = 90th percentile over the pixels of the
        largest channel deviation from the median.

    Raises:
        InputError: when no pixel lies outside the masks.
    """
    outs = outside_masks(masks, dilate)
    pix = np.concatenate([img[o] for img, o in zip(images, outs)], axis=0)  # (N, 3)
    if len(pix) == 0:
        raise InputError("background: the masks cover every pixel; give --background R,G,B")
    n = len(pix)
    if n > _MAX_SAMPLES:
        pix = pix[np.random.default_rng(seed).choice(n, _MAX_SAMPLES, replace=False)]
    color = np.median(pix, axis=0)
    spread = float(np.percentile(np.abs(pix - color).max(axis=1), 90))
    return color.astype(np.float32), spread, n


def fill_background(
    image: np.ndarray, mask: np.ndarray, color, dilate: int = FILL_DILATE, sigma=FILL_SIGMA
):
    """(H, W, 3) per-pixel background: the photo outside the dilated ``mask``; inside, the
    normalized convolution of the surrounding background (``color`` where none is near)."""
    out = outside_masks([mask], dilate)[0]
    wgt = cv2.GaussianBlur(out.astype(np.float32), (0, 0), sigma)
    acc = cv2.GaussianBlur(image * out[..., None].astype(np.float32), (0, 0), sigma)
    near = wgt > 1e-3
    fill = np.where(near[..., None], acc / np.maximum(wgt, 1e-3)[..., None], color)
    return np.where(out[..., None], image, fill).astype(np.float32)


def resolve_background(capture, spec, view_ids, masks=None) -> Background:
    """The :class:`Background` of ``capture`` for a ``spec`` of :func:`parse_background`.

    Args:
        capture: a Capture (its views' ``image``, ``mask`` and ``alpha``).
        spec: ``auto``, ``photo``, a colour name, ``R,G,B`` or an RGB triple.
        view_ids: views whose photos are used for detection (the training views).
        masks: view index -> (H, W) bool object masks to use where a view has none
            (e.g. the coverage of the initial mesh for captures without masks).
    """
    parsed = parse_background(spec)
    if isinstance(parsed, tuple):
        return Background("constant", parsed, f"given ({spec})")
    views = capture.views

    def mask_of(i):
        m = views[i].mask
        return m if m is not None else (masks or {}).get(i)

    ids = [int(i) for i in view_ids if mask_of(int(i)) is not None]
    if not ids:
        raise InputError(
            "background: no masks to tell the object from the background; give "
            "--background R,G,B (or black/white)"
        )
    color, spread, n = detect_background([views[i].image for i in ids], [mask_of(i) for i in ids])
    how = f"median of {n} pixels outside the masks dilated by {DILATE} px, spread {spread:.3f}"
    color = tuple(float(c) for c in color)
    if parsed == "auto" and spread <= SPREAD_TOL:
        return Background("constant", color, f"detected: {how}", spread)
    why = "given (photo)" if parsed == "photo" else f"detected non-constant ({how})"
    images = {}
    for i in range(len(views)):
        m = mask_of(i)
        if m is None:
            raise InputError(f"background: view {views[i].name} has no mask for 'photo'")
        images[i] = fill_background(views[i].image, m, color)
    return Background("photo", color, f"{why}: the photo outside the masks", spread, images)
