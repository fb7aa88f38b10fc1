"""The run directory of a mission, written step by step.

Every file is complete on disk when its step ends: files are written to a temporary
name in the same folder and moved into place with ``os.replace`` (atomic on POSIX), and
``steps.jsonl`` gets one line per finished step, flushed and synced. A step counts as
finished once its line is in ``steps.jsonl``; its images, depth, trajectory and
uncertainty map are written before that line, so an interrupted run keeps every
finished step, and files left by an unfinished one are simply overwritten on resume.

Layout::

    config.yaml            the resolved configuration (enough to repeat or resume the run)
    steps.jsonl            one JSON object per finished step (arm_nbv.records.StepRecord)
    images/NNN.png         wrist-camera RGB, 8 bit
    depth/NNN.png          depth along the optical axis, 16-bit PNG in millimetres (0 = none)
    masks/NNN.png          segmentation, 8-bit grey: 0 arm, 128 the rest, 255 object (nerfstudio's mask)
    uncertainty/NNN.npy    predicted per-pixel uncertainty (h, w) of the chosen view, before capture
    uncertainty/NNN.png    the same, colour-mapped (0 … 0.25)
    trajectories/NNN.npz   the executed joint trajectory (motion.Trajectory.save)
    third_person/NNN.png   a third-person frame after the step (for mission.gif)
    frames/NNN_KK.png      wrist | third-person frames along the step's motion (for mission.gif)
    transforms.json        instant-ngp / nerfstudio camera file (see arm_nbv.export)
    summary.png, mission.gif
"""

from __future__ import annotations

import io
import json
import logging
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from . import config as config_io
from .errors import ArmNbvError, AssetError, ConfigError, InputError, RunDirectoryError
from .records import StepRecord, read_step

log = logging.getLogger(__name__)

__all__ = ["RunRecorder", "atomic_write_bytes", "atomic_write_text", "image_to_uint8", "quantize", "read_image", "read_depth",
           "read_mask", "arm_pixels", "read_arm_pixels", "step_line", "MASK_ARM", "MASK_REST", "MASK_OBJECT"]

STEPS = "steps.jsonl"
MASK_ARM, MASK_REST, MASK_OBJECT = 0, 128, 255
"""Values of ``masks/NNN.png``. nerfstudio trains on the pixels whose mask is not 0, so
the same file is its ``mask_path``: everything but the arm."""
CONFIG = "config.yaml"


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and ``os.replace``.

    The file gets the permissions the umask gives a new file (``0o666 & ~umask``), as if
    ``open`` had created it; the temporary file's private ``0o600`` does not stay."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def image_to_uint8(rgb: np.ndarray) -> np.ndarray:
    """float [0, 1] → uint8, rounded (what a PNG on disk holds)."""
    return np.clip(np.rint(np.asarray(rgb, np.float32) * 255.0), 0, 255).astype(np.uint8)


def quantize(rgb: np.ndarray) -> np.ndarray:
    """The float32 image that reading its own PNG back gives (so a resumed run sees the
    same pixels as an uninterrupted one)."""
    return image_to_uint8(rgb).astype(np.float32) / 255.0


def _png_bytes(array: np.ndarray) -> bytes:
    import cv2  # images only: sweep.py imports this module for its file writing

    a = np.asarray(array)
    if a.ndim == 3:
        a = a[..., ::-1]  # RGB → BGR for OpenCV
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(a))
    if not ok:
        raise ArmNbvError("could not encode a PNG")
    return buf.tobytes()


def read_image(path: str | os.PathLike) -> np.ndarray:
    """A PNG written here as ``(H, W, 3)`` float32 in [0, 1]."""
    import cv2  # images only: sweep.py imports this module for its file writing

    a = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if a is None:
        raise ArmNbvError(f"{path}: not a readable image")
    return a[..., ::-1].astype(np.float32) / 255.0


def read_depth(path: str | os.PathLike) -> np.ndarray:
    """A depth PNG written here as ``(H, W)`` float32 [m] (0 where there was none)."""
    import cv2  # images only: sweep.py imports this module for its file writing

    a = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if a is None:
        raise ArmNbvError(f"{path}: not a readable depth image")
    return a.astype(np.float32) / 1000.0


def read_mask(path: str | os.PathLike) -> np.ndarray:
    """A mask PNG written here as ``(H, W)`` uint8 (:data:`MASK_ARM`, :data:`MASK_REST`, :data:`MASK_OBJECT`)."""
    import cv2  # images only: sweep.py imports this module for its file writing

    a = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if a is None:
        raise ArmNbvError(f"{path}: not a readable mask image")
    return a


def arm_pixels(mask: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: the arm's pixels (:data:`MASK_ARM`) of a label image ``masks/NNN.png``
    as read by OpenCV (``(H, W)`` or ``(H, W, C)``; labels in the first channel)."""
    mask = np.asarray(mask)
    return (mask[..., 0] if mask.ndim == 3 else mask) == MASK_ARM


def read_arm_pixels(path: str | os.PathLike) -> np.ndarray:
    """:func:`arm_pixels` of the mask PNG at ``path``."""
    return arm_pixels(read_mask(path))


def side_by_side(*images: np.ndarray) -> np.ndarray:
    """uint8 RGB images next to each other, each scaled to the tallest one's height."""
    import cv2  # images only: sweep.py imports this module for its file writing

    h = max(im.shape[0] for im in images)
    out = []
    for im in images:
        if im.shape[0] != h:
            w = int(round(im.shape[1] * h / im.shape[0]))
            im = cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA if im.shape[0] > h else cv2.INTER_LINEAR)
        out.append(im)
    return np.concatenate(out, axis=1)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, str):
        return str(obj)  # str subclasses (torch's version) as plain strings
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    if hasattr(obj, "value") and hasattr(obj, "name") and not isinstance(obj, (str, int, float)):  # Enum
        return obj.name
    if isinstance(obj, Path):
        return str(obj)
    return obj


class RunRecorder:
    """Writes (and, on resume, reads back) one mission's run directory.

    Args:
        directory: The run directory.
        create: Create it when missing; ``False`` (reading a run, resuming one) refuses a
            directory that does not exist.

    Raises:
        RunDirectoryError: ``directory`` is a file, cannot be created, or (``create`` False)
            does not exist.
    """

    def __init__(self, directory: str | os.PathLike, create: bool = True):
        self.root = Path(directory)
        if self.root.exists() and not self.root.is_dir():
            raise RunDirectoryError(self.root, "is a file, not a run directory")
        if not create:
            if not self.root.is_dir():
                raise RunDirectoryError(self.root, "no such run directory")
            return
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RunDirectoryError(self.root, f"cannot create the run directory ({exc.strerror})") from None

    @staticmethod
    def check_writable(directory: str | os.PathLike, argument: str = "--out") -> None:
        """Refuse a ``directory`` a run cannot be written to, leaving no trace.

        The missing part of the path is created, a small file written, synced and removed,
        then what was created is removed again: a file in the way, a read-only or pseudo
        file system (``/proc``, ``/sys``), a full disk, all fail here, before a run starts.

        Raises:
            InputError: naming ``argument``.
        """
        d = Path(directory)
        if d.exists() and not d.is_dir():
            raise InputError(argument, f"{d} is a file, not a directory; name a new or empty directory")
        created: list[Path] = []
        try:
            missing = [a for a in [d, *d.parents] if not a.exists()]
            for a in reversed(missing):
                a.mkdir()
                created.append(a)
            probe = d / ".arm-nbv-write-test"
            with open(probe, "wb") as f:
                f.write(b"\0" * 4096)
                f.flush()
                os.fsync(f.fileno())
            probe.unlink()
        except OSError as exc:
            where = f" ({exc.filename})" if exc.filename and str(exc.filename) != str(d) else ""
            raise InputError(argument, f"{d} cannot be created or written: {exc.strerror or exc}{where}") from None
        finally:
            for a in reversed(created):
                try:
                    a.rmdir()
                except OSError:
                    pass

    @staticmethod
    def holds_run(directory: str | os.PathLike) -> bool:
        """Whether ``directory`` already holds (part of) a run: a config or a finished step."""
        d = Path(directory)
        return (d / CONFIG).is_file() or ((d / STEPS).is_file() and (d / STEPS).stat().st_size > 0)

    def discard_partial_files(self) -> list[Path]:
        """Remove the temporary files an interrupted write left (``.NAME.*.tmp``, never a
        finished file: those are only ever moved into place whole). Returns what was removed."""
        removed = []
        for pattern in (".*.tmp", ".*.tmp.npz"):
            for path in [*self.root.glob(pattern), *self.root.glob(f"*/{pattern}")]:
                if path.is_file():
                    path.unlink()
                    removed.append(path)
        if removed:
            log.info("%s: removed %d files of an interrupted write", self.root, len(removed))
        return removed

    # ---------------------------------------------------------------- config
    def write_config(self, resolved: dict) -> Path:
        """The resolved configuration as ``config.yaml``."""
        return atomic_write_text(self.root / CONFIG, yaml.safe_dump(_jsonable(resolved), sort_keys=False))

    def read_config(self) -> dict:
        path = self.root / CONFIG
        if not path.is_file():
            raise RunDirectoryError(self.root, f"not a run directory of arm-nbv: it has no {CONFIG}")
        try:
            data = yaml.safe_load(path.read_text())
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            raise ConfigError(str(path), None, f"not a readable run configuration ({exc})") from None
        if not isinstance(data, dict):
            raise ConfigError(str(path), None, "not a run configuration: expected a mapping at the top level")
        return data

    # ------------------------------------------------------------ step files
    def path(self, kind: str, step: int, ext: str) -> Path:
        return self.root / kind / f"{step:03d}.{ext}"

    def write_image(self, step: int, rgb: np.ndarray) -> str:
        """Wrist RGB ``(H, W, 3)`` float in [0, 1] as ``images/NNN.png``; returns the relative path."""
        p = atomic_write_bytes(self.path("images", step, "png"), _png_bytes(image_to_uint8(rgb)))
        return str(p.relative_to(self.root))

    def write_depth(self, step: int, depth: np.ndarray) -> str:
        """Depth ``(H, W)`` [m] as a 16-bit PNG in millimetres (non-finite → 0)."""
        d = np.nan_to_num(np.asarray(depth, float), nan=0.0, posinf=0.0, neginf=0.0)
        mm = np.clip(np.rint(d * 1000.0), 0, 65535).astype(np.uint16)
        p = atomic_write_bytes(self.path("depth", step, "png"), _png_bytes(mm))
        return str(p.relative_to(self.root))

    def write_mask(self, step: int, object_mask: np.ndarray, arm_mask: np.ndarray) -> str:
        """Segmentation ``(H, W)`` bools of the object and the arm as ``masks/NNN.png``
        (one label a pixel: the segmentation names one body a pixel)."""
        m = np.full(np.shape(object_mask), MASK_REST, np.uint8)
        m[np.asarray(object_mask, bool)] = MASK_OBJECT
        m[np.asarray(arm_mask, bool)] = MASK_ARM
        p = atomic_write_bytes(self.path("masks", step, "png"), _png_bytes(m))
        return str(p.relative_to(self.root))

    def write_uncertainty(self, step: int, uncertainty: np.ndarray) -> str:
        """Per-pixel uncertainty ``(h, w)`` as ``.npy`` and a colour-mapped ``.png``."""
        from matplotlib import colormaps  # only with save_uncertainty

        u = np.asarray(uncertainty, np.float32)
        buf = io.BytesIO()
        np.save(buf, u)
        p = atomic_write_bytes(self.path("uncertainty", step, "npy"), buf.getvalue())
        rgb = colormaps["inferno"](np.clip(u / 0.25, 0.0, 1.0))[..., :3]
        atomic_write_bytes(self.path("uncertainty", step, "png"), _png_bytes(image_to_uint8(rgb)))
        return str(p.relative_to(self.root))

    def write_trajectory(self, step: int, trajectory) -> str:
        """The executed ``motion.Trajectory`` as ``trajectories/NNN.npz`` (its own ``save``)."""
        final = self.path("trajectories", step, "npz")
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = final.with_name(f".{final.stem}.tmp.npz")
        trajectory.save(tmp)
        os.replace(tmp, final)
        return str(final.relative_to(self.root))

    def write_third_person(self, step: int, rgb: np.ndarray) -> str:
        p = atomic_write_bytes(self.path("third_person", step, "png"), _png_bytes(image_to_uint8(rgb)))
        return str(p.relative_to(self.root))

    def write_frame(self, step: int, index: int, wrist: np.ndarray, third_person: np.ndarray) -> str:
        """One ``mission.gif`` frame along step ``step``'s motion: the wrist image beside the
        third-person view, as ``frames/NNN_KK.png``."""
        p = atomic_write_bytes(self.root / "frames" / f"{step:03d}_{index:02d}.png",
                               _png_bytes(side_by_side(image_to_uint8(wrist), image_to_uint8(third_person))))
        return str(p.relative_to(self.root))

    def write_json(self, name: str, obj: Any) -> Path:
        return atomic_write_text(self.root / name, json.dumps(_jsonable(obj), indent=2))

    # ----------------------------------------------------------------- steps
    def append_step(self, record: StepRecord) -> None:
        """Append one finished step to ``steps.jsonl`` (flushed and synced: the commit point)."""
        line = step_line(record)
        with open(self.root / STEPS, "a", encoding="utf-8") as f:
            f.write(line + "\n")
            f.flush()
            os.fsync(f.fileno())

    def read_steps(self, repair: bool = False) -> list[StepRecord]:
        """Finished steps, in order.

        A torn last line (a crash while appending: no newline at its end, or not JSON) is
        ignored, and with ``repair`` cut off the file so that appending continues cleanly.
        Anything else that is wrong is an error, never silently dropped: a garbled line
        before the last, a line that is not a step record (an unknown or missing key, a
        value of the wrong type: :class:`~arm_nbv.records.StepRecordError` names the line
        and the key), step indices other than 0, 1, 2, … (a duplicated or missing line).

        Raises:
            RunDirectoryError: ``steps.jsonl`` is not a consistent record of steps.
        """
        path = self.root / STEPS
        if not path.is_file():
            return []
        raw = path.read_bytes()
        lines = raw.split(b"\n")
        tail = lines.pop()  # what follows the last newline: empty unless torn
        steps, good = [], 0
        for i, line in enumerate(lines):
            try:
                record = json.loads(line)
            except (json.JSONDecodeError, UnicodeDecodeError):
                if i == len(lines) - 1 and not tail:
                    tail = line + b"\n"
                    break
                raise RunDirectoryError(path, f"line {i + 1} is not JSON, and finished steps follow it: the "
                                        "file was damaged; restore it or start a new run") from None
            steps.append(_check_index(path, i, read_step(record, path, i + 1)))
            good += len(line) + 1
        if tail:
            log.warning("%s: ignoring an unfinished last line (%d bytes)", path, len(raw) - good)
            if repair:
                with open(path, "r+b") as f:
                    f.truncate(good)
        return steps


def step_line(record: StepRecord) -> str:
    """A step's line of ``steps.jsonl``, without its newline: the keys of the record in the
    order of its fields, compact, non-finite floats as ``null``."""
    if not isinstance(record, StepRecord):
        raise TypeError(f"a step is written as a StepRecord, not a {type(record).__name__}")
    return json.dumps(_jsonable(config_io.to_dict(record)), separators=(",", ":"))


def _check_index(path: Path, i: int, record: StepRecord) -> StepRecord:
    k = record.step
    if k != i:
        what = "a duplicated or out-of-order line" if k < i else "a missing line"
        raise RunDirectoryError(path, f"line {i + 1} holds step {k}, expected step {i}: {what}; steps must "
                                "run 0, 1, 2, …")
    return record
