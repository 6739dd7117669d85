"""ManiSkill's own env-test patterns, applied to MobileDock-v1, plus the task's physics."""

import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch
from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

from mani_dock.task import geometry
from mani_dock.task.actions import DiscreteDockActions
from mani_dock.task.dock_env import MAX_EPISODE_STEPS

OBS_MODES = ["state", "state_dict", "rgb", "rgb+depth+segmentation", "sensor_data", "none"]


def _docked_qpos(env, dx=0.0, dy=0.0, yaw=0.0, tilt=0.5):
    x, y = env.docked_base_xy.tolist()
    return torch.tensor([[x + dx, y + dy, yaw, tilt]])


@pytest.mark.parametrize("obs_mode", OBS_MODES)
def test_obs_modes_with_and_without_cpu_wrapper(obs_mode):
    env = gym.make("MobileDock-v1", obs_mode=obs_mode, furniture=2, obstacles=1)
    obs, info = env.reset(seed=0)
    for _ in range(2):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert reward.shape == (1,) and terminated.dtype == torch.bool
    for key in ("success", "fail", "dock_distance", "dock_heading_error"):
        assert key in info
    if obs_mode == "state":
        assert obs.shape == (1, env.observation_space.shape[1]) and obs.dtype == torch.float32
    elif obs_mode == "state_dict":
        assert obs["extra"]["lidar"].shape == (1, 90)
        assert obs["extra"]["dock_pose"].shape == (1, 4)
    elif obs_mode.startswith("rgb"):
        cam = obs["sensor_data"]["head_camera"]
        assert list(obs["sensor_data"]) == ["head_camera"]  # the lidar strips are not images
        assert cam["rgb"].shape == (1, 96, 128, 3) and cam["rgb"].dtype == torch.uint8
        assert (
            obs["extra"]["lidar"].shape == (1, 90) and obs["extra"]["lidar"].dtype == torch.float32
        )
        assert "dock_pose" not in obs["extra"]  # privileged goal only in state modes
        # no absolute base pose either: the station is at the origin of every room
        assert set(obs["agent"]) == {"head_tilt", "head_tilt_vel", "base_vel"}
        if "depth" in obs_mode:
            assert cam["depth"].shape == (1, 96, 128, 1)
            assert cam["segmentation"].shape == (1, 96, 128, 1)
    cpu = CPUGymWrapper(env)
    obs, _ = cpu.reset(seed=1)
    obs, reward, terminated, truncated, info = cpu.step(cpu.action_space.sample())
    assert isinstance(reward, float) and isinstance(terminated, bool)
    if obs_mode == "state":
        assert isinstance(obs, np.ndarray) and obs.ndim == 1
    env.close()


def test_seeded_reset_is_reproducible(rgb_env):
    obs_a, _ = rgb_env.reset(seed=7)
    state_a = rgb_env.unwrapped.get_state()
    rgb_env.reset(seed=8)
    obs_b, _ = rgb_env.reset(seed=7)
    assert torch.equal(rgb_env.unwrapped.get_state(), state_a)
    assert torch.equal(
        obs_a["sensor_data"]["head_camera"]["rgb"], obs_b["sensor_data"]["head_camera"]["rgb"]
    )
    assert torch.allclose(obs_a["extra"]["lidar"], obs_b["extra"]["lidar"])
    obs_c, _ = rgb_env.reset(seed=9)
    assert not torch.equal(
        obs_a["sensor_data"]["head_camera"]["rgb"], obs_c["sensor_data"]["head_camera"]["rgb"]
    )


def test_nan_action_raises(state_env):
    state_env.reset(seed=0)
    with pytest.raises(ValueError):
        state_env.step(np.array([np.nan, 0.0, 0.0], np.float32))


def _drive(env, action, steps):
    """(distance moved, |yaw turned|, tilt change) after `steps` of `action`."""
    u = env.unwrapped
    before = u.agent.robot.get_qpos()[0].clone()
    for _ in range(steps):
        env.step(np.array(action, np.float32))
    after = u.agent.robot.get_qpos()[0]
    moved = float(torch.linalg.norm(after[:2] - before[:2]))
    return moved, abs(float(after[2] - before[2])), float(after[3] - before[3])


def test_actions_are_clipped_to_the_action_box(state_env):
    low, high = state_env.action_space.low, state_env.action_space.high
    assert np.allclose(high.reshape(-1), [0.5, 1.5, 0.1]) and np.allclose(low, -high)
    state_env.reset(seed=0)
    moved, _, _ = _drive(state_env, [5.0, 0.0, 0.0], 5)
    assert 0.15 < moved <= 0.5 * 0.5 + 0.01  # 0.5 s at the 0.5 m/s bound, not 2.5 m
    state_env.reset(seed=0)
    moved_inf, _, _ = _drive(state_env, [np.inf, 0.0, 0.0], 5)
    assert moved_inf == pytest.approx(moved, abs=1e-4)
    state_env.reset(seed=0)
    _, turned, _ = _drive(state_env, [0.0, 15.0, 0.0], 5)
    assert 0.5 < turned <= 1.5 * 0.5 + 0.02  # not 7.5 rad
    state_env.reset(seed=0)
    tilt_before = float(state_env.unwrapped.agent.head_tilt[0])
    _, _, tilted = _drive(state_env, [0.0, 0.0, 1.0], 1)
    assert tilted <= 0.1 + 0.01 and tilt_before + tilted < 1.1  # one 0.1 rad step, not 1 rad
    with pytest.raises(ValueError):
        state_env.step(np.array([0.5, np.nan, 0.0], np.float32))


def test_tilt_targets_are_clipped_to_the_tilt_limits():
    env = gym.make(
        "MobileDock-v1",
        obs_mode="state",
        furniture=0,
        detector="none",
        reward_mode="sparse",
        control_mode="pd_base_vel_tilt_pos",
    )
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.array([0.0, 0.0, 5.0], np.float32))
    assert float(env.unwrapped.agent.head_tilt[0]) <= 1.1 + 0.02
    env.close()


def test_every_cluttered_task_places_all_its_obstacles_clear_of_each_other():
    from mani_dock.task.scene import OBSTACLE_MAX_RADIUS

    env = gym.make(
        "MobileDock-v1", obs_mode="state", obstacles=2, detector="none", reward_mode="sparse"
    )
    u = env.unwrapped
    starts = []
    for seed in range(50):
        _, info = env.reset(seed=seed)
        assert int(u.obstacles_placed[0]) == 2 and int(info["obstacles_placed"][0]) == 2
        radii = u.obstacle_radius[0]
        assert (radii <= OBSTACLE_MAX_RADIUS).all()
        xy = torch.stack([o.pose.p[0, :2] for o in u.obstacles])
        assert all(abs(float(o.pose.p[0, 2])) < 1e-3 for o in u.obstacles)  # on the floor
        start = u.agent.base_pose_2d[0, :2]
        gaps = torch.linalg.norm(xy - start, dim=1) - radii - 0.25
        assert (gaps >= 0.15).all()
        assert float(torch.linalg.norm(xy[0] - xy[1])) >= float(radii.sum()) + 0.05
        # both lie between the start and the final 1 m lane, near the straight line
        path = u.docked_base_xy - start
        along = ((xy - start) @ path) / path.norm()
        assert (along > 0).all() and (along < path.norm() - 1.0).all()
        starts.append(float(path.norm()))
    assert min(starts) > 2.5 and max(starts) <= 4.0 + 1e-4
    env.close()


def test_a_curriculum_stands_the_obstacles_off_the_line_and_back():
    env = gym.make(
        "MobileDock-v1", obs_mode="state", obstacles=2, detector="none", reward_mode="sparse"
    )
    u = env.unwrapped

    def offsets(seeds) -> list[float]:
        # each obstacle stands beside the start-to-station segment, so this is its line offset
        out = []
        for seed in seeds:
            env.reset(seed=seed)
            start = u.agent.base_pose_2d[0, :2]
            for o in u.obstacles:
                d = geometry.point_segment_distance(o.pose.p[0, :2], start, u.docked_base_xy)
                out.append(float(d))
        return out

    task = offsets(range(5))
    assert max(task) <= 0.2 + 1e-4
    u.set_obstacle_offset((0.6, 0.8))
    assert all(0.6 - 1e-4 <= d <= 0.8 + 1e-4 for d in offsets(range(5)))
    u.set_obstacle_offset((0.0, 0.2))
    assert offsets(range(5)) == pytest.approx(task)  # the same seeds, the same tasks again
    for bad in ((-0.1, 0.2), (0.3, 0.1), (0.0, float("nan"))):
        with pytest.raises(ValueError, match="obstacle_offset_m"):
            u.set_obstacle_offset(bad)
    assert u.obstacle_offset == (0.0, 0.2)
    env.close()


def test_obstacles_that_cannot_fit_are_refused():
    with pytest.raises(ValueError, match="obstacles=3 cannot fit"):
        gym.make("MobileDock-v1", obs_mode="state", obstacles=3)
    with pytest.raises(ValueError, match="obstacles=1 cannot fit"):
        gym.make("MobileDock-v1", obs_mode="state", obstacles=1, start_distance=(1.0, 2.0))
    env = gym.make("MobileDock-v1", obs_mode="state", obstacles=1)
    with pytest.raises(ValueError, match="cannot fit"):  # a curriculum cannot bring it nearer
        env.unwrapped.set_start_ranges((0.5, 1.0), (-5, 5), (-5, 5))
    assert env.unwrapped.start_distance == (1.0, 4.0)
    env.close()


def test_held_back_obstacles_wait_under_the_floor_until_the_starts_leave_room_for_them():
    env = gym.make(
        "MobileDock-v1", obs_mode="state", obstacles=2, detector="none", reward_mode="sparse"
    )
    u = env.unwrapped
    with pytest.raises(ValueError, match="cannot fit"):  # held back first, then nearer starts
        u.set_start_ranges((0.3, 0.5), (-5, 5), (-5, 5))
    u.obstacles_enabled = False
    u.set_start_ranges((0.3, 0.5), (-5, 5), (-5, 5))
    _, info = env.reset(seed=0)
    assert int(info["obstacles_placed"][0]) == 0
    assert all(float(o.pose.p[0, 2]) < -1.0 for o in u.obstacles)
    assert float(torch.linalg.norm(u.docked_base_xy - u.agent.base_pose_2d[0, :2])) <= 0.5 + 1e-4
    with pytest.raises(ValueError, match="cannot fit"):
        u.obstacles_enabled = True
    with pytest.raises(ValueError, match="1 of them"):
        u.obstacles_enabled = [True, False]
    assert not u.obstacles_enabled.any()  # a refused setting leaves the env as it was
    u.set_start_ranges((1.0, 4.0), (-45, 45), (-60, 60))
    u.obstacles_enabled = True
    _, info = env.reset(seed=0)
    assert int(info["obstacles_placed"][0]) == 2
    assert all(abs(float(o.pose.p[0, 2])) < 1e-3 for o in u.obstacles)
    env.close()


def test_state_dict_round_trip(state_env):
    u = state_env.unwrapped
    state_env.reset(seed=3)
    for _ in range(3):
        state_env.step(np.array([0.3, 0.5, 0.05], np.float32))
    saved = u.get_state_dict()
    qpos = u.agent.robot.get_qpos().clone()
    for _ in range(5):
        state_env.step(np.array([0.5, -1.0, -0.1], np.float32))
    assert not torch.allclose(u.agent.robot.get_qpos(), qpos)
    u.set_state_dict(saved)
    assert torch.allclose(u.agent.robot.get_qpos(), qpos, atol=1e-5)


def test_async_vector_env_of_two_cpu_envs():
    envs = gym.vector.AsyncVectorEnv(
        # the module prefix imports mani_dock inside each worker process
        [lambda: CPUGymWrapper(gym.make("mani_dock:MobileDock-v1", obs_mode="state", furniture=1))]
        * 2,
        context="forkserver",
    )
    try:
        obs, _ = envs.reset(seed=[0, 1])
        assert obs.shape[0] == 2 and not np.allclose(obs[0], obs[1])
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        assert reward.shape == (2,)
    finally:
        envs.close()


def test_time_limit():
    assert gym.spec("MobileDock-v1").max_episode_steps == MAX_EPISODE_STEPS == 1000
    env = gym.make("MobileDock-v1", obs_mode="state", furniture=0, max_episode_steps=5)
    env.reset(seed=0)
    for _ in range(5):
        _, _, terminated, truncated, _ = env.step(np.zeros(3, np.float32))
    assert bool(truncated) and not bool(terminated)
    env.close()


def test_lidar_matches_a_wall_at_known_distance_and_angle(state_env):
    """Face the station's wall (x = 0) from 2 m at 20 degrees; beams that hit the open wall read
    the nearest point of their sector."""
    u = state_env.unwrapped
    state_env.reset(seed=0)
    yaw = math.radians(20)
    x, y = -2.0, u.room_min[0, 1].item() + 2.0  # clear of the station, well inside the room
    u.agent.robot.set_qpos(torch.tensor([[x, y, yaw, 0.3]]))
    pooled = u.lidar_ranges()[0].numpy()
    laser_x = x + 0.255 * math.cos(yaw)
    laser_y = y + 0.255 * math.sin(yaw)
    angles = yaw + u.lidar.beam_angles()
    hit_y = laser_y + np.tan(angles) * -laser_x
    use = (
        (np.abs(angles) < math.radians(60))
        & (hit_y < -0.4)
        & (hit_y > u.room_min[0, 1].item() + 0.1)
    )
    assert use.sum() > 10
    # the wall point nearest the laser within half a beam spacing of the ray
    nearest = np.maximum(np.abs(angles) - u.lidar.beam_spacing() / 2, 0.0)
    expected_min = -laser_x / np.cos(nearest)
    assert np.abs(pooled[use] - expected_min[use]).max() < 0.03
    assert (pooled <= u.lidar.max_range).all() and (pooled > 0).all()


def test_success_at_dock_pose_and_sparse_reward(state_env):
    u = state_env.unwrapped
    state_env.reset(seed=0)
    u.agent.robot.set_qpos(_docked_qpos(u, dx=-0.01))
    u.agent.controller.reset()
    _, reward, terminated, _, info = state_env.step(np.array([0.05, 0.0, 0.0], np.float32))
    assert bool(info["success"]) and not bool(info["fail"]) and bool(terminated)
    assert float(reward) == 1.0
    x, y, cos, sin = info["dock_pose"].reshape(4).tolist()  # privileged: straight ahead, aligned
    assert 0 < x < 0.5 and abs(y) < 0.02 and cos > 0.99 and abs(sin) < 0.1
    # squint by 20 degrees: no longer docked
    u.agent.robot.set_qpos(_docked_qpos(u, dx=-0.05, yaw=math.radians(20)))
    u.agent.controller.reset()
    _, reward, _, _, info = state_env.step(np.zeros(3, np.float32))
    assert not bool(info["success"]) and float(reward) == 0.0


def _drive_into(piece: str):
    """Steps of driving at 0.5 m/s into the first of `piece` ("furniture" or "obstacles") stood
    1 m ahead of the start: (rewards, infos, ended)."""
    from mani_skill.utils.structs import Pose

    env = gym.make("MobileDock-v1", obs_mode="state", **{"furniture": 0, piece: 1})
    u = env.unwrapped
    env.reset(seed=0)
    x, y, yaw = u.agent.base_pose_2d[0].tolist()
    ahead = torch.tensor([[x + math.cos(yaw), y + math.sin(yaw), 0.0]])
    getattr(u, piece)[0].set_pose(Pose.create_from_pq(ahead, torch.tensor([[1.0, 0, 0, 0]])))
    rewards, infos, ended = [], [], False
    for _ in range(40):
        _, reward, terminated, _, info = env.step(np.array([0.5, 0.0, 0.0], np.float32))
        rewards.append(float(reward))
        infos.append(info)
        if bool(terminated):
            ended = True
            break
    env.close()
    return rewards, infos, ended


def test_driving_into_furniture_fails():
    rewards, infos, ended = _drive_into("furniture")
    assert ended and bool(infos[-1]["fail"]) and not bool(infos[-1]["success"])
    # the crash costs the collision penalty on top of the shaped term (at most 1/Max_s)
    assert -0.1 - 1.01e-3 <= rewards[-1] <= -0.1 + 1.01e-3


def test_driving_into_an_obstacle_fails():
    rewards, infos, ended = _drive_into("obstacles")
    assert ended and bool(infos[-1]["fail"]) and not bool(infos[-1]["success"])
    assert -0.1 - 1.01e-3 <= rewards[-1] <= -0.1 + 1.01e-3


def test_max_s_scales_the_shaped_reward():
    rewards = {}
    for max_steps in (1000, 5000):
        env = gym.make("MobileDock-v1", obs_mode="state", furniture=0, reward_max_steps=max_steps)
        env.reset(seed=3)
        rewards[max_steps] = [
            float(env.step(np.array([0.0, 0.2, 0.3], np.float32))[1]) for _ in range(3)
        ]
        env.close()
    assert all(r != 0.0 for r in rewards[1000])  # the pattern in view, or lost: never zero
    assert rewards[5000] == pytest.approx([r / 5 for r in rewards[1000]], rel=1e-5)


def test_human_render_camera(rgb_env):
    rgb_env.reset(seed=0)
    frame = rgb_env.render()
    assert frame.shape == (1, 384, 512, 3) and frame.dtype == torch.uint8
    assert frame.float().std() > 5  # not a blank image


def test_discrete_actions(state_env):
    env = DiscreteDockActions(state_env)
    assert env.action_space == gym.spaces.MultiDiscrete([3, 3, 3])
    env.reset(seed=0)
    p0 = env.unwrapped.agent.base_pose_2d.clone()
    for _ in range(5):
        env.step(np.array([1, 0, 0]))
    moved = env.unwrapped.agent.base_pose_2d - p0
    assert 0.1 < torch.linalg.norm(moved[0, :2]) < 0.16 and abs(moved[0, 2]) < 1e-3
    with pytest.raises(ValueError, match="branch"):
        env.step(np.array([3, 0, 0]))


def test_gym_make_with_module_prefix_needs_no_import():
    code = (
        "import gymnasium as gym; e = gym.make('mani_dock:MobileDock-v1', obs_mode='state'); "
        "print(e.unwrapped.agent.uid)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("giraff")


@pytest.mark.parametrize(
    "kwargs,word",
    [
        (dict(colour="red"), "colour"),
        (dict(start_distance=(3.0, 1.0)), "start_distance"),
        (dict(room_width=(-5.0, 6.0)), "room_width"),
        (dict(camera_width=-1), "camera_width"),
        (dict(pattern=dict(circle_radius=-0.1)), "circle_radius"),
        (dict(robot_uids="fetch"), "robot_uids"),
        (dict(control_mode="pd_ee_delta_pose"), "control_mode"),
        (dict(obstacles=-1), "obstacles"),
        (dict(lidar_beams=1), "lidar_beams"),
        (dict(collision_penalty=-1.0), "collision_penalty"),
        (dict(reward_max_steps=0), "reward_max_steps"),
        (dict(reward_max_steps=2.5), "reward_max_steps"),
        (dict(start_distance=(float("nan"), 4.0)), "start_distance"),
        (dict(start_heading_deg=(-60.0, float("inf"))), "start_heading_deg"),
        (dict(success_distance=float("inf")), "success_distance"),
        (dict(success_heading_deg=float("nan")), "success_heading_deg"),
        (dict(collision_penalty=float("nan")), "collision_penalty"),
        (dict(lidar_max_range=float("inf")), "lidar_max_range"),
        (dict(camera_width=128.0), "camera_width"),
        (dict(odometry_noise=(0.02, -1.0)), "odometry_noise"),
    ],
)
def test_bad_input_names_the_parameter(kwargs, word):
    with pytest.raises((ValueError, TypeError), match=word):
        gym.make("MobileDock-v1", obs_mode="state", **kwargs)
