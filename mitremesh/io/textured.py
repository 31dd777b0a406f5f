"""Textured meshes: a UV-mapped triangle mesh with one RGB texture (layer 3, numpy only).

Writes GLB (binary glTF 2.0, via trimesh) and OBJ + MTL + PNG, and reads both back.

Conventions:

- ``uv`` follows OBJ (and trimesh): ``(0, 0)`` is the **bottom-left** corner of the image,
  ``v`` grows upwards; ``texture[0]`` is the image's top row. glTF puts ``(0, 0)`` at the
  top-left; trimesh flips ``v`` on GLB export and import, so files carry each format's own
  convention.
- Vertices are split along UV seams: one ``uv`` per vertex, faces index both. ``normals``
  (optional) are computed on the welded surface so that the seams do not show in shading.
- Colour space: ``texture`` holds what the photos hold (sRGB-encoded for 8-bit photos, the
  project's convention, see :mod:`mitremesh.io.capture`). glTF's ``baseColorTexture`` and
  OBJ viewers' ``map_Kd`` are sRGB-encoded images, so an sRGB texture is written as it is
  and a ``color_space="linear"`` one (generated scenes) is sRGB-encoded on write.
- The GLB material is a non-metal (``metallicFactor`` 0, ``roughnessFactor`` 1): glTF's
  default metallic factor 1 would show the texture as dark metal.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..atomic import write_bytes_atomic, write_text_atomic
from ..errors import InputError
from .images import linear_to_srgb, srgb_to_linear, write_image

#: suffixes :func:`save_textured` writes
TEXTURED_SUFFIXES = (".glb", ".obj")


@dataclass
class TexturedMesh:
    """A UV-mapped mesh with one texture.

    Attributes:
        positions: (V, 3) float64, vertices split along UV seams.
        faces: (F, 3) int64 indices into positions and uv.
        uv: (V, 2) float64 texture coordinates in [0, 1], OBJ convention (module doc).
        texture: (H, W, 3) float32 in [0, 1]; row 0 is the top of the image.
        normals: (V, 3) unit vertex normals of the welded surface, or None.
        color_space: ``"srgb"`` or ``"linear"``: what ``texture`` holds.
    """

    positions: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    texture: np.ndarray
    normals: np.ndarray | None = None
    color_space: str = "srgb"

    def __post_init__(self) -> None:
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float64)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)
        self.uv = np.ascontiguousarray(self.uv, dtype=np.float64)
        self.texture = np.ascontiguousarray(self.texture, dtype=np.float32)
        v = len(self.positions)
        if self.positions.ndim != 2 or self.positions.shape[1] != 3:
            raise ValueError(f"positions: expected (V, 3), got {self.positions.shape}")
        if self.uv.shape != (v, 2):
            raise ValueError(f"uv: expected ({v}, 2), got {self.uv.shape}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3 or len(self.faces) == 0:
            raise ValueError(f"faces: expected (F, 3) with F > 0, got {self.faces.shape}")
        if self.faces.min() < 0 or self.faces.max() >= v:
            raise ValueError(f"faces: indices outside [0, {v - 1}]")
        if self.texture.ndim != 3 or self.texture.shape[2] != 3:
            raise ValueError(f"texture: expected (H, W, 3), got {self.texture.shape}")
        if self.normals is not None:
            self.normals = np.ascontiguousarray(self.normals, dtype=np.float64)
            if self.normals.shape != (v, 3):
                raise ValueError(f"normals: expected ({v}, 3), got {self.normals.shape}")
        if self.color_space not in ("srgb", "linear"):
            raise ValueError(f"color_space: expected 'srgb' or 'linear', got {self.color_space!r}")

    @property
    def V(self) -> int:  # noqa: N802 - the shape names of the design document
        return len(self.positions)

    @property
    def F(self) -> int:  # noqa: N802
        return len(self.faces)

    def srgb_texture(self) -> np.ndarray:
        """(H, W, 3) float32 sRGB-encoded texture (what GLB and OBJ files hold)."""
        if self.color_space == "srgb":
            return np.clip(self.texture, 0.0, 1.0)
        return linear_to_srgb(self.texture).astype(np.float32)


def _png_bytes(texture: np.ndarray) -> bytes:
    import cv2

    img = np.round(np.clip(texture, 0.0, 1.0) * 255.0).astype(np.uint8)
    ok, buf = cv2.imencode(".png", img[..., ::-1])
    if not ok:  # pragma: no cover - OpenCV always encodes uint8 RGB
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def _write_glb(path: Path, mesh: TexturedMesh) -> None:
    import trimesh
    from PIL import Image

    image = Image.open(io.BytesIO(_png_bytes(mesh.srgb_texture())))
    material = trimesh.visual.material.PBRMaterial(
        name="texture",
        baseColorTexture=image,
        metallicFactor=0.0,
        roughnessFactor=1.0,
    )
    visual = trimesh.visual.TextureVisuals(uv=mesh.uv, material=material)
    tm = trimesh.Trimesh(mesh.positions, mesh.faces, visual=visual, process=False)
    normals = mesh.normals is not None
    if normals:
        tm.vertex_normals = mesh.normals
    glb = tm.export(file_type="glb", include_normals=normals)
    write_bytes_atomic(path, _with_buffer_view_targets(glb))


#: glTF ``bufferView.target`` of vertex attributes and of indices
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def _with_buffer_view_targets(glb: bytes) -> bytes:
    """``glb`` with ``bufferView.target`` set on the vertex and index views (trimesh leaves
    it out; the Khronos validator hints at each such view, and some loaders guess)."""
    import struct

    n_json, kind = struct.unpack_from("<II", glb, 12)
    if glb[:4] != b"glTF" or kind != 0x4E4F534A:  # pragma: no cover - trimesh writes this
        raise RuntimeError("GLB without a leading JSON chunk")
    doc = json.loads(glb[20 : 20 + n_json])
    views, accessors = doc.get("bufferViews", []), doc.get("accessors", [])
    for mesh in doc.get("meshes", []):
        for prim in mesh.get("primitives", []):
            for a in prim.get("attributes", {}).values():
                views[accessors[a]["bufferView"]]["target"] = _ARRAY_BUFFER
            if "indices" in prim:
                views[accessors[prim["indices"]]["bufferView"]]["target"] = _ELEMENT_ARRAY_BUFFER
    text = json.dumps(doc, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)  # chunks are 4-byte aligned, JSON padded with spaces
    rest = glb[20 + n_json :]
    head = struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(text) + len(rest))
    return head + struct.pack("<II", len(text), 0x4E4F534A) + text + rest


def _write_obj(path: Path, mesh: TexturedMesh) -> None:
    png = path.with_suffix(".png")
    mtl = path.with_suffix(".mtl")
    write_image(png, mesh.srgb_texture())
    write_text_atomic(
        mtl,
        "# mitremesh\nnewmtl texture\nKa 0 0 0\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\n"
        f"map_Kd {png.name}\n",
    )
    v = mesh.positions
    parts = [f"# mitremesh\nmtllib {mtl.name}\n"]
    parts.append(("v %.9g %.9g %.9g\n" * len(v)) % tuple(v.ravel().tolist()))
    parts.append(("vt %.7g %.7g\n" * len(v)) % tuple(mesh.uv.ravel().tolist()))
    f = mesh.faces + 1
    if mesh.normals is not None:
        parts.append(("vn %.6g %.6g %.6g\n" * len(v)) % tuple(mesh.normals.ravel().tolist()))
        row, idx = "f %d/%d/%d %d/%d/%d %d/%d/%d\n", np.repeat(f, 3, axis=1)
    else:
        row, idx = "f %d/%d %d/%d %d/%d\n", np.repeat(f, 2, axis=1)
    parts.append("usemtl texture\n" + (row * len(f)) % tuple(idx.ravel().tolist()))
    write_text_atomic(path, "".join(parts))


def save_textured(path: str | os.PathLike, mesh: TexturedMesh) -> list[Path]:
    """Write ``mesh`` atomically as ``.glb`` or ``.obj`` (+ ``.mtl`` and ``.png`` beside it).

    Returns:
        The files written.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".glb":
        _write_glb(path, mesh)
        return [path]
    if suffix == ".obj":
        _write_obj(path, mesh)
        return [path, path.with_suffix(".mtl"), path.with_suffix(".png")]
    raise InputError(
        f"{path}: unsupported textured format {suffix!r} (supported: "
        f"{', '.join(TEXTURED_SUFFIXES)})"
    )


def load_textured(path: str | os.PathLike, color_space: str = "srgb") -> TexturedMesh:
    """Read a GLB or OBJ + MTL + PNG written by :func:`save_textured` (via trimesh).

    Args:
        color_space: what the returned ``texture`` holds; files hold sRGB.
    """
    import trimesh

    path = Path(path)
    if path.suffix.lower() not in TEXTURED_SUFFIXES:
        raise InputError(f"{path}: expected one of {', '.join(TEXTURED_SUFFIXES)}")
    if not path.is_file():
        raise FileNotFoundError(2, "mesh file not found", str(path))
    tm = trimesh.load(path, force="mesh", process=False)
    visual = tm.visual
    material = getattr(visual, "material", None)
    image = getattr(material, "baseColorTexture", None) or getattr(material, "image", None)
    if getattr(visual, "uv", None) is None or image is None:
        raise InputError(f"{path}: no texture coordinates or no texture image")
    tex = np.asarray(image.convert("RGB"), dtype=np.float32) / 255.0
    if color_space == "linear":
        tex = srgb_to_linear(tex).astype(np.float32)
    return TexturedMesh(tm.vertices, tm.faces, visual.uv, tex, color_space=color_space)


#: The Khronos validator's node module: ``$MITREMESH_GLTF_VALIDATOR``, else where
#: scripts/test.sh installs it (``npm install --prefix <venv>/node gltf-validator``).
GLTF_VALIDATOR = Path(
    os.environ.get(
        "MITREMESH_GLTF_VALIDATOR", Path(sys.prefix) / "node" / "node_modules" / "gltf-validator"
    )
)
_VALIDATE_JS = """
const [lib, file] = process.argv.slice(-2);  // node -e: argv is [node, ...args]
const validator = require(lib);
const data = new Uint8Array(require('fs').readFileSync(file));
validator.validateBytes(data)
  .then((r) => console.log(JSON.stringify(r.issues)))
  .catch((e) => { console.error(String(e)); process.exit(1); });
"""


def validate_glb(path: str | os.PathLike, validator: Path | None = None) -> dict | str:
    """The Khronos glTF validator's ``issues`` of a GLB file (``numErrors``,
    ``numWarnings``, ``messages``, ...), run under node.

    Returns:
        The issues dict, or a string saying why the validator could not run (no node, the
        npm package ``gltf-validator`` not installed at :data:`GLTF_VALIDATOR`).

    Raises:
        RuntimeError: the validator ran and failed (e.g. an unreadable file).
    """
    validator = Path(validator or GLTF_VALIDATOR)
    node = shutil.which("node")
    if node is None:
        return "node is not installed"
    if not (validator / "package.json").is_file():
        return (
            f"gltf-validator is not installed at {validator} (npm install --prefix "
            f"{validator.parent.parent} gltf-validator)"
        )
    cmd = [node, "-e", _VALIDATE_JS, str(validator), str(path)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if r.returncode != 0:
        raise RuntimeError(f"{path}: glTF validator failed: {r.stderr.strip()}")
    return json.loads(r.stdout)
