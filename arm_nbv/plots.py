"""Pictures of a finished (or interrupted) run, drawn from its run directory alone.

``summary.png``: the views taken, each beside the uncertainty map predicted there before
it was captured (one colour scale, one colour bar), and a 3D plot of the hemisphere with
every candidate (coloured by reach verdict and utility, as ``arm-nbv view`` colours them),
the chosen views and the camera path. ``mission.gif``: the wrist camera beside a
third-person view along each motion and at each view, labelled.
All use matplotlib's Agg backend (no window). The planner comparison draws its own curves
and paired differences (:mod:`arm_nbv.evaluation.planner_comparison`, ``plots/paired.png``).
"""

from __future__ import annotations

import io
import logging
import math
from pathlib import Path

import numpy as np

from .recorder import RunRecorder, atomic_write_bytes, image_to_uint8, read_image, side_by_side
from .viewer.colors import REACHABLE_UNSCORED, REASON_COLORS, UTILITY_COLORMAP, candidate_colors, utility_range
from .viewer.run_data import StepView

log = logging.getLogger(__name__)

__all__ = ["gif_frames", "summary_figure", "write_gif", "write_summary"]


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


def _grid_columns(n: int) -> int:
    """Columns of the views' grid: about √n, at most 4, then the one of it and one more
    with fewer empty cells."""
    c = min(4, max(1, math.ceil(math.sqrt(n))))
    return min((x for x in (c + 1, c) if x <= 4), key=lambda x: math.ceil(n / x) * x - n)


def summary_figure(run_dir: str | Path, hemisphere_center, hemisphere_radius: float, min_elevation: float):
    """The figure of ``summary.png`` (a matplotlib ``Figure``, no window).

    A grid of the views in order, each cell the captured image beside the uncertainty
    predicted there before the capture, titled with its step number and utility; one colour
    scale for every map (up to the run's 99th percentile), whose bar takes the map slot of
    the first view (nothing was predicted before it); beside the grid, the hemisphere with
    every candidate coloured as ``arm-nbv view`` colours it (reach verdict, and utility for
    the reachable ones), the views and the camera's path.
    """
    rec = RunRecorder(run_dir)
    steps = [StepView.of(s) for s in rec.read_steps()]
    n = len(steps)
    maps = {k: np.load(rec.root / s.uncertainty) for k, s in enumerate(steps) if s.uncertainty}
    # one colour scale for the whole run (the maps seldom come near the 0.25 bound)
    vmax = max([float(np.percentile(m, 99)) for m in maps.values()] + [1e-3])
    cols = _grid_columns(max(n, 1))
    rows = max(1, math.ceil(n / cols))
    tile = 1.75  # [in] one image
    pair = 2 if maps else 1
    fig = _figure(figsize=(cols * pair * tile + 6.2, max(rows * (tile + 0.42) + 0.55, 4.6)), dpi=100)
    outer = fig.add_gridspec(1, 2, width_ratios=(cols * pair * tile, 5.6), left=0.01, right=0.99, bottom=0.04,
                             top=1.0 - 0.5 / fig.get_figheight(), wspace=0.04)
    cells = outer[0].subgridspec(rows, cols * pair, wspace=0.04, hspace=0.28)
    colorbar_done = False
    for k, s in enumerate(steps):
        r, c = divmod(k, cols)
        ax = fig.add_subplot(cells[r, pair * c])
        ax.imshow(read_image(rec.root / s.image))
        kind = "initial" if s.kind == "initial" else f"u = {_fmt(None if math.isnan(s.utility) else s.utility)}"
        ax.set_title(f"view {k} · {kind}", fontsize=9, loc="left", pad=3)
        ax.axis("off")
        if pair == 1:
            continue
        ax = fig.add_subplot(cells[r, pair * c + 1])
        if k in maps:
            im = ax.imshow(maps[k], cmap="inferno", vmin=0.0, vmax=vmax)
            ax.axis("off")
        elif not colorbar_done:
            colorbar_done = True
            ax.axis("off")
            ax.set_box_aspect(next(iter(maps.values())).shape[0] / next(iter(maps.values())).shape[1])
            cax = ax.inset_axes((0.38, 0.04, 0.14, 0.92))
            from matplotlib import cm, colors

            bar = fig.colorbar(cm.ScalarMappable(colors.Normalize(0.0, vmax), "inferno"), cax=cax)
            bar.ax.tick_params(labelsize=7)
            bar.set_label("uncertainty predicted\nbefore the capture", fontsize=7)
        else:
            ax.text(0.5, 0.5, "nothing\npredicted", ha="center", va="center", fontsize=8, color="0.4",
                    transform=ax.transAxes)
            ax.axis("off")
    if maps and not colorbar_done:  # every view has a map: the bar goes below the grid
        fig.colorbar(im, ax=fig.axes, location="bottom", fraction=0.03, pad=0.02, shrink=0.5).ax.tick_params(
            labelsize=7)

    ax3 = fig.add_subplot(outer[1], projection="3d")
    center = np.asarray(hemisphere_center, float)
    _hemisphere_wire(ax3, center, hemisphere_radius, min_elevation)
    u_max = utility_range(steps)
    for s in steps:
        if len(s.candidate_positions):
            ax3.scatter(*s.candidate_positions.T, s=5, c=candidate_colors(s, u_max) / 255.0, depthshade=False)
        if len(s.camera_path):
            ax3.plot(*s.camera_path.T, color="tab:green", lw=1.0)
    taken = np.array([s.camera_to_world[:3, 3] for s in steps]).reshape(-1, 3)
    if len(taken):
        ax3.scatter(*taken.T, s=36, c="tab:red", edgecolors="k", linewidths=0.4, depthshade=False)
        for k, p in enumerate(taken):
            ax3.text(*p, f" {k}", fontsize=8)
    ax3.scatter(*center, s=40, c="k", marker="*")
    ax3.set_xlabel("x [m]", fontsize=8)
    ax3.set_ylabel("y [m]", fontsize=8)
    ax3.set_zlabel("z [m]", fontsize=8)
    ax3.tick_params(labelsize=7)
    lim = hemisphere_radius * 1.1
    ax3.set_xlim(center[0] - lim, center[0] + lim)
    ax3.set_ylim(center[1] - lim, center[1] + lim)
    ax3.set_zlim(center[2] - 0.1 * lim, center[2] + 1.1 * lim)
    handles = [_dot(REACHABLE_UNSCORED, "reachable (by utility: " + UTILITY_COLORMAP + ")")]
    handles += [_dot(rgb, name.lower().replace("_", " ")) for name, rgb in REASON_COLORS.items()]
    handles += [_dot((214, 39, 40), "views taken", edge=True), _line("camera path")]
    ax3.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(0.0, 1.02), frameon=False, ncol=2)
    fig.suptitle(f"{n} views" + ("; beside each, the uncertainty predicted there before it was taken" if maps else ""),
                 fontsize=11)
    return fig


def _dot(rgb, label: str, edge: bool = False):
    from matplotlib.lines import Line2D

    return Line2D([], [], ls="", marker="o", ms=5, mfc=np.asarray(rgb) / 255.0, mec="k" if edge else "none",
                  label=label)


def _line(label: str):
    from matplotlib.lines import Line2D

    return Line2D([], [], color="tab:green", lw=1.0, label=label)


def write_summary(run_dir: str | Path, hemisphere_center, hemisphere_radius: float, min_elevation: float,
                  path: str | Path | None = None) -> Path:
    """Draw ``summary.png`` of the run in ``run_dir`` (:func:`summary_figure`).

    Args:
        hemisphere_center: Centre [m] of the view hemisphere.
        hemisphere_radius: Its radius [m].
        min_elevation: Its lowest elevation [rad].
    """
    fig = summary_figure(run_dir, hemisphere_center, hemisphere_radius, min_elevation)
    path = Path(path) if path is not None else Path(run_dir) / "summary.png"
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return atomic_write_bytes(path, buf.getvalue())


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.4f}"


def _label(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` (uint8 RGB) under a dark bar carrying ``text``; the parts of ``text`` (split
    at double spaces) go on as many lines as the frame's width needs."""
    import cv2  # only for the GIF's captions

    font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.45
    lines: list[str] = []
    for part in text.split("  "):
        trial = f"{lines[-1]}  {part}" if lines else part
        if lines and cv2.getTextSize(trial, font, scale, 1)[0][0] <= frame.shape[1] - 12:
            lines[-1] = trial
        else:
            lines.append(part)
    bar = np.full((18 * len(lines) + 4, frame.shape[1], 3), 32, np.uint8)
    for i, line in enumerate(lines):
        cv2.putText(bar, line, (6, 15 + 18 * i), font, scale, (235, 235, 235), 1, cv2.LINE_AA)
    return np.concatenate([bar, frame], axis=0)


def gif_frames(run_dir: str | Path, frame_s: float = 0.12, view_s: float = 1.0) -> tuple[list[np.ndarray], list[float]]:
    """The frames of ``mission.gif`` and their durations [s]: per step, the frames along
    its motion (``frame_s`` each), then the captured wrist image beside the third-person
    view (``view_s``); each under a bar that names the view, its kind, its utility and
    how far along the motion it is."""
    rec = RunRecorder(run_dir)
    steps = rec.read_steps()
    frames, durations = [], []
    n = len(steps)
    for s in steps:
        k = s.step
        u = s.choice.utility
        head = f"view {k} ({k + 1} of {n})  {s.kind}" + ("" if s.kind == "initial" else f" ({s.planner})")
        head += "" if u is None else f"  u={u:.4f}"
        moving = s.motion_frames or ()
        for j, f in enumerate(moving):
            frames.append(_label(image_to_uint8(read_image(rec.root / f)), f"{head}  moving {j + 1}/{len(moving)}"))
            durations.append(frame_s)
        wrist = image_to_uint8(read_image(rec.root / s.image))
        if s.third_person:
            wrist = side_by_side(wrist, image_to_uint8(read_image(rec.root / s.third_person)))
        frames.append(_label(wrist, f"{head}  captured"))
        durations.append(view_s)
    return frames, durations


def write_gif(run_dir: str | Path, path: str | Path | None = None, frame_s: float = 0.12, view_s: float = 1.0) -> Path:
    """Draw ``mission.gif`` (:func:`gif_frames`)."""
    import imageio.v2 as imageio

    frames, durations = gif_frames(run_dir, frame_s, view_s)
    path = Path(path) if path is not None else Path(run_dir) / "mission.gif"
    if not frames:
        raise ValueError(f"{run_dir}: no finished step to draw")
    h = max(f.shape[0] for f in frames)
    w = max(f.shape[1] for f in frames)
    frames = [np.pad(f, ((0, h - f.shape[0]), (0, w - f.shape[1]), (0, 0))) for f in frames]
    buf = io.BytesIO()
    imageio.mimsave(buf, frames, format="GIF", duration=[d * 1000.0 for d in durations], loop=0)
    return atomic_write_bytes(path, buf.getvalue())


# ------------------------------------------------------------------------- planner comparison
