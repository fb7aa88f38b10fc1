"""Tests of arm_nbv.assets: meshes through trimesh, every material its own part.

The files are made here with trimesh. References are derived: a face lit by the fixed
light shows its material's colour times one shading factor, so the ratios of its
channels are the material's; a box 3 units tall along y stands 3 units tall along z once
``up: y`` turns it; every piece together is the source's triangles.
"""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest
import trimesh
from PIL import Image

from arm_nbv import assets
from arm_nbv import scene as sc
from arm_nbv.camera import look_at
from arm_nbv.errors import AssetError, ConfigError
from arm_nbv.scene import load_camera_config
from arm_nbv.sim.objects import load_into
from arm_nbv.sim.render import render_view

RED_TEXTURE = (220, 40, 30)
GREEN = (40, 190, 60)
BLUE = (30, 60, 210)


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ARM_NBV_CACHE", str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def client():
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(cid)


def _box(center, extents=(1.0, 1.0, 1.0)):
    m = trimesh.creation.box(extents)
    m.apply_translation(center)
    return m


def _two_material_obj(folder):
    """Two unit boxes side by side along y: one textured (a plain red image, white Kd),
    one green (Kd, no texture), written by trimesh as one OBJ with two materials."""
    textured = _box((0.0, -0.6, 0.0))
    uv = np.random.default_rng(0).random((len(textured.vertices), 2))
    image = Image.new("RGB", (16, 16), RED_TEXTURE)
    textured.visual = trimesh.visual.TextureVisuals(
        uv=uv, material=trimesh.visual.material.SimpleMaterial(image=image, diffuse=(255, 255, 255, 255), name="paint"))
    plain = _box((0.0, 0.6, 0.0))
    plain.visual = trimesh.visual.TextureVisuals(
        material=trimesh.visual.material.SimpleMaterial(diffuse=(*GREEN, 255), name="green"))
    path = folder / "two.obj"
    trimesh.Scene([textured, plain]).export(path)
    return path


def _render_parts(client, scene, eye_offset=(0.15, 0.0, 0.45)):
    """Render ``scene`` from above; per part, the mean colour of its pixels and its pixel count."""
    p.resetSimulation(physicsClientId=client)
    bodies = load_into(client, scene)
    c = np.asarray(scene.object_center)
    K = load_camera_config().intrinsics
    rgb, _, seg = render_view(client, look_at(c + np.asarray(eye_offset), c), K)
    out = []
    for body in bodies.part_bodies:
        m = seg == body
        out.append((rgb[m].mean(0) if m.any() else np.full(3, np.nan), int(m.sum())))
    return out


def _chroma(rgb):
    rgb = np.asarray(rgb, float)
    return rgb / rgb.sum()


def test_two_material_obj_renders_each_material_in_its_colour(tmp_path, client):
    path = _two_material_obj(tmp_path)
    assert open(path).read().count("usemtl") == 2
    s = sc.load_scene(str(path))
    assert len(s.parts) == 2
    by_texture = {part.textured: (i, part) for i, part in enumerate(s.parts)}
    assert set(by_texture) == {True, False}
    i_tex, tex = by_texture[True]
    i_plain, plain = by_texture[False]
    np.testing.assert_allclose(plain.rgba, (*np.divide(GREEN, 255), 1.0), atol=0.5 / 255)
    assert tex.rgba == (1.0, 1.0, 1.0, 1.0)  # the texture carries the colour
    rendered = _render_parts(client, s)
    for i, want in ((i_tex, RED_TEXTURE), (i_plain, GREEN)):
        colour, n = rendered[i]
        assert n > 300
        # lit by one white light: the channels keep the material's proportions
        np.testing.assert_allclose(_chroma(colour), _chroma(want), atol=0.03)
        assert 0.5 < colour.max() / (max(want) / 255) < 1.15


def test_pieces_together_are_the_source_triangles_and_collide(tmp_path, client):
    path = _two_material_obj(tmp_path)
    pieces = assets.mesh_pieces(path)
    assert sorted(pc.material for pc in pieces) == ["green", "paint"]
    verts = np.concatenate([trimesh.load(pc.path, process=False, force="mesh").vertices for pc in pieces])
    np.testing.assert_allclose(verts.min(0), [-0.5, -1.1, -0.5], atol=1e-9)
    np.testing.assert_allclose(verts.max(0), [0.5, 1.1, 0.5], atol=1e-9)
    s = sc.load_scene(str(path))
    p.resetSimulation(physicsClientId=client)
    bodies = load_into(client, s, furniture=False)
    for body in bodies.part_bodies:  # the collision shape is the piece's own mesh
        assert p.getCollisionShapeData(body, -1, physicsClientId=client)[0][2] == p.GEOM_MESH
    # the planner's obstacles are the same files, and coal reads them
    obstacles = s.obstacles[len(s.static_boxes):]
    assert [o.path for o in obstacles] == [part.path for part in s.parts]
    from arm_nbv.robot import Robot

    robot = Robot("ur5")
    assert robot.collision_checker(s.obstacles).is_free(robot.home)
    # written once: a second load reads the cache
    assert assets._convert(str(path), assets._read(str(path), assets._stamp(str(path)))) == pieces


def test_glb_with_two_colours(tmp_path, client):
    a, b = _box((0.0, -0.6, 0.0)), _box((0.0, 0.6, 0.0))
    a.visual = trimesh.visual.TextureVisuals(material=trimesh.visual.material.PBRMaterial(baseColorFactor=(*BLUE, 255)))
    b.visual = trimesh.visual.TextureVisuals(material=trimesh.visual.material.PBRMaterial(baseColorFactor=(*GREEN, 255)))
    path = tmp_path / "two.glb"
    trimesh.Scene([a, b]).export(path)
    s = sc.load_scene(str(path))
    assert len(s.parts) == 2
    colours = sorted(tuple(np.round(np.multiply(part.rgba[:3], 255))) for part in s.parts)
    assert colours == sorted([BLUE, GREEN])
    rendered = _render_parts(client, s)
    for part, (colour, n) in zip(s.parts, rendered):
        assert n > 300
        np.testing.assert_allclose(_chroma(colour), _chroma(part.rgba[:3]), atol=0.03)


def test_ply_vertex_colours_are_drawn(tmp_path, client):
    """A box whose vertices with y < 0 are red, those with y > 0 blue: its two end faces
    (y = -1 and y = +1) have one colour each, and each must be drawn in it."""
    m = trimesh.creation.box((1.0, 2.0, 1.0))
    colours = np.where(m.vertices[:, 1:2] < 0, [*RED_TEXTURE, 255], [*BLUE, 255]).astype(np.uint8)
    m.visual = trimesh.visual.ColorVisuals(m, vertex_colors=colours)
    path = tmp_path / "scan.ply"
    m.export(path)
    s = sc.load_scene(str(path))
    assert len(s.parts) == 1 and s.parts[0].textured
    p.resetSimulation(physicsClientId=client)
    bodies = load_into(client, s, furniture=False)
    c = np.asarray(s.object_center)
    K = load_camera_config().intrinsics
    for side, want in ((-1, RED_TEXTURE), (1, BLUE)):  # look at each pure end face
        rgb, _, seg = render_view(client, look_at(c + np.array([0.02, side * 0.45, 0.05]), c), K)
        mask = seg == bodies.part_bodies[0]
        assert mask.sum() > 300
        np.testing.assert_allclose(_chroma(np.median(rgb[mask], 0)), _chroma(want), atol=0.03)


def test_y_up_mesh_stands_upright_with_up_y(tmp_path):
    m = _box((0.0, 0.0, 0.0), extents=(1.0, 3.0, 1.0))  # tall along y, as a y-up export is
    path = tmp_path / "tall.obj"
    m.export(path)
    flat = sc.load_scene(str(path))
    upright = sc.load_scene(str(path), up="y")
    def extent(scene):
        pts = np.concatenate([sc._part_world_points(q) for q in scene.parts])
        return pts.max(0) - pts.min(0)
    e_flat, e_up = extent(flat), extent(upright)
    assert e_flat[1] == pytest.approx(3 * e_flat[2]) and e_up[2] == pytest.approx(3 * e_up[0])
    assert e_up[2] == pytest.approx(e_flat[1])
    # the same from a scene YAML, with a quarter turn about the vertical and a size
    (tmp_path / "tall.yaml").write_text("objects:\n  - source: tall.obj\n    up: y\n    yaw_deg: 90\n    size: 0.3\n")
    turned = sc.load_scene(str(tmp_path / "tall.yaml"))
    e = extent(turned)
    assert e[2] == pytest.approx(3 * e[1]) and e[0] == pytest.approx(e[1])
    assert turned.object_radius == pytest.approx(0.15)
    assert sc.load_scene(str(path), up="x").parts  # x-up is accepted too
    e_x = extent(sc.load_scene(str(path), up="x"))
    assert e_x[0] == pytest.approx(e_flat[2]) and e_x[2] == pytest.approx(e_flat[0])


def test_object_up_and_size_are_checked(tmp_path):
    path = tmp_path / "c.off"
    _box((0, 0, 0)).export(path)
    s = sc.load_scene(str(path), size=0.1)
    assert s.object_radius == pytest.approx(0.05)
    with pytest.raises(ConfigError, match="up"):
        sc.load_scene(str(path), up="w")
    with pytest.raises(ConfigError, match="size must be positive"):
        sc.load_scene(str(path), size=-1.0)
    with pytest.raises(ConfigError, match="one object"):
        sc.load_scene("indoor", size=0.2)
    (tmp_path / "both.yaml").write_text("objects:\n  - source: c.off\n    size: 0.2\n    radius: 0.1\n")
    with pytest.raises(ConfigError, match="give one"):
        sc.load_scene(str(tmp_path / "both.yaml"))


def test_unreadable_and_faceless_meshes_name_file_and_reason(tmp_path):
    bad = tmp_path / "broken.glb"
    bad.write_bytes(b"glTF\x02\x00\x00\x00garbage")
    with pytest.raises(AssetError, match=r"broken\.glb: trimesh cannot read it \(") as info:
        sc.load_scene(str(bad))
    assert "\n" not in str(info.value)
    cloud = tmp_path / "cloud.ply"
    trimesh.PointCloud(np.random.default_rng(1).random((50, 3))).export(cloud)
    with pytest.raises(AssetError, match=r"cloud\.ply: the mesh has no faces \(trimesh read a PointCloud\)"):
        sc.load_scene(str(cloud))


@pytest.mark.parametrize("ext", ["obj", "glb"])
def test_texture_coordinates_keep_their_orientation(tmp_path, client, ext):
    """A texture red above, blue below, sampled near its top (v = 0.9, OBJ's convention):
    the mesh must come out red from either format (glTF counts v from the top)."""
    image = np.zeros((16, 16, 3), np.uint8)
    image[:8], image[8:] = RED_TEXTURE, BLUE
    m = trimesh.creation.box((1.0, 1.0, 1.0))
    m.visual = trimesh.visual.TextureVisuals(uv=np.tile([0.5, 0.9], (len(m.vertices), 1)),
                                             material=trimesh.visual.material.SimpleMaterial(image=Image.fromarray(image)))
    path = tmp_path / f"box.{ext}"
    m.export(path)
    s = sc.load_scene(str(path), up="z")
    (colour, n), = _render_parts(client, s)
    assert n > 300
    np.testing.assert_allclose(_chroma(colour), _chroma(RED_TEXTURE), atol=0.03)
