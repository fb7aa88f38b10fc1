"""Tests of arm_nbv.scene: the object catalogue, normalisation, obstacles, errors.

References are derived: a cube of edge a has the bounding sphere a·√3/2, so its scale
after normalisation is known; every object's lowest point must lie on the support and
its footprint be centred where the YAML says; the planner's obstacles must be the
parts' own files and scales, readable by coal; the enclosing radius lies between half
the largest extent and half the bounding-box diagonal.
"""

from __future__ import annotations

import struct
import sys

import numpy as np
import pytest

from arm_nbv import assets
from arm_nbv import scene as sc
from arm_nbv.errors import ArmNbvError, AssetError, ConfigError, UnknownNameError
from arm_nbv.geometry import Box, Mesh

CATALOGUE = ["car", "duck", "teddy", "mug", "indoor", "random:000", "random:999"]


def _world_points(scene):
    return np.concatenate([sc._part_world_points(p) for p in scene.parts])


def _object_points(scene, name):
    return np.concatenate([sc._part_world_points(p) for p in scene.parts if p.object_name == name])


def test_scene_module_does_not_import_pybullet():
    import subprocess

    code = "import sys, arm_nbv.scene as s; s.load_scene('car').obstacles; print('pybullet' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_known_objects_lists_catalogue_and_random_pattern():
    names = sc.known_objects()
    for name in ("car", "duck", "teddy", "mug", "indoor"):
        assert name in names
    assert "random" not in names  # the template is not an object
    assert any(n.startswith("random:000") and "999" in n for n in names)


@pytest.mark.parametrize("name", CATALOGUE)
def test_catalogue_objects_are_normalised_and_stand_on_the_table(name):
    s = sc.load_scene(name)
    cfg = s.config
    assert s.parts and s.table is not None
    pts = _world_points(s)
    # nothing below the table top, and something on it (not floating)
    assert pts[:, 2].min() == pytest.approx(cfg.table.top_z, abs=1e-9)
    for spec in cfg.objects:
        obj = spec.name or sc._default_name(spec.source)
        op = _object_points(s, obj)
        r = spec.radius if spec.radius is not None else cfg.object_radius
        extent = op.max(0) - op.min(0)
        # the minimal enclosing radius is between half the largest extent and half the diagonal
        assert extent.max() / 2 - 1e-9 <= r <= np.linalg.norm(extent) / 2 + 1e-9
        centre = assets.bounding_sphere(op)[0]
        assert np.max(np.linalg.norm(op - centre, axis=1)) == pytest.approx(r, rel=1e-9)
        if not spec.stands_on:
            assert op[:, 2].min() == pytest.approx(cfg.table.top_z, abs=1e-9)
        xy = (op.min(0) + op.max(0))[:2] / 2
        np.testing.assert_allclose(xy, np.add(cfg.object_xy, spec.offset), atol=1e-9)
    # the hemisphere is centred on the whole group's bounding sphere
    np.testing.assert_allclose(s.object_center, assets.bounding_sphere(pts)[0], atol=1e-12)
    assert np.max(np.linalg.norm(pts - s.object_center, axis=1)) == pytest.approx(s.object_radius, rel=1e-9)
    assert s.object_radius <= 0.3  # fits within the hemisphere of every scene


def test_objects_standing_on_another_rest_on_its_top():
    s = sc.load_scene("indoor")
    table_top = _object_points(s, "coffee_table")[:, 2].max()
    for name in ("mug", "duck"):
        assert _object_points(s, name)[:, 2].min() == pytest.approx(table_top, abs=1e-9)
    assert table_top > s.config.table.top_z + 0.02


def test_hemisphere_follows_the_scene():
    s = sc.load_scene("car")
    h = s.hemisphere
    np.testing.assert_allclose(h.center, s.object_center)
    assert h.radius == s.config.hemisphere.radius == 0.4
    assert h.min_elevation_deg == s.config.hemisphere.min_elevation_deg
    assert sc.load_scene("indoor").hemisphere.radius == pytest.approx(0.42)


def test_obstacles_are_the_parts_own_geometry_and_coal_reads_them():
    import coal

    s = sc.load_scene("car")
    obstacles = s.obstacles
    boxes = [o for o in obstacles if isinstance(o, Box)]
    assert {"table", "ground", "pedestal"} <= {b.name for b in boxes}
    table = next(b for b in boxes if b.name == "table")
    assert table.pose[2, 3] + table.size[2] / 2 == pytest.approx(s.config.table.top_z)
    part_obstacles = obstacles[len(s.static_boxes):]
    assert len(part_obstacles) == len(s.parts)
    # the arm keeps the configured clearance from the object only
    assert s.config.object_clearance == 0.01
    assert all(ob.clearance == 0.01 for ob in part_obstacles) and all(b.clearance == 0.0 for b in s.static_boxes)
    assert all(ob.clearance == 0.0 for ob in sc.load_scene("car", object_clearance=0.0).obstacles)
    for part, ob in zip(s.parts, part_obstacles):
        np.testing.assert_array_equal(ob.pose, part.pose)
        if part.kind == "mesh":
            assert isinstance(ob, Mesh) and ob.path == part.path and ob.scale == part.scale
            bvh = coal.MeshLoader().load(ob.path, np.asarray(ob.scale))
            assert bvh.num_tris > 0
            # coal's vertices are the ones this module measured
            np.testing.assert_allclose(np.asarray(bvh.vertices()).min(0), (sc.mesh_vertices(part.path) * part.scale).min(0),
                                       atol=1e-5)
        elif part.kind == "box":
            assert isinstance(ob, Box) and ob.size == part.size
    assert hash(obstacles) == hash(sc.load_scene("car").obstacles)  # a stable key for checker caches


def test_robot_at_home_is_free_among_every_scene():
    from arm_nbv.robot import Robot

    for robot in (Robot("ur5"), Robot("panda")):
        for name in ("car", "indoor"):
            res = robot.check_collision(robot.home, sc.load_scene(name).obstacles)
            assert res.free, (robot, name, res)


def test_random_objects_come_from_the_template():
    a, b = sc.load_scene("random:000"), sc.load_scene("random:123")
    assert a.name == "random:000" and b.name == "random:123"
    assert a.parts[0].path.endswith("random_urdfs/000/000.obj")
    assert b.parts[0].path.endswith("random_urdfs/123/123.obj")
    assert a.parts[0].rgba != b.parts[0].rgba or a.parts[0].path != b.parts[0].path


@pytest.mark.parametrize("bad", ["sofa", "random:1000", "random:12", "random"])
def test_unknown_name_lists_known_ones(bad):
    with pytest.raises(UnknownNameError) as info:
        sc.load_scene(bad)
    msg = str(info.value)
    assert "car" in msg and "random:000" in msg and "indoor" in msg


def _write_cube_obj(path, edge=2.0, mtl_color=None):
    h = edge / 2
    v = [(x, y, z) for x in (-h, h) for y in (-h, h) for z in (-h, h)]
    faces = [(1, 2, 4), (1, 4, 3), (5, 7, 8), (5, 8, 6), (1, 5, 6), (1, 6, 2), (3, 4, 8), (3, 8, 7), (1, 3, 7),
             (1, 7, 5), (2, 6, 8), (2, 8, 4)]
    lines = []
    if mtl_color is not None:
        (path.parent / "cube.mtl").write_text("newmtl m\nKd %g %g %g\n" % tuple(mtl_color))
        lines.append("mtllib cube.mtl\nusemtl m")
    lines += ["v %g %g %g" % p for p in v] + ["f %d %d %d" % f for f in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_user_obj_is_normalised_by_its_bounding_sphere(tmp_path):
    path = _write_cube_obj(tmp_path / "cube.obj", edge=2.0, mtl_color=(0.1, 0.6, 0.3))
    s = sc.load_scene(str(path))
    assert len(s.parts) == 1
    part = s.parts[0]
    r = s.config.object_radius
    # a cube of edge 2 has the bounding sphere √3: scale = r / √3
    np.testing.assert_allclose(part.scale, [r / np.sqrt(3.0)] * 3, rtol=1e-9)
    np.testing.assert_allclose(part.rgba, (0.1, 0.6, 0.3, 1.0), atol=0.5 / 255)  # the material's colour (8 bit)
    pts = _world_points(s)
    assert pts[:, 2].min() == pytest.approx(s.config.table.top_z)
    assert s.object_radius == pytest.approx(r)


def test_user_mesh_without_colour_gets_the_default(tmp_path):
    s = sc.load_scene(str(_write_cube_obj(tmp_path / "plain.obj")))
    assert s.parts[0].rgba == s.config.default_color
    s2 = sc.load_scene(str(tmp_path / "plain.obj"), default_color=[0.2, 0.2, 0.9, 1.0])
    assert s2.parts[0].rgba == (0.2, 0.2, 0.9, 1.0)


def test_user_binary_stl(tmp_path):
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    faces = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
    data = b"\0" * 80 + struct.pack("<I", len(faces))
    for f in faces:
        data += struct.pack("<3f", 0, 0, 0) + b"".join(struct.pack("<3f", *tri[i]) for i in f) + b"\0\0"
    path = tmp_path / "tet.stl"
    path.write_bytes(data)
    s = sc.load_scene(str(path))
    assert len(s.parts) == 1 and s.parts[0].kind == "mesh"
    assert s.object_radius == pytest.approx(s.config.object_radius)


def test_user_urdf_with_mesh_and_primitives(tmp_path):
    _write_cube_obj(tmp_path / "cube.obj", edge=1.0)
    (tmp_path / "thing.urdf").write_text("""<robot name="thing">
  <material name="green"><color rgba="0 1 0 1"/></material>
  <link name="base"><visual><geometry><mesh filename="cube.obj" scale="0.1 0.1 0.1"/></geometry>
    <material name="green"/></visual></link>
  <link name="top"><visual><origin xyz="0 0 0.1"/><geometry><box size="0.05 0.05 0.1"/></geometry></visual>
    <visual><origin xyz="0.1 0 0"/><geometry><cylinder radius="0.02" length="0.1"/></geometry></visual></link>
  <joint name="j" type="revolute"><parent link="base"/><child link="top"/><origin xyz="0 0 0.05"/></joint>
</robot>""")
    s = sc.load_scene(str(tmp_path / "thing.urdf"))
    kinds = [p.kind for p in s.parts]
    assert kinds == ["mesh", "box", "cylinder"]
    assert s.parts[0].rgba == (0.0, 1.0, 0.0, 1.0)
    # relative placement is kept: the box centre sits 0.15 m (unscaled) above the cube centre
    k = s.parts[0].scale[0] / 0.1
    np.testing.assert_allclose(s.parts[1].pose[:3, 3] - s.parts[0].pose[:3, 3], [0, 0, 0.15 * k], atol=1e-9)
    obstacles = s.obstacles[len(s.static_boxes):]
    assert isinstance(obstacles[1], Box) and isinstance(obstacles[2], Mesh)
    assert obstacles[2].path.endswith("unit_cylinder.obj")
    np.testing.assert_allclose(obstacles[2].scale, [0.02 * k, 0.02 * k, 0.1 * k])


def test_bad_paths_and_meshes_are_clear_errors(tmp_path):
    with pytest.raises(AssetError, match="no such file") as info:
        sc.load_scene(str(tmp_path / "missing.obj"))
    assert "car" in str(info.value)  # lists the known names
    (tmp_path / "empty.obj").write_text("# nothing\n")
    with pytest.raises(AssetError, match="no faces"):
        sc.load_scene(str(tmp_path / "empty.obj"))
    (tmp_path / "points.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(AssetError):
        sc.load_scene(str(tmp_path / "points.obj"))
    (tmp_path / "bad.stl").write_bytes(b"\x01\x02garbage")
    with pytest.raises(AssetError, match="bad.stl: the mesh has no faces: .* not a valid STL"):
        sc.load_scene(str(tmp_path / "bad.stl"))
    (tmp_path / "mesh.ply").write_text("ply\n")
    with pytest.raises(AssetError, match="mesh.ply: trimesh cannot read it"):
        sc.load_scene(str(tmp_path / "mesh.ply"))
    (tmp_path / "mesh.3ds").write_text("x")
    with pytest.raises(AssetError, match="unsupported file type"):
        sc.load_scene(str(tmp_path / "mesh.3ds"))
    (tmp_path / "broken.urdf").write_text("<robot><link name='a'>")
    with pytest.raises(AssetError, match="URDF"):
        sc.load_scene(str(tmp_path / "broken.urdf"))
    (tmp_path / "ghost.urdf").write_text(
        "<robot name='g'><link name='a'><visual><geometry><mesh filename='nope.obj'/></geometry></visual></link></robot>")
    with pytest.raises(AssetError, match="does not exist"):
        sc.load_scene(str(tmp_path / "ghost.urdf"))
    assert issubclass(AssetError, ArmNbvError)


def test_scene_yaml_is_strict(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("objects:\n  - source: pybullet_data:duck_vhacd.urdf\n    colour: [1, 0, 0, 1]\n")
    with pytest.raises(ConfigError) as info:
        sc.load_scene(str(path))
    assert "colour" in str(info.value) and "mine.yaml" in str(info.value)
    path.write_text("objects:\n  - source: pybullet_data:duck_vhacd.urdf\nobject_radius: -1\n")
    with pytest.raises(ConfigError, match="object_radius"):
        sc.load_scene(str(path))
    path.write_text("objects:\n  - source: pybullet_data:nothing_here.urdf\n")
    with pytest.raises(AssetError, match="pybullet_data has no file"):
        sc.load_scene(str(path))
    path.write_text("objects:\n  - source: pybullet_data:duck_vhacd.urdf\n    stands_on: table9\n")
    with pytest.raises(ConfigError, match="stands_on"):
        sc.load_scene(str(path))


def test_scene_yaml_with_relative_user_mesh(tmp_path):
    _write_cube_obj(tmp_path / "cube.obj")
    (tmp_path / "s.yaml").write_text("objects:\n  - source: cube.obj\ntable: null\n")
    s = sc.load_scene(str(tmp_path / "s.yaml"))
    assert s.table is None and s.support_z == s.config.ground.z
    assert _world_points(s)[:, 2].min() == pytest.approx(s.config.ground.z)


def test_with_overrides_rescales_on_the_support_and_recolours():
    s = sc.load_scene("duck")
    t = s.with_overrides(color=(1.0, 0.0, 0.0, 1.0), scale=0.5)
    assert t.object_radius == pytest.approx(0.5 * s.object_radius)
    pts = _world_points(t)
    assert pts[:, 2].min() == pytest.approx(s.support_z, abs=1e-9)
    assert np.max(np.linalg.norm(pts - t.object_center, axis=1)) == pytest.approx(t.object_radius, rel=1e-9)
    assert all(p.rgba == (1.0, 0.0, 0.0, 1.0) for p in t.parts)
    assert t.obstacles != s.obstacles and t.hemisphere.center != s.hemisphere.center
    with pytest.raises(ValueError):
        s.with_overrides(scale=0.0)


def test_camera_config():
    cam = sc.load_camera_config()
    assert (cam.width, cam.height) == (200, 200)
    K = cam.intrinsics
    assert K.fov_y_deg == pytest.approx(cam.fov_deg)
    assert sc.load_camera_config(fov_deg=30.0).intrinsics.fy > K.fy
    with pytest.raises(ConfigError):
        sc.load_camera_config(near=0.0)
    with pytest.raises(ConfigError, match="fov"):
        sc.load_camera_config(fovy=30.0)


def test_a_changed_user_mesh_is_read_again(tmp_path):
    import os

    path = _write_cube_obj(tmp_path / "c.obj", edge=2.0)
    a = sc.load_scene(str(path))
    _write_cube_obj(path, edge=2.0, mtl_color=(1.0, 0.0, 0.0))
    os.utime(path, (1e9, 1e9))
    b = sc.load_scene(str(path))
    assert a.parts[0].rgba != b.parts[0].rgba == (1.0, 0.0, 0.0, 1.0)


def test_urdf_package_paths_resolve(tmp_path):
    pkg = tmp_path / "my_pkg"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "urdf").mkdir()
    _write_cube_obj(pkg / "meshes" / "cube.obj")
    (pkg / "urdf" / "thing.urdf").write_text(
        "<robot name='t'><link name='a'><visual><geometry><mesh filename='package://my_pkg/meshes/cube.obj'/>"
        "</geometry></visual></link></robot>")
    s = sc.load_scene(str(pkg / "urdf" / "thing.urdf"))
    assert s.parts[0].path == str((pkg / "meshes" / "cube.obj").resolve())
