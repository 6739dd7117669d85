"""The one observation spec of demonstrations, policies and checkpoints."""

from __future__ import annotations

import json

import torch

from mani_dock.learning.obs_spec import ObsSpec
from mani_dock.learning.policies import PPOPolicy


def test_a_spec_round_trips_through_json_and_compares_by_value():
    spec = ObsSpec("pd_base_vel_tilt_pos", False, True, False, (96, 128, 3), (106,))
    again = ObsSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
    assert again == spec and again.detection_memory is True
    other = ObsSpec("pd_base_vel_tilt_pos", False, False, False, (96, 128, 3), (100,))
    assert spec != other
    assert spec.differences(other) == "detection_memory: True != False, state: (106,) != (100,)"
    assert (
        ObsSpec.of_space(
            {"rgb": torch.zeros(96, 128, 3), "state": torch.zeros(106)}, **spec.options()
        )
        == spec
    )


def test_files_from_before_the_spec_read_as_the_same_spec():
    old_policy = dict(
        args=dict(control_mode="auto", discrete="False", detection_memory="True"),
        obs_shapes=dict(rgb=[96, 128, 3], state=[106]),
    )
    old_demos = dict(
        control_mode="pd_base_vel_tilt_pos",
        detection_memory=True,
        laser_memory=False,
        obs_shapes=dict(rgb=[96, 128, 3], state=[106]),
    )
    new = ObsSpec("pd_base_vel_tilt_pos", False, True, False, (96, 128, 3), (106,))
    assert ObsSpec.of_saved(old_policy) == new == ObsSpec.of_saved(old_demos)
    assert ObsSpec.of_saved(dict(obs_spec=new.to_dict())) == new


def test_the_shipped_policies_read_their_spec():
    spec = PPOPolicy("models/ppo_shield.pt").spec
    assert spec.control_mode == "pd_base_vel_tilt_pos" and spec.laser_memory is True
