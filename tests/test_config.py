"""Strict YAML loading: unknown keys, wrong types and unknown names are errors naming file and key."""

from dataclasses import dataclass, field
from typing import Literal

import pytest
import yaml

from arm_nbv import config as config_io
from arm_nbv.errors import ArmNbvError, ConfigError, UnknownNameError
from arm_nbv.geometry import Pose
from arm_nbv.presets import KINDS, known_presets, load_preset, preset_dir, preset_names, preset_path, resolve_preset
from arm_nbv.robot import known_robots, load_robot_config


@dataclass(frozen=True)
class Inner:
    speed: float = 1.0
    """[m/s]"""


@dataclass(frozen=True)
class Outer:
    name: str
    count: int = 3
    mode: Literal["fast", "slow"] = "fast"
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    values: tuple[float, ...] = ()
    inner: Inner = Inner()
    optional: float | None = None
    table: dict[str, float] = field(default_factory=dict)


def test_from_dict_fills_and_converts():
    cfg = config_io.from_dict(Outer, {"name": "a", "count": 5, "xyz": [1, 2, 3], "values": [1, 2.5],
                                      "inner": {"speed": 2}, "optional": 4, "table": {"j": 1}})
    assert cfg == Outer("a", 5, "fast", (1.0, 2.0, 3.0), (1.0, 2.5), Inner(2.0), 4.0, {"j": 1.0})
    assert isinstance(cfg.xyz[0], float) and isinstance(cfg.inner.speed, float)
    assert config_io.to_dict(cfg)["inner"] == {"speed": 2.0}


@pytest.mark.parametrize("data,key,words", [
    ({"name": "a", "cuont": 1}, "cuont", "unknown key"),
    ({"count": 1}, "name", "required"),
    ({"name": "a", "count": 1.5}, "count", "integer"),
    ({"name": "a", "count": True}, "count", "integer"),
    ({"name": 3}, "name", "string"),
    ({"name": "a", "mode": "medium"}, "mode", "one of"),
    ({"name": "a", "xyz": [1, 2]}, "xyz", "3 values"),
    ({"name": "a", "values": [1, "x"]}, "values[1]", "number"),
    ({"name": "a", "inner": {"sped": 1}}, "inner.sped", "unknown key"),
    ({"name": "a", "inner": 5}, "inner", "mapping"),
    ({"name": "a", "optional": "x"}, "optional", "expected"),
])
def test_from_dict_rejects_with_file_and_key(data, key, words):
    with pytest.raises(ConfigError) as info:
        config_io.from_dict(Outer, data, source="my.yaml")
    err = info.value
    assert err.source == "my.yaml" and err.key == key
    assert words in str(err) and "my.yaml" in str(err) and key in str(err)
    assert isinstance(err, ArmNbvError)


def test_unknown_key_lists_the_known_ones():
    with pytest.raises(ConfigError, match="known keys of Outer: count, inner, mode"):
        config_io.from_dict(Outer, {"name": "a", "colour": 1})


def test_load_reads_a_file_and_names_it(tmp_path):
    path = tmp_path / "outer.yaml"
    path.write_text("name: b\ncount: 2\n")
    assert config_io.load(Outer, path, count=7) == Outer("b", 7)
    path.write_text("name: b\ncount: two\n")
    with pytest.raises(ConfigError, match="outer.yaml, key 'count'"):
        config_io.load(Outer, path)
    path.write_text("- a list\n")
    with pytest.raises(ConfigError, match="mapping"):
        config_io.load(Outer, path)
    path.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        config_io.load(Outer, path)
    with pytest.raises(ConfigError, match="cannot read"):
        config_io.load(Outer, tmp_path / "missing.yaml")


def test_every_robot_preset_loads_strictly():
    names = known_robots()
    assert {"ur5", "ur10", "panda"} <= set(names)
    for name in names:
        cfg = load_robot_config(name)
        assert cfg.name == name and cfg.source.endswith(f"{name}.yaml")
        assert len(cfg.acceleration_limits) == len(cfg.jerk_limits) == len(cfg.home)
        assert cfg.camera_box_size is not None and all(s > 0 for s in cfg.camera_box_size)
        assert isinstance(cfg.tool_to_camera, Pose)


def _robot_yaml(tmp_path, **changes):
    data = yaml.safe_load((preset_dir("robots") / "ur5.yaml").read_text())
    for k, v in changes.items():
        if v is None:
            data.pop(k)
        else:
            data[k] = v
    path = tmp_path / "myrobot.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("changes,key", [
    ({"tool_frmae": "tool0"}, "tool_frmae"),
    ({"home": "up"}, "home"),
    ({"tool_to_camera": {"xyz": [0, 0, 0.1], "rpy": [0, 0, 0]}}, "tool_to_camera.rpy"),
    ({"loader": "ur55"}, "loader"),
    ({"jerk_limits": None}, "jerk_limits"),
    ({"camera_box_size": [0.04, 0.04]}, "camera_box_size"),
])
def test_a_broken_robot_yaml_names_the_file_and_the_key(tmp_path, changes, key):
    path = _robot_yaml(tmp_path, **changes)
    with pytest.raises(ConfigError) as info:
        load_robot_config(path)
    assert info.value.key == key and str(path) in str(info.value)


def test_robot_values_checked_against_the_model_name_file_and_key(tmp_path):
    from arm_nbv.robot import Robot

    for changes, key in [({"home": [0.0] * 5}, "home"), ({"acceleration_limits": [5.0] * 5 + [-1.0]}, "acceleration_limits"),
                         ({"tool_frame": "no_such_frame"}, "tool_frame"), ({"home": [0, 0.5, 0, 0, 0, 0]}, "home"),
                         ({"camera_box_size": [0.04, 0.0, 0.03]}, "camera_box_size")]:
        with pytest.raises(ConfigError) as info:
            Robot(load_robot_config(_robot_yaml(tmp_path, **changes)))
        assert info.value.key == key, changes
        assert "myrobot.yaml" in str(info.value)


def test_unknown_preset_names_list_the_known_ones():
    with pytest.raises(UnknownNameError) as info:
        load_robot_config("ur55")
    assert "ur5" in info.value.known and "unknown robot 'ur55'" in str(info.value)
    with pytest.raises(UnknownNameError):
        preset_path("robots", "nothing", "robot")
    assert "ur5" in preset_names("robots")
    with pytest.raises(ValueError, match="preset folder"):
        preset_dir("models")


def test_a_model_with_continuous_joints_is_refused_by_name(tmp_path):
    from arm_nbv.robot import Robot

    path = tmp_path / "kinova.yaml"
    path.write_text(yaml.safe_dump({
        "loader": "kinova", "tool_frame": "j2s6s200_end_effector",
        "tool_to_camera": {"xyz": [0, 0, 0], "rpy_deg": [0, 0, 0]},
        "acceleration_limits": [1.0] * 6, "jerk_limits": [10.0] * 6, "home": [0.0] * 6}))
    with pytest.raises(ConfigError, match="continuous") as info:
        Robot(load_robot_config(path))
    assert info.value.key == "loader" and "kinova.yaml" in str(info.value)


def test_one_loader_resolves_every_kind_of_preset(tmp_path):
    from arm_nbv.motion import MotionSettings
    from arm_nbv.planners import PlannerConfig
    from arm_nbv.scene import CameraConfig

    assert set(KINDS) == {"planner", "motion settings", "robot", "object", "camera", "execution"}
    assert resolve_preset("camera") == preset_dir("sim") / "camera.yaml"
    assert resolve_preset("object", "mug") == preset_dir("sim") / "objects" / "mug.yaml"
    assert "motion" not in known_presets("planner") and "uncertainty" in known_presets("planner")
    assert known_presets("camera") == ["camera"] and known_presets("object")[-1] == "random:000–random:999"
    with pytest.raises(UnknownNameError, match="'motion' holds the motion-planning settings"):
        resolve_preset("planner", "motion")
    with pytest.raises(UnknownNameError, match="unknown camera 'world'; known cameras: camera"):
        resolve_preset("camera", "world")  # a file of the folder, but not a camera
    with pytest.raises(UnknownNameError, match="unknown object 'random'"):
        resolve_preset("object", "random")  # the template
    with pytest.raises(ValueError, match="preset kind"):
        resolve_preset("sofa", "x")
    cfg = load_preset(PlannerConfig, "planner", "uncertainty", {"budget": 3}, name_key="name")
    assert (cfg.name, cfg.budget, cfg.source) == ("uncertainty", 3, str(preset_dir("planners") / "uncertainty.yaml"))
    assert load_preset(MotionSettings, "motion settings").source.endswith("motion.yaml")
    path = tmp_path / "cam.yaml"
    path.write_text("fov_deg: 40.0\nfovy: 3\n")
    with pytest.raises(ConfigError) as info:
        load_preset(CameraConfig, "camera", path)
    assert info.value.key == "fovy" and str(path) in str(info.value)
