"""The vcolor_projective plugin through Mitsuba's own interfaces: scene XML, mi.render,
forward/backward mode, property validation."""

from __future__ import annotations

import numpy as np
import pytest
from _render_scenes import camera, sphere, weights

import mitremesh.render  # noqa: F401  (registers the plugin factory)
from mitremesh.config import RenderConfig
from mitremesh.render.integrator import integrator_class
from mitremesh.render.renderer import MeshRenderer
from mitremesh.render.sensors import sensor_to_world

RES = 32


def _write_ply(path, v, f, c):
    """ASCII PLY with float red/green/blue (Mitsuba reads them as a 3-float vertex_color)."""
    lines = [
        "ply",
        "format ascii 1.0",
        f"element vertex {len(v)}",
        *[f"property float {n}" for n in ("x", "y", "z", "red", "green", "blue")],
        f"element face {len(f)}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    lines += [" ".join(f"{x:.7g}" for x in row) for row in np.hstack([v, c])]
    lines += [f"3 {a} {b} {d}" for a, b, d in f]
    path.write_text("\n".join(lines) + "\n")


def _xml(ply, cam, aovs="depth,normal", rfilter="box", pixel_format="rgba"):
    m = sensor_to_world(cam)
    matrix = " ".join(f"{x:.9g}" for x in m.ravel())
    fov = np.degrees(2 * np.arctan(0.5 * cam.width / cam.fx))
    return f"""<scene version="3.0.0">
  <integrator type="vcolor_projective">
    <string name="aovs" value="{aovs}"/>
    <rgb name="background" value="0.1, 0.2, 0.3"/>
    <integer name="sppp" value="4"/>
  </integrator>
  <sensor type="perspective">
    <float name="fov" value="{fov}"/>
    <string name="fov_axis" value="x"/>
    <transform name="to_world"><matrix value="{matrix}"/></transform>
    <sampler type="independent"><integer name="sample_count" value="16"/></sampler>
    <film type="hdrfilm">
      <integer name="width" value="{cam.width}"/>
      <integer name="height" value="{cam.height}"/>
      <string name="pixel_format" value="{pixel_format}"/>
      <boolean name="sample_border" value="true"/>
      <rfilter type="{rfilter}"/>
    </film>
  </sensor>
  <shape type="ply" id="mesh">
    <string name="filename" value="{ply}"/>
    <bsdf type="diffuse">
      <texture type="mesh_attribute" name="reflectance">
        <string name="name" value="vertex_color"/>
      </texture>
    </bsdf>
  </shape>
</scene>"""


@pytest.fixture(scope="module")
def xml_scene(tmp_path_factory, mi):
    v, f, c = sphere(3)
    cam = camera(RES)
    ply = tmp_path_factory.mktemp("plugin") / "sphere.ply"
    _write_ply(ply, v, f, c)
    return mi.load_string(_xml(ply, cam)), (v, f, c), cam, ply


def test_scene_xml_render_matches_mesh_renderer(xml_scene, mi):
    scene, (v, f, c), cam, _ = xml_scene
    assert isinstance(scene.integrator(), integrator_class())
    img = np.array(mi.render(scene, spp=64, seed=1))
    assert img.shape == (RES, RES, 3 + 1 + 1 + 3)  # RGB, A, depth, normal
    r = MeshRenderer([cam], RenderConfig(spp=64, background=(0.1, 0.2, 0.3)))
    r.set_mesh(v, f, c, requires_grad=False)
    ref = r.render(0, seed=1)
    np.testing.assert_allclose(img[..., 3], ref["alpha"], atol=0.2)
    assert abs(img[..., 3].sum() - ref["alpha"].sum()) < 0.01 * ref["alpha"].sum()
    inner = (ref["alpha"] == 1) & (img[..., 3] == 1)
    np.testing.assert_allclose(img[inner][:, :3], ref["rgb"][inner], atol=2e-3)
    np.testing.assert_allclose(img[inner][:, 4], ref["depth"][inner], rtol=1e-4)
    np.testing.assert_allclose(img[inner][:, 5:], ref["normal"][inner], atol=2e-3)
    empty = (ref["alpha"] == 0) & (img[..., 3] == 0)
    np.testing.assert_allclose(
        img[empty][:, :3], np.broadcast_to([0.1, 0.2, 0.3], (empty.sum(), 3)), atol=1e-6
    )


def test_mi_render_backward_matches_mesh_renderer(xml_scene, mi):
    """Gradients through mi.render + dr.backward (film layout) agree with the
    MeshRenderer's (different samples: 10% tolerance on a translation)."""
    import drjit as dr

    scene, (v, f, c), cam, _ = xml_scene
    w = weights(RES)
    wimg = np.concatenate([w["rgb"], w["alpha"][..., None], np.zeros((RES, RES, 4))], -1)
    params = mi.traverse(scene)
    key = "mesh.vertex_positions"
    vals = []
    for s in range(6):
        dr.enable_grad(params[key])
        params.update()
        img = mi.render(scene, params, spp=8, seed=s)
        dr.backward(dr.sum(img * mi.TensorXf(wimg.astype(np.float32))))
        vals.append(float(dr.grad(params[key]).numpy().reshape(-1, 3)[:, 0].sum()))
        dr.clear_grad(params[key])
    r = MeshRenderer([cam], RenderConfig(spp=8, spp_silhouette=256, background=(0.1, 0.2, 0.3)))
    r.set_mesh(v, f, c)
    ours = []
    for s in range(6):
        r.render(0, channels=("rgb", "alpha"), seed=s)
        r.backward(0, {"rgb": w["rgb"], "alpha": w["alpha"]}, seed=s)
        ours.append(float(r.gradients()[0][:, 0].sum()))
    assert abs(np.mean(vals) - np.mean(ours)) < 0.1 * abs(np.mean(ours)), (vals, ours)


def test_forward_mode_is_refused_clearly(xml_scene, mi):
    scene = xml_scene[0]
    with pytest.raises(NotImplementedError, match="forward-mode"):
        scene.integrator().render_forward(scene, mi.traverse(scene))


def test_property_validation(mi):
    with pytest.raises(Exception, match="aovs"):
        mi.load_dict({"type": "vcolor_projective", "aovs": "depth,albedo"})
    with pytest.raises(Exception, match="normal_space"):
        mi.load_dict({"type": "vcolor_projective", "normal_space": "screen"})
    with pytest.raises(Exception, match="silhouette_sampling"):
        mi.load_dict({"type": "vcolor_projective", "silhouette_sampling": "sobol"})
    with pytest.raises(Exception, match="background"):
        mi.load_dict({"type": "vcolor_projective", "background": "red"})
    assert "pluginparameters" in integrator_class().__doc__


def test_differentiable_rendering_needs_box_filter(xml_scene, mi):
    import drjit as dr

    _, (v, f, c), cam, ply = xml_scene
    scene = mi.load_string(_xml(ply, cam, rfilter="gaussian"))
    img = mi.render(scene, spp=4)  # the primal render works with any filter
    assert np.isfinite(np.array(img)).all()
    params = mi.traverse(scene)
    dr.enable_grad(params["mesh.vertex_positions"])
    params.update()
    with pytest.raises(Exception, match="box"):
        dr.backward(dr.sum(mi.render(scene, params, spp=4)))
