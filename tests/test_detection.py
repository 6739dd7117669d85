"""Detector backends, alone and in the env's loop."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from torchvision.ops import box_iou

from mani_dock.expert import DockingExpert
from mani_dock.perception.classical import ClassicalDetector
from mani_dock.perception.model import build_model, load_checkpoint, save_checkpoint
from mani_dock.task.detection import (
    CameraFrame,
    Detections,
    OracleDetector,
    make_detector,
    mask_boxes,
)
from mani_dock.task.projection import docked_view, head_camera_pose


def test_mask_boxes():
    mask = torch.zeros(2, 10, 20, dtype=torch.bool)
    mask[0, 2:5, 3:9] = True
    det = mask_boxes(mask)
    assert det.found.tolist() == [True, False]
    assert det.boxes[0].tolist() == [3, 2, 9, 5]
    assert det.areas[0].item() == 18


def test_detection_vector():
    det = Detections(
        torch.tensor([True, False]),
        torch.tensor([[10.0, 20, 30, 60], [1, 2, 3, 4]]),
        torch.tensor([0.9, 0.7]),
    )
    vec = det.to_vector(100, 80)
    assert vec.shape == (2, 6)
    assert torch.allclose(vec[0], torch.tensor([1.0, 0.2, 0.5, 0.2, 0.5, 0.9]))
    assert torch.all(vec[1] == 0)


def test_oracle_noise_is_seeded():
    seg = torch.zeros(50, 20, 30, 1, dtype=torch.int16)
    seg[:, 5:15, 5:25] = 7
    frame = CameraFrame(segmentation=seg, pattern_ids=torch.full((50,), 7))
    noisy = OracleDetector(miss_rate=0.3, box_noise=0.05)
    noisy.seed(1)
    a = noisy(frame)
    noisy.seed(1)
    b = noisy(frame)
    assert torch.equal(a.found, b.found) and torch.equal(a.boxes, b.boxes)
    assert 5 <= (~a.found).sum() <= 25  # about 30 % missed
    clean = OracleDetector()(frame)
    assert clean.found.all() and torch.all(clean.boxes == torch.tensor([5.0, 5, 25, 15]))


def test_head_camera_kinematics_match_the_sim(state_env):
    u = state_env.unwrapped
    state_env.reset(seed=0)
    x, y, yaw, tilt = -2.0, 0.5, 0.3, 0.6
    u.agent.robot.set_qpos(torch.tensor([[x, y, yaw, tilt]]))
    sim = u.agent.head_camera_link.pose.to_transformation_matrix()[0]
    model = head_camera_pose((x, y), yaw, tilt)
    assert torch.allclose(sim, model, atol=1e-4)


@pytest.fixture(scope="module")
def docked_env():
    env = gym.make("MobileDock-v1", obs_mode="state", furniture=0, reward_mode="dense")
    yield env
    env.close()


def test_docked_oracle_box_matches_projection_and_max_area(docked_env):
    u = docked_env.unwrapped
    docked_env.reset(seed=0)
    x, y = u.docked_base_xy.tolist()
    u.agent.robot.set_qpos(torch.tensor([[x, y, 0.0, u.docked_tilt]]))
    det = u.detect_pattern()
    _, area, box = docked_view(u.head_camera, u.pattern_spec, u.station_spec)
    assert det.found.item()
    assert abs(det.areas.item() - u.max_pattern_area) / u.max_pattern_area < 0.10
    assert box_iou(det.boxes, box[None]).item() > 0.8


def test_detection_when_the_pattern_is_out_of_view(docked_env):
    u = docked_env.unwrapped
    docked_env.reset(seed=0)
    u.agent.robot.set_qpos(torch.tensor([[-2.0, 0.0, math.pi, 0.3]]))  # back to the station
    u.agent.controller.reset()
    obs, reward, *_ = docked_env.step(np.zeros(3, np.float32))
    detection = u._last_detection.to_vector(128, 96)
    assert detection.shape == (1, 6) and torch.all(detection == 0)
    assert float(reward) == pytest.approx(-1 / u.reward_max_steps)


def test_reward_modes_switch():
    rewards = {}
    for mode in ("sparse", "dense", "normalized_dense"):
        env = gym.make("MobileDock-v1", obs_mode="state_dict", furniture=0, reward_mode=mode)
        env.reset(seed=4)
        obs, r, *_ = env.step(np.zeros(3, np.float32))
        rewards[mode] = float(r)
        assert obs["extra"]["detection"].shape == (1, 6)
        env.close()
    assert rewards["sparse"] == 0.0
    assert rewards["dense"] == rewards["normalized_dense"] != 0.0
    with pytest.raises(ValueError, match="detector"):
        gym.make("MobileDock-v1", obs_mode="state", reward_mode="dense", detector="none")


def _agreement_with_oracle(detector, seeds: tuple[int, ...]) -> tuple[int, int, int]:
    """Drive the expert; count frames with the pattern visible (oracle box >= 50 px), those the
    detector boxes at IoU > 0.5, and its false alarms on frames without the pattern."""
    env = gym.make("MobileDock-v1", obs_mode="rgb", reward_mode="dense")
    u = env.unwrapped
    agree = total = false_alarms = 0
    expert = DockingExpert(u)
    for seed in seeds:
        env.reset(seed=seed)
        expert.reset()
        for _ in range(200):
            obs, _, terminated, truncated, _ = env.step(expert.act())
            oracle = u._last_detection
            found = detector(CameraFrame(rgb=obs["sensor_data"]["head_camera"]["rgb"]))
            if oracle.found[0] and oracle.areas[0] > 50:
                total += 1
                agree += int(found.found[0] and box_iou(found.boxes, oracle.boxes)[0, 0] > 0.5)
            elif not oracle.found[0]:
                false_alarms += int(found.found[0])
            if terminated or truncated:
                break
    env.close()
    return agree, total, false_alarms


def test_classical_detector_finds_the_pattern_where_the_oracle_does():
    agree, total, false_alarms = _agreement_with_oracle(ClassicalDetector(), seeds=(1,))
    assert total > 20 and agree / total > 0.6 and false_alarms == 0


def test_shipped_detector_finds_the_pattern_where_the_oracle_does():
    from mani_dock.paths import SHIPPED_DETECTOR

    assert SHIPPED_DETECTOR.is_file()
    agree, total, false_alarms = _agreement_with_oracle(make_detector("model"), seeds=(2, 3))
    assert total > 40 and agree / total > 0.7 and false_alarms <= 2


def test_model_backend_runs_a_checkpoint_in_the_env(tmp_path):
    model = build_model("ssdlite320_mobilenet_v3_large")
    path = tmp_path / "detector.pt"
    save_checkpoint(path, model, "ssdlite320_mobilenet_v3_large", {})
    loaded, info = load_checkpoint(path)
    assert info["arch"] == "ssdlite320_mobilenet_v3_large"
    env = gym.make(
        "MobileDock-v1",
        obs_mode="state_dict",
        furniture=0,
        detector="model",
        detector_kwargs=dict(checkpoint=path, score_threshold=0.0),
    )
    obs, _ = env.reset(seed=0)
    assert obs["extra"]["detection"].shape == (1, 6)
    env.close()
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable"):
        load_checkpoint(tmp_path / "bad.pt")


def test_onnxruntime_and_torch_find_the_same_boxes_in_env_frames():
    from mani_dock.paths import SHIPPED_DETECTOR
    from mani_dock.perception.model import ModelDetector

    env = gym.make("MobileDock-v1", obs_mode="rgb", furniture=0)
    env.reset(seed=2)
    expert = DockingExpert(env.unwrapped)
    expert.reset()
    frames = []
    for _ in range(100):
        obs, *_ = env.step(expert.act())
        frames.append(obs["sensor_data"]["head_camera"]["rgb"])
    env.close()
    frame = CameraFrame(rgb=torch.cat(frames[::2]))  # search, approach and docking
    by_torch = ModelDetector(SHIPPED_DETECTOR, runtime="torch")(frame)
    by_onnx = ModelDetector(SHIPPED_DETECTOR, runtime="onnxruntime")(frame)
    assert by_torch.found.sum() >= 10
    assert torch.equal(by_torch.found, by_onnx.found)
    assert torch.allclose(by_torch.boxes, by_onnx.boxes, atol=0.05)
    with pytest.raises(ValueError, match="runtime"):
        ModelDetector(SHIPPED_DETECTOR, runtime="tensorrt")
