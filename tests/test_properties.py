"""Property-based tests: whatever a user or a damaged file hands in, arm-nbv answers with a
typed :class:`~arm_nbv.errors.ArmNbvError` or a valid result, never another exception.

Covered: the strict YAML loaders (random keys, types, nesting), the scorer's arguments
(shapes, dtypes, NaN, pose conventions), trajectory files cut short or garbled, and
``steps.jsonl`` with torn, duplicated or garbled lines. Example counts come from the
hypothesis profile of ``tests/conftest.py`` (``ci`` by default).
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from arm_nbv import config as config_io
from arm_nbv.errors import ArmNbvError, AssetError, ConfigError, InputError, RunDirectoryError

# --------------------------------------------------------------- YAML loaders
scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.integers(), st.floats(allow_nan=True),
                    st.text(max_size=8))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.text(max_size=6), inner, max_size=4)),
                      max_leaves=12)


def _config_classes():
    from arm_nbv.mission import MissionConfig
    from arm_nbv.motion import MotionSettings
    from arm_nbv.planners import PlannerConfig
    from arm_nbv.robot import RobotConfig
    from arm_nbv.scene import CameraConfig, SceneConfig
    from arm_nbv.sim.world import ExecutionSettings

    return [PlannerConfig, MotionSettings, ExecutionSettings, CameraConfig, SceneConfig, RobotConfig, MissionConfig]


CLASSES = _config_classes()


def _field_names(cls) -> list[str]:
    import dataclasses

    return [f.name for f in dataclasses.fields(cls)]


@st.composite
def documents(draw, cls):
    """A mapping that mixes the class's own keys (with random values) and random keys."""
    names = _field_names(cls)
    keys = draw(st.lists(st.sampled_from(names), max_size=len(names), unique=True))
    doc = {k: draw(values) for k in keys}
    if draw(st.booleans()):
        doc.update(draw(st.dictionaries(st.text(max_size=6), values, max_size=2)))
    return doc


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
@given(data=st.data())
def test_strict_loading_of_any_mapping_is_a_config_or_a_config_error(cls, data):
    doc = data.draw(documents(cls))
    try:
        out = config_io.from_dict(cls, doc, source="random.yaml")
    except ConfigError as exc:
        assert exc.source == "random.yaml"
        return
    assert isinstance(out, cls)


@pytest.mark.parametrize("cls", [CLASSES[0], CLASSES[2]], ids=lambda c: c.__name__)
@given(data=st.data())
def test_a_preset_with_one_value_replaced_loads_or_names_the_key(cls, data, tmp_path_factory):
    """The shipped preset with one key given a random value (nested where the value nests):
    either it loads, or the error names that key."""
    import yaml

    from arm_nbv.presets import preset_dir

    path = preset_dir("planners") / "uncertainty.yaml" if cls is CLASSES[0] else preset_dir("sim") / "world.yaml"
    doc = yaml.safe_load(path.read_text())
    key = data.draw(st.sampled_from(sorted(doc)))
    doc[key] = data.draw(values)
    out = tmp_path_factory.mktemp("yaml") / "preset.yaml"
    out.write_text(yaml.safe_dump(doc))
    try:
        loaded = config_io.load(cls, out)
    except ConfigError as exc:
        assert exc.key is None or exc.key.split(".")[0].split("[")[0] == key, (exc.key, key)
        return
    assert isinstance(loaded, cls)


@given(text=st.one_of(st.text(max_size=60), st.binary(max_size=60).map(lambda b: b.decode("latin-1"))))
def test_any_text_as_a_yaml_file_is_a_mapping_or_a_config_error(text, tmp_path_factory):
    path = tmp_path_factory.mktemp("yaml") / "any.yaml"
    path.write_text(text, encoding="utf-8")
    try:
        data = config_io.load_yaml(path)
    except ConfigError:
        return
    assert isinstance(data, dict)


# ----------------------------------------------------------------- the scorer
@pytest.fixture(scope="module")
def scorer_setup():
    from arm_nbv import ReachableViewScorer
    from arm_nbv.camera import Intrinsics
    from arm_nbv.nn import Renderer, load_model
    from arm_nbv.scene import load_scene
    from arm_nbv.views import sample_global, sample_local

    scene = load_scene("car")
    hemi = scene.hemisphere
    scorer = ReachableViewScorer("ur5", obstacles=scene.obstacles, scene_center=hemi.center, scene_radius=hemi.radius,
                                 resolution=(6, 6), rays_per_view=9, prescreen_rays=None, max_references=2,
                                 renderer=Renderer(load_model(os.environ.get("ARM_NBV_TEST_MODEL"))))
    rng = np.random.default_rng(0)
    poses = sample_global(hemi, 2, rng)
    return dict(scorer=scorer, intr=Intrinsics.from_fov(8, 8, 50.0), poses=poses,
                images=rng.random((2, 8, 8, 3)).astype(np.float32), candidates=sample_local(hemi, poses[-1], 2, rng))


_MM = np.ones((4, 4))
_MM[:3, 3] = 1000.0  # translations in millimetres

CONVENTIONS = {
    "opencv": lambda T: T,
    "opengl": lambda T: T @ np.diag([1.0, -1, -1, 1]),
    "world_to_camera": lambda T: np.linalg.inv(T),
    "millimetres": lambda T: np.concatenate([T[..., :3, :], T[..., 3:, :]], -2) * _MM,
    "transposed": lambda T: np.swapaxes(T, -1, -2),
    "scaled": lambda T: T @ np.diag([2.0, 2, 2, 1]),
}


@st.composite
def image_batches(draw, base: np.ndarray):
    kind = draw(st.sampled_from(["valid", "uint8", "dtype", "shape", "nan", "range"]))
    if kind == "valid":
        return base
    if kind == "uint8":
        return np.rint(base * 255).astype(np.uint8)
    if kind == "dtype":
        dtype = draw(st.sampled_from([np.uint16, np.int64, np.int8, np.float16, np.float64, np.bool_, np.complex64]))
        return (base * 255).astype(dtype)
    if kind == "shape":
        return draw(hnp.arrays(np.float32, hnp.array_shapes(min_dims=0, max_dims=5, max_side=4),
                               elements=st.floats(0, 1, width=32)))
    if kind == "nan":
        out = base.copy()
        out.flat[draw(st.integers(0, out.size - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
        return out
    return base * draw(st.floats(-300, 300, allow_nan=False))


@given(data=st.data())
@settings(max_examples=40)
def test_any_score_input_is_a_result_or_an_input_error(scorer_setup, data):
    from arm_nbv.scorer import ScoreResult

    s = scorer_setup
    images = data.draw(image_batches(s["images"]), label="images")
    convention = data.draw(st.sampled_from(sorted(CONVENTIONS)), label="convention")
    which = data.draw(st.sampled_from(["references", "candidates"]), label="which")
    poses, candidates = s["poses"], s["candidates"]
    if which == "references":
        poses = CONVENTIONS[convention](poses)
    else:
        candidates = CONVENTIONS[convention](candidates)
    if data.draw(st.booleans(), label="nan pose"):
        candidates = candidates.copy()
        candidates[0, data.draw(st.integers(0, 3)), data.draw(st.integers(0, 3))] = np.nan
    q_now = data.draw(st.one_of(st.just(s["scorer"].robot.home),
                                hnp.arrays(np.float64, st.integers(0, 8), elements=st.floats(allow_nan=True))),
                      label="q_now")
    intr = data.draw(st.one_of(st.just(s["intr"]), st.just(s["intr"].K),
                               hnp.arrays(np.float64, st.sampled_from([(3, 3), (2, 2), (9,)]),
                                          elements=st.floats(-100, 100))), label="intrinsics")
    try:
        result = s["scorer"].score(images, poses, candidates, q_now, intr)
    except InputError as exc:
        assert isinstance(exc, ArmNbvError) and exc.argument in (
            "images", "camera_to_world_poses", "candidate_poses", "q_now", "intrinsics")
        return
    assert isinstance(result, ScoreResult) and len(result.views) == len(candidates)
    assert convention == "opencv"  # every other convention is refused
    for v in result.views:
        assert (v.reachable and 0.0 <= v.utility <= 0.25) or (not v.reachable and np.isnan(v.utility))


@given(name=st.sampled_from(sorted(set(CONVENTIONS) - {"opencv"})))
def test_every_other_pose_convention_is_refused_with_a_hint(scorer_setup, name):
    s = scorer_setup
    with pytest.raises(InputError) as err:
        s["scorer"].score(s["images"], s["poses"], CONVENTIONS[name](s["candidates"]), s["scorer"].robot.home,
                          s["intr"])
    assert err.value.argument == "candidate_poses"
    hint = {"opengl": "OpenGL axes", "world_to_camera": "world_to_camera", "millimetres": "millimetres",
            "transposed": "transposed", "scaled": "scaled by"}[name]
    assert hint in str(err.value), str(err.value)


# ------------------------------------------------------------ trajectory files
@pytest.fixture(scope="module")
def trajectory_bytes(tmp_path_factory) -> bytes:
    from arm_nbv import motion
    from arm_nbv.robot import Robot

    robot = Robot("ur5")
    traj = motion.time_parametrize(np.stack([robot.home, robot.home + 0.2]), robot, motion.load_motion_settings(), ())
    return traj.save(tmp_path_factory.mktemp("traj") / "t.npz").read_bytes()


@st.composite
def damaged(draw, raw: bytes) -> bytes:
    kind = draw(st.sampled_from(["truncate", "flip", "splice", "noise"]))
    if kind == "truncate":
        return raw[: draw(st.integers(0, len(raw) - 1))]
    if kind == "flip":
        b = bytearray(raw)
        for _ in range(draw(st.integers(1, 4))):
            b[draw(st.integers(0, len(b) - 1))] ^= draw(st.integers(1, 255))
        return bytes(b)
    if kind == "splice":
        i = draw(st.integers(0, len(raw)))
        return raw[:i] + draw(st.binary(min_size=1, max_size=64)) + raw[i:]
    return draw(st.binary(max_size=256))


@given(data=st.data())
def test_a_damaged_trajectory_file_reads_as_an_asset_error(trajectory_bytes, data, tmp_path_factory):
    from arm_nbv.motion import Trajectory

    path = tmp_path_factory.mktemp("traj") / "d.npz"
    path.write_bytes(data.draw(damaged(trajectory_bytes)))
    try:
        traj = Trajectory.load(path)
    except AssetError as exc:
        assert exc.path == str(path)
        return
    assert isinstance(traj, Trajectory) and traj.nq == 6


# ------------------------------------------------------------------ steps.jsonl
def _record(k: int) -> dict:
    import step_records

    return config_io.to_dict(step_records.step(k))


@st.composite
def step_files(draw) -> tuple[bytes, int]:
    """``steps.jsonl`` bytes of ``n`` good records, then damage: a torn tail, a duplicated,
    dropped or garbled line, or random bytes anywhere."""
    n = draw(st.integers(0, 5))
    lines = [json.dumps(_record(k)).encode() + b"\n" for k in range(n)]
    kind = draw(st.sampled_from(["clean", "torn", "duplicate", "drop", "garble", "insert"]))
    if kind == "torn" and lines:
        last = lines.pop()
        lines.append(last[: draw(st.integers(0, len(last) - 1))])
    elif kind == "duplicate" and lines:
        i = draw(st.integers(0, len(lines) - 1))
        lines.insert(i + 1, lines[i])
    elif kind == "drop" and lines:
        lines.pop(draw(st.integers(0, len(lines) - 1)))
    elif kind == "garble" and lines:
        i = draw(st.integers(0, len(lines) - 1))
        b = bytearray(lines[i])
        b[draw(st.integers(0, len(b) - 2))] = draw(st.integers(0, 255))
        lines[i] = bytes(b)
    elif kind == "insert":
        lines.insert(draw(st.integers(0, len(lines))), draw(st.binary(max_size=40)))
    return b"".join(lines), n


@given(data=step_files())
def test_any_steps_file_reads_as_a_prefix_of_the_steps_or_a_run_directory_error(data, tmp_path_factory):
    from arm_nbv.recorder import RunRecorder

    raw, n = data
    d = tmp_path_factory.mktemp("run")
    (d / "steps.jsonl").write_bytes(raw)
    try:
        steps = RunRecorder(d, create=False).read_steps(repair=True)
    except RunDirectoryError:
        assert (d / "steps.jsonl").read_bytes() == raw  # an error cuts nothing off
        return
    assert [s.step for s in steps] == list(range(len(steps)))
    assert len(steps) <= raw.count(b"\n")
    repaired = (d / "steps.jsonl").read_bytes()
    assert raw.startswith(repaired) and (not repaired or repaired.endswith(b"\n"))
    assert len(repaired.splitlines()) == len(steps)
