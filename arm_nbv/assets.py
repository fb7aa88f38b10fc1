"""Object meshes read through trimesh: every material, textures, vertex colours.

PyBullet and coal read OBJ and STL themselves, but PyBullet draws an OBJ with its first
material only and knows nothing of PLY, OFF or glTF. So a mesh file is split here into
*pieces*, one per material, each a file both of them read:

* a file PyBullet already draws as it says (an ``.obj`` with at most one material, an
  ``.stl``) is its own single piece, unchanged;
* anything else (several materials, ``.ply``, ``.off``, ``.glb``/``.gltf``) is written as
  one OBJ per material in a cache folder (``$ARM_NBV_CACHE``, else
  ``$XDG_CACHE_HOME/arm-nbv``, else ``~/.cache/arm-nbv``), keyed by the source's path and
  the modification times of the files beside it. A textured material keeps its texture
  coordinates and image (PyBullet takes one texture per visual shape, from the OBJ's
  ``map_Kd``); a plain one becomes a colour; vertex or face colours are baked into a
  texture with one texel per face, every corner of a face mapped to its texel's centre,
  so each face shows its colour (the mean of its vertices'), which TinyRenderer cannot
  draw otherwise.

Each piece is drawn and collided with as its own body, so the collision geometry is the
same triangles as the picture. Vertices stay in the file's units and axes; the scene
orients and scales them (:mod:`arm_nbv.scene`).

An object's *source* (``pybullet_data:<path>``, ``random:NNN``, a mesh or URDF file) is
read here into :class:`RawPart` values (:func:`raw_parts`): a mesh file's pieces, or every
visual of a URDF's links (meshes and box, cylinder and sphere primitives) posed at the
joints' zero positions. :func:`local_points` and :func:`bounding_sphere` measure them.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import shutil
import tempfile
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from .errors import AssetError
from .geometry import pose_matrix
from .presets import known_presets, preset_dir

log = logging.getLogger(__name__)

__all__ = ["MeshPiece", "MESH_SUFFIXES", "USER_SUFFIXES", "RANDOM_PATTERN", "PYBULLET_PREFIX", "mesh_pieces",
           "mesh_vertices", "cache_dir", "RawPart", "resolve_source", "raw_parts", "primitive_mesh_path",
           "local_points", "bounding_sphere"]

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")
"""Mesh formats an object may come in (read through trimesh)."""
NATIVE_SUFFIXES = (".obj", ".stl")
"""Formats PyBullet and coal read themselves."""
Y_UP_SUFFIXES = (".glb", ".gltf")
"""Formats whose specification puts +y up (glTF 2.0)."""
USER_SUFFIXES = MESH_SUFFIXES + (".urdf",)
"""Files a user may give as an object: a mesh, or a URDF."""
RANDOM_PATTERN = re.compile(r"^random:(\d{3})$")
"""``random:NNN``: pybullet_data's procedural ``random_urdfs/NNN/NNN.urdf``."""
PYBULLET_PREFIX = "pybullet_data:"
"""Prefix of a source that is a file of pybullet_data."""
_FORMAT = 1  # bump when the written pieces change, so that old cache entries are not reused

Rgba = tuple[float, float, float, float]


@dataclass(frozen=True)
class MeshPiece:
    """One material of a mesh file, as a file PyBullet and coal read."""

    path: str
    """The file (the source itself, or a written OBJ)."""
    rgba: Rgba | None
    """Diffuse colour in [0, 1]; ``None`` where the file gives none."""
    textured: bool
    """The piece carries a texture (its OBJ's ``map_Kd``, loaded by PyBullet with it)."""
    material: str = ""
    """The material's name in the file."""


def cache_dir() -> Path:
    """Where converted meshes are kept."""
    if os.environ.get("ARM_NBV_CACHE"):
        return Path(os.environ["ARM_NBV_CACHE"]).expanduser() / "meshes"
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "arm-nbv" / "meshes"


def _stamp(path: str) -> float:
    try:
        return os.path.getmtime(path)
    except OSError:
        raise AssetError(path, "mesh file does not exist") from None


# ---------------------------------------------------------------------------- reading
@lru_cache(maxsize=256)
def _read(path: str, mtime: float) -> tuple:
    """The file's triangle meshes (trimesh objects with faces), scene transforms applied."""
    import trimesh

    suffix = Path(path).suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise AssetError(path, f"unsupported mesh format '{Path(path).suffix}'; use one of {', '.join(MESH_SUFFIXES)}")
    logging.getLogger("trimesh").setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():  # trimesh's texture guesses warn on meshes without texture coordinates
            warnings.simplefilter("ignore", RuntimeWarning)
            loaded = trimesh.load(path, process=False, maintain_order=True)
    except Exception as exc:  # trimesh raises whatever its parsers raise
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise AssetError(path, f"trimesh cannot read it ({reason[:200]})") from None
    if isinstance(loaded, trimesh.Scene):
        geoms = loaded.dump(concatenate=False) if len(loaded.geometry) else []
    else:
        geoms = [loaded]
    meshes = tuple(g for g in geoms if isinstance(g, trimesh.Trimesh) and len(g.faces) > 0)
    if not geoms:
        raise AssetError(path, f"the mesh has no faces: trimesh found no geometry in it (an empty file, or not "
                         f"a valid {suffix[1:].upper()})")
    if not meshes:
        kinds = sorted({type(g).__name__ for g in geoms})
        raise AssetError(path, f"the mesh has no faces (trimesh read a {', '.join(kinds)}); "
                         "give a triangle or polygon mesh, not a point cloud")
    verts = np.concatenate([np.asarray(m.vertices, float) for m in meshes])
    if not np.all(np.isfinite(verts)):
        raise AssetError(path, "the mesh has non-finite vertex coordinates")
    if np.count_nonzero(verts.max(0) - verts.min(0) > 0) < 2:
        raise AssetError(path, "the mesh is degenerate (all vertices on a line or a point)")
    return meshes


def mesh_vertices(path: str | os.PathLike) -> np.ndarray:
    """Vertices ``(V, 3)`` of every face-bearing geometry of a mesh file, in file units.

    Raises:
        AssetError: the file is missing, of another format, unreadable, or has no faces.
    """
    path = str(path)
    out = _vertices_cached(path, _stamp(path))
    return out


@lru_cache(maxsize=512)
def _vertices_cached(path: str, mtime: float) -> np.ndarray:
    verts = np.concatenate([np.asarray(m.vertices, float) for m in _read(path, mtime)])
    verts.setflags(write=False)
    return verts


# ------------------------------------------------------------------------- materials
def _material_of(mesh):
    """``(name, rgba or None, image or None, uv or None)`` of a trimesh mesh's visual."""
    import trimesh

    vis = mesh.visual
    if isinstance(vis, trimesh.visual.TextureVisuals):
        mat = vis.material
        if mat is None:
            return "", None, None, None
        if isinstance(mat, trimesh.visual.material.PBRMaterial):
            name = mat.name or ""
            mat = mat.to_simple()
        else:
            name = getattr(mat, "name", "") or ""
        rgba = tuple(float(v) / 255.0 for v in np.asarray(mat.diffuse, float)[:4])
        image = getattr(mat, "image", None)
        uv = vis.uv
        if image is not None and uv is not None and len(uv) == len(mesh.vertices):
            return name, rgba, image, np.asarray(uv, float)
        if image is not None:  # an image without texture coordinates: its mean colour
            px = np.asarray(image.convert("RGB"), float) / 255.0
            return name, (*px.reshape(-1, 3).mean(0), 1.0), None, None
        return name, rgba, None, None
    if isinstance(vis, trimesh.visual.ColorVisuals) and vis.kind in ("vertex", "face"):
        colors = np.asarray(vis.face_colors, np.uint8)
        if len(np.unique(colors, axis=0)) == 1:
            return "", tuple(float(v) / 255.0 for v in colors[0]), None, None
        return "face_colors", None, colors, None
    return "", None, None, None


def _obj_is_native(path: str, meshes: tuple) -> bool:
    """An OBJ or STL that PyBullet draws as its file says: one material, no vertex colours."""
    import trimesh

    if Path(path).suffix.lower() not in NATIVE_SUFFIXES or len(meshes) != 1:
        return False
    vis = meshes[0].visual
    return not (isinstance(vis, trimesh.visual.ColorVisuals) and vis.kind in ("vertex", "face"))


def _folder_key(path: str) -> str:
    """Cache key of a source: its absolute path, the writer's format, and the names,
    sizes and modification times of the files beside it (material and texture files)."""
    p = Path(path).resolve()
    h = hashlib.sha1(f"{p}|{_FORMAT}".encode())
    try:
        entries = sorted(os.scandir(p.parent), key=lambda e: e.name)
    except OSError:
        entries = []
    for e in entries:
        try:
            if e.is_file():
                st = e.stat()
                h.update(f"|{e.name}:{st.st_size}:{st.st_mtime_ns}".encode())
        except OSError:
            continue
    return f"{p.stem[:40]}-{h.hexdigest()[:16]}"


def _fmt(rows: np.ndarray, tag: str) -> str:
    return "".join(f"{tag} " + " ".join(f"{v:.9g}" for v in r) + "\n" for r in rows)


def _write_piece(folder: Path, k: int, name: str, vertices, faces, normals, uv, image, rgba) -> MeshPiece:
    """One piece as ``piece_KK.obj`` (+ ``.mtl`` and ``.png`` when textured)."""
    stem = f"piece_{k:02d}"
    lines = [f"# material '{name}' of the source, written by arm-nbv\n"]
    textured = image is not None
    if textured:
        image.save(folder / f"{stem}.png")
        (folder / f"{stem}.mtl").write_text(f"newmtl m\nKa 0 0 0\nKd 1 1 1\nKs 0 0 0\nmap_Kd {stem}.png\n")
        lines += [f"mtllib {stem}.mtl\n", "usemtl m\n"]
    lines.append(_fmt(vertices, "v"))
    lines.append(_fmt(normals, "vn"))
    f1 = np.asarray(faces, int) + 1
    if textured:
        lines.append(_fmt(uv, "vt"))
        lines.append("".join(f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}\n" for a, b, c in f1))
    else:
        lines.append("".join(f"f {a}//{a} {b}//{b} {c}//{c}\n" for a, b, c in f1))
    (folder / f"{stem}.obj").write_text("".join(lines))
    return MeshPiece(str(folder / f"{stem}.obj"), None if textured else rgba, textured, name)


def _face_texture(mesh, colors: np.ndarray):
    """Vertices, faces, normals, uv and image of a mesh whose faces have their own
    colours ``(F, 4)`` uint8: one texel per face, every corner of a face at its centre."""
    from PIL import Image

    faces = np.asarray(mesh.faces, int)
    n = len(faces)
    side = int(np.ceil(np.sqrt(n)))
    img = np.zeros((side * side, 3), np.uint8)
    img[:n] = colors[:, :3]
    col, row = np.arange(n) % side, np.arange(n) // side
    uv_face = np.stack([(col + 0.5) / side, 1.0 - (row + 0.5) / side], -1)  # OBJ: v = 0 at the image's bottom
    vertices = np.asarray(mesh.vertices, float)[faces].reshape(-1, 3)
    normals = np.asarray(mesh.vertex_normals, float)[faces].reshape(-1, 3)
    uv = np.repeat(uv_face, 3, axis=0)
    return vertices, np.arange(3 * n).reshape(n, 3), normals, uv, Image.fromarray(img.reshape(side, side, 3))


def _convert(path: str, meshes: tuple) -> tuple[MeshPiece, ...]:
    folder = cache_dir() / _folder_key(path)
    done = folder / "pieces.txt"
    if done.is_file():
        return tuple(_piece_from_line(folder, line) for line in done.read_text().splitlines() if line)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}."))
    pieces = []
    for k, mesh in enumerate(meshes):
        name, rgba, image, uv = _material_of(mesh)
        if isinstance(image, np.ndarray):  # per-face colours
            v, f, nrm, uv, image = _face_texture(mesh, image)
        else:
            v, f = np.asarray(mesh.vertices, float), np.asarray(mesh.faces, int)
            nrm = np.asarray(mesh.vertex_normals, float)
        piece = _write_piece(tmp, k, name, v, f, nrm, uv, image, rgba)
        pieces.append(piece)
    (tmp / "pieces.txt").write_text("".join(_piece_line(p) for p in pieces))
    try:
        os.replace(tmp, folder)  # atomic: a folder is complete or absent
    except OSError:  # another process wrote it first (a non-empty folder cannot be replaced)
        shutil.rmtree(tmp, ignore_errors=True)
    log.info("%s: %d pieces written to %s", path, len(pieces), folder)
    return tuple(_piece_from_line(folder, line) for line in done.read_text().splitlines() if line)


def _piece_line(p: MeshPiece) -> str:
    rgba = " ".join(f"{v:.9g}" for v in p.rgba) if p.rgba is not None else "-"
    return f"{Path(p.path).name}\t{int(p.textured)}\t{rgba}\t{p.material}\n"


def _piece_from_line(folder: Path, line: str) -> MeshPiece:
    name, textured, rgba, material = (line.split("\t") + [""] * 4)[:4]
    color = None if rgba == "-" else tuple(float(v) for v in rgba.split())
    return MeshPiece(str(folder / name), color, textured == "1", material)


@lru_cache(maxsize=256)
def _pieces_cached(path: str, mtime: float) -> tuple[MeshPiece, ...]:
    meshes = _read(path, mtime)
    if _obj_is_native(path, meshes):
        name, rgba, image, _ = _material_of(meshes[0])
        if image is not None:
            return (MeshPiece(path, None, True, name),)
        return (MeshPiece(path, rgba if Path(path).suffix.lower() == ".obj" and name else None, False, name),)
    return _convert(path, meshes)


def mesh_pieces(path: str | os.PathLike) -> tuple[MeshPiece, ...]:
    """The file's materials as pieces (see the module docstring), in the file's order.

    Raises:
        AssetError: the file is missing, of another format, unreadable, or has no faces.
    """
    path = str(path)
    return _pieces_cached(path, _stamp(path))


# ------------------------------------------------------------------ object sources
@dataclass(frozen=True)
class RawPart:
    """A piece of an object source in the source's own frame, before the scene orients,
    normalises and places it (:mod:`arm_nbv.scene`)."""

    link: str
    kind: str
    path: str
    scale: tuple[float, float, float]
    size: tuple[float, float, float]
    pose: np.ndarray  # part_to_source (4, 4)
    rgba: Rgba | None
    textured: bool


def _pybullet_data_dir() -> Path:
    try:
        import pybullet_data  # a data-only package: no simulator is imported
    except ImportError:  # pragma: no cover - pybullet is a dependency
        raise AssetError("pybullet_data", "the pybullet package (which ships pybullet_data) is not installed") from None
    return Path(pybullet_data.getDataPath())


def resolve_source(source: str, origin: str = "") -> Path:
    """The file a source string names: ``pybullet_data:<path>``, ``random:NNN`` or a path
    (see :mod:`arm_nbv.scene`); ``origin`` is where it was named, for the error."""
    m = RANDOM_PATTERN.match(source)
    if m:
        nnn = m.group(1)
        return _pybullet_data_dir() / "random_urdfs" / nnn / f"{nnn}.urdf"
    if source.startswith(PYBULLET_PREFIX):
        rel = source[len(PYBULLET_PREFIX):].lstrip("/")
        path = _pybullet_data_dir() / rel
        if not path.is_file():
            raise AssetError(str(path), f"pybullet_data has no file '{rel}' (named in {origin or 'the scene'})")
        return path
    path = Path(source).expanduser()
    if not path.is_file():
        raise AssetError(source, f"no such file (named in {origin or 'the scene'}); give an existing "
                         f"{', '.join(USER_SUFFIXES)} file, or one of the known objects: {', '.join(known_presets('object'))}")
    return path.resolve()


@lru_cache(maxsize=256)
def raw_parts(source: str, origin: str = "", stamp: float | None = None) -> tuple[RawPart, ...]:
    """The parts of object source ``source`` (named in ``origin``), read once per ``stamp``
    (the file's modification time: a changed file is read again)."""
    path = resolve_source(source, origin)
    suffix = path.suffix.lower()
    if suffix == ".urdf":
        parts = _urdf_parts(path)
    elif suffix in MESH_SUFFIXES:
        parts = _mesh_parts("mesh", path, (1.0, 1.0, 1.0), np.eye(4))
    else:
        raise AssetError(str(path), f"unsupported file type '{path.suffix}'; use one of {', '.join(USER_SUFFIXES)}")
    if not parts:
        raise AssetError(str(path), "the URDF has no visual geometry (nothing to see)")
    return tuple(parts)


def _mesh_parts(link: str, path: Path, scale, pose: np.ndarray, rgba: Rgba | None = None) -> list[RawPart]:
    """A mesh file's parts: one per material (:func:`arm_nbv.assets.mesh_pieces`). A
    colour ``rgba`` (a URDF's material) paints the whole mesh, as PyBullet does; an OBJ or
    STL it paints stays one part, the file itself."""
    pieces = mesh_pieces(path)
    if rgba is not None and path.suffix.lower() in (".obj", ".stl"):
        return [RawPart(link, "mesh", str(path), tuple(scale), (0, 0, 0), pose, rgba, pieces[0].textured)]
    return [RawPart(link, "mesh", piece.path, tuple(scale), (0, 0, 0), pose, rgba or piece.rgba, piece.textured)
            for piece in pieces]


def _floats(text: str | None, n: int, default: tuple[float, ...], where: str) -> tuple[float, ...]:
    if text is None:
        return default
    try:
        vals = tuple(float(v) for v in text.split())
    except ValueError:
        raise AssetError(where, f"expected {n} numbers, got '{text}'") from None
    if len(vals) == 1 and n == 3:
        vals = vals * 3
    if len(vals) != n:
        raise AssetError(where, f"expected {n} numbers, got '{text}'")
    return vals


def _origin(el, where: str) -> np.ndarray:
    o = el.find("origin") if el is not None else None
    if o is None:
        return np.eye(4)
    return pose_matrix(_floats(o.get("xyz"), 3, (0.0, 0.0, 0.0), where), _floats(o.get("rpy"), 3, (0.0, 0.0, 0.0), where))


def _urdf_parts(path: Path) -> list[RawPart]:
    """Visual geometry of every link of a URDF, posed at the joints' zero positions."""
    where = str(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise AssetError(where, f"not a readable URDF ({exc})") from None
    if root.tag != "robot":
        raise AssetError(where, f"not a URDF: the root element is <{root.tag}>, expected <robot>")
    materials: dict[str, Rgba] = {}
    for mat in root.findall("material"):
        c = mat.find("color")
        if mat.get("name") and c is not None and c.get("rgba"):
            materials[mat.get("name")] = _floats(c.get("rgba"), 4, (1, 1, 1, 1), where)
    links = {ln.get("name"): ln for ln in root.findall("link")}
    parent_of: dict[str, tuple[str, np.ndarray]] = {}
    for j in root.findall("joint"):
        parent = j.find("parent")
        child = j.find("child")
        if parent is None or child is None:
            raise AssetError(where, f"joint '{j.get('name')}' lacks a parent or child")
        parent_of[child.get("link")] = (parent.get("link"), _origin(j, where))

    @lru_cache(maxsize=None)
    def link_to_root(name: str) -> tuple[float, ...]:
        if name not in parent_of:
            return tuple(np.eye(4).ravel())
        parent, T = parent_of[name]
        return tuple((np.reshape(link_to_root(parent), (4, 4)) @ T).ravel())

    parts = []
    for lname, link in links.items():
        T_link = np.reshape(link_to_root(lname), (4, 4))
        for vis in link.findall("visual"):
            geom = vis.find("geometry")
            if geom is None or len(geom) == 0:
                continue
            g = geom[0]
            rgba = None
            mat = vis.find("material")
            if mat is None:
                mat = geom.find("material")  # misplaced in some files (racecar's laser)
            if mat is not None:
                c = mat.find("color")
                if c is not None and c.get("rgba"):
                    rgba = _floats(c.get("rgba"), 4, (1, 1, 1, 1), where)
                elif mat.get("name") in materials:
                    rgba = materials[mat.get("name")]
            pose = T_link @ _origin(vis, where)
            if g.tag == "mesh":
                mpath = _mesh_path(path, g.get("filename", ""))
                if mpath.suffix.lower() not in MESH_SUFFIXES:
                    raise AssetError(str(mpath), f"mesh format '{mpath.suffix}' (in {path.name}, link '{lname}') is "
                                     f"not supported; convert it to one of {', '.join(MESH_SUFFIXES)}")
                if not mpath.is_file():
                    raise AssetError(str(mpath), f"mesh named by {path.name} (link '{lname}') does not exist")
                scale = _floats(g.get("scale"), 3, (1.0, 1.0, 1.0), where)
                parts += _mesh_parts(lname, mpath, scale, pose, rgba)
            elif g.tag == "box":
                size = _floats(g.get("size"), 3, (1.0, 1.0, 1.0), where)
                parts.append(RawPart(lname, "box", "", (1, 1, 1), size, pose, rgba, False))
            elif g.tag == "cylinder":
                r, length = float(g.get("radius", 0)), float(g.get("length", 0))
                parts.append(RawPart(lname, "cylinder", "", (1, 1, 1), (r, r, length), pose, rgba, False))
            elif g.tag == "sphere":
                r = float(g.get("radius", 0))
                parts.append(RawPart(lname, "sphere", "", (1, 1, 1), (r, r, r), pose, rgba, False))
    return parts


def _mesh_path(urdf: Path, filename: str) -> Path:
    """The file a URDF's ``<mesh filename>`` names: relative to the URDF, absolute,
    ``file://`` or ``package://<package>/<path>`` (the package is looked for as a folder
    above the URDF, then the path relative to the URDF's folder and its parent)."""
    if filename.startswith("file://"):
        return Path(filename[len("file://"):])
    m = re.match(r"^package://([^/]+)/(.*)$", filename)
    if m:
        package, rest = m.groups()
        candidates = [parent / rest for parent in urdf.resolve().parents if parent.name == package]
        candidates += [urdf.parent / rest, urdf.parent.parent / rest]
        for c in candidates:
            if c.is_file():
                return c.resolve()
        return candidates[0] if candidates else urdf.parent / rest
    p = Path(filename)
    return p if p.is_absolute() else (urdf.parent / p).resolve()


_PRIMITIVE_POINTS: dict[str, np.ndarray] = {}


def _primitive_points(kind: str) -> np.ndarray:
    """Points on the surface of the unit primitive (enough to bound it)."""
    if kind not in _PRIMITIVE_POINTS:
        if kind == "box":
            pts = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
        elif kind == "cylinder":
            a = np.linspace(0, 2 * np.pi, 32, endpoint=False)
            ring = np.stack([np.cos(a), np.sin(a)], -1)
            pts = np.concatenate([np.c_[ring, np.full(32, -0.5)], np.c_[ring, np.full(32, 0.5)]])
        else:
            g = np.random.default_rng(0).normal(size=(256, 3))  # fixed point set, not a random choice of the scene
            pts = g / np.linalg.norm(g, axis=1, keepdims=True)
        _PRIMITIVE_POINTS[kind] = pts
    return _PRIMITIVE_POINTS[kind]


def local_points(kind: str, path: str, scale, size) -> np.ndarray:
    """Points [m] bounding a part in its own frame: a mesh's vertices times ``scale``, or
    points on a unit primitive (``box``, ``cylinder``, ``sphere``) times ``size``."""
    if kind == "mesh":
        return mesh_vertices(path) * np.asarray(scale, float)
    return _primitive_points(kind) * np.asarray(size, float)


def bounding_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and radius of a sphere enclosing ``points`` (Ritter's algorithm, refined)."""
    pts = np.asarray(points, float)
    lo, hi = pts.min(0), pts.max(0)
    center = (lo + hi) / 2
    radius = float(np.max(np.linalg.norm(pts - center, axis=1)))
    # Ritter: start from the two far points, grow to include everything; keep the smaller
    a = pts[np.argmax(np.linalg.norm(pts - pts[0], axis=1))]
    b = pts[np.argmax(np.linalg.norm(pts - a, axis=1))]
    c2, r2 = (a + b) / 2, float(np.linalg.norm(b - a) / 2)
    d = np.linalg.norm(pts - c2, axis=1)
    for i in np.flatnonzero(d > r2):
        di = float(np.linalg.norm(pts[i] - c2))
        if di > r2:
            new_r = (r2 + di) / 2
            c2 = c2 + (di - new_r) / di * (pts[i] - c2)
            r2 = new_r
    r2 = float(np.max(np.linalg.norm(pts - c2, axis=1)))
    if r2 < radius:
        center, radius = c2, r2
    return center, radius


def primitive_mesh_path(kind: str) -> Path:
    """The shipped unit mesh for a primitive: ``cylinder`` (radius 1, length 1 along z)
    or ``sphere`` (radius 1)."""
    if kind not in ("cylinder", "sphere"):
        raise ValueError(f"no unit mesh for primitive '{kind}'")
    return preset_dir("sim") / "assets" / f"unit_{kind}.obj"
