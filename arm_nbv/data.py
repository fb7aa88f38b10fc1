"""Multi-view training and test data rendered with PyBullet (``arm-nbv data``).

Objects: pybullet_data's 1,000 procedural ``random_urdfs`` split *by index* — train
``random:000``–``random:899``, test ``random:900``–``random:999``, never mixed — plus, in
the train split, a few other pybullet_data meshes (:data:`EXTRA_TRAIN_SOURCES`). The
catalogue objects of the missions (``car``, ``duck``, ``teddy``, ``mug``) are never
rendered for training. Each object is placed by :func:`arm_nbv.scene.load_scene` on the
checkerboard table (the same layout as the missions), randomly recoloured (with
probability ``recolor_probability``) and rescaled, and photographed from ``views`` poses
spread uniformly in area over the scene's hemisphere band, the radius jittered around the
scene's, looking at the centre (±a small jitter), with a random roll for half the views.

On-disk layout (one folder per object, ``DIR/<split>/<name>/``)::

    rgb/000.png ...     8-bit RGB, ``size`` × ``size`` px
    depth/000.png ...   16-bit PNG, z-depth along the optical axis in millimetres
    mask/000.png ...    8-bit, 255 where the object is seen
    cameras.json        {"object", "split", "seed", "scale", "color", "scene_center" [m],
                         "scene_radius" [m] (the nominal hemisphere radius),
                         "object_radius" [m], "intrinsics" {width, height, fx, fy, cx, cy},
                         "near", "far" [m], "frames": [{"rgb", "depth", "mask",
                         "camera_to_world" 4×4 OpenCV}]}

``cameras.json`` is written last, atomically: a folder without it is unfinished and is
rendered again on the next run (resume). Each object's randomness comes from its own
generator seeded by ``(seed, object index)``, so a run is deterministic for a seed
whatever the order, the resumption or the subset rendered. Images are rendered at the
camera's resolution (``sim/camera.yaml``) and area-downsampled when ``size`` is smaller.
"""

from __future__ import annotations

import colorsys
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pybullet_data
from tqdm import tqdm

from .camera import Intrinsics, look_at
from .errors import ArmNbvError, AssetError
from .views import sample_global

log = logging.getLogger(__name__)

__all__ = ["DataOptions", "ObjectEntry", "object_list", "render_object", "render_dataset", "load_object",
           "ObjectViews", "list_objects", "TRAIN_RANGE", "TEST_RANGE", "EXTRA_TRAIN_SOURCES"]

TRAIN_RANGE = range(0, 900)
"""``random_urdfs`` indices of the train split."""
TEST_RANGE = range(900, 1000)
"""``random_urdfs`` indices of the test split (held out)."""
EXTRA_TRAIN_SOURCES = (
    "bunny.obj", "soccerball.obj", "torus/torus_textured.obj", "lego/lego.obj", "jenga/jenga.obj",
    "toys/concave_box.obj", "toys/cylinder.obj", "toys/prism.obj", "toys/shape_sorter.obj", "cube.obj",
    "sphere_smooth.obj", "r2d2.urdf", "stone.obj",
)
"""Other pybullet_data meshes added to the train split (none is a mission object)."""


@dataclass(frozen=True)
class DataOptions:
    """How each object is rendered."""

    views: int = 50
    """Views per object."""
    size: int = 200
    """Stored image size [px] (square; rendered at the camera's size, area-downsampled)."""
    scale_range: tuple[float, float] = (0.7, 1.2)
    """Object size factor, uniform, applied to the scene's normalised object radius."""
    radius_jitter: tuple[float, float] = (0.85, 1.2)
    """Camera distance factor, uniform per view, on the scene's hemisphere radius."""
    recolor_probability: float = 0.75
    """Probability to replace the object's colours with one random colour."""
    roll_probability: float = 0.5
    """Probability that a view gets a random roll about its optical axis (else roll 0)."""
    target_jitter: float = 0.05
    """Look-at point jitter, uniform in a cube of this half-size × the hemisphere radius."""


@dataclass(frozen=True)
class ObjectEntry:
    """One object to render: its index (seeds its generator), scene source and split."""

    index: int
    source: str
    name: str
    split: str


def object_list(which: str) -> list[ObjectEntry]:
    """``train`` (random 000–899 + extras), ``test`` (random 900–999), ``all``, or a
    comma-separated list of indices / ``random:NNN`` names / ranges ``A-B`` (random_urdfs),
    ``extra`` (the :data:`EXTRA_TRAIN_SOURCES`) and the split names."""
    data_dir = Path(pybullet_data.getDataPath())
    train = [ObjectEntry(i, f"random:{i:03d}", f"random_{i:03d}", "train") for i in TRAIN_RANGE]
    train += [ObjectEntry(1000 + k, str(data_dir / s), "pybullet_" + Path(s).stem, "train")
              for k, s in enumerate(EXTRA_TRAIN_SOURCES) if (data_dir / s).is_file()]
    test = [ObjectEntry(i, f"random:{i:03d}", f"random_{i:03d}", "test") for i in TEST_RANGE]
    if which == "train":
        return train
    if which == "test":
        return test
    if which == "all":
        return train + test
    out = []
    for word in which.split(","):
        word = word.strip().removeprefix("random:")
        if word in ("train", "test", "extra"):
            out += test if word == "test" else [e for e in train if word == "train" or e.index >= 1000]
            continue
        try:
            if "-" in word:
                a, b = (int(x) for x in word.split("-"))
                idx = list(range(a, b + 1))
            else:
                idx = [int(word)]
        except ValueError:
            raise ArmNbvError(f"--objects: '{word}' is not train, test, all, extra, an index 0-999, a range A-B "
                              f"or random:NNN") from None
        for i in idx:
            if not 0 <= i <= 999:
                raise ArmNbvError(f"--objects: random_urdfs index {i} is out of 0-999")
            out.append(ObjectEntry(i, f"random:{i:03d}", f"random_{i:03d}", "test" if i in TEST_RANGE else "train"))
    return out


def _view_poses(center: np.ndarray, hemisphere, n: int, opts: DataOptions, rng: np.random.Generator) -> np.ndarray:
    base = sample_global(hemisphere, n, rng)
    poses = []
    for T in base:
        direction = (T[:3, 3] - center) / np.linalg.norm(T[:3, 3] - center)
        dist = hemisphere.radius * rng.uniform(*opts.radius_jitter)
        target = center + rng.uniform(-1.0, 1.0, 3) * opts.target_jitter * hemisphere.radius
        roll = rng.uniform(-np.pi, np.pi) if rng.random() < opts.roll_probability else 0.0
        poses.append(look_at(center + dist * direction, target, roll=roll))
    return np.stack(poses)


def _random_color(rng: np.random.Generator) -> tuple[float, float, float, float]:
    h, s, v = rng.uniform(0, 1), rng.uniform(0.15, 1.0), rng.uniform(0.25, 1.0)
    return (*colorsys.hsv_to_rgb(h, s, v), 1.0)


def render_object(client_id: int, entry: ObjectEntry, folder: Path, seed: int, opts: DataOptions) -> dict:
    """Render one object into ``folder`` (see the module docstring); returns its cameras.json."""
    import pybullet as p  # with sim/ below: only when rendering

    from .scene import load_camera_config, load_scene  # scipy's rotations, for the renders only
    from .sim.objects import load_into
    from .sim.render import render_view

    rng = np.random.default_rng([int(seed), int(entry.index)])
    scale = float(rng.uniform(*opts.scale_range))
    color = _random_color(rng) if rng.random() < opts.recolor_probability else None
    scene = load_scene(entry.source).with_overrides(color=color, scale=scale)
    camera = load_camera_config()
    full = camera.intrinsics
    stored = full.scaled(opts.size, opts.size) if opts.size != full.width or opts.size != full.height else full
    hemi = scene.hemisphere
    center = np.asarray(scene.object_center, float)
    poses = _view_poses(center, hemi, opts.views, opts, rng)

    p.resetSimulation(physicsClientId=client_id)
    bodies = load_into(client_id, scene)
    object_ids = bodies.object_ids
    for sub in ("rgb", "depth", "mask"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    frames = []
    for i, T in enumerate(poses):
        rgb, depth, seg = render_view(client_id, T, full, camera.near, camera.far)
        mask = np.isin(seg, object_ids)
        if (stored.width, stored.height) != (full.width, full.height):
            rgb = cv2.resize(rgb, (stored.width, stored.height), interpolation=cv2.INTER_AREA)
            depth = cv2.resize(depth, (stored.width, stored.height), interpolation=cv2.INTER_NEAREST)
            mask = cv2.resize(mask.astype(np.float32), (stored.width, stored.height),
                              interpolation=cv2.INTER_AREA) > 0.5
        name = f"{i:03d}.png"
        cv2.imwrite(str(folder / "rgb" / name), cv2.cvtColor(np.round(rgb * 255).astype(np.uint8), cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(folder / "depth" / name), np.clip(np.round(depth * 1000.0), 0, 65535).astype(np.uint16))
        cv2.imwrite(str(folder / "mask" / name), mask.astype(np.uint8) * 255)
        frames.append({"rgb": f"rgb/{name}", "depth": f"depth/{name}", "mask": f"mask/{name}",
                       "camera_to_world": np.round(T, 8).tolist()})
    meta = {
        "object": entry.source if entry.source.startswith("random:") else Path(entry.source).name,
        "name": entry.name, "split": entry.split, "index": entry.index, "seed": int(seed),
        "scale": scale, "color": None if color is None else list(color),
        "scene_center": center.tolist(), "scene_radius": float(hemi.radius),
        "object_radius": float(scene.object_radius), "intrinsics": stored.to_dict(),
        "near": camera.near, "far": camera.far, "frames": frames,
    }
    tmp = folder / "cameras.json.tmp"
    tmp.write_text(json.dumps(meta, indent=1))
    os.replace(tmp, folder / "cameras.json")
    return meta


def render_dataset(out: str | os.PathLike, entries: list[ObjectEntry], seed: int = 0,
                   opts: DataOptions = DataOptions(), progress: bool = True) -> list[Path]:
    """Render every entry not finished yet under ``out/<split>/<name>``; returns all folders."""
    import pybullet as p

    out = Path(out)
    folders = [out / e.split / e.name for e in entries]
    todo = [(e, f) for e, f in zip(entries, folders) if not (f / "cameras.json").is_file()]
    if len(todo) < len(entries):
        log.info("%d of %d objects already rendered in %s; resuming", len(entries) - len(todo), len(entries), out)
    cid = p.connect(p.DIRECT)
    try:
        for entry, folder in tqdm(todo, desc="rendering objects", unit="obj", disable=not progress):
            try:
                render_object(cid, entry, folder, seed, opts)
            except AssetError as exc:
                log.warning("skipping %s: %s", entry.source, exc)
    finally:
        p.disconnect(cid)
    return [f for f in folders if (f / "cameras.json").is_file()]


@dataclass(frozen=True)
class ObjectViews:
    """One object's views loaded in memory.

    Attributes:
        name, split: from cameras.json.
        rgb: ``(V, H, W, 3)`` uint8.
        camera_to_world: ``(V, 4, 4)`` [m].
        intrinsics: of the stored (or resized) images.
        scene_center: ``(3,)`` [m]; scene_radius [m].
        depth: ``(V, H, W)`` float32 [m] or None; mask: ``(V, H, W)`` bool or None.
    """

    name: str
    split: str
    rgb: np.ndarray
    camera_to_world: np.ndarray
    intrinsics: Intrinsics
    scene_center: np.ndarray
    scene_radius: float
    depth: np.ndarray | None = None
    mask: np.ndarray | None = None


def list_objects(root: str | os.PathLike, split: str | None = None) -> list[Path]:
    """Finished object folders under ``root`` (``root/<split>/<name>`` or ``root/<name>``), sorted."""
    root = Path(root)
    if (root / "cameras.json").is_file():
        return [root]
    pattern = f"{split}/*/cameras.json" if split else "**/cameras.json"
    return sorted(p.parent for p in root.glob(pattern))


def load_object(folder: str | os.PathLike, size: int | None = None, depth: bool = False,
                mask: bool = False) -> ObjectViews:
    """Load one object folder; ``size`` resizes images (area) and scales the intrinsics."""
    folder = Path(folder)
    try:
        meta = json.loads((folder / "cameras.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise AssetError(str(folder / "cameras.json"), f"not a rendered object folder ({exc})") from None
    intr = Intrinsics(**meta["intrinsics"])
    w, h = (intr.width, intr.height) if size is None else (size, size)

    def read(rel: str, flags: int) -> np.ndarray:
        im = cv2.imread(str(folder / rel), flags)
        if im is None:
            raise AssetError(str(folder / rel), "missing or unreadable image")
        return im

    rgbs, depths, masks = [], [], []
    for fr in meta["frames"]:
        im = cv2.cvtColor(read(fr["rgb"], cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        if im.shape[:2] != (h, w):
            im = cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA)
        rgbs.append(im)
        if depth:
            d = read(fr["depth"], cv2.IMREAD_UNCHANGED).astype(np.float32) / 1000.0
            depths.append(cv2.resize(d, (w, h), interpolation=cv2.INTER_NEAREST) if d.shape != (h, w) else d)
        if mask:
            m = read(fr["mask"], cv2.IMREAD_GRAYSCALE)
            masks.append((cv2.resize(m, (w, h), interpolation=cv2.INTER_AREA) if m.shape != (h, w) else m) > 127)
    return ObjectViews(
        name=meta["name"], split=meta["split"], rgb=np.stack(rgbs),
        camera_to_world=np.asarray([fr["camera_to_world"] for fr in meta["frames"]], dtype=float),
        intrinsics=intr.scaled(w, h) if (w, h) != (intr.width, intr.height) else intr,
        scene_center=np.asarray(meta["scene_center"], float), scene_radius=float(meta["scene_radius"]),
        depth=np.stack(depths) if depth else None, mask=np.stack(masks) if mask else None,
    )
