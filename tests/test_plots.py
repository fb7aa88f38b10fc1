"""The static pictures: ``summary.png``'s layout, ``mission.gif``'s frames and labels, and
the planner comparison's figure with the paired differences."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import step_records
from arm_nbv.plots import gif_frames, summary_figure, write_gif, write_summary
from arm_nbv.recorder import RunRecorder
from arm_nbv.records import Candidate, matrix

N_VIEWS = 5
MOTION_FRAMES = 8


def _pose(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


@pytest.fixture()
def run_dir(tmp_path) -> Path:
    """A run directory as ``arm-nbv run`` writes it, with made-up pictures (no simulator)."""
    rng = np.random.default_rng(0)
    rec = RunRecorder(tmp_path / "run")
    for k in range(N_VIEWS):
        candidates = [
            Candidate(index=i, reason=r, camera_to_world=matrix(_pose(0.4 + 0.05 * i, 0.1, 0.3)),
                      **({"q": (0.0,) * 6, "roll": 0.0, "score": 0.01 * (i + 1)} if r == "REACHABLE" else {}))
            for i, r in enumerate(["REACHABLE", "REACHABLE", "NO_IK", "SELF_COLLISION"])]
        step = step_records.step(k, candidates, score_name="random" if k < 2 else "utility",
                                 utility=None if k == 0 else 0.01 * k)
        rec.append_step(dataclasses.replace(
            step, choice=dataclasses.replace(step.choice, candidate=1),
            camera_to_world=matrix(_pose(0.4, 0.0, 0.2 + 0.05 * k)),
            camera_path=((0.4, 0.0, 0.2), (0.4, 0.0, 0.2 + 0.05 * k)),
            image=rec.write_image(k, rng.random((60, 60, 3))),
            third_person=rec.write_third_person(k, rng.random((48, 64, 3))),
            motion_frames=tuple(rec.write_frame(k, j, rng.random((60, 60, 3)), rng.random((48, 64, 3)))
                                for j in range(MOTION_FRAMES)),
            # nothing to predict the first view from
            uncertainty=rec.write_uncertainty(k, rng.random((12, 12)) * 0.1 * k) if k > 0 else None))
    return rec.root


def test_summary_has_large_tiles_one_colour_bar_step_labels_and_no_empty_slot(run_dir):
    fig = summary_figure(run_dir, (0.45, 0.0, 0.03), 0.4, np.radians(15.0))
    fig.canvas.draw()
    grid = [ax for ax in fig.axes if ax.name != "3d"]
    with_image = [ax for ax in grid if ax.images]
    assert len(with_image) == N_VIEWS + (N_VIEWS - 1)  # every view, and every map there is
    for ax in with_image:  # the tiles are at least 150 px wide
        assert ax.get_window_extent().width >= 150
    titles = [ax.get_title(loc="left") for ax in with_image if ax.get_title(loc="left")]
    assert titles == ["view 0 · initial", "view 1 · initial", "view 2 · u = 0.0200", "view 3 · u = 0.0300",
                      "view 4 · u = 0.0400"]
    # one colour scale: every map on [0, the 99th percentile over all maps], one bar showing it
    maps = [np.load(run_dir / f"uncertainty/{k:03d}.npy") for k in range(1, N_VIEWS)]
    vmax = max(float(np.percentile(m, 99)) for m in maps)
    clims = [ax.images[0].get_clim() for ax in with_image if ax.images[0].get_array().ndim == 2]
    assert len(clims) == N_VIEWS - 1 and all(c == (0.0, pytest.approx(vmax)) for c in clims)
    bars = [c for ax in grid for c in ax.child_axes]  # the bar is drawn inside a grid cell
    assert len(bars) == 1 and bars[0].get_ylim() == (0.0, pytest.approx(vmax))
    assert bars[0].axes.get_subplotspec().colspan.start == 1  # view 0's map slot
    # the bar sits in view 0's map slot: no cell of the grid is left blank
    empty = [ax for ax in grid if not ax.images and not ax.child_axes and not ax.texts]
    assert empty == []
    out = write_summary(run_dir, (0.45, 0.0, 0.03), 0.4, np.radians(15.0))
    assert out == run_dir / "summary.png" and out.stat().st_size > 10_000


def test_gif_has_every_motion_frame_and_a_label_on_each(run_dir):
    frames, durations = gif_frames(run_dir)
    assert len(frames) == N_VIEWS * (MOTION_FRAMES + 1) and len(durations) == len(frames)
    assert durations[:MOTION_FRAMES + 1] == [pytest.approx(0.12)] * MOTION_FRAMES + [1.0]
    for f in frames:
        bar = f[:22]
        assert np.median(bar) == 32  # the dark label bar
        assert (bar > 200).sum() > 100  # with text on it
    # the label differs frame to frame along a motion ("moving 1/8" ... "captured")
    assert len({f[:40].tobytes() for f in frames[:MOTION_FRAMES + 1]}) == MOTION_FRAMES + 1
    import imageio.v2 as imageio

    gif = imageio.mimread(write_gif(run_dir))
    assert len(gif) == len(frames)


def test_mission_default_renders_eight_frames_per_motion():
    from arm_nbv.mission import MissionConfig

    assert MissionConfig().motion_frames >= 8
