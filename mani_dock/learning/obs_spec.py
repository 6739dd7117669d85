"""What a learned policy sees and sends: one record saved in every demonstrations file, policy
file and PPO checkpoint, and compared with `==` wherever two of them meet (PPO + BC, --init-from,
--resume, evaluation)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from mani_dock.learning.envs import resolve_control_mode

SHAPES = ("rgb", "state")


@dataclass(frozen=True)
class ObsSpec:
    control_mode: str | None
    """the robot's controller, so the meaning of a continuous action"""
    discrete: bool = False
    """the paper's discrete action branches instead of continuous [v, omega, tilt]"""
    detection_memory: bool = False
    laser_memory: bool = False
    rgb: tuple[int, ...] = ()
    """(H, W, 3) of the flattened camera image"""
    state: tuple[int, ...] = ()
    """(D,) of the flattened state vector"""

    @classmethod
    def of_space(cls, space, **options) -> ObsSpec:
        """The spec of a flattened {"rgb", "state"} observation space, with `options`."""
        return cls(rgb=tuple(space["rgb"].shape), state=tuple(space["state"].shape), **options)

    def options(self) -> dict:
        """The fields besides the shapes: what a run, a recording or a policy is made with."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in SHAPES}

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> ObsSpec:
        d = {f.name: d[f.name] for f in fields(cls) if f.name in d}
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})

    @classmethod
    def of_saved(cls, payload: dict) -> ObsSpec:
        """The spec a policy file, checkpoint or demonstrations meta holds; files from before the
        spec kept the same facts as option strings and `obs_shapes`, read the same way here."""
        if "obs_spec" in payload:
            return cls.from_dict(payload["obs_spec"])
        options = payload.get("args", payload)

        def flag(name: str) -> bool:
            return str(options.get(name, False)) == "True"

        shapes = payload["obs_shapes"]
        discrete = flag("discrete")
        return cls(
            control_mode=resolve_control_mode(
                options.get("control_mode", "pd_base_vel_tilt_delta"), discrete
            ),
            discrete=discrete,
            detection_memory=flag("detection_memory"),
            laser_memory=flag("laser_memory"),
            rgb=tuple(shapes["rgb"]),
            state=tuple(shapes["state"]),
        )

    def differences(self, other: ObsSpec) -> str:
        """`name: mine != theirs` for every field that differs, comma-separated."""
        return ", ".join(
            f"{f.name}: {getattr(self, f.name)} != {getattr(other, f.name)}"
            for f in fields(self)
            if getattr(self, f.name) != getattr(other, f.name)
        )
