"""Textured rendering, baking and fine-tuning of export-asset (mitremesh.asset)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("xatlas", reason="the 'asset' extra (xatlas) is not installed")
pytest.importorskip("pymeshlab", reason="the 'asset' extra (pymeshlab) is not installed")

from mitremesh.asset import AssetConfig, FinetuneConfig, asset_metrics, make_asset  # noqa: E402
from mitremesh.asset.finetune import finetune_texture  # noqa: E402
from mitremesh.asset.render import TexturedRenderer  # noqa: E402
from mitremesh.io.camera import Camera, look_at  # noqa: E402
from mitremesh.io.textured import TexturedMesh  # noqa: E402
from mitremesh.optimize.report import render_metrics  # noqa: E402
from mitremesh.render.renderer import MeshRenderer  # noqa: E402

#: Held-out masked PSNR (dB) that a baked texture must reach on the generated band scene
#: (64² photos, 10 views, GT mesh decimated 40k -> 4000 faces, 256² texture; measured 30.2
#: baked, 30.6 after 15 fine-tuning steps, vertex colours at 4000 faces 24.7).
BAKE_PSNR_MIN = 28.0


def _quad(texture: np.ndarray) -> TexturedMesh:
    """The square [-1, 1]² in z = 0 with uv = (x + 1) / 2, (y + 1) / 2 (v up)."""
    p = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)
    return TexturedMesh(p, [[0, 1, 2], [0, 2, 3]], (p[:, :2] + 1) / 2, texture)


def _front_camera(size: int = 64) -> Camera:
    c2w = look_at(np.array([0.0, 0.0, 3.0]), np.zeros(3))
    return Camera(size, size, size / 2, size / 2, size, size, c2w)


def test_texture_orientation_matches_the_obj_convention(mi):
    """Texture row 0 is the top of the image, v = 1: it shows at the top of the render."""
    tex = np.zeros((4, 4, 3), np.float32)
    tex[0, 0] = (1, 0, 0)  # top-left texel
    cam = _front_camera()
    r = TexturedRenderer([cam], _quad(tex), spp=1)
    rgb = r.render(0)["rgb"]
    top_left = cam.project(np.array([[-0.75, 0.75, 0.0]]))[0][0].astype(int)
    bottom_left = cam.project(np.array([[-0.75, -0.75, 0.0]]))[0][0].astype(int)
    assert rgb[top_left[1], top_left[0], 0] > 0.9
    assert rgb[bottom_left[1], bottom_left[0], 0] < 0.1


def test_texture_gradient_reaches_the_texels(mi):
    tex = np.full((8, 8, 3), 0.5, np.float32)
    cam = _front_camera(32)
    r = TexturedRenderer([cam], _quad(tex), spp=2)
    r.set_background((1.0, 1.0, 1.0))
    out = r.render(0)
    assert out["alpha"].max() == 1.0 and out["rgb"][0, 0, 0] == 1.0  # corners: background
    import drjit as dr

    from mitremesh.asset.render import TEXTURE_KEY

    dr.enable_grad(r.params[TEXTURE_KEY])
    r.params.update()
    r.render(0)
    r.backward(0, np.ones((32, 32, 3), np.float32))
    g = dr.grad(r.params[TEXTURE_KEY]).numpy()
    # d(sum of pixels)/d(texel) > 0 everywhere the quad shows the texture, and sums to the
    # covered pixel count per channel (the bilinear weights of each sample sum to one)
    assert (g > 0).mean() > 0.9
    np.testing.assert_allclose(g[..., 0].sum(), (out["alpha"] > 0).sum(), rtol=0.05)


@pytest.fixture(scope="module")
def band(tmp_path_factory):
    from mitremesh.io.meshes import load_mesh
    from mitremesh.pipeline import load_capture
    from mitremesh.scenegen import SceneConfig, make_scene

    out = tmp_path_factory.mktemp("band")
    make_scene("band", out, SceneConfig(views=10, resolution=64, spp=4, background="white"))
    return load_capture(out), load_mesh(out / "gt.ply")


@pytest.mark.slow
def test_bake_then_render_reproduces_the_procedural_texture(mi, band):
    capture, gt = band
    res = make_asset(gt, capture, AssetConfig(faces=4000, texture=256, bake="photos"))
    assert res.light.F <= 4000
    assert res.report["asset"]["texels_unseen"] < 0.01 * res.report["asset"]["texels"]
    tex, _ = asset_metrics(res, capture)
    vc, _ = render_metrics(
        MeshRenderer(capture.cameras),
        capture,
        res.light,
        capture.test_ids,
        background=res.background,
    )
    assert tex["psnr_masked"] >= BAKE_PSNR_MIN, tex
    assert tex["psnr_masked"] > vc["psnr_masked"] + 3  # the texture holds what vertices lose
    # fine-tuning lowers the training loss and keeps the held-out PSNR
    rep = finetune_texture(res.renderer, capture, res.background, FinetuneConfig(steps=15))
    assert np.mean(rep.losses[-5:]) < np.mean(rep.losses[:5])
    assert asset_metrics(res, capture)[0]["psnr_masked"] >= tex["psnr_masked"] - 0.1


@pytest.mark.slow
def test_bake_from_vertex_colours_matches_the_dense_render(mi, band):
    capture, gt = band
    res = make_asset(gt, None, AssetConfig(faces=4000, texture=256))
    assert res.renderer is None and res.report["source"] == "vertex colours"
    from mitremesh.metrics import psnr

    r = TexturedRenderer(capture.cameras, res.asset, spp=4)
    mr = MeshRenderer(capture.cameras)
    for i in capture.test_ids:
        a = r.render(i, seed=1)
        mr.set_mesh(gt.positions, gt.faces, gt.attrs["color"], requires_grad=False)
        b = mr.render(i, channels=("rgb", "alpha"), seed=1)
        mr.set_mesh(res.light.positions, res.light.faces, res.light.attrs["color"])
        c = mr.render(i, channels=("rgb", "alpha"), seed=1)
        both = (a["alpha"] > 0.99) & (b["alpha"] > 0.99) & (c["alpha"] > 0.99)
        # measured 28.9 / 28.2 dB (texture) and 24.0 / 23.6 dB (vertex colours)
        assert psnr(a["rgb"], b["rgb"], both) > 27.0
        assert psnr(a["rgb"], b["rgb"], both) > psnr(c["rgb"], b["rgb"], both) + 2.0


def test_dense_colors_follow_a_linear_colour_field(mi):
    """Colours of the nearest dense surface point along the normal (rays both ways)."""
    import trimesh

    from mitremesh.asset.bake import dense_colors
    from mitremesh.mesh import Mesh

    s = trimesh.creation.icosphere(5)
    dense = Mesh(s.vertices, s.faces, {"color": 0.5 + 0.4 * s.vertices})
    rng = np.random.default_rng(0)
    d = rng.normal(size=(500, 3))
    n = d / np.linalg.norm(d, axis=1, keepdims=True)
    r = rng.uniform(0.97, 1.03, size=(500, 1))  # inside and outside the surface
    got = dense_colors(dense, r * n, n)
    np.testing.assert_allclose(got, 0.5 + 0.4 * n, atol=0.01)
