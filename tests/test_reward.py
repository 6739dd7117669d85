import pytest
import torch

from mani_dock.task.reward import extrinsic_reward, extrinsic_reward_of_vectors

W, H, MAX_A, MAX_S = 128, 96, 1500.0, 1000


def reward(center, area, detected=True):
    return extrinsic_reward(
        torch.tensor([center], dtype=torch.float32),
        torch.tensor([area], dtype=torch.float32),
        torch.tensor([detected]),
        (W, H),
        MAX_A,
        MAX_S,
    )[0].item()


def test_centred_at_max_area_gives_one_over_max_steps():
    assert reward((W / 2, H / 2), MAX_A) == pytest.approx(1 / MAX_S)


def test_corner_with_zero_area_gives_two_ninths():
    assert reward((0.0, 0.0), 0.0) == pytest.approx(2 / (9 * MAX_S))
    assert reward((W, H), 0.0) == pytest.approx(2 / (9 * MAX_S))


def test_not_detected_is_minus_one_over_max_steps():
    assert reward((W / 2, H / 2), MAX_A, detected=False) == pytest.approx(-1 / MAX_S)


def test_each_term():
    # x off by W/4 costs 1 of er_x's 3; half of Max_a gives 1.5 of er_z's 3
    assert reward((W / 4, H / 2), MAX_A / 2) == pytest.approx((2 + 3 + 1.5) / (9 * MAX_S))


def test_beyond_max_area_and_outside_image_stay_in_range():
    assert reward((W / 2, H / 2), 10 * MAX_A) == pytest.approx(1 / MAX_S)
    assert reward((-50.0, H + 50.0), 0.0) == pytest.approx(2 / (9 * MAX_S))


def test_batched_and_range():
    torch.manual_seed(0)
    n = 1000
    centers = torch.rand(n, 2) * torch.tensor([2 * W, 2 * H]) - torch.tensor([W / 2, H / 2])
    areas = torch.rand(n) * 2 * MAX_A
    r = extrinsic_reward(centers, areas, torch.ones(n, dtype=torch.bool), (W, H), MAX_A, MAX_S)
    assert r.shape == (n,)
    assert (r >= 2 / (9 * MAX_S) - 1e-9).all() and (r <= 1 / MAX_S + 1e-9).all()


def test_bad_arguments():
    with pytest.raises(ValueError, match="max_area"):
        extrinsic_reward(
            torch.zeros(1, 2), torch.zeros(1), torch.ones(1, dtype=torch.bool), (W, H), 0, MAX_S
        )


def test_the_reward_of_observed_detection_vectors_is_the_reward_of_their_boxes():
    w, h, max_area = 128, 96, 1500.0
    vectors = torch.tensor([[1.0, 0.25, 0.5, 0.5, 0.25, 0.9], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    reward = extrinsic_reward_of_vectors(vectors, (w, h), max_area, 1000)
    boxes = extrinsic_reward(
        torch.tensor([[32.0, 48.0], [0.0, 0.0]]),
        torch.tensor([64.0 * 24.0, 0.0]),
        torch.tensor([True, False]),
        (w, h),
        max_area,
        1000,
    )
    assert torch.allclose(reward, boxes) and reward[1] == -1 / 1000
