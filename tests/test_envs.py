"""Task registry and TorchRL env wrappers (robosuite, ManiSkill)."""

from pathlib import Path

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from gap_rl.envs import SHIPPED_TASKS as SHIPPED
from gap_rl.envs import TASKS, make_env

ALL_TASKS = sorted(TASKS)


def test_registry_shape():
    expected = {
        "lift", "can", "square", "tool_hang", "stack_cube", "pick_cube", "place_sphere",
        "lift_white", "place_sphere_white", "stack_cube_joints", "stack_cube_ee",
    }
    assert expected <= set(TASKS)
    assert TASKS["tool_hang"].entities == ("robot", "tool", "frame", "stand")
    assert TASKS["stack_cube"].entities == ("robot", "cubeA", "cubeB")
    assert TASKS["place_sphere"].entities == ("robot", "sphere", "bin")
    assert TASKS["lift"].max_episode_steps == 400 and TASKS["tool_hang"].max_episode_steps == 700
    for spec in TASKS.values():
        assert spec.entities[0] == "robot"
        assert set(spec.cameras) == {"agentview", "wrist"}
        assert spec.simulator in ("robosuite", "maniskill")
        with pytest.raises(Exception):
            spec.name = "x"  # frozen


def test_unknown_task_lists_known():
    with pytest.raises(ValueError, match="lift"):
        make_env("no_such_task")


@pytest.mark.slow
@pytest.mark.parametrize("task", ALL_TASKS)
def test_env_specs_images_masks(task):
    env = make_env(task, image_size=64, masks=True, seed=0)
    try:
        check_env_specs(env)
        td = env.reset()
        spec = TASKS[task]
        for cam in ("agentview", "wrist"):
            pix = td[cam, "pixels"]
            assert pix.shape == (64, 64, 3) and pix.dtype == torch.uint8
            assert pix.max() > pix.min(), f"{cam} image constant"
            masks = td[cam, "masks"]
            assert masks.shape == (spec.num_entities, 64, 64) and masks.dtype == torch.bool
        assert not torch.equal(td["agentview", "pixels"], td["wrist", "pixels"])
        # the manipulated object (first non-robot entity) is visible in the agent view
        assert td["agentview", "masks"][1].any(), f"{spec.entities[1]} not visible"
        assert td["observation"].shape == (spec.proprio_dim,) and td["observation"].dtype == torch.float32
        assert td["state"].dtype == torch.float64
        assert not td["success"].item()
        out = env.rollout(3)
        assert out["next", "observation"].shape == (3, spec.proprio_dim)
    finally:
        env.close()


def _arm_joints(backend) -> np.ndarray:
    """The arm's joint positions, read from the simulator itself."""
    if backend.spec.simulator == "maniskill":
        return backend.env.agent.robot.get_qpos()[0, :-2].cpu().numpy()
    robot = backend.env.robots[0]
    return backend.env.sim.data.qpos[robot._ref_joint_pos_indexes]


@pytest.mark.slow
@pytest.mark.parametrize("ee_task,joints_task", [("stack_cube", "stack_cube_joints"), ("lift", "lift_joints")])
def test_joint_proprio_is_the_ee_proprio_then_the_arm_joints(ee_task, joints_task):
    """``proprio="ee_joints"``: the same first 9 entries, then the arm's 7 joint positions."""
    import dataclasses

    from gap_rl.envs import register_task, unregister_task

    if joints_task not in TASKS:
        register_task(dataclasses.replace(TASKS[ee_task], name=joints_task, proprio="ee_joints", proprio_dim=16))
    try:
        envs = {t: make_env(t, image_size=32, seed=1) for t in (ee_task, joints_task)}
        try:
            action = torch.zeros(TASKS[ee_task].action_dim)
            action[0] = 0.3  # move the first joint (ManiSkill) / the end effector (robosuite)
            obs = {}
            for t, env in envs.items():
                td = env.step(env.reset().set("action", action))
                obs[t] = td["next", "observation"].numpy()
            joints = _arm_joints(envs[joints_task].backend)
            assert obs[joints_task].shape == (16,) and obs[ee_task].shape == (9,)
            np.testing.assert_allclose(obs[joints_task][:9], obs[ee_task], atol=1e-5)
            # robosuite samples its observables before the step's last physics substeps
            np.testing.assert_allclose(obs[joints_task][9:], joints, atol=1e-3)
            assert np.abs(joints).max() > 0.01  # a real arm configuration, not zeros
        finally:
            for env in envs.values():
                env.close()
    finally:
        if joints_task not in SHIPPED:
            unregister_task(joints_task)


@pytest.mark.slow
def test_ee_delta_task_moves_the_hand_toward_the_commanded_offset():
    """``stack_cube_ee`` (pd_ee_delta_pose): +0.5 on an axis sets a target 5 cm (0.1 m at
    1.0) along the robot base's axis from where the hand is; one control step moves the
    TCP part of the way there along that axis only."""
    assert TASKS["stack_cube_ee"].action_dim == 7 and TASKS["stack_cube"].action_dim == 8
    env = make_env("stack_cube_ee", image_size=32, seed=1)
    try:
        assert env.action_spec.shape == (7,)
        td = env.reset()
        for axis in (0, 2):
            start = td["observation"][:3].clone()
            action = torch.zeros(7)
            action[axis], action[-1] = 0.5, 1.0
            td = env.step(td.set("action", action))["next"]
            moved = (td["observation"][:3] - start).numpy()
            assert 0.005 < moved[axis] <= 0.05, (axis, moved)
            assert np.abs(np.delete(moved, axis)).max() < moved[axis] / 3, (axis, moved)
    finally:
        env.close()


@pytest.mark.slow
def test_camera_fov_zooms_that_camera_only():
    """``stack_cube_ee_zoom`` narrows the agent view's field of view (90 deg -> 0.8 rad):
    at the same seed each cube covers several times the pixels; the wrist camera's
    frames are the same as the stock task's."""
    frames = {}
    for task in ("stack_cube_ee", "stack_cube_ee_zoom"):
        env = make_env(task, image_size=84, masks=True, seed=1)
        try:
            frames[task] = env.reset()
        finally:
            env.close()
    stock, zoom = frames["stack_cube_ee"], frames["stack_cube_ee_zoom"]
    cube_pixels = {t: td["agentview", "masks"][1:].flatten(1).sum(1).float() for t, td in frames.items()}
    assert (cube_pixels["stack_cube_ee"] > 0).all()
    assert (cube_pixels["stack_cube_ee_zoom"] > 3 * cube_pixels["stack_cube_ee"]).all(), cube_pixels
    assert torch.equal(stock["wrist", "pixels"], zoom["wrist", "pixels"])
    assert not torch.equal(stock["agentview", "pixels"], zoom["agentview", "pixels"])


def _tcp_travel(env, td, action, steps):
    start = td["observation"][:3].clone()
    for _ in range(steps):
        td = env.step(td.set("action", torch.as_tensor(action)))["next"]
    return td, float((td["observation"][:3] - start).norm())


@pytest.mark.slow
@pytest.mark.parametrize("task", ["stack_cube_ee", "lift"])
def test_hold_action_keeps_a_delta_controlled_hand_still(task):
    """After moving along x, the backend's hold action stops the TCP within 1 cm over 10
    steps (robosuite's OSC coasts ~6 mm) with the gripper command kept, where repeating
    the last (moving) action goes on moving: the padding a demo gets past its end and
    what an expert sends past its plan."""
    env = make_env(task, image_size=32, seed=2)
    try:
        dim = TASKS[task].action_dim
        move = np.zeros(dim, dtype=np.float32)
        move[0], move[-1] = 0.5, 1.0
        td, _ = _tcp_travel(env, env.reset(), move, 3)
        hold = env.backend.hold_action(move)
        assert hold[-1] == move[-1] and hold.shape == (dim,)
        td, still = _tcp_travel(env, td, hold, 10)
        _, repeated = _tcp_travel(env, td, move, 10)
        assert still < 0.01 and repeated > max(0.02, 4 * still), (still, repeated)
        with pytest.raises(ValueError, match="hold_action expects"):
            env.backend.hold_action(move[:-1])
    finally:
        env.close()


@pytest.mark.slow
def test_hold_action_of_an_absolute_target_is_the_target():
    env = make_env("stack_cube", image_size=32, seed=0)
    try:
        target = np.linspace(-0.5, 0.5, TASKS["stack_cube"].action_dim).astype(np.float32)
        held = env.backend.hold_action(target)
        assert np.array_equal(held, target) and held is not target
    finally:
        env.close()


@pytest.mark.slow
@pytest.mark.parametrize("task, open_command", [("lift", -1.0), ("stack_cube_ee", 1.0), ("stack_cube", 1.0)])
def test_still_action_keeps_the_hand_where_it_is_with_the_gripper_open(task, open_command):
    """From a reset, the backend's still action moves the TCP under 1 cm over 10 steps for
    delta controllers and absolute joint targets alike, with the simulator's open command."""
    env = make_env(task, image_size=32, seed=3)
    try:
        td = env.reset()
        still = env.backend.still_action()
        assert still.shape == (TASKS[task].action_dim,) and still[-1] == open_command
        _, travel = _tcp_travel(env, td, still, 10)
        assert travel < 0.01, travel
    finally:
        env.close()


def _table_brightness(task, seed=0):
    env = make_env(task, image_size=64, masks=False, seed=seed)
    try:
        img = env.reset()["agentview", "pixels"].float()
    finally:
        env.close()
    return img[-16:].mean().item()  # bottom rows: table top in front of the robot


@pytest.mark.slow
@pytest.mark.parametrize("base,white", [("lift", "lift_white"), ("place_sphere", "place_sphere_white")])
def test_white_table_variants(base, white):
    assert _table_brightness(white) > _table_brightness(base) + 5


@pytest.mark.slow
def test_seed_reproducible():
    env = make_env("lift", image_size=64, seed=3)
    try:
        a = env.reset()["state"]
        env.set_seed(3)
        b = env.reset()["state"]
        env.set_seed(4)
        c = env.reset()["state"]
    finally:
        env.close()
    assert torch.equal(a, b) and not torch.equal(a, c)


@pytest.mark.slow
def test_frames_survive_a_garbage_collection_after_the_model_rebuild():
    """robosuite leaves the render context of the model it rebuilds for our XML processors
    to the garbage collector; collected mid-episode, it used to turn every later frame into
    garbage (evaluations at 0% success, demo files with noise frames)."""
    import gc

    env = make_env("can", image_size=64, seed=0)
    try:
        env.set_seed(5)
        first = env.reset()["agentview", "pixels"].clone()
        gc.collect()
        again = torch.from_numpy(env.backend.observe().images["agentview"].copy())
    finally:
        env.close()
    assert torch.equal(first, again)


@pytest.mark.slow
def test_two_robosuite_envs_in_one_process_render_their_own_scenes():
    lift, can = make_env("lift", image_size=64, seed=0), make_env("can", image_size=64, seed=0)
    try:
        lift.set_seed(1)
        alone = lift.reset()["agentview", "pixels"].clone()
        can.set_seed(1)
        can.reset()  # its GL context is the current one now
        back = torch.from_numpy(lift.backend.observe().images["agentview"].copy())
    finally:
        lift.close()
        can.close()
    assert torch.equal(alone, back)


@pytest.mark.slow
def test_hard_resets_leave_no_render_context_to_the_garbage_collector():
    import gc

    env = make_env("lift", image_size=64, seed=0, hard_reset=True)
    try:
        env.set_seed(2)
        env.reset()
        env.set_seed(2)
        first = env.reset()["agentview", "pixels"].clone()  # a rebuilt model
        gc.collect()
        again = torch.from_numpy(env.backend.observe().images["agentview"].copy())
    finally:
        env.close()
    assert torch.equal(first, again)


@pytest.mark.slow
def test_closing_one_robosuite_env_leaves_the_others_frames_intact():
    import gc

    lift, can = make_env("lift", image_size=64, seed=0), make_env("can", image_size=64, seed=0)
    try:
        lift.set_seed(1)
        alone = lift.reset()["agentview", "pixels"].clone()
        can.close()
        gc.collect()
        back = torch.from_numpy(lift.backend.observe().images["agentview"].copy())
    finally:
        lift.close()
    assert torch.equal(alone, back)


def test_lite_robot_assets_are_per_install_and_relink_to_it(tmp_path, monkeypatch):
    """Two ManiSkill installs (a CI clone's venv beside the work tree's) get their own lite
    robot folders; a cached mesh link into a vanished install is pointed at the current one;
    the camera visual is dropped from the URDF copy."""
    from gap_rl.envs import maniskill_env

    def install(name):
        robot = tmp_path / name / "panda"
        for sub in ("franka_description", "realsense2_description"):
            (robot / sub).mkdir(parents=True)
        urdf = robot / "panda_v3.urdf"
        urdf.write_text('<robot name="p"><link name="camera_link"><visual/><collision/></link>'
                        '<link name="panda_link0"><visual/></link></robot>')
        return urdf

    monkeypatch.setenv("GAP_RL_CACHE_DIR", str(tmp_path / "cache"))
    urdf, other = install("site"), install("clone_site")
    out_dir = maniskill_env._asset_dir(urdf.parent)
    out_dir.mkdir(parents=True)
    (out_dir / "franka_description").symlink_to(tmp_path / "deleted" / "franka_description")

    lite = maniskill_env._write_lite_urdf(str(urdf))
    other_lite = maniskill_env._write_lite_urdf(str(other))

    assert Path(lite).parent == out_dir and Path(other_lite).parent != out_dir
    for sub in ("franka_description", "realsense2_description"):
        assert (out_dir / sub).resolve() == (urdf.parent / sub).resolve()
        assert (Path(other_lite).parent / sub).resolve() == (other.parent / sub).resolve()
    text = open(lite).read()
    assert text.count("<visual") == 1 and "<collision" in text
    assert maniskill_env._write_lite_urdf(str(urdf)) == lite  # idempotent


def _simulators_object_pose(backend, source: str):
    """A scene object's pose (position, quaternion w, x, y, z) by another path than
    ``Backend.object_poses``: robosuite's own object observations, ManiSkill's task attribute."""
    if backend.spec.simulator == "maniskill":
        pose = getattr(backend.env, source).pose
        return pose.p[0].cpu().numpy(), pose.q[0].cpu().numpy()
    obs = backend.env._get_observations(force_update=True)
    x, y, z, w = obs[f"{source}_quat"]
    return obs[f"{source}_pos"], np.array([w, x, y, z])


@pytest.mark.slow
@pytest.mark.parametrize("task", ["square", "stack_cube"])
def test_object_poses_are_where_the_simulator_puts_each_object(task):
    env = make_env(task, image_size=32, seed=0)
    try:
        env.reset()
        poses = env.backend.object_poses()
        assert list(poses) == list(TASKS[task].entities[1:])
        for entity, (position, quat) in poses.items():
            ref_position, ref_quat = _simulators_object_pose(env.backend, TASKS[task].entity_sources[entity][0])
            np.testing.assert_allclose(position, ref_position, atol=1e-5)
            assert abs(float(np.dot(quat, ref_quat))) == pytest.approx(1.0, abs=1e-5)  # q and -q: one rotation
        env.set_seed(1)
        env.reset()
        moved = env.backend.object_poses()
        assert all(not np.allclose(moved[e][0], poses[e][0]) for e in poses)  # placements are random
    finally:
        env.close()


@pytest.mark.slow
def test_object_poses_name_a_source_the_scene_lacks():
    import dataclasses

    env = make_env("square", image_size=32, seed=0)
    try:
        env.reset()
        backend = env.backend
        backend.spec = dataclasses.replace(backend.spec, entity_sources={"square_nut": ("NoSuchNut",)})
        with pytest.raises(KeyError, match="NoSuchNut.*SquareNut"):
            backend.object_poses()
    finally:
        env.close()
