"""The pictures of the viewer's panel: uncertainty maps, the colour legend, PSNR curves."""

from __future__ import annotations

import io

import cv2
import numpy as np

from .colors import CURRENT_VIEW_COLOR, PATH_COLOR, REACHABLE_UNSCORED, REASON_COLORS, UTILITY_COLORMAP, VIEW_COLOR

__all__ = ["inferno", "legend_image", "psnr_figure"]


def inferno(u: np.ndarray, vmax: float, scale: int = 4) -> np.ndarray:
    """``(h·scale, w·scale, 3)`` uint8 of an uncertainty map on inferno over ``[0, vmax]``."""
    from matplotlib import colormaps

    rgb = colormaps["inferno"](np.clip(np.asarray(u, float) / max(vmax, 1e-9), 0.0, 1.0))[..., :3]
    rgb = np.repeat(np.repeat(rgb, scale, axis=0), scale, axis=1)
    return np.rint(rgb * 255.0).astype(np.uint8)


def _png_to_rgb(data: bytes) -> np.ndarray:
    return np.ascontiguousarray(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)[..., ::-1])


def legend_image(vmax: float, width_px: int = 300) -> np.ndarray:
    """``(H, W, 3)`` uint8: the candidates' colours (utility bar, then each reach verdict)
    and the views'."""
    from matplotlib import colormaps
    from matplotlib.figure import Figure

    entries = [("reachable, not scored", REACHABLE_UNSCORED)]
    entries += [(name.lower().replace("_", " "), c) for name, c in REASON_COLORS.items()]
    entries += [("current view", CURRENT_VIEW_COLOR), ("views before it", VIEW_COLOR), ("camera path", PATH_COLOR)]
    rows = (len(entries) + 1) // 2
    fig = Figure(figsize=(width_px / 100.0, (0.62 + 0.2 * rows)), dpi=100)
    ax = fig.add_axes((0.04, 1.0 - 0.5 / (0.62 + 0.2 * rows), 0.92, 0.16 / (0.62 + 0.2 * rows)))
    ax.imshow(colormaps[UTILITY_COLORMAP](np.linspace(0.0, 1.0, 256))[None], aspect="auto",
              extent=(0.0, vmax, 0.0, 1.0))
    ax.set_yticks([])
    ax.tick_params(labelsize=7, length=2, pad=1)
    ax.set_title("reachable candidates: utility", fontsize=7, pad=2)
    for i, (label, rgb) in enumerate(entries):
        r, c = divmod(i, 2)
        y = 1.0 - (0.62 + 0.2 * r + 0.1) / (0.62 + 0.2 * rows)
        fig.text(0.05 + 0.5 * c, y, "●", color=np.asarray(rgb) / 255.0, fontsize=9, va="center")
        fig.text(0.11 + 0.5 * c, y, label, fontsize=7, va="center")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return _png_to_rgb(buf.getvalue())


def psnr_figure(missions, width_px: int = 420) -> np.ndarray:
    """``(H, W, 3)`` uint8: PSNR against the number of views, one line per mission
    (mean ± std over the test views)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_px / 100.0, 0.62 * width_px / 100.0), dpi=100)
    ax = fig.add_subplot()
    for m in missions:
        x = np.array(m.n_views)
        mean, std = m.psnr_mean, m.psnr_std
        (line,) = ax.plot(x, mean, marker="o", ms=3, label=m.planner)
        ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.15, linewidth=0)
    ax.set_xticks(sorted({n for m in missions for n in m.n_views}))
    ax.set_xlabel("views")
    ax.set_ylabel("PSNR [dB]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return _png_to_rgb(buf.getvalue())
