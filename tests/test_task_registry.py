"""Tasks (and experts) registered at run time: checks, errors, and the simulator for real."""

import dataclasses

import h5py
import pytest
import torch
from torchrl.envs.utils import check_env_specs

import gap_rl.envs
from gap_rl.envs import (
    SHIPPED_TASKS,
    TASKS,
    TaskSpec,
    TaskSpecError,
    UnknownTaskError,
    make_env,
    make_expert,
    register_expert,
    register_task,
    unregister_task,
)
from gap_rl.envs import tasks as tasks_module


@pytest.fixture
def registry():
    """Leaves TASKS and the registered experts exactly as they were."""
    from gap_rl.envs import registry as reg

    tasks, experts = dict(tasks_module._REGISTRY), dict(reg._EXPERTS)
    yield
    tasks_module._REGISTRY.clear()
    tasks_module._REGISTRY.update(tasks)
    reg._EXPERTS.clear()
    reg._EXPERTS.update(experts)


def variant(name="lift_variant", **changes):
    return dataclasses.replace(SHIPPED_TASKS["lift"], name=name, **changes)


def as_dict(spec):
    return {f.name: getattr(spec, f.name) for f in dataclasses.fields(TaskSpec)}


# --------------------------------------------------------------------------- fast

def test_registered_task_appears_in_every_view_of_tasks(registry):
    stored = register_task(variant())
    assert "lift_variant" in TASKS and TASKS["lift_variant"] is stored
    assert gap_rl.envs.TASKS["lift_variant"] is stored and tasks_module.TASKS["lift_variant"] is stored
    assert "lift_variant" not in SHIPPED_TASKS
    with pytest.raises(TypeError):
        TASKS["x"] = stored  # still a read-only view
    unregister_task("lift_variant")
    assert "lift_variant" not in TASKS


def test_grid_validation_accepts_a_registered_task(registry):
    from gap_rl.experiment import validate_run

    cfg = {"task": "lift_variant", "method": "gap", "num_demos": 2, "data": {"total_demos": 5},
           "backbone": "resnet18", "weights": None,
           "proxy": {"task": "lift_variant", "terms": ["center"], "entities": ["cube"]},
           "adapter": {"num_keypoints": 4}}
    with pytest.raises(ValueError, match="lift_variant"):
        validate_run(cfg)
    register_task(variant())
    validate_run(cfg)


def test_duplicate_name_is_refused_unless_overwrite(registry):
    with pytest.raises(ValueError, match=r"'lift' exists \(a shipped task\).*overwrite=True"):
        register_task(variant("lift"))
    register_task(variant())
    with pytest.raises(ValueError, match=r"'lift_variant' exists \(already registered\)"):
        register_task(variant(max_episode_steps=50))
    assert TASKS["lift_variant"].max_episode_steps == 400
    register_task(variant(max_episode_steps=50), overwrite=True)
    assert TASKS["lift_variant"].max_episode_steps == 50

    register_task(variant("lift", max_episode_steps=10), overwrite=True)  # a shipped one, replaced
    assert TASKS["lift"].max_episode_steps == 10
    unregister_task("lift")  # ... and given back
    assert TASKS["lift"] is SHIPPED_TASKS["lift"]
    with pytest.raises(KeyError, match="no task 'nope'"):
        unregister_task("nope")


@pytest.mark.parametrize(
    "change,field,message",
    [
        ({"cameras": {}}, "cameras", "must map our camera names"),
        ({"cameras": {"agentview": "agentview"}}, "cameras", r"missing \['wrist'\]"),
        ({"entities": ()}, "entities", "non-empty list"),
        ({"entities": ("cube",), "entity_sources": {}}, "entities", "must start with 'robot'"),
        ({"entities": "robot"}, "entities", "non-empty list"),
        ({"simulator": "pybullet"}, "simulator", r"unknown simulator 'pybullet'; known: \['robosuite', 'maniskill'\]"),
        ({"sim_id": ""}, "sim_id", "non-empty string"),
        ({"entities": ("robot", "cube", "plate")}, "entity_sources", r"missing \['plate'\]"),
        ({"entity_sources": {"cube": ("cube",), "bowl": ("Bowl",)}}, "entity_sources", r"not entities \['bowl'\]"),
        ({"entity_sources": {"cube": ()}}, "entity_sources['cube']", "non-empty list"),
        ({"max_episode_steps": 0}, "max_episode_steps", "positive int"),
        ({"action_dim": 7.0}, "action_dim", "positive int"),
        ({"table_color": (1, 1, 1)}, "table_color", "RGBA"),
        ({"name": "has space"}, "name", "letters, digits"),
        ({"sim_kwargs": ["robots"]}, "sim_kwargs", "mapping"),
        ({"proprio": "joints"}, "proprio", r"unknown proprio layout 'joints'; known: \['ee', 'ee_joints'\]"),
        ({"camera_fov": {"agentview": 0.8}}, "camera_fov", "only ManiSkill cameras"),
    ],
)
def test_malformed_spec_is_refused_naming_the_field(registry, change, field, message):
    with pytest.raises(TaskSpecError, match=message) as ei:
        register_task(variant(**change))
    assert ei.value.field == field and f"field {field!r}" in str(ei.value)
    assert set(TASKS) == set(SHIPPED_TASKS)


@pytest.mark.parametrize(
    "fov,field,message",
    [
        ({"top": 0.8}, "camera_fov['top']", r"not one of the task's cameras \['agentview', 'wrist'\]"),
        ({"agentview": 4.0}, "camera_fov['agentview']", r"radians in \(0, pi\), got 4.0"),
        ({"agentview": "wide"}, "camera_fov['agentview']", "radians"),
        ([0.8], "camera_fov", "must map camera names"),
    ],
)
def test_malformed_camera_fov_is_refused_naming_the_camera(registry, fov, field, message):
    spec = dataclasses.replace(SHIPPED_TASKS["stack_cube_ee"], name="zoomed", camera_fov=fov)
    with pytest.raises(TaskSpecError, match=message) as ei:
        register_task(spec)
    assert ei.value.field == field
    stored = register_task(dataclasses.replace(spec, camera_fov={"agentview": 1}))
    assert stored.camera_fov == {"agentview": 1.0} and isinstance(stored.camera_fov["agentview"], float)


def test_spec_as_a_mapping(registry):
    fields = as_dict(variant("lift_from_dict"))
    fields.update(entities=["robot", "cube"], entity_sources={"cube": "cube"},
                  cameras={"wrist": "robot0_eye_in_hand", "agentview": "agentview"}, sim_kwargs={"robots": "IIWA"})
    stored = register_task(fields)
    assert stored.entities == ("robot", "cube") and stored.entity_sources["cube"] == ("cube",)
    assert list(stored.cameras) == ["agentview", "wrist"]  # agent view first
    fields["sim_kwargs"]["robots"] = "Sawyer"  # the stored spec is a frozen copy
    assert stored.sim_kwargs["robots"] == "IIWA"
    with pytest.raises(TypeError):
        stored.sim_kwargs["robots"] = "Sawyer"

    missing = {k: v for k, v in fields.items() if k != "cameras"}
    with pytest.raises(TaskSpecError, match=r"field 'cameras': missing required field\(s\) \['cameras'\]"):
        register_task({**missing, "name": "no_cams"})
    with pytest.raises(TaskSpecError, match=r"unknown field\(s\) \['robot'\]"):
        register_task({**fields, "name": "typo", "robot": "IIWA"})


def test_registered_expert_is_used_by_make_expert_and_collect(registry, tmp_path):
    from gap_rl.collect import collect
    from test_collect import FakeEnv, fake_rollout

    made = []

    def expert(env):
        made.append(env)
        return "my expert"

    register_task(variant("lift_scripted"), expert=expert)
    assert make_expert("lift_scripted", "the env") == "my expert" and made == ["the env"]

    seen = []

    def runner(env, exp, seed):
        seen.append(exp)
        return fake_rollout(env, exp, 0)[0], True

    report = collect("lift_scripted", 2, tmp_path / "d.hdf5", image_size=16, progress=False,
                     env_factory=lambda task, **kw: FakeEnv(kw["image_size"], kw["masks"]), episode_runner=runner)
    assert report.complete and seen == ["my expert", "my expert"]
    with h5py.File(tmp_path / "d.hdf5", "r") as f:
        assert '"task": "lift_scripted"' in f["data"].attrs["env_args"]

    register_task(variant("lift_scripted"), overwrite=True)  # the old expert goes with the old spec
    register_expert("lift", expert)
    with pytest.raises(ValueError, match="has a registered expert already"):
        register_expert("lift", expert)
    register_expert("lift", lambda env: "better", overwrite=True)
    assert make_expert("lift", None) == "better"
    with pytest.raises(UnknownTaskError, match="register_expert .*: unknown task 'nope'; known tasks"):
        register_expert("nope", expert)
    with pytest.raises(TypeError, match="callable"):
        register_task(variant("lift_bad_expert"), expert="LiftExpert")


def test_a_task_without_any_expert_says_how_to_give_one(registry):
    register_task(variant("stack", sim_id="Stack", entities=("robot", "cubeA", "cubeB"),
                          entity_sources={"cubeA": ("cubeA",), "cubeB": ("cubeB",)}))
    with pytest.raises(ValueError, match=r"no scripted expert for robosuite 'Stack'.*register_task\(spec, expert="):
        make_expert("stack", None)


# --------------------------------------------------------------------------- simulator

@pytest.mark.slow
def test_registered_variant_builds_passes_specs_and_has_masks(registry):
    # robosuite Lift with another arm and gripper (KUKA IIWA, Robotiq 140): 13-D proprio
    register_task(variant("lift_iiwa", proprio_dim=13, max_episode_steps=5, sim_kwargs={"robots": "IIWA"}))
    env = make_env("lift_iiwa", image_size=32, masks=True, seed=0)
    try:
        check_env_specs(env)
        td = env.reset()
        masks = td["agentview", "masks"]
        assert masks.shape == (2, 32, 32) and masks.dtype == torch.bool
        assert masks[0].any() and masks[1].any()  # the IIWA and the cube are both in view
        assert td["observation"].shape == (13,)
        assert "IIWA0" in env.backend.robot_instance_names()
        out = env.rollout(3)
        assert out["next", "observation"].shape == (3, 13)
    finally:
        env.close()

    # a wrong proprio_dim is caught when the first frame arrives, naming the field
    register_task(variant("lift_iiwa_wrong", max_episode_steps=5, sim_kwargs={"robots": "IIWA"}))
    env = make_env("lift_iiwa_wrong", image_size=32, seed=0)
    try:
        with pytest.raises(ValueError, match=r"proprio_dim is 9 .* set proprio_dim=13"):
            env.reset()
    finally:
        env.close()


def test_get_task_returns_a_registered_spec_and_names_the_known_ones_for_an_unknown_name():
    from gap_rl.envs import get_task

    assert get_task("lift") is TASKS["lift"]
    with pytest.raises(UnknownTaskError, match=r"unknown task 'lfit'; known tasks: \[.*'lift'"):
        get_task("lfit")
    with pytest.raises(UnknownTaskError, match="unknown task 'lfit'"):  # before any simulator loads
        make_env("lfit")
    with pytest.raises(UnknownTaskError, match="unknown task 'lfit'"):
        make_expert("lfit", None)


@pytest.mark.parametrize("key, override", [
    ("task", {"task": "cann"}),
    ("proxy.task", {"proxy": {"task": "cann"}}),
])
def test_grid_validation_names_the_config_key_and_the_known_tasks_for_an_unknown_task(key, override):
    from gap_rl.experiment import validate_run

    cfg = {"method": "gap", "backbone": "resnet18", "weights": None, **override}
    with pytest.raises(UnknownTaskError, match=rf"run config '{key}': unknown task 'cann'; known tasks: \[.*'can'"):
        validate_run(cfg)
