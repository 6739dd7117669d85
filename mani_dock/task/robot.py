"""The Giraff-like robot: a round base driven like ManiSkill's Fetch, a tilting head camera,
a front laser scanner and front charging contacts."""

from __future__ import annotations

import numpy as np
import sapien
import torch
from mani_skill.agents.base_agent import BaseAgent, Keyframe
from mani_skill.agents.controllers import (
    PDBaseForwardVelControllerConfig,
    PDJointPosControllerConfig,
)
from mani_skill.agents.registration import register_agent
from mani_skill.utils.structs import Link

from mani_dock.paths import GIRAFF_URDF


@register_agent()
class Giraff(BaseAgent):
    """Control modes (action order: base forward velocity, base yaw rate, head tilt):

    - ``pd_base_vel_tilt_delta`` (default): ``[v m/s, omega rad/s, d_tilt rad per step]``.
    - ``pd_base_vel_tilt_pos``: ``[v m/s, omega rad/s, tilt target rad]``.

    Positive tilt looks down. Bounds are the physical limits below, not [-1, 1]; every action
    is clipped to them (an infinite command too), as ManiSkill's controllers clip when they
    normalize, and a NaN action is refused.
    """

    uid = "giraff"
    urdf_path = str(GIRAFF_URDF)
    fix_root_link = True
    disable_self_collisions = True
    keyframes = dict(rest=Keyframe(pose=sapien.Pose(), qpos=np.array([0.0, 0.0, 0.0, 0.25])))

    base_joint_names = ["root_x_axis_joint", "root_y_axis_joint", "root_z_rotation_joint"]
    tilt_joint_name = "head_tilt_joint"
    base_radius = 0.25
    max_forward_speed = 0.5  # m/s, a domestic robot's pace
    max_yaw_rate = 1.5  # rad/s
    max_tilt_step = 0.1  # rad per control step
    tilt_limits = (-0.35, 1.1)  # rad, as in the URDF
    head_joint_height = 0.9  # m, head_tilt_joint's origin in the URDF
    head_camera_offset = (0.03, 0.0, 0.07)  # m, head_camera_joint's origin in the URDF
    laser_mount = (0.255, 0.0, 0.0)  # x, y (m), yaw (rad) of laser_joint on the base, as the URDF

    @property
    def _controller_configs(self):
        base = PDBaseForwardVelControllerConfig(
            self.base_joint_names,
            lower=[-self.max_forward_speed, -self.max_yaw_rate],
            upper=[self.max_forward_speed, self.max_yaw_rate],
            damping=1000,
            force_limit=500,
            normalize_action=False,
        )
        tilt_delta = PDJointPosControllerConfig(
            [self.tilt_joint_name],
            lower=-self.max_tilt_step,
            upper=self.max_tilt_step,
            stiffness=200,
            damping=20,
            force_limit=50,
            use_delta=True,
            normalize_action=False,
        )
        tilt_pos = PDJointPosControllerConfig(
            [self.tilt_joint_name],
            lower=self.tilt_limits[0],
            upper=self.tilt_limits[1],
            stiffness=200,
            damping=20,
            force_limit=50,
            normalize_action=False,
        )
        return dict(
            pd_base_vel_tilt_delta=dict(base=base, tilt=tilt_delta),
            pd_base_vel_tilt_pos=dict(base=base, tilt=tilt_pos),
        )

    def set_action(self, action: torch.Tensor) -> None:
        action = torch.as_tensor(action)
        key = (self.control_mode, action.dtype, action.device)
        if getattr(self, "_bounds", (None,))[0] != key:  # made once, not every step
            space = self.single_action_space
            self._bounds = (
                key,
                *(
                    torch.as_tensor(b, dtype=action.dtype, device=action.device)
                    for b in (space.low, space.high)
                ),
            )
        # clamp keeps NaN, which the base class then refuses (CPU sim, as ManiSkill does)
        super().set_action(torch.clamp(action, *self._bounds[1:]))

    def _after_init(self):
        links = self.robot.links_map
        self.base_link: Link = links["base_link"]
        self.head_link: Link = links["head_link"]
        self.head_camera_link: Link = links["head_camera_link"]
        self.laser_link: Link = links["laser_link"]
        self.charging_contacts_link: Link = links["charging_contacts_link"]
        self.body_link_names = [link.name for link in self.robot.get_links()]

    @property
    def base_pose_2d(self) -> torch.Tensor:
        """(N, 3) x, y, yaw of the base in the world frame (the root sits at the origin)."""
        return self.robot.get_qpos()[:, :3]

    @property
    def head_tilt(self) -> torch.Tensor:
        """(N,) current head tilt in rad, positive looking down."""
        return self.robot.get_qpos()[:, 3]
