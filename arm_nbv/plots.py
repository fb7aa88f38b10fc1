"""Pictures of a finished (or interrupted) run, drawn from its run directory alone.

``summary.png``: the views taken, the uncertainty map predicted at each chosen view
before it was captured, and a 3D plot of the hemisphere with every candidate (reachable
or not), the chosen views and the camera path. ``mission.gif``: the wrist camera beside
a third-person view, one frame per step. Both use matplotlib's Agg backend (no window).
"""

from __future__ import annotations

import io
import logging
import math
from pathlib import Path

import numpy as np

from .recorder import RunRecorder, atomic_write_bytes, image_to_uint8, read_image, side_by_side

log = logging.getLogger(__name__)

__all__ = ["write_summary", "write_gif"]


def _figure(*args, **kwargs):
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure  # no pyplot: no global state, no window

    return Figure(*args, **kwargs)


def _hemisphere_wire(ax, center, radius, min_elevation):
    az = np.linspace(0.0, 2.0 * math.pi, 37)
    for el in np.linspace(min_elevation, math.pi / 2, 5):
        ax.plot(center[0] + radius * math.cos(el) * np.cos(az), center[1] + radius * math.cos(el) * np.sin(az),
                center[2] + radius * math.sin(el) * np.ones_like(az), color="0.8", lw=0.5)
    el = np.linspace(min_elevation, math.pi / 2, 10)
    for a in np.linspace(0.0, 2.0 * math.pi, 12, endpoint=False):
        ax.plot(center[0] + radius * np.cos(el) * math.cos(a), center[1] + radius * np.cos(el) * math.sin(a),
                center[2] + radius * np.sin(el), color="0.8", lw=0.5)


def write_summary(run_dir: str | Path, hemisphere_center, hemisphere_radius: float, min_elevation: float,
                  path: str | Path | None = None) -> Path:
    """Draw ``summary.png`` of the run in ``run_dir``.

    Args:
        hemisphere_center: Centre [m] of the view hemisphere.
        hemisphere_radius: Its radius [m].
        min_elevation: Its lowest elevation [rad].
    """
    rec = RunRecorder(run_dir)
    steps = rec.read_steps()
    path = Path(path) if path is not None else rec.root / "summary.png"
    n = len(steps)
    cols = max(1, min(10, n))
    rows = max(1, math.ceil(n / cols))
    fig = _figure(figsize=(2.0 * cols + 7.0, 4.0 * rows + 0.5), dpi=80)
    grid = fig.add_gridspec(2 * rows, cols + 4)
    maps = {k: np.load(rec.root / s["uncertainty"]) for k, s in enumerate(steps) if s.get("uncertainty")}
    # one colour scale for the whole run (the maps seldom come near the 0.25 bound)
    vmax = max([float(np.percentile(m, 99)) for m in maps.values()] + [1e-3])
    for k, s in enumerate(steps):
        r, c = divmod(k, cols)
        ax = fig.add_subplot(grid[2 * r, c])
        ax.imshow(read_image(rec.root / s["image"]))
        ax.set_title(f"{k}" + (" init" if s["kind"] == "initial" else f" u={_fmt(s['choice'].get('utility'))}"),
                     fontsize=7)
        ax.axis("off")
        ax = fig.add_subplot(grid[2 * r + 1, c])
        if k in maps:
            ax.imshow(maps[k], cmap="inferno", vmin=0.0, vmax=vmax)
        ax.axis("off")
    ax3 = fig.add_subplot(grid[:, cols:], projection="3d")
    center = np.asarray(hemisphere_center, float)
    _hemisphere_wire(ax3, center, hemisphere_radius, min_elevation)
    for s in steps:
        cands = s.get("candidates", [])
        if cands:
            xyz = np.array([np.asarray(c["camera_to_world"])[:3, 3] for c in cands])
            ok = np.array([c["reason"] == "REACHABLE" for c in cands])
            if (~ok).any():
                ax3.scatter(*xyz[~ok].T, s=3, c="0.6", marker="x", depthshade=False)
            if ok.any():
                ax3.scatter(*xyz[ok].T, s=4, c="tab:blue", depthshade=False)
        path_xyz = np.asarray(s.get("camera_path") or [], float).reshape(-1, 3)
        if len(path_xyz):
            ax3.plot(*path_xyz.T, color="tab:green", lw=1.0)
    taken = np.array([np.asarray(s["camera_to_world"])[:3, 3] for s in steps]).reshape(-1, 3)
    if len(taken):
        ax3.scatter(*taken.T, s=30, c="tab:red", depthshade=False)
        for k, p in enumerate(taken):
            ax3.text(*p, str(k), fontsize=7)
    ax3.scatter(*center, s=40, c="k", marker="*")
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    lim = hemisphere_radius * 1.1
    ax3.set_xlim(center[0] - lim, center[0] + lim)
    ax3.set_ylim(center[1] - lim, center[1] + lim)
    ax3.set_zlim(center[2] - 0.1 * lim, center[2] + 1.1 * lim)
    ax3.set_title("hemisphere: candidates (blue reachable, grey x not), views (red), camera path (green)", fontsize=8)
    fig.suptitle(f"{n} views; below each, the uncertainty predicted there before it was taken "
                 f"(inferno, 0 to {vmax:.3f})", fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return atomic_write_bytes(path, buf.getvalue())


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.4f}"


def write_gif(run_dir: str | Path, path: str | Path | None = None, frame_s: float = 0.25, view_s: float = 1.0) -> Path:
    """Draw ``mission.gif``: per step, the frames along its motion (``frame_s`` each), then
    the captured wrist image beside the third-person view (``view_s``)."""
    import imageio.v2 as imageio

    rec = RunRecorder(run_dir)
    steps = rec.read_steps()
    path = Path(path) if path is not None else rec.root / "mission.gif"
    frames, durations = [], []
    for s in steps:
        for f in s.get("motion_frames") or ():
            frames.append(image_to_uint8(read_image(rec.root / f)))
            durations.append(frame_s)
        wrist = image_to_uint8(read_image(rec.root / s["image"]))
        if s.get("third_person"):
            frames.append(side_by_side(wrist, image_to_uint8(read_image(rec.root / s["third_person"]))))
        else:
            frames.append(wrist)
        durations.append(view_s)
    if not frames:
        raise ValueError(f"{run_dir}: no finished step to draw")
    h = max(f.shape[0] for f in frames)
    w = max(f.shape[1] for f in frames)
    frames = [np.pad(f, ((0, h - f.shape[0]), (0, w - f.shape[1]), (0, 0))) for f in frames]
    buf = io.BytesIO()
    imageio.mimsave(buf, frames, format="GIF", duration=[d * 1000.0 for d in durations], loop=0)
    return atomic_write_bytes(path, buf.getvalue())


