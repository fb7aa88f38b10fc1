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
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
import warnings
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from .errors import AssetError

log = logging.getLogger(__name__)

__all__ = ["MeshPiece", "MESH_SUFFIXES", "mesh_pieces", "mesh_vertices", "cache_dir"]

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")
"""Mesh formats an object may come in (read through trimesh)."""
NATIVE_SUFFIXES = (".obj", ".stl")
"""Formats PyBullet and coal read themselves."""
Y_UP_SUFFIXES = (".glb", ".gltf")
"""Formats whose specification puts +y up (glTF 2.0)."""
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
        import shutil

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
