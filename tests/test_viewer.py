"""``arm-nbv view``: what it reads from a run directory, the colours, the arm's link meshes,
the scene meshes, clear errors; and (slow) the viser scene of a real small run, checked
through viser's own handles, then a clean stop."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import yaml
import step_records
from test_mission import SMALL as SMALL_MISSION

from arm_nbv import cli
from arm_nbv import config as config_io
from arm_nbv.viewer.colors import REACHABLE_UNSCORED, REASON_COLORS, candidate_colors, utility_range
from arm_nbv.viewer.run_data import EvalData, NotViewableError, RunData, StepView, open_folder

UR5_LINKS = ["base_link", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
             "wrist_3_link"]


def _pose(x: float, y: float, z: float) -> list:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T.tolist()


_candidate = step_records.candidate
_step = step_records.step


def _line(step) -> str:
    return json.dumps(config_io.to_dict(step), separators=(",", ":")) + "\n"


def _fake_run(root: Path, steps: list, torn: str = "") -> Path:
    root.mkdir(parents=True, exist_ok=True)
    (root / "config.yaml").write_text(yaml.safe_dump({
        "mission": {"robot": "ur5", "object": "car", "seed": 0, "planner": {"strategy": "uncertainty", "budget": 4}},
        "robot": {}, "scene": {}, "hemisphere": {"center": [0.45, 0.0, 0.03], "radius": 0.4, "min_elevation_deg": 15.0},
        "intrinsics": {"width": 200, "height": 100, "fx": 150.0, "fy": 150.0, "cx": 100.0, "cy": 50.0}}))
    (root / "steps.jsonl").write_text("".join(_line(s) for s in steps) + torn)
    return root


# ------------------------------------------------------------------------------ colours
def test_candidates_are_coloured_by_reason_and_by_utility():
    from matplotlib import colormaps

    s = StepView.of(_step(2, [_candidate(0, "REACHABLE", 0.04), _candidate(1, "REACHABLE", 0.01),
                                       _candidate(2, "NO_IK"), _candidate(3, "SELF_COLLISION"),
                                       _candidate(4, "ENVIRONMENT_COLLISION"), _candidate(5, "REACHABLE", None)]))
    assert utility_range([s]) == pytest.approx(0.04)
    rgb = candidate_colors(s, vmax=0.04)
    assert rgb.shape == (6, 3) and rgb.dtype == np.uint8
    top = np.rint(np.array(colormaps["viridis"](1.0)[:3]) * 255)
    quarter = np.rint(np.array(colormaps["viridis"](0.25)[:3]) * 255)
    assert np.array_equal(rgb[0], top) and np.array_equal(rgb[1], quarter)
    assert tuple(rgb[2]) == REASON_COLORS["NO_IK"]
    assert tuple(rgb[3]) == REASON_COLORS["SELF_COLLISION"]
    assert tuple(rgb[4]) == REASON_COLORS["ENVIRONMENT_COLLISION"]
    assert tuple(rgb[5]) == REACHABLE_UNSCORED  # reachable, beyond the candidates scored
    # another planner's scores are not utilities: reachable ones all get the plain colour
    r = StepView.of(_step(3, [_candidate(0, "REACHABLE", 0.7)], score_name="random"))
    assert tuple(candidate_colors(r, vmax=0.04)[0]) == REACHABLE_UNSCORED
    assert utility_range([r]) == pytest.approx(1e-3)


# ------------------------------------------------------------------------------ reading
def test_run_data_reads_finished_steps_and_follows_a_growing_run(tmp_path):
    steps = [_step(k, [_candidate(0, "REACHABLE", 0.01 * (k + 1)), _candidate(1, "NO_IK")]) for k in range(3)]
    line2 = _line(steps[2])
    root = _fake_run(tmp_path / "run", steps[:2], torn=line2[:40])  # the third line half written
    run = open_folder(root)
    assert isinstance(run, RunData)
    assert [s.step for s in run.steps] == [0, 1]
    assert run.budget == 4 and run.image_size == (200, 100)
    assert run.fov_y == pytest.approx(2 * np.arctan(50.0 / 150.0))
    s = run.steps[1]
    assert s.candidate_reasons == ("REACHABLE", "NO_IK") and s.n_reachable == 1
    assert np.allclose(s.candidate_positions, [[0.0, 0.0, 0.3], [0.1, 0.0, 0.3]])
    assert s.candidate_scores[0] == pytest.approx(0.02) and np.isnan(s.candidate_scores[1])
    assert s.duration == 1.5 and s.timings["plan_step_s"] == 1.6
    assert run.uncertainty(1) is None and run.trajectory(1) is None  # not on disk: none, not an error
    with open(root / "steps.jsonl", "w") as f:  # the line is finished
        f.write("".join(_line(x) for x in steps))
    assert [n.step for n in run.refresh()] == [2]
    assert run.refresh() == [] and len(run.steps) == 3


def test_folders_that_are_neither_a_run_nor_an_evaluation_are_refused(tmp_path, capsys):
    with pytest.raises(NotViewableError, match="no such folder"):
        open_folder(tmp_path / "missing")
    with pytest.raises(NotViewableError, match="no config.yaml"):
        open_folder(tmp_path)
    (tmp_path / "config.yaml").write_text("model: {}\n")  # some other program's config
    with pytest.raises(NotViewableError, match="not written by 'arm-nbv run'"):
        open_folder(tmp_path)
    (tmp_path / "config.yaml").unlink()
    (tmp_path / "results").mkdir()
    with pytest.raises(NotViewableError, match="no finished mission"):
        open_folder(tmp_path)
    assert cli.main(["view", str(tmp_path), "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "arm-nbv: error:" in err and "no finished mission" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]  # nothing written


def _fake_eval(root: Path, planners=("uncertainty", "random"), seeds=(0, 1)) -> Path:
    (root / "results").mkdir(parents=True)
    for p in planners:
        for seed in seeds:
            rid = f"car__ur5__{p}__s{seed}__b4__0123456789"
            rec = {"id": rid, "status": "ok",
                   "spec": {"object": "car", "robot": "ur5", "planner": p, "seed": seed, "budget": 4},
                   "result": {"n_views": [2, 4], "psnr": [[14.0, 16.0], [17.0 + seed, 19.0 + (p == "random")]],
                              "collected_camera_to_world": [_pose(0.4, 0, 0.4)] * 4}}
            (root / "results" / f"{rid}.json").write_text(json.dumps(rec))
    (root / "results" / "broken.json").write_text("{")
    return root


def test_eval_data_gives_one_mission_per_planner(tmp_path):
    data = open_folder(_fake_eval(tmp_path / "eval"))
    assert isinstance(data, EvalData)
    assert data.objects == ["car"] and data.seeds == [0, 1]
    chosen = data.select(seed=1)
    assert [m.planner for m in chosen] == data.planners and {m.seed for m in chosen} == {1}
    m = next(m for m in chosen if m.planner == "random")
    assert m.n_views == (2, 4) and np.allclose(m.psnr_mean, [15.0, 19.0]) and np.allclose(m.psnr_std, [1.0, 1.0])
    assert m.run_dir is None  # no runs/ kept
    with pytest.raises(NotViewableError, match="seeds: 0, 1"):
        data.select(seed=7)
    with pytest.raises(NotViewableError, match="objects: car"):
        data.select(object="duck")


# ------------------------------------------------------------------------ robot and scene
def test_link_meshes_move_with_pinocchio_frames():
    from arm_nbv.robot import Robot
    from arm_nbv.viewer.robot_visual import RobotVisual

    robot = Robot("ur5")
    visual = RobotVisual(robot.config)
    assert visual.links == UR5_LINKS
    assert visual.nq == robot.nq == 6
    assert {m.link for m in visual.meshes} == set(UR5_LINKS)
    assert all(len(m.faces) > 100 and m.faces.max() < len(m.vertices) for m in visual.meshes)
    rng = np.random.default_rng(0)
    for _ in range(3):
        q = robot.random_configuration(rng)
        poses = visual.link_poses(q)
        for link in UR5_LINKS:
            assert np.allclose(poses[link], robot.frame_pose(q, link), atol=1e-12)
    # the meshes, once placed, hang together: the wrist mesh sits within 0.2 m of the camera
    q = robot.home
    wrist = next(m for m in visual.meshes if m.link == "wrist_3_link")
    T = visual.link_poses(q)["wrist_3_link"]
    world = wrist.vertices @ T[:3, :3].T + T[:3, 3]
    assert np.linalg.norm(world.mean(axis=0) - robot.camera_pose(q)[:3, 3]) < 0.2
    with pytest.raises(ValueError, match="6 joint values"):
        visual.link_poses(np.zeros(7))


def test_scene_meshes_walls_face_inwards_and_checkerboards_tile_the_table():
    from arm_nbv.scene import load_scene
    from arm_nbv.viewer.scene_meshes import scene_meshes

    scene = load_scene("car")
    meshes = {m.name: m for m in scene_meshes(scene)}
    walls = meshes["walls"]
    inside = np.array([*scene.config.object_xy, 0.5])
    v = walls.vertices[walls.faces].astype(float)  # (F, 3, 3)
    normals = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    to_inside = inside - v.mean(axis=1)
    assert len(normals) == 8 and np.all(np.einsum("ij,ij->i", normals, to_inside) > 0)
    # table 0.8 m x 1.0 m in 0.1 m squares: 80 squares, half of them light, two triangles each
    assert len(meshes["checker/table_light"].faces) == 80 and len(meshes["checker/table_dark"].faces) == 80
    top = scene.table.object_to_world[11] + scene.table.size[2] / 2
    assert np.allclose(meshes["checker/table_light"].vertices[:, 2], top + 5e-4, atol=1e-6)
    parts = [m for name, m in meshes.items() if name.startswith("objects/car/")]
    assert len(parts) == len(scene.parts)
    lo = np.min([m.vertices.min(axis=0) for m in parts], axis=0)
    hi = np.max([m.vertices.max(axis=0) for m in parts], axis=0)
    assert np.linalg.norm((hi - lo) / 2) == pytest.approx(scene.object_radius, rel=0.05)
    assert lo[2] == pytest.approx(scene.support_z, abs=2e-3)  # standing on the table


# ----------------------------------------------------------------------------- imports
def test_run_does_not_import_viser_without_the_flag():
    code = ("import sys; from arm_nbv.cli import build_parser; import arm_nbv.mission; "
            "a = build_parser(['run']).parse_args(['run', '--viewer', '--viewer-port', '9']); "
            "assert a.viewer and a.viewer_port == 9; print('viser' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         cwd=Path(__file__).resolve().parents[1])
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def _interactive_sigint() -> None:
    """Ctrl-C as a terminal delivers it: a test run started in the background (``cmd &`` in a
    script) hands its children SIGINT ignored, and Python then keeps it ignored."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_port_in_use_is_a_clear_error(tmp_path, capsys):
    pytest.importorskip("viser")
    from arm_nbv.viewer.server import PortInUseError, start_server

    root = _fake_run(tmp_path / "run", [])
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(PortInUseError, match=f"port {port} on 127.0.0.1 is in use"):
            start_server("127.0.0.1", port)
        assert cli.main(["view", str(root), "--port", str(port)]) == 2
        # a mission with --viewer on that port stops before it writes anything
        assert cli.main(["run", "--out", str(tmp_path / "mission"), "--viewer", "--viewer-port", str(port),
                         "--no-progress"]) == 2
    assert not (tmp_path / "mission").exists()
    err = capsys.readouterr().err
    assert err.count("is in use; pass another --port") == 2


# ------------------------------------------------------------------ a real run, served
SMALL = SMALL_MISSION.replace("budget: 4", "budget: 3")  # the mission tests' small preset, one view fewer


@pytest.fixture(scope="module")
def small_run(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("viewer")
    (d / "small.yaml").write_text(SMALL)
    out = d / "run"
    assert cli.main(["run", "--robot", "ur5", "--object", "car", "--planner", str(d / "small.yaml"), "--seed", "1",
                     "--out", str(out), "--no-progress", "--no-gif", "--no-summary", "--threads", "1"]) == 0
    return out


def _snapshot(root: Path) -> dict:
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) for p in sorted(root.rglob("*"))}


def _expected_colors(raw: dict, vmax: float) -> np.ndarray:
    """From the steps.jsonl line alone: the reason's colour, viridis(utility / vmax) for
    reachable candidates scored by utility, blue for other reachable ones."""
    from matplotlib import colormaps

    out = []
    for c in raw["candidates"]:
        if c["reason"] != "REACHABLE":
            out.append(REASON_COLORS[c["reason"]])
        elif raw["score_name"] == "utility" and c.get("score") is not None:
            out.append(tuple(np.rint(np.array(colormaps["viridis"](min(c["score"] / vmax, 1.0))[:3]) * 255)))
        else:
            out.append(REACHABLE_UNSCORED)
    return np.array(out, np.uint8)


@pytest.mark.slow
def test_viewer_serves_the_scene_of_a_finished_run_and_stops_cleanly(small_run, tmp_path):
    pytest.importorskip("viser")
    import viser

    from arm_nbv.robot import Robot
    from arm_nbv.viewer.eval_viewer import EvalViewer
    from arm_nbv.viewer.mission_viewer import MissionViewer
    from arm_nbv.viewer.server import start_server

    raw = [json.loads(line) for line in (small_run / "steps.jsonl").read_text().splitlines()]
    assert len(raw) == 3
    before = _snapshot(small_run)
    port = _free_port()
    server = start_server("127.0.0.1", port)
    try:
        assert server.get_port() == port
        viewer = MissionViewer(server, RunData(small_run))
        # viser lists the scene's nodes by name only in this mapping (it has no public listing)
        nodes = dict(server.scene._handle_from_node_name)

        # a node for each robot link, moved to Pinocchio's pose of that link
        for link in UR5_LINKS:
            assert isinstance(nodes[f"/mission/robot/{link}"], viser.FrameHandle)
        robot = Robot("ur5")
        for k, s in enumerate(raw):
            for frac, q in ((0.0, s["q_start"]), (1.0, s["q_final"])):
                viewer.mission.show(k, frac)
                T = robot.frame_pose(np.array(q), "wrist_3_link")
                frame = nodes["/mission/robot/wrist_3_link"]
                assert np.allclose(frame.position, T[:3, 3], atol=1e-5)

        # one frustum per view, where the camera was, textured with the captured image
        frustums = sorted(n for n in nodes if n.startswith("/mission/views/"))
        assert frustums == [f"/mission/views/{k:03d}" for k in range(3)]
        for k, name in enumerate(frustums):
            f = nodes[name]
            assert isinstance(f, viser.CameraFrustumHandle)
            assert np.allclose(f.position, np.array(raw[k]["camera_to_world"])[:3, 3], atol=1e-6)
            assert f.image.shape == (200, 200, 3)
            assert np.array_equal(f.image, viewer.run.image(k))

        # candidates with the colours steps.jsonl gives them
        vmax = max(c["score"] for s in raw if s["score_name"] == "utility" for c in s["candidates"]
                   if c["reason"] == "REACHABLE" and c.get("score") is not None)
        scored = 0
        for k, s in enumerate(raw):
            pc = nodes[f"/mission/candidates/{k:03d}"]
            assert isinstance(pc, viser.PointCloudHandle)
            assert len(pc.points) == len(s["candidates"]) >= 8
            assert np.array_equal(pc.colors, _expected_colors(s, vmax))
            scored += s["score_name"] == "utility"
        assert scored == 1  # the one planned step; its colours spread over the colormap
        pc = nodes["/mission/candidates/002"]
        assert len({tuple(c) for c in pc.colors}) >= 4
        # on each step's own scale the step's best candidate is the colormap's top
        viewer.mission.set_utility_scale("step")
        best = max(c["score"] for c in raw[2]["candidates"] if c["reason"] == "REACHABLE" and c.get("score") is not None)
        assert np.array_equal(pc.colors, _expected_colors(raw[2], best))
        viewer.mission.set_utility_scale("run")
        assert np.array_equal(pc.colors, _expected_colors(raw[2], vmax))

        # the timeline shows one step's candidates and the views so far
        viewer.mission.show(1, 0.5)
        assert [nodes[f"/mission/candidates/{k:03d}"].visible for k in range(3)] == [False, True, False]
        assert [nodes[n].visible for n in frustums] == [True, True, False]

        # a browser gets the client
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read().lower()

        # side by side: an evaluation output whose missions' run directories were kept
        ev = _fake_eval(tmp_path / "eval", planners=("uncertainty", "random"), seeds=(1,))
        for rid in [p.stem for p in (ev / "results").glob("*.json") if p.stem != "broken"]:
            shutil.copytree(small_run, ev / "runs" / rid)
        eval_viewer = EvalViewer(server, EvalData(ev))
        nodes = dict(server.scene._handle_from_node_name)
        for planner in ("uncertainty", "random"):
            assert sum(n.startswith(f"/{planner}/views/") for n in nodes) == 3
            assert isinstance(nodes[f"/{planner}/robot/wrist_3_link"], viser.FrameHandle)
        offsets = [np.asarray(nodes[f"/{p}"].position) for p in ("uncertainty", "random")]
        assert abs(offsets[0][1] - offsets[1][1]) == pytest.approx(1.5)  # the 1 m tables side by side, 0.5 m apart
        assert "/random/scene/walls" not in nodes and "/random/scene/furniture/table" in nodes  # no rooms overlap
        assert eval_viewer.plot.image.shape[2] == 3
        viewer.close()
        eval_viewer.close()
    finally:
        server.stop()
    assert not [t for t in threading.enumerate() if t.name == "arm-nbv-viewer-play"]
    with socket.socket() as s:  # the port is free again: nothing listens there (a closed connection may linger)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))
    assert _snapshot(small_run) == before  # the viewer wrote nothing into the run


@pytest.mark.slow
def test_viewer_follows_a_run_as_its_steps_finish(small_run, tmp_path):
    pytest.importorskip("viser")
    from arm_nbv.viewer.mission_viewer import MissionViewer
    from arm_nbv.viewer.server import start_server

    live = tmp_path / "live"
    shutil.copytree(small_run, live)
    lines = (live / "steps.jsonl").read_text().splitlines(keepends=True)
    (live / "steps.jsonl").write_text(lines[0])
    server = start_server("127.0.0.1", 0)
    try:
        viewer = MissionViewer(server, RunData(live), follow=True)
        assert len(viewer.mission.frustums) == 1
        assert viewer.refresh() == 0
        with open(live / "steps.jsonl", "a") as f:
            f.write(lines[1] + lines[2][:30])  # one more step, and half a line
        assert viewer.refresh() == 1 and len(viewer.mission.frustums) == 2
        with open(live / "steps.jsonl", "a") as f:
            f.write(lines[2][30:])
        assert viewer.refresh() == 1 and len(viewer.mission.frustums) == 3
        assert viewer.timeline.step.max == 2 and viewer.timeline.step.value == 2  # followed to the newest step
        viewer.close()
    finally:
        server.stop()


@pytest.mark.slow
def test_view_command_prints_the_url_and_stops_on_ctrl_c(small_run):
    pytest.importorskip("viser")
    import signal
    import time

    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "arm_nbv.cli", "view", str(small_run), "--port", str(port)],
                            cwd=Path(__file__).resolve().parents[1], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_interactive_sigint)
    try:
        line = proc.stderr.readline()  # the first line arm-nbv prints is the URL
        assert f"at http://localhost:{port}" in line, line
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as r:
            assert r.status == 200
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=120) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    with socket.socket() as s:  # nothing listens there any more (a closed connection may linger)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs Debian's chromium (apt-get install chromium)")
def test_screenshot_script_photographs_the_viewer_in_headless_chromium(small_run, tmp_path):
    pytest.importorskip("viser")
    from PIL import Image

    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "viewer.png"
    proc = subprocess.run([sys.executable, str(root / "experiments" / "viewer_screenshot.py"), str(small_run),
                           "--out", str(out), "--size", "800", "500", "--wait", "30"],
                          cwd=root, capture_output=True, text=True, timeout=400,
                          env={**os.environ, "PYTHONPATH": str(root)})
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["png"] == str(out) and out.stat().st_size == report["bytes"]
    im = np.asarray(Image.open(out).convert("RGB"))
    assert im.shape == (500, 800, 3)
    assert im.std() > 20  # a drawn page, not a blank one


@pytest.mark.slow
def test_run_with_viewer_serves_the_mission_as_it_runs_and_stays_up(tmp_path):
    pytest.importorskip("viser")
    import signal

    (tmp_path / "small.yaml").write_text(SMALL)
    port, out = _free_port(), tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "arm_nbv.cli", "run", "--robot", "ur5", "--object", "car",
                             "--planner", str(tmp_path / "small.yaml"), "--out", str(out), "--no-progress", "--no-gif",
                             "--no-summary", "--threads", "1", "--viewer", "--viewer-port", str(port)],
                            cwd=Path(__file__).resolve().parents[1], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=_interactive_sigint)
    try:
        err = []
        for line in proc.stderr:  # the URL first, then (after the mission) that the viewer stays up
            err.append(line)
            if "the viewer stays up" in line:
                break
        text = "".join(err)
        assert f"at http://localhost:{port}" in text and "the viewer stays up" in text, text
        assert len((out / "steps.jsonl").read_text().splitlines()) == 3
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as r:
            assert r.status == 200
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=120) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
