"""PPO for MobileDock-v1 with the paper's shaped reward (or the sparse one), CleanRL style.

    python -m mani_dock.ppo                       # the paper's method: shaped reward, random
                                                  # weights, start curriculum (runs/ppo_paper)
    python -m mani_dock.ppo --reward sparse --exp-name ppo_sparse    # plain PPO, the baseline
    python -m mani_dock.ppo --reward sparse --bc-demos D.npz --bc-coef 0.5 --exp-name ppo_bc
                                                  # PPO + BC, the paper's other baseline
    python -m mani_dock.ppo --exp-name NAME --resume   # continue a killed run (same options)
    python -m mani_dock.ppo --env-id PushCube-v1 --no-curriculum --no-detection-memory \
        --exp-name push_cube                     # the same PPO on any ManiSkill env with rgb

Writes runs/NAME/args.json, runs/NAME/ckpt.pt (everything to resume; the optimizer's moments
in bfloat16 keep it under git's 20 MB, so a run can go on on another machine),
runs/NAME/policy.pt (the policy alone, for `mani_dock.evaluate`) and policy_<step>.pt at every
evaluation, all atomically, videos of the evaluation episodes in runs/NAME/videos and
TensorBoard logs with ManiSkill's names (charts/, losses/, train/, eval/, time/).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import tyro
from torch import nn
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from mani_dock.learning.advantages import gae
from mani_dock.learning.agent import DockingAgent
from mani_dock.learning.curriculum import (
    EASY_DISTANCE,
    FailureWeightedStarts,
    ObstacleCurriculum,
    StartCurriculum,
)
from mani_dock.learning.demos import load_demos, to_branches
from mani_dock.learning.envs import (
    DOCK_ENV_ID,
    DockVectorEnv,
    EnvConfig,
    detection_columns,
    resolve_control_mode,
)
from mani_dock.learning.obs_spec import ObsSpec
from mani_dock.learning.policies import (
    load_policy_file,
    network_options,
    policy_payload,
    saved_near_range,
)
from mani_dock.perception.model import SCORE_THRESHOLD
from mani_dock.runs import (
    arg_strings,
    check_resumed_options,
    check_run_folder,
    compact_optimizer_state,
    pick_device,
    save_atomic,
    seed_everything,
    start_run_folder,
)
from mani_dock.task.actions import DEFAULT_STEPS
from mani_dock.task.dock_env import MAX_EPISODE_STEPS
from mani_dock.task.reward import extrinsic_reward_of_vectors


@dataclass
class Args:
    exp_name: str = "ppo_paper"
    """run name: runs/<exp_name>/"""
    env_id: str = DOCK_ENV_ID
    """MobileDock-v1, or any ManiSkill env with rgb observations, trained on its own reward
    (--reward shaped: its normalized dense one); the options marked MobileDock-v1's then stay off"""
    seed: int = 0
    reward: Literal["shaped", "sparse"] = "shaped"
    """shaped: the paper's extrinsic reward + 1 on docking; sparse: + 1 on docking only"""
    obstacles: int = 0
    """obstacles in a row before the station in the training tasks of --obstacle-envs of the
    envs; with the curriculum they come in once its starts reach the task's full region"""
    obstacle_envs: int | None = None
    """how many of the envs place the obstacles (None: all); the others train obstacle-free"""
    obstacle_curriculum: bool = False
    """the obstacles come in 1.0-1.2 m off the straight line and move onto it (the task's 0-0.2 m)
    as the cluttered envs dock (mani_dock.learning.curriculum.ObstacleCurriculum); needs
    --obstacles and the start curriculum"""
    detector: str = "oracle"
    """who finds the pattern for the reward and the observation"""
    detector_checkpoint: Path | None = None
    """with --detector model, the detector that runs in the training envs (None: the shipped
    models/detector.pt; models/detector_240.pt costs a third of its time per frame)"""
    detector_miss_rate: float = 0.0
    """with --detector oracle, drop each frame's box with this probability, for the reward and the
    observation alike, as a learned detector misses (the shipped one, at its score of 0.8, finds
    83 % of the frames with the pattern that the recipe's policy sees:
    scripts/detector_agreement.py)"""
    discrete: bool = False
    """the paper's discrete actions instead of continuous [v, omega, tilt]"""
    detection_memory: bool = True
    """give the policy the env's memory of its last detection (needed to tell "never seen" from
    "just lost" the station; demonstrations and --init-from policies must match)"""
    near_range_m: float = 0.0
    """> 0: the network also reads the laser's proximity within this range (DockingAgent;
    --init-from policies must match)"""
    laser_memory: bool = False
    """give the policy the env's memory of the last 3 s of scans all round the base, read by
    the proximity branch (needs --near-range-m; demonstrations and --init-from must match)"""
    shield: bool = False
    """train through the laser safety shield (mani_dock.task.shield.LaserShield, with its escape):
    the policy learns what its commands do once shielded; evaluate it with --shield"""
    control_mode: str = "auto"
    """auto: pd_base_vel_tilt_pos (a tilt target: exploration noise does not pile up into a head
    stuck on the floor or ceiling, as with tilt steps) or, with --discrete, the paper's tilt
    steps (pd_base_vel_tilt_delta)"""
    num_envs: int = 4
    """parallel envs: processes on the CPU (4 beat 2 on a 2-core machine), or one GPU batch"""
    num_steps: int = 512
    """rollout length per env per iteration: with 4 envs a batch of 2048 steps (batches of 512
    docked ~20 points less from the 0.1-0.2 m first level; docs/experiments.md)"""
    total_timesteps: int = 358_400
    """the paper's budget: 350k env steps (175 iterations of 2048)"""
    learning_rate: float = 3e-4
    anneal_lr: bool = True
    gamma: float = 0.99
    gae_lambda: float = 0.98
    """GAE's lambda: at 0.98 an advantage weighs a reward 50 steps on by 0.22 (at 0.95 by 0.05),
    which reaches the curve onto the station's normal (three seeds at 0.95 docked 6 points less
    on the mean; docs/experiments.md)"""
    num_minibatches: int = 8
    """of 256 steps each, with the default batch"""
    update_epochs: int = 4
    clip_coef: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float = 0.1
    """stop an update early when the policy moved further than this"""
    eval_every: int = 50
    """iterations between evaluations (0: never)"""
    eval_episodes: int = 4
    capture_video: bool = True
    """record the evaluation episodes (ManiSkill's RecordEpisode) in runs/<exp_name>/videos"""
    bc_demos: tuple[Path, ...] | None = None
    """expert demonstrations (python -m mani_dock.expert --record PATH) for PPO + BC; several
    files are one set"""
    bc_coef: float = 0.0
    """weight of the behaviour-cloning loss added to every PPO minibatch (ML-Agents' strength)"""
    bc_steps: int = 0
    """anneal that weight linearly to 0 over this many env steps (ML-Agents' steps; 0: keep it)"""
    init_from: Path | None = None
    """start a new run from these policy weights (a policy.pt of mani_dock.bc or mani_dock.ppo)
    instead of random ones"""
    privileged_critic: bool = False
    """the critic also reads the robot's true pose at the station (an asymmetric actor-critic;
    the policy never does, and deploys on its sensors alone): an addition to the paper"""
    critic_warmup_iters: int = 0
    """the first iterations fit the critic's head alone on the policy's fixed features and
    leave the policy as it is: a policy from --init-from starts with an untrained critic, whose
    first advantages are noise"""
    runs_dir: Path = Path("runs")
    resume: bool = False
    device: str = "auto"
    sim_backend: str = "auto"
    collision_penalty: float = 0.1
    """subtracted from the shaped reward on a crash: enough to make crashing a loss, small enough
    that it does not teach the policy to stand still (1.0 did: results/fig5_cpu_attempts.json)"""
    reward_max_steps: int = MAX_EPISODE_STEPS
    """Max_s of the shaped reward (eq. 3 pays at most 1/Max_s a step): by default the evaluation's
    1000-step limit; the paper's was its 5k-step training episodes"""
    curriculum: bool = True
    """start training episodes close to and facing the station, widening to the full start
    region as the policy docks (mani_dock.learning.curriculum); evaluation uses the full one"""
    curriculum_demote_at: float = 0.2
    """the curriculum also steps back a level when at most this share of a level's last 20
    training episodes docked (0: it only widens, as runs before this default did)"""
    curriculum_first_distance: tuple[float, float] = EASY_DISTANCE
    """the curriculum's first level: starts this far (m) from the docked pose, facing the
    station, where the untrained policy docks by chance (scripts/random_docking.py)"""
    failure_weighted_starts: bool = False
    """once the curriculum reaches the full region, draw training starts more often from the
    region's cells (distance x bearing) the policy fails from
    (mani_dock.learning.curriculum.FailureWeightedStarts); needs the curriculum"""
    train_episode_steps: int = 300
    """step limit of training episodes (evaluation keeps the paper's 1000 steps = 100 s)"""
    env_kwargs: dict[str, int] = field(default_factory=dict)
    """extra MobileDock-v1 kwargs, e.g. max_episode_steps for quick tests"""


# MobileDock-v1's own options, with their off values: another --env-id refuses them changed
DOCK_ONLY_ARGS = dict(
    obstacles=0,
    obstacle_envs=None,
    obstacle_curriculum=False,
    detector="oracle",
    detector_checkpoint=None,
    detector_miss_rate=0.0,
    discrete=False,
    detection_memory=False,
    near_range_m=0.0,
    laser_memory=False,
    shield=False,
    collision_penalty=0.1,
    reward_max_steps=MAX_EPISODE_STEPS,
    curriculum=False,
    curriculum_first_distance=EASY_DISTANCE,
    failure_weighted_starts=False,
    train_episode_steps=300,
)


# what a resumed run may change: how long it goes on, how it is watched, where it runs; every
# other option is the run's and is refused on --resume if it differs
RESUMABLE_ARGS = (
    "resume",
    "total_timesteps",
    "eval_every",
    "eval_episodes",
    "capture_video",
    "device",
    "runs_dir",
    "exp_name",
)


def bc_strength(coef: float, anneal_steps: int, global_step: int) -> float:
    """The BC loss weight after `global_step` env steps: `coef`, falling linearly to 0 at
    `anneal_steps` (0: constant), as ML-Agents' behavioral_cloning strength and steps."""
    if not anneal_steps:
        return coef
    return coef * max(0.0, 1.0 - global_step / anneal_steps)


def evaluate(agent: DockingAgent, env: DockVectorEnv, episodes: int, seed: int, device) -> dict:
    """Deterministic policy, `episodes` full episodes; ManiSkill's eval metrics."""
    obs, results = env.reset(seed), []
    while len(results) < episodes:
        with torch.no_grad():
            action, *_ = agent.act(obs, deterministic=True)
        out = env.step(action)
        obs = out["obs"]
        results += out["episodes"]
    return {k: float(np.mean([r[k] for r in results[:episodes]])) for k in results[0]}


def run_options(args: Args) -> dict[str, str]:
    """The options saved beside a run and compared on --resume; with --detector model also the
    score its boxes count from (a constant, not an option, but it shapes the reward)."""
    options = arg_strings(args)
    if args.detector == "model":
        options["detector_threshold"] = str(SCORE_THRESHOLD)
    return options


def env_config(args: Args, control_mode: str) -> EnvConfig:
    """The envs a run trains and evaluates in (the training ones then cut episodes shorter)."""
    dock = args.env_id == DOCK_ENV_ID
    kwargs = (
        {"collision_penalty": args.collision_penalty, "reward_max_steps": args.reward_max_steps}
        if dock
        else {}
    )
    if args.detector == "model":
        kwargs["detector_kwargs"] = {"score_threshold": SCORE_THRESHOLD}
        if args.detector_checkpoint is not None:
            kwargs["detector_kwargs"]["checkpoint"] = str(args.detector_checkpoint)
    if args.detector_miss_rate:
        kwargs["detector_kwargs"] = {"miss_rate": args.detector_miss_rate}
    return EnvConfig(
        env_id=args.env_id,
        num_envs=args.num_envs,
        obstacles=args.obstacles,
        detector=args.detector,
        discrete=args.discrete,
        control_mode=control_mode,
        detection_memory=args.detection_memory,
        laser_memory=args.laser_memory,
        shield=args.shield,
        privileged=args.privileged_critic,
        reward_mode="normalized_dense" if args.reward == "shaped" else "sparse",
        sim_backend=args.sim_backend,
        env_kwargs=kwargs | args.env_kwargs,
    )


def main(args: Args) -> dict:
    if args.num_envs <= 0 or args.num_steps <= 0 or args.total_timesteps <= 0:
        raise SystemExit("--num-envs, --num-steps and --total-timesteps must be positive")
    batch = args.num_envs * args.num_steps
    if batch % args.num_minibatches:
        raise SystemExit(
            f"num_envs * num_steps ({batch}) must divide into {args.num_minibatches} minibatches"
        )
    if (args.bc_demos is None) != (args.bc_coef == 0):
        raise SystemExit("behaviour cloning needs both --bc-demos PATH and --bc-coef > 0")
    if args.collision_penalty < 0 or args.train_episode_steps <= 0:
        raise SystemExit("--collision-penalty must be >= 0 and --train-episode-steps positive")
    if args.reward_max_steps <= 0:
        raise SystemExit(f"--reward-max-steps must be positive, got {args.reward_max_steps}")
    if args.init_from is not None and args.privileged_critic:
        raise SystemExit("--privileged-critic trains its critic from scratch: not with --init-from")
    if args.privileged_critic and args.env_id != DOCK_ENV_ID:
        raise SystemExit(f"--privileged-critic reads MobileDock-v1's dock_pose: not {args.env_id}")
    if args.init_from is not None and args.resume:
        raise SystemExit("--init-from starts a new run; --resume continues one from its ckpt")
    if args.bc_steps < 0:
        raise SystemExit(f"--bc-steps must be >= 0, got {args.bc_steps}")
    if args.total_timesteps < batch:
        raise SystemExit(
            f"--total-timesteps {args.total_timesteps} is less than one iteration "
            f"(num_envs * num_steps = {batch}): nothing would be trained"
        )
    for name in ("learning_rate", "clip_coef", "max_grad_norm", "target_kl"):
        if not getattr(args, name) > 0:
            raise SystemExit(f"--{name.replace('_', '-')} must be > 0, got {getattr(args, name)}")
    if not (0 < args.gamma <= 1 and 0 <= args.gae_lambda <= 1):
        raise SystemExit(
            f"--gamma must be in (0, 1] and --gae-lambda in [0, 1], got "
            f"{args.gamma}, {args.gae_lambda}"
        )
    if args.ent_coef < 0 or args.vf_coef < 0 or args.update_epochs < 1:
        raise SystemExit("--ent-coef and --vf-coef must be >= 0 and --update-epochs >= 1")
    if args.obstacle_envs is not None and not args.obstacles:
        raise SystemExit("--obstacle-envs says which envs place --obstacles: it needs --obstacles")
    if args.obstacle_envs is not None and not 0 <= args.obstacle_envs <= args.num_envs:
        raise SystemExit(
            f"--obstacle-envs must be in [0, --num-envs {args.num_envs}], got {args.obstacle_envs}"
        )
    if args.obstacle_curriculum and not (args.obstacles and args.curriculum):
        raise SystemExit("--obstacle-curriculum moves --obstacles in after the start curriculum")
    try:  # the curriculum's own checks, before any work
        StartCurriculum(demote_at=args.curriculum_demote_at)
    except ValueError as error:
        raise SystemExit(f"--curriculum-demote-at must be in [0, promote_at): {error}") from None
    try:
        StartCurriculum(first_distance=args.curriculum_first_distance)
    except ValueError as error:
        raise SystemExit(f"--curriculum-first-distance: {error}") from None
    if args.curriculum_first_distance != EASY_DISTANCE and not args.curriculum:
        raise SystemExit("--curriculum-first-distance needs the start curriculum (--curriculum)")
    if args.failure_weighted_starts and (args.obstacles or not args.curriculum):
        raise SystemExit(
            "--failure-weighted-starts take over from the start curriculum on obstacle-free "
            "tasks: they need --curriculum and no --obstacles"
        )
    if args.curriculum_demote_at and args.failure_weighted_starts:
        raise SystemExit(
            "--failure-weighted-starts draw the starts once the curriculum is done, and "
            "--curriculum-demote-at would step it back: add --curriculum-demote-at 0"
        )
    if args.bc_coef < 0:
        raise SystemExit(f"--bc-coef must be >= 0, got {args.bc_coef}")
    if args.critic_warmup_iters < 0:
        raise SystemExit(f"--critic-warmup-iters must be >= 0, got {args.critic_warmup_iters}")
    if args.near_range_m < 0:
        raise SystemExit(f"--near-range-m must be >= 0, got {args.near_range_m}")
    if args.laser_memory and args.near_range_m <= 0:
        raise SystemExit("--laser-memory feeds the proximity branch: it needs --near-range-m")
    if args.detector_checkpoint is not None:
        if args.detector != "model":
            raise SystemExit(
                "--detector-checkpoint is the model detector's: it needs --detector model"
            )
        if not args.detector_checkpoint.is_file():
            raise SystemExit(f"--detector-checkpoint: no detector at {args.detector_checkpoint}")
    if not 0.0 <= args.detector_miss_rate < 1.0:
        raise SystemExit(f"--detector-miss-rate must be in [0, 1), got {args.detector_miss_rate}")
    if args.detector_miss_rate and args.detector != "oracle":
        raise SystemExit("--detector-miss-rate drops the oracle's boxes: needs --detector oracle")
    dock = args.env_id == DOCK_ENV_ID
    if not dock:
        for name, off in DOCK_ONLY_ARGS.items():
            if getattr(args, name) != off:
                flag = name.replace("_", "-")
                hint = f"--no-{flag}" if isinstance(off, bool) else f"--{flag} {off}"
                raise SystemExit(f"--{flag} is MobileDock-v1's: for --env-id {args.env_id} {hint}")
        if args.bc_demos is not None:
            raise SystemExit("--bc-demos are the docking expert's: MobileDock-v1 only")
    run = args.runs_dir / args.exp_name
    ckpt_path = run / "ckpt.pt"
    check_run_folder(ckpt_path, args.resume, "a new --exp-name")
    device = pick_device(args.device)
    seed_everything(args.seed)
    state = None
    if args.resume:  # check the run before starting any env
        state = torch.load(ckpt_path, map_location=device, weights_only=True)
        # a key older runs lack was at its default then: the threshold today's, the
        # curriculum's stepping back off
        older = run_options(Args()) | {
            "detector_threshold": str(SCORE_THRESHOLD),
            "curriculum_demote_at": "0.0",
        }
        check_resumed_options(state["args"], run_options(args), RESUMABLE_ARGS, older)
    control_mode = resolve_control_mode(args.control_mode, args.discrete, args.env_id)
    # this run's observations and actions; the shapes come from the env once it is made
    wanted = ObsSpec(control_mode, args.discrete, args.detection_memory, args.laser_memory)
    init = None
    if args.init_from is not None:
        init = load_policy_file(args.init_from, device)
        made = ObsSpec.of_saved(init)
        near = saved_near_range(init["args"])
        if replace(made, rgb=(), state=()) != wanted or near != args.near_range_m:
            raise SystemExit(
                f"--init-from {args.init_from} was made with other observations or network: "
                f"{replace(made, rgb=(), state=()).differences(wanted) or ''}"
                f"{'' if near == args.near_range_m else f' near_range_m: {near}'}"
            )
    demos = load_demos(args.bc_demos, device) if args.bc_demos is not None else None
    if demos is not None:
        # continuous demonstrations serve the discrete branches too (to_branches)
        recorded = replace(ObsSpec.from_dict(demos["meta"]["obs_spec"]), rgb=(), state=())
        if recorded.control_mode != control_mode:
            raise SystemExit(
                f"--bc-demos hold {recorded.control_mode} actions; this run uses "
                f"{control_mode} (pass --control-mode {recorded.control_mode})"
            )
        if recorded != replace(wanted, discrete=False):
            raise SystemExit(
                "--bc-demos were recorded with other observations: "
                + recorded.differences(replace(wanted, discrete=False))
            )
    config = env_config(args, control_mode)
    train_kwargs = (
        {"max_episode_steps": args.train_episode_steps} if dock else {}
    ) | config.env_kwargs
    envs = DockVectorEnv(EnvConfig(**{**asdict(config), "env_kwargs": train_kwargs}), device)
    eval_config = EnvConfig(
        **{
            **asdict(config),
            "num_envs": 1,
            "video_dir": str(run / "videos") if args.capture_video else None,
        }
    )
    eval_envs = DockVectorEnv(eval_config, device) if args.eval_every else None
    obs_space = envs.single_observation_space
    image_hw = tuple(obs_space["rgb"].shape[:2])
    agent = DockingAgent(
        image_hw,
        obs_space["state"].shape[0],
        envs.single_action_space,
        **network_options(
            args.near_range_m,
            args.laser_memory,
            obs_space["state"].shape[0],
            args.privileged_critic,
        ),
    ).to(device)
    spec = ObsSpec.of_space(obs_space, **wanted.options())
    if demos is not None:
        recorded = ObsSpec.from_dict(demos["meta"]["obs_spec"])
        if recorded != replace(spec, discrete=False):
            raise SystemExit(
                "--bc-demos observations differ from the env's: "
                + recorded.differences(replace(spec, discrete=False))
            )
        if args.discrete:
            demos["actions"] = to_branches(demos["actions"], torch.tensor(DEFAULT_STEPS))
    if init is not None:
        if ObsSpec.of_saved(init) != spec:
            raise SystemExit(
                "--init-from: policy observations differ from the env's: "
                + ObsSpec.of_saved(init).differences(spec)
            )
        agent.load_state_dict(init["agent"])
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)
    curriculum = (
        StartCurriculum(
            demote_at=args.curriculum_demote_at, first_distance=args.curriculum_first_distance
        )
        if args.curriculum
        else None
    )
    obstacle_curriculum = ObstacleCurriculum() if args.obstacle_curriculum else None
    starts = FailureWeightedStarts(seed=args.seed) if args.failure_weighted_starts else None
    iterations = args.total_timesteps // batch
    start_iteration, global_step = 0, 0
    if state is not None:
        if ObsSpec.of_saved(state) != spec:
            raise SystemExit(
                "--resume: checkpoint observations differ from the env's: "
                + ObsSpec.of_saved(state).differences(spec)
            )
        agent.load_state_dict(state["agent"])
        optimizer.load_state_dict(state["optimizer"])
        start_iteration, global_step = state["iteration"], state["global_step"]
        torch.set_rng_state(state["torch_rng"])
        if curriculum is not None and state.get("curriculum") is not None:
            curriculum.load_state_dict(state["curriculum"])
        if obstacle_curriculum is not None:
            obstacle_curriculum.load_state_dict(state["obstacle_curriculum"])
        if starts is not None:
            starts.load_state_dict(state["starts"])
        print(f"resuming {run} at iteration {start_iteration} ({global_step} steps)", flush=True)
    else:
        start_run_folder(run, run_options(args))
    writer = SummaryWriter(str(run), purge_step=global_step)
    obstacle_envs = args.num_envs if args.obstacle_envs is None else args.obstacle_envs

    def place_obstacles() -> None:
        # where and whether obstacles stand, in the order the env's checks allow: a row
        # needs the full region's starts
        full = curriculum is None or curriculum.level == curriculum.levels
        enabled = [i < obstacle_envs and full for i in range(args.num_envs)]
        if args.obstacles and not full:
            envs.set_obstacles_enabled(enabled)
        if curriculum is not None:
            envs.set_task("set_start_ranges", **curriculum.ranges())
        if obstacle_curriculum is not None:
            envs.set_task("set_obstacle_offset", obstacle_curriculum.offset())
        if args.obstacles and full:
            envs.set_obstacles_enabled(enabled)

    place_obstacles()
    start_cells: list[int | None] = [None] * args.num_envs  # where each env's episode began
    next_cell: int | None = None  # where the envs' next resets begin (failure-weighted starts)

    def draw_start_cell() -> None:
        nonlocal next_cell
        next_cell, side = starts.draw()
        envs.set_task("set_start_ranges", **starts.ranges(next_cell, side))

    if starts is not None and curriculum.level == curriculum.levels:
        draw_start_cell()
        start_cells = [next_cell] * args.num_envs

    n, t_len = args.num_envs, args.num_steps
    # what the robot saw each step, whatever the reward: the paper's phases (the pattern kept in
    # sight, approached, docked) show in these before a policy docks
    if dock:
        det_cols = slice(*detection_columns(envs.task_attr("lidar").beams))
        reward_terms = (
            tuple(obs_space["rgb"].shape[1::-1]),
            envs.task_attr("max_pattern_area"),
            envs.task_attr("reward_max_steps"),
        )
    detected, extrinsic = (torch.zeros((t_len, n), device=device) for _ in range(2))
    rgb_buf = torch.zeros((t_len, n, *obs_space["rgb"].shape), dtype=torch.uint8, device=device)
    state_buf = torch.zeros((t_len, n, obs_space["state"].shape[0]), device=device)
    # the critic's privileged input, when it has one (0 columns otherwise)
    privileged_buf = torch.zeros((t_len, n, agent.privileged_dim), device=device)
    act_shape = envs.single_action_space.shape
    actions = torch.zeros((t_len, n, *act_shape), device=device)
    logprobs, rewards, dones, values, final_values = (
        torch.zeros((t_len, n), device=device) for _ in range(5)
    )
    obs = envs.reset(
        args.seed + start_iteration * 7919
    )  # a fresh, reproducible start on resume too
    next_done = torch.zeros(n, device=device)
    recent: list[dict] = []
    bar = tqdm(
        range(start_iteration, iterations), initial=start_iteration, total=iterations, unit="it"
    )
    t0 = time.perf_counter()
    for iteration in bar:
        t_rollout = time.perf_counter()
        if args.anneal_lr:
            optimizer.param_groups[0]["lr"] = args.learning_rate * (1 - iteration / iterations)
        for step in range(t_len):
            rgb_buf[step], state_buf[step], dones[step] = obs["rgb"], obs["state"], next_done
            if agent.privileged_dim:
                privileged_buf[step] = obs["privileged"]
            resets_begin_in = next_cell  # an env that ends its episode this step restarts here
            with torch.no_grad():
                action, logp, _, value = agent.act(obs)
            actions[step], logprobs[step], values[step] = action, logp, value
            out = envs.step(agent.env_action(action))
            obs, rewards[step] = out["obs"], out["reward"]
            if dock:
                seen = out["final_obs"]["state"][:, det_cols]  # what this step's reward was of
                detected[step] = seen[:, 0]
                extrinsic[step] = extrinsic_reward_of_vectors(seen, *reward_terms)
            next_done = (out["terminated"] | out["truncated"]).float()
            cut = out["truncated"] & ~out["terminated"]  # a time limit: the episode goes on
            final_values[step] = 0.0
            if cut.any():
                with torch.no_grad():
                    last = {k: v[cut] for k, v in out["final_obs"].items()}
                    final_values[step, cut] = agent.value(last)
            for ep in out["episodes"]:
                recent = (recent + [ep])[-50:]
                for key in ("return", "episode_len", "success_once", "fail_once"):
                    if key in ep:
                        writer.add_scalar(f"train/{key}", ep[key], global_step)
                timed_out = not (ep.get("success_once") or ep.get("fail_once"))
                writer.add_scalar("train/timed_out", float(timed_out), global_step)
                if ep.get("obstacles_placed"):  # the cluttered envs' episodes, apart
                    for key in ("success_once", "fail_once"):
                        writer.add_scalar(f"train_obstacles/{key}", ep[key], global_step)
                    if obstacle_curriculum is not None and obstacle_curriculum.record(
                        ep["success_once"] > 0
                    ):
                        place_obstacles()
                if curriculum is not None and curriculum.record(ep["success_once"] > 0):
                    place_obstacles()
            if starts is not None and out["episodes"]:
                ended = torch.nonzero(next_done).flatten().tolist()
                if len(ended) != len(out["episodes"]):
                    raise RuntimeError(f"{len(ended)} envs ended, {len(out['episodes'])} reported")
                for i, ep in zip(ended, out["episodes"], strict=True):
                    if start_cells[i] is not None:
                        starts.record(start_cells[i], ep["success_once"] > 0)
                    start_cells[i] = resets_begin_in
                if curriculum.level == curriculum.levels:
                    draw_start_cell()
            global_step += n
        t_update = time.perf_counter()
        with torch.no_grad():
            advantages, returns = gae(
                rewards,
                values,
                dones,
                agent.value(obs),
                next_done,
                final_values,
                args.gamma,
                args.gae_lambda,
            )
        b_rgb, b_state = rgb_buf.flatten(0, 1), state_buf.flatten(0, 1)
        b_privileged = privileged_buf.flatten(0, 1)
        b_actions, b_logprobs = actions.flatten(0, 1), logprobs.flatten(0, 1)
        b_adv, b_returns, b_values = advantages.flatten(), returns.flatten(), values.flatten()
        mb = batch // args.num_minibatches
        bc_weight = bc_strength(args.bc_coef, args.bc_steps, global_step)
        clipfracs = []
        warmup = iteration < args.critic_warmup_iters
        for _ in range(args.update_epochs):
            order = torch.randperm(batch, device=device)
            for start in range(0, batch, mb):
                idx = order[start : start + mb]
                minibatch = {"rgb": b_rgb[idx], "state": b_state[idx]}
                if agent.privileged_dim:
                    minibatch["privileged"] = b_privileged[idx]
                if warmup:
                    newvalue = agent.value(minibatch, detach_features=True)
                else:
                    _, newlogp, entropy, newvalue = agent.act(
                        minibatch, b_actions[idx].long() if args.discrete else b_actions[idx]
                    )
                v_loss = 0.5 * ((newvalue - b_returns[idx]) ** 2).mean()
                loss = args.vf_coef * v_loss
                if not warmup:
                    logratio = newlogp - b_logprobs[idx]
                    ratio = logratio.exp()
                    with torch.no_grad():
                        approx_kl = ((ratio - 1) - logratio).mean()
                        clipfracs.append(
                            ((ratio - 1.0).abs() > args.clip_coef).float().mean().item()
                        )
                    adv = b_adv[idx]
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                    pg_loss = torch.max(
                        -adv * ratio, -adv * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)
                    ).mean()
                    loss = loss + pg_loss - args.ent_coef * entropy.mean()
                    if demos is not None:
                        d = torch.randint(len(demos["actions"]), (mb,), device=device)
                        bc_loss = agent.bc_loss(
                            {"rgb": demos["rgb"][d], "state": demos["state"][d]},
                            demos["actions"][d],
                        )
                        loss = loss + bc_weight * bc_loss
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()
            if not warmup and args.target_kl and approx_kl > args.target_kl:
                break
        # new observation statistics only between updates, so each update's ratios are exact
        agent.update_norms({"state": b_state, "privileged": b_privileged})
        var_y = b_returns.var()
        explained = float("nan") if var_y == 0 else 1 - (b_returns - b_values).var() / var_y
        if dock:
            writer.add_scalar("train/detected", detected.mean().item(), global_step)
            writer.add_scalar("train/extrinsic_reward", extrinsic.mean().item(), global_step)
        writer.add_scalar("charts/learning_rate", optimizer.param_groups[0]["lr"], global_step)
        if curriculum is not None:
            writer.add_scalar("charts/curriculum_level", curriculum.level, global_step)
        if starts is not None:
            for cell, weight in enumerate(starts.weights()):
                writer.add_scalar(f"starts/weight_cell{cell}", weight, global_step)
        if obstacle_curriculum is not None:
            level = obstacle_curriculum.level
            writer.add_scalar("charts/obstacle_curriculum_level", level, global_step)
        writer.add_scalar("losses/value_loss", v_loss.item(), global_step)
        writer.add_scalar("losses/explained_variance", float(explained), global_step)
        writer.add_scalar("charts/critic_warmup", float(warmup), global_step)
        if not warmup:
            writer.add_scalar("losses/policy_loss", pg_loss.item(), global_step)
            writer.add_scalar("losses/entropy", entropy.mean().item(), global_step)
            writer.add_scalar("losses/approx_kl", approx_kl.item(), global_step)
            writer.add_scalar("losses/clipfrac", float(np.mean(clipfracs)), global_step)
        if demos is not None and not warmup:
            writer.add_scalar("losses/bc_loss", bc_loss.item(), global_step)
            writer.add_scalar("charts/bc_weight", bc_weight, global_step)
        writer.add_scalar("time/rollout_time", t_update - t_rollout, global_step)
        writer.add_scalar("time/update_time", time.perf_counter() - t_update, global_step)
        writer.add_scalar("time/rollout_fps", batch / (t_update - t_rollout), global_step)
        sps = (global_step - start_iteration * batch) / (time.perf_counter() - t0)
        writer.add_scalar("time/steps_per_s", sps, global_step)
        success = np.mean([r.get("success_once", 0.0) for r in recent]) if recent else float("nan")
        bar.set_postfix(
            steps=global_step,
            sps=f"{sps:.0f}",
            success=f"{success:.2f}",
            **({"level": curriculum.level} if curriculum is not None else {}),
        )
        evaluated = eval_envs is not None and (iteration + 1) % args.eval_every == 0
        if evaluated:
            metrics = evaluate(agent, eval_envs, args.eval_episodes, 10**6 + iteration, device)
            for key, value in metrics.items():
                writer.add_scalar(f"eval/{key}", value, global_step)
            print(
                json.dumps(dict(iteration=iteration + 1, global_step=global_step, **metrics)),
                flush=True,
            )
        saved_args = run_options(args)
        payload = policy_payload(agent, saved_args, spec)
        save_atomic(run / "policy.pt", payload)
        if evaluated:  # the evaluated weights stay, as ManiSkill keeps ckpt_<iteration>.pt
            save_atomic(run / f"policy_{global_step}.pt", payload)
        save_atomic(
            ckpt_path,
            dict(
                agent=agent.state_dict(),
                optimizer=compact_optimizer_state(optimizer.state_dict()),
                iteration=iteration + 1,
                global_step=global_step,
                torch_rng=torch.get_rng_state(),
                args=saved_args,
                obs_spec=spec.to_dict(),
                curriculum=curriculum.state_dict() if curriculum is not None else None,
                obstacle_curriculum=(
                    obstacle_curriculum.state_dict() if obstacle_curriculum is not None else None
                ),
                starts=starts.state_dict() if starts is not None else None,
            ),
        )
    writer.close()
    envs.close()
    if eval_envs is not None:
        eval_envs.close()
    summary = dict(run=str(run), global_step=global_step, iterations=iterations)
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main(tyro.cli(Args))
    sys.exit(0)
