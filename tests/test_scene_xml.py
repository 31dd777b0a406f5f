"""Mitsuba scene XML input: sensors -> Cameras (exact inverse of sensor_dict), mesh, images."""

from __future__ import annotations

import numpy as np
import pytest

from mitremesh.errors import FormatError, InputError
from mitremesh.io.camera import Camera, look_at
from mitremesh.io.images import write_image
from mitremesh.io.meshes import save_mesh
from mitremesh.mesh import Mesh
from mitremesh.pipeline import load_capture


def sensor_xml(cam: Camera, sid: str | None) -> str:
    """A perspective sensor in scene-XML form, with the values ``sensor_dict`` uses."""
    from mitremesh.render.sensors import sensor_to_world

    fov = float(np.degrees(2 * np.arctan(0.5 * cam.width / cam.fx)))
    m = " ".join(repr(float(v)) for v in sensor_to_world(cam).ravel())
    ident = f' id="{sid}"' if sid else ""
    return f"""
  <sensor type="perspective"{ident}>
    <float name="fov" value="{fov!r}"/>
    <string name="fov_axis" value="x"/>
    <float name="principal_point_offset_x" value="{(0.5 * cam.width - cam.cx) / cam.width!r}"/>
    <float name="principal_point_offset_y" value="{(0.5 * cam.height - cam.cy) / cam.height!r}"/>
    <float name="near_clip" value="{cam.near!r}"/>
    <float name="far_clip" value="{cam.far!r}"/>
    <transform name="to_world"><matrix value="{m}"/></transform>
    <film type="hdrfilm">
      <integer name="width" value="{cam.width}"/><integer name="height" value="{cam.height}"/>
    </film>
  </sensor>"""


def _cameras() -> list[Camera]:
    return [
        Camera(60.0, 60.0, 28.3, 21.1, 64, 48, look_at([0.3, 0.2, 3.0], [0, 0, 0]), 0.1, 20.0),
        Camera(45.0, 45.0, 16.0, 16.0, 32, 32, look_at([-2.0, 1.0, 1.0], [0, 0.1, 0]), 0.2, 9.0),
    ]


def _scene(tmp_path, ids=("view_000", "view_001"), extra="") -> tuple[list[Camera], Mesh]:
    import trimesh

    ico = trimesh.creation.icosphere(subdivisions=1)
    rng = np.random.default_rng(0)
    mesh = Mesh(ico.vertices * 0.5, ico.faces, {"color": rng.uniform(0, 1, (len(ico.vertices), 3))})
    save_mesh(tmp_path / "mesh.ply", mesh)
    cams = _cameras()
    body = "".join(sensor_xml(c, i) for c, i in zip(cams, ids))
    shape = '<shape type="ply" id="obj"><string name="filename" value="mesh.ply"/></shape>'
    (tmp_path / "scene.xml").write_text(
        f'<scene version="3.0.0">{body}\n  {shape}{extra}\n</scene>'
    )
    return cams, mesh


def test_sensors_become_the_original_cameras(tmp_path, mi):
    from mitremesh.render.scene_xml import load_scene

    cams, mesh = _scene(tmp_path)
    sc = load_scene(tmp_path / "scene.xml")
    assert [c.name for c in sc.cameras] == ["view_000", "view_001"]
    for a, b in zip(cams, sc.cameras):
        assert (a.width, a.height) == (b.width, b.height)
        assert b.fx == b.fy == pytest.approx(a.fx, rel=1e-5)
        assert (b.cx, b.cy) == pytest.approx((a.cx, a.cy), abs=1e-4)
        assert (b.near, b.far) == pytest.approx((a.near, a.far), rel=1e-6)
        np.testing.assert_allclose(b.c2w, a.c2w, atol=1e-6)
    np.testing.assert_allclose(sc.mesh.positions, mesh.positions, atol=1e-7)
    np.testing.assert_array_equal(sc.mesh.faces, mesh.faces)
    np.testing.assert_allclose(sc.mesh.attrs["color"], mesh.attrs["color"], atol=0.5 / 255 + 1e-7)
    assert "vertex_color in 0..255 divided by 255" in sc.meta["mesh_report"]


def test_mitsuba_rays_pass_through_the_projected_pixels(tmp_path, mi):
    """Independent of sensor_dict: rays Mitsuba's own sensors shoot through film positions
    (u/W, v/H) must hit 3D points that the extracted Camera projects back to (u, v)."""
    from mitremesh.render.scene_xml import load_scene

    _scene(tmp_path)
    sc = load_scene(tmp_path / "scene.xml")
    scene = mi.load_file(str(tmp_path / "scene.xml"))
    rng = np.random.default_rng(2)
    for sensor, cam in zip(scene.sensors(), sc.cameras):
        uv = rng.uniform(0, 1, (20, 2)) * [cam.width, cam.height]
        ray, _ = sensor.sample_ray(
            0.0, 0.5, mi.Point2f(uv[:, 0] / cam.width, uv[:, 1] / cam.height), mi.Point2f(0.5, 0.5)
        )
        o, d = np.array(ray.o).T, np.array(ray.d).T
        np.testing.assert_allclose(cam.project(o + 2.5 * d)[0], uv, atol=2e-3)


def test_lookat_and_fov_axis_y(tmp_path, mi):
    from mitremesh.render.scene_xml import load_scene

    xml = """<scene version="3.0.0"><sensor type="perspective">
      <float name="fov" value="30"/><string name="fov_axis" value="y"/>
      <transform name="to_world"><lookat origin="1,2,3" target="0,0.5,0" up="0,1,0"/></transform>
      <film type="hdrfilm"><integer name="width" value="40"/><integer name="height" value="20"/></film>
    </sensor></scene>"""
    (tmp_path / "s.xml").write_text(xml)
    (cam,) = load_scene(tmp_path / "s.xml").cameras
    assert cam.fy == pytest.approx(10 / np.tan(np.radians(15)), rel=1e-5)
    eye = np.array([1.0, 2, 3])
    fwd = -eye + [0, 0.5, 0]
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0, 1, 0])  # OpenCV x: image right; y = z x x: image down
    right /= np.linalg.norm(right)
    want = np.eye(4)
    want[:3, 0], want[:3, 1], want[:3, 2], want[:3, 3] = right, np.cross(fwd, right), fwd, eye
    np.testing.assert_allclose(cam.c2w, want, atol=1e-6)
    # A point above the target is in the upper half of the image (v < cy).
    assert cam.project(np.array([[0.0, 1.0, 0.0]]))[0][0, 1] < cam.cy
    assert (cam.cx, cam.cy, cam.name) == (20.0, 10.0, "sensor_000")


def test_capture_from_xml_by_id_and_by_order(tmp_path, mi):
    cams, _ = _scene(tmp_path)
    for c, name in zip(cams, ("view_000", "view_001")):
        write_image(tmp_path / "images" / f"{name}.png", np.full((c.height, c.width, 4), 0.5))
    cap = load_capture(tmp_path / "scene.xml")
    assert cap.meta["format"] == "mitsuba" and len(cap.views) == 2
    assert cap.views[1].image.shape == (32, 32, 3) and cap.views[1].mask.all()
    assert cap.meta["scene_mesh"].F == 80
    # Without ids, images are taken in sorted order.
    _scene(tmp_path, ids=(None, None))
    (tmp_path / "images" / "view_000.png").rename(tmp_path / "images" / "a.png")
    (tmp_path / "images" / "view_001.png").rename(tmp_path / "images" / "b.png")
    cap = load_capture(tmp_path / "scene.xml")
    assert [v.name for v in cap.views] == ["sensor_000", "sensor_001"]
    (tmp_path / "images" / "b.png").unlink()
    with pytest.raises(InputError, match="1 images for 2 sensors"):
        load_capture(tmp_path / "scene.xml")


def test_bad_scene_files_give_one_line_errors(tmp_path, mi):
    from mitremesh.render.scene_xml import load_scene

    (tmp_path / "bad.xml").write_text('<scene version="3.0.0"><sensor type="perspective">')
    with pytest.raises(FormatError, match=r"bad\.xml: Mitsuba cannot load the scene") as e:
        load_scene(tmp_path / "bad.xml")
    assert "\n" not in str(e.value)
    (tmp_path / "none.xml").write_text('<scene version="3.0.0"><shape type="sphere"/></scene>')
    with pytest.raises(InputError, match="no perspective sensor"):
        load_scene(tmp_path / "none.xml")
    with pytest.raises(FileNotFoundError):
        load_scene(tmp_path / "missing.xml")
