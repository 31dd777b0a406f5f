"""Image and mask files: PNG/JPG/EXR, 8/16-bit and float, alpha as mask (layer 3, numpy only).

Pixel values are returned as stored ("linear-as-stored"): 8-bit and 16-bit integers are
divided by 255 and 65535, float EXR values are kept; no sRGB conversion is applied here.
:func:`srgb_to_linear` and :func:`linear_to_srgb` are the one implementation of the sRGB
transfer curve (IEC 61966-2-1) for the loaders and writers that need it.

EXR goes through the ``openexr`` package (a dependency; ``pip install openexr``), the
other formats through OpenCV. Importing this module changes no environment variable.
Without ``openexr``, reading or writing an EXR raises :class:`InputError` saying so;
nothing falls back silently to another format.
"""

from __future__ import annotations

import logging
import os
import tempfile
from pathlib import Path

import cv2
import numpy as np

from ..atomic import default_file_mode, write_bytes_atomic, write_error
from ..errors import FormatError, InputError

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".exr", ".tif", ".tiff", ".bmp")


# -- EXR ---------------------------------------------------------------------------------
def _openexr():
    try:
        import OpenEXR  # type: ignore[import-not-found]
    except ImportError:
        return None
    return OpenEXR


def exr_backend() -> str | None:
    """``"openexr"``, or None when this installation cannot read/write EXR."""
    return "openexr" if _openexr() is not None else None


def _need_exr(path: Path) -> None:
    if exr_backend() is None:
        raise InputError(
            f"{path}: EXR needs the 'openexr' package (pip install openexr), which is missing"
        )


def _read_exr_openexr(path: Path) -> np.ndarray:
    exr = _openexr()
    try:
        with exr.File(str(path)) as f:
            channels = {k: np.asarray(v.pixels) for k, v in f.channels().items()}
    except Exception as e:  # the binding raises plain Exceptions for corrupt files
        raise FormatError(f"{path}: cannot read EXR, damaged or truncated? ({e})") from e
    for key in ("RGBA", "RGB"):
        if key in channels:
            return channels[key].astype(np.float32)
    parts = [channels[c] for c in ("R", "G", "B", "A") if c in channels]
    if not parts:  # a single unnamed/luminance channel
        parts = [next(iter(channels.values()))]
    out = np.stack(parts, axis=-1) if len(parts) > 1 else parts[0]
    return out.astype(np.float32)


def _write_exr_openexr(path: Path, image: np.ndarray) -> None:
    exr = _openexr()
    image = np.ascontiguousarray(image, dtype=np.float32)
    if image.ndim == 2:
        channels = {"Y": image}
    else:
        names = {1: "Y", 3: "RGB", 4: "RGBA"}.get(image.shape[2])
        if names is None:
            raise InputError(f"{path}: EXR images need 1, 3 or 4 channels, got {image.shape}")
        channels = {names: image if image.shape[2] > 1 else image[..., 0]}
    header = {"compression": exr.ZIP_COMPRESSION, "type": exr.scanlineimage}
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".exr")
        os.close(fd)
        with exr.File(header, channels) as f:
            f.write(tmp)
        os.chmod(tmp, default_file_mode())  # mkstemp's 0600 -> what open() would give
        os.replace(tmp, path)
    except OSError as e:
        raise write_error(e, path) from None
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


# -- colour -------------------------------------------------------------------------------
def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] -> linear (any shape, float64)."""
    x = np.asarray(x, dtype=np.float64)
    return np.where(x <= 0.04045, x / 12.92, ((np.maximum(x, 0.04045) + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """Linear values -> sRGB-encoded values in [0, 1] (clipped first; any shape, float64)."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return np.where(
        x <= 0.0031308, 12.92 * x, 1.055 * np.maximum(x, 0.0031308) ** (1 / 2.4) - 0.055
    )


# -- reading ------------------------------------------------------------------------------
def read_raw(path: str | os.PathLike) -> np.ndarray:
    """The stored array of an image file: (H, W) or (H, W, C) RGB(A) order, native dtype."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "image file not found", str(path))
    if path.suffix.lower() == ".exr":
        _need_exr(path)
        return _read_exr_openexr(path)
    cut = cut_short(path)
    if cut is not None:
        raise FormatError(f"{path}: truncated or damaged image ({cut}); expected a complete file")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FormatError(f"{path}: not a readable image (damaged, truncated or unsupported)")
    if img.ndim == 3:
        code = {3: cv2.COLOR_BGR2RGB, 4: cv2.COLOR_BGRA2RGBA}.get(img.shape[2])
        img = cv2.cvtColor(img, code) if code is not None else img
    return img


#: the bytes a complete file of the format ends with: JPEG's end-of-image marker, PNG's
#: IEND chunk. OpenCV decodes a JPEG cut short as grey with only a printed warning.
END_MARKERS = {".jpg": b"\xff\xd9", ".jpeg": b"\xff\xd9", ".png": b"IEND\xaeB`\x82"}


def cut_short(path: str | os.PathLike) -> str | None:
    """Why the JPEG or PNG file ``path`` is incomplete, or None when it is whole.

    A file that ends with its format's end marker (zero padding allowed) is whole. One that
    does not (cut short, or with data appended after the image, as some cameras write) is
    decoded by Pillow, which reports missing image data as truncated; other formats return
    None (their decoders refuse damaged files themselves).
    """
    path = Path(path)
    marker = END_MARKERS.get(path.suffix.lower())
    if marker is None:
        return None
    with open(path, "rb") as fh:
        size = fh.seek(0, os.SEEK_END)
        fh.seek(max(0, size - 4096))
        tail = fh.read()
    if tail.rstrip(b"\0").endswith(marker):
        return None
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - Pillow comes with scikit-image
        return f"it ends after {size} bytes without its end marker"
    try:
        with Image.open(path) as im:
            im.load()
    except Exception as e:  # "image file is truncated (282 bytes not processed)", ...
        if "truncated" in str(e):
            return f"it ends after {size} bytes without its end marker: {e}"
    return None  # whole, or not such an image at all (left to the decoder's own error)


def to_float(img: np.ndarray) -> np.ndarray:
    """Integer images -> float32 in [0, 1] (divided by the dtype maximum); floats as stored."""
    if np.issubdtype(img.dtype, np.integer):
        return img.astype(np.float32) / np.float32(np.iinfo(img.dtype).max)
    return img.astype(np.float32)


def image_size(path: str | os.PathLike) -> tuple[int, int]:
    """(width, height) of an image file, reading only its header when Pillow can."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "image file not found", str(path))
    if path.suffix.lower() != ".exr":
        try:
            from PIL import Image

            with Image.open(path) as im:
                return int(im.size[0]), int(im.size[1])
        except ImportError:  # pragma: no cover - Pillow comes with scikit-image
            pass
        except Exception as e:  # PIL.UnidentifiedImageError, truncated headers, ...
            raise FormatError(f"{path}: not a readable image (corrupt or unsupported)") from e
    img = read_raw(path)
    return int(img.shape[1]), int(img.shape[0])


def read_rgba(
    path: str | os.PathLike, downscale: float = 1.0
) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a colour image and its alpha channel, premultiplied.

    Alpha in PNG/JPG/TIFF/BMP files is taken as *straight* (unassociated), as PNG defines
    it and as NeRF-synthetic renders store it: the photo over a background ``B`` is
    ``α·RGB + (1-α)·B``; EXR colours are premultiplied already (OpenEXR's convention) and
    are kept as stored. The colour returned is premultiplied, ``α·RGB`` (the photo over
    black), which area-averages correctly and which
    :func:`mitremesh.io.background.composite` puts onto any other background.

    Args:
        path: PNG/JPG/EXR/TIFF file (8/16-bit or float; grey, RGB or RGBA).
        downscale: divide width and height by this factor (>= 1) with area averaging.

    Returns:
        image: (H, W, 3) float32, linear-as-stored (see module doc), premultiplied.
        alpha: (H, W) float32 coverage in [0, 1], or None without an alpha channel.
    """
    raw = read_raw(path)
    img = to_float(raw)
    if img.ndim == 2:
        img = img[..., None]
    if img.shape[2] not in (1, 2, 3, 4):
        raise FormatError(f"{path}: expected 1-4 channels, got {img.shape[2]}")
    alpha = None
    if img.shape[2] in (2, 4):
        alpha = np.clip(img[..., -1], 0.0, 1.0)
        img = img[..., :-1]
        if Path(path).suffix.lower() != ".exr":  # EXR stores premultiplied colour
            img = img * alpha[..., None]
    if img.shape[2] == 1:
        img = np.repeat(img, 3, axis=2)
    if downscale != 1:
        img = downscale_image(img, downscale)
        alpha = None if alpha is None else downscale_image(alpha, downscale)
    return np.ascontiguousarray(img, np.float32), alpha


def read_image(
    path: str | os.PathLike, downscale: float = 1.0
) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a colour image and its alpha mask.

    Args:
        path: PNG/JPG/EXR/TIFF file (8/16-bit or float; grey, RGB or RGBA).
        downscale: divide width and height by this factor (>= 1) with area averaging.

    Returns:
        image: (H, W, 3) float32, linear-as-stored; RGBA files composited onto black
            (straight alpha, see :func:`read_rgba`).
        mask: (H, W) bool (alpha > 0.5) when the file has an alpha channel, else None.
    """
    img, alpha = read_rgba(path, downscale)
    return img, None if alpha is None else alpha > 0.5


def read_mask(path: str | os.PathLike, downscale: float = 1.0) -> np.ndarray:
    """Read a mask file: (H, W) bool (value > 0.5).

    Uses the alpha channel when there is one and it varies, else the mean of the colour
    channels (a 16-bit RGBA mask with a constant alpha, as DTC's, holds the mask in RGB).
    """
    img = to_float(read_raw(path))
    if img.ndim == 3:
        has_alpha = img.shape[2] in (2, 4) and np.ptp(img[..., -1]) > 0
        colour = img[..., : 3 if img.shape[2] >= 3 else 1]
        img = img[..., -1] if has_alpha else colour.mean(axis=2)
    if downscale != 1:
        img = downscale_image(img, downscale)
    return img > 0.5


def scaled_size(width: int, height: int, downscale: float) -> tuple[int, int]:
    """Image size after dividing by ``downscale`` (rounded, at least 1 pixel)."""
    if not np.isfinite(downscale) or downscale < 1:
        raise InputError(f"downscale must be a number >= 1, got {downscale}")
    return max(1, int(round(width / downscale))), max(1, int(round(height / downscale)))


def downscale_image(img: np.ndarray, downscale: float) -> np.ndarray:
    """Area-average an (H, W) or (H, W, C) float image down by ``downscale`` (>= 1)."""
    h, w = img.shape[:2]
    return resize_image(img, *scaled_size(w, h, downscale))


def resize_image(img: np.ndarray, nw: int, nh: int) -> np.ndarray:
    """Resize an (H, W) or (H, W, C) float image to (nh, nw) with area averaging."""
    h, w = img.shape[:2]
    if (nw, nh) == (w, h):
        return img
    out = cv2.resize(img.astype(np.float32), (nw, nh), interpolation=cv2.INTER_AREA)
    if img.ndim == 3 and out.ndim == 2:
        out = out[..., None]
    return out


def resample_rows(img: np.ndarray, scale: float, center: float) -> np.ndarray:
    """Resample an image vertically: output row coordinate v' samples input v.

    With continuous corner-origin coordinates, ``v = center + scale * (v' - center)``
    (bilinear; rows outside the input repeat the border). Used to make pixels square.

    Args:
        img: (H, W) or (H, W, C) float array.
        scale: input rows per output row.
        center: the corner-origin row coordinate that stays fixed (the principal point).
    """
    h, w = img.shape[:2]
    # OpenCV maps pixel-centre coordinates: v_c = v - 0.5.
    b = (center - 0.5) * (1.0 - scale)
    m = np.array([[1.0, 0.0, 0.0], [0.0, scale, b]])
    src = img.astype(np.float32)
    out = cv2.warpAffine(
        src,
        m,
        (w, h),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )
    if img.ndim == 3 and out.ndim == 2:
        out = out[..., None]
    return out


# -- writing ------------------------------------------------------------------------------
def write_image(path: str | os.PathLike, image: np.ndarray, bits: int = 8) -> None:
    """Write an image atomically.

    Args:
        path: ``.png`` (8 or 16 bit), ``.jpg`` (8 bit) or ``.exr`` (float32).
        image: (H, W), (H, W, 3) or (H, W, 4) RGB(A); floats in [0, 1] for PNG/JPG (clipped),
            any float for EXR; integer arrays are written as they are.
        bits: 8 or 16 for PNG.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    image = np.asarray(image)
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3, 4)):
        raise InputError(f"{path}: image must be (H, W), (H, W, 3) or (H, W, 4), got {image.shape}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".exr":
        _need_exr(path)
        _write_exr_openexr(path, image)
        return
    if suffix in (".png", ".jpg", ".jpeg"):
        if suffix != ".png" and bits != 8:
            raise InputError(f"{path}: JPEG supports 8 bits only, got bits={bits}")
        if bits not in (8, 16):
            raise InputError(f"{path}: bits must be 8 or 16, got {bits}")
        dtype = np.uint8 if bits == 8 else np.uint16
        if np.issubdtype(image.dtype, np.integer):
            data = image.astype(dtype)
        else:
            top = np.iinfo(dtype).max
            data = np.round(np.clip(image, 0.0, 1.0) * top).astype(dtype)
    else:
        raise InputError(f"{path}: unsupported image suffix {suffix!r} (use .png, .jpg or .exr)")
    if data.ndim == 3:
        code = {3: cv2.COLOR_RGB2BGR, 4: cv2.COLOR_RGBA2BGRA}.get(data.shape[2])
        data = cv2.cvtColor(data, code) if code is not None else data[..., 0]
    ok, buf = cv2.imencode(suffix, data)
    if not ok:
        raise InputError(f"{path}: OpenCV could not encode the image")
    write_bytes_atomic(path, buf.tobytes())


def write_mask(path: str | os.PathLike, mask: np.ndarray) -> None:
    """Write an (H, W) bool mask as an 8-bit 0/255 PNG."""
    write_image(path, np.asarray(mask, dtype=bool).astype(np.uint8) * 255)


def mask_signed_distance(mask: np.ndarray, clamp: float = 64.0) -> np.ndarray:
    """(H, W) float32 signed distance to the mask boundary in pixels (positive inside).

    The boundary lies half a pixel beyond the outermost mask pixel centres; values are
    clamped to ±``clamp``.
    """
    m = np.asarray(mask).astype(bool)
    if m.all():
        return np.full(m.shape, clamp, dtype=np.float32)
    if not m.any():
        return np.full(m.shape, -clamp, dtype=np.float32)
    from scipy import ndimage

    inside = ndimage.distance_transform_edt(m)
    outside = ndimage.distance_transform_edt(~m)
    sd = np.where(m, inside - 0.5, 0.5 - outside)
    return np.clip(sd, -clamp, clamp).astype(np.float32)
