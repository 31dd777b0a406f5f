"""Scene XML both ways: export-scene of a capture, refine --scene on it, colours in plain Mitsuba."""

from __future__ import annotations

import numpy as np
import pytest

from mitremesh.errors import InputError


@pytest.fixture(scope="module")
def scene(tmp_path_factory, mi):
    from mitremesh.scenegen import SceneConfig, make_scene

    out = tmp_path_factory.mktemp("xmlscene")
    meta = make_scene("band", out, SceneConfig(views=9, resolution=32, spp=2, gt_faces=4000))
    return out, meta


def _export(scene, folder, *extra):
    from mitremesh.cli import main

    out, meta = scene
    xml = folder / "scene.xml"
    argv = ["export-scene", "--capture", str(out), "--mesh", str(out / meta["init_mesh"])]
    assert main(argv + ["--out", str(xml), *extra]) == 0
    return xml


def test_export_then_load_gives_the_capture_back(scene, tmp_path, capsys):
    from mitremesh.io.meshes import load_mesh
    from mitremesh.pipeline import load_capture
    from mitremesh.render.scene_xml import load_scene, test_views

    out, meta = scene
    xml = _export(scene, tmp_path / "x")
    assert "mitremesh refine --scene" in capsys.readouterr().out
    a, b = load_capture(out), load_capture(xml)
    assert b.meta["format"] == "mitsuba"
    assert b.meta["color_space"] == a.meta["color_space"] == "linear"  # as generated scenes
    assert test_views(xml, len(b.views)) == [0, 8]  # the split is read from the file
    assert (a.train_ids, a.test_ids) == (b.train_ids, b.test_ids) == (a.train_ids, [0, 8])
    for va, vb in zip(a.views, b.views):
        assert vb.name == va.name  # the sensor id, i.e. the image file stem
        # RGBA photos load premultiplied (off the 8-bit grid) and are written as 16-bit PNG
        np.testing.assert_allclose(vb.image, va.image, atol=1 / 65535)
        np.testing.assert_array_equal(vb.mask, va.mask)
        np.testing.assert_allclose(vb.camera.c2w, va.camera.c2w, atol=1e-6)
        assert vb.camera.fx == pytest.approx(va.camera.fx, rel=1e-6)
    init = load_mesh(out / meta["init_mesh"])
    sc = load_scene(xml)
    np.testing.assert_allclose(sc.mesh.positions, init.positions, atol=1e-6)
    np.testing.assert_allclose(sc.mesh.attrs["color"], init.attrs["color"], atol=1e-6)
    assert any("texture scale 0.00392157" in r for r in sc.meta["mesh_report"])
    with pytest.raises(InputError, match="already holds files"):
        _export_raw(scene, xml)
    other = tmp_path / "masks_taken" / "scene.xml"  # the masks' folder is checked too
    (other.parent / "masks").mkdir(parents=True)
    (other.parent / "masks" / "mine.png").write_bytes(b"a file of the user's")
    with pytest.raises(InputError, match="masks: already holds files"):
        _export_raw(scene, other)
    assert sorted(p.name for p in other.parent.rglob("*")) == ["masks", "mine.png"]


def _export_raw(scene, xml):
    from mitremesh.io.meshes import load_mesh
    from mitremesh.pipeline import load_capture
    from mitremesh.render.scene_xml import export_capture_scene

    out, meta = scene
    export_capture_scene(load_capture(out), load_mesh(out / meta["init_mesh"]), xml)


def test_refine_scene_reproduces_the_capture_run(scene, tmp_path):
    from mitremesh import config
    from mitremesh.pipeline import load_inputs, refine_to_folder

    out, meta = scene
    xml = _export(scene, tmp_path / "x")
    cfg = config.preset("fast")
    cfg.iterations, cfg.checkpoint_every = 1, 0
    runs = {}
    for tag, kw in (("capture", {"capture": out, "mesh": out / meta["init_mesh"]}),
                    ("scene", {"scene": xml})):  # fmt: skip
        cap, mesh = load_inputs(**kw)
        runs[tag] = refine_to_folder(cap, mesh, tmp_path / tag, cfg, progress=False)
    a, b = runs["capture"], runs["scene"]
    assert (a["vertices_init"], a["test_views"]) == (b["vertices_init"], b["test_views"])
    assert b["psnr_init"] == pytest.approx(a["psnr_init"], abs=1e-4)
    assert b["psnr_masked_init"] == pytest.approx(a["psnr_masked_init"], abs=1e-4)


def test_float_colour_ply_needs_no_scale(scene, tmp_path, mi):
    from mitremesh.io.meshes import load_mesh
    from mitremesh.render.scene_xml import load_scene

    out, meta = scene
    xml = _export(scene, tmp_path / "f", "--float-colors")
    assert '<float name="scale" value="1"/>' in xml.read_text()
    shape = [s for s in mi.load_file(str(xml)).shapes() if s.is_mesh()][0]
    raw = np.asarray(mi.traverse(shape)["vertex_color"]).reshape(-1, 3)
    assert raw.max() <= 1.0  # Mitsuba loads the float columns in [0, 1]
    sc = load_scene(xml)
    init = load_mesh(out / meta["init_mesh"])
    np.testing.assert_allclose(sc.mesh.attrs["color"], init.attrs["color"], atol=1e-6)
    assert load_mesh(xml.parent / "scene_mesh.ply").attrs["color"].max() <= 1.0


USER_XML = """<scene version="3.0.0">
  <integrator type="vcolor_projective"/>
  <sensor type="perspective">
    <float name="fov" value="40"/>
    <transform name="to_world"><lookat origin="0.4,0.6,3.2" target="0,0,0" up="0,1,0"/></transform>
    <film type="hdrfilm"><integer name="width" value="40"/><integer name="height" value="40"/>
      <rfilter type="box"/></film>
  </sensor>
  <shape type="ply"><string name="filename" value="{ply}"/>
    <bsdf type="diffuse"><texture type="mesh_attribute" name="reflectance">
      <string name="name" value="vertex_color"/>{scale}
    </texture></bsdf>
  </shape>
</scene>"""


@pytest.mark.parametrize("float_colors", [False, True])
def test_written_refined_ply_renders_right_from_a_user_xml(scene, tmp_path, mi, float_colors):
    from mitremesh.io.meshes import load_mesh, save_mesh
    from mitremesh.render.renderer import MeshRenderer
    from mitremesh.render.scene_xml import UCHAR_SCALE, load_scene

    out, meta = scene
    mesh = load_mesh(out / meta["gt_mesh"]).with_attrs(["color"])
    save_mesh(tmp_path / "refined.ply", mesh, float_colors=float_colors)
    scale = "" if float_colors else f'\n      <float name="scale" value="{UCHAR_SCALE!r}"/>'
    (tmp_path / "user.xml").write_text(USER_XML.format(ply="refined.ply", scale=scale))
    img = np.asarray(mi.render(mi.load_file(str(tmp_path / "user.xml")), spp=64))[..., :3]
    cam = load_scene(tmp_path / "user.xml").cameras[0]
    r = MeshRenderer([cam])
    r.set_mesh(mesh.positions, mesh.faces, mesh.attrs["color"], requires_grad=False)
    ours = r.render(0, channels=("rgb",), spp=64)["rgb"]
    assert img.max() <= 1.0 + 1e-5 and ours.max() > 0.3
    assert np.abs(img - ours).mean() < 0.01
    if not float_colors:  # the same file without the scale: 255x too bright
        (tmp_path / "bare.xml").write_text(USER_XML.format(ply="refined.ply", scale=""))
        bare = np.asarray(mi.render(mi.load_file(str(tmp_path / "bare.xml")), spp=4))
        assert bare.max() > 50


def test_sensor_ids_and_test_view_errors(tmp_path, mi):
    from mitremesh.render.scene_xml import sensor_ids, test_views

    assert sensor_ids(["view_000", "0001.jpg", "", "a b", "a b"]) == [
        "view_000",
        "view_0001",
        "view_002",
        "a_b",
        "a_b_1",
    ]
    (tmp_path / "s.xml").write_text(
        '<scene version="3.0.0"><default name="mitremesh_test_views" value="0, 9"/></scene>'
    )
    with pytest.raises(InputError, match=r"s\.xml: default 'mitremesh_test_views'.*\[0, 4\)"):
        test_views(tmp_path / "s.xml", 4)
    assert test_views(tmp_path / "s.xml", 10) == [0, 9]


def test_cli_errors_are_one_line(scene, tmp_path, capsys):
    from mitremesh.cli import main

    out, meta = scene
    base = ["export-scene", "--capture", str(out), "--mesh", str(out / meta["init_mesh"])]
    assert main(base + ["--out", str(tmp_path / "scene.txt")]) == 2
    assert "expected a .xml file name" in capsys.readouterr().err
    assert main(base + ["--out", str(out / meta["init_mesh"] / "s.xml")]) == 2  # under a file
    err = capsys.readouterr().err.strip()
    assert err.startswith("mitremesh export-scene: error: --out") and len(err.splitlines()) == 1
    assert "is a file, not a folder" in err and not (tmp_path / "images").exists()
