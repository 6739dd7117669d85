"""The paper's evaluation (section 3.3): N docking tasks of 100 s each, recording where the robot
started relative to the station, how long it took and whether it docked.

    python -m mani_dock.evaluate --checkpoint runs/ppo_paper/policy.pt --episodes 3000 --obstacles 2
    python -m mani_dock.evaluate --policy align-and-drive --detector classical --episodes 200
    python -m mani_dock.evaluate --policy expert --episodes 200
    python -m mani_dock.evaluate --checkpoint models/bc_sd.pt --episodes 3000 --workers 2

Writes OUT/episodes.csv (one row per task, appended as it goes: a killed run resumes where it
stopped, and a larger --episodes extends a finished one; --workers K runs the tasks in K
processes, each task the same as in one), OUT/heatmap.png (the paper's Fig. 6:
success by initial distance x orientation), OUT/summary.json, and prints a line per task and,
last, a JSON summary with episodes, success_rate, mean_time_s (docked tasks) and
collision_rate.
"""

from __future__ import annotations

import json
import multiprocessing
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import gymnasium as gym
import numpy as np
import torch
import tyro

from mani_dock.learning.envs import EnvConfig, make_dock_env
from mani_dock.learning.evaluation import (
    append_episode,
    plot_heatmap,
    read_episodes,
    start_geometry,
    summarize,
    write_episodes,
)
from mani_dock.learning.policies import make_policy
from mani_dock.paths import SHIPPED_DETECTOR
from mani_dock.perception.model import SCORE_THRESHOLD
from mani_dock.runs import file_digest, folder_lock, write_json_atomic
from mani_dock.task.dock_env import CONTROL_FREQ, TASK_REVISION
from mani_dock.task.odometry import check_noise

# the model detector's threshold of every evaluation folder that does not record one
LEGACY_SCORE_THRESHOLD = 0.5


@dataclass
class Args:
    policy: Literal["ppo", "expert", "align-and-drive"] = "ppo"
    """ppo: a trained policy (--checkpoint); expert: the privileged planner; align-and-drive:
    the classical detector-driven controller"""
    checkpoint: Path | None = None
    """policy file: models/ppo_shield.pt, runs/NAME/policy.pt or runs/NAME/ckpt.pt"""
    episodes: int = 100
    """docking tasks (the paper ran 3000 per scenario)"""
    obstacles: int = 0
    """obstacles between the start and the station (the paper's second scenario: 2)"""
    seed: int = 0
    """task i is the episode reset with seed + i"""
    detector: Literal["oracle", "model", "classical"] = "oracle"
    """who finds the pattern for ppo and align-and-drive (the expert needs none)"""
    detector_checkpoint: Path = SHIPPED_DETECTOR
    """the fine-tuned detector, for --detector model"""
    detector_threshold: float = SCORE_THRESHOLD
    """the lowest score of --detector model that counts as the pattern"""
    shield: bool = False
    """drive through the laser safety shield (`mani_dock.task.shield.LaserShield`): a command
    that would hit what the laser has seen becomes the nearest one that does not"""
    shield_margin: float = 0.01
    """m the shield keeps between the base and what the laser has seen"""
    odometry_noise: tuple[float, float] = (0.0, 0.0)
    """drift of the wheel odometry that places the laser memory's and the shield's scans:
    standard deviations of the distance (m per m) and turn (rad per rad) scale errors"""
    furniture: int = 6
    time_limit_s: float = 100.0
    """seconds per task (the paper's 100 s)"""
    out: Path | None = None
    """results folder (default results/eval/<policy>_<detector>[_shield][_sampled]_obstacles<K>)"""
    videos: int = 0
    """record the first this many tasks as videos in OUT/videos (ManiSkill's RecordEpisode)"""
    sample_actions: bool = False
    """act by drawing from the trained policy's distribution, as in training (clipped to the
    action box, seeded by the task), not by its mean; ML-Agents, which the paper trained with,
    samples at inference unless told to be deterministic"""
    device: str = "cpu"
    workers: int = 1
    """processes running tasks side by side, one env each (task i is the same in any of them)"""


def _check(args: Args) -> Path:
    if args.episodes <= 0:
        raise SystemExit(f"--episodes must be positive, got {args.episodes}")
    if not 0 < args.time_limit_s <= 100.0:
        raise SystemExit(f"--time-limit-s must be in (0, 100], got {args.time_limit_s}")
    if args.obstacles < 0 or args.furniture < 0 or args.videos < 0:
        raise SystemExit("--obstacles, --furniture and --videos must be >= 0")
    if not 0 <= args.shield_margin < 0.5:
        raise SystemExit(f"--shield-margin must be in [0, 0.5) m, got {args.shield_margin}")
    try:
        check_noise(args.odometry_noise)
    except ValueError as error:
        raise SystemExit(f"--{error}") from None
    if args.workers < 1:
        raise SystemExit(f"--workers must be >= 1, got {args.workers}")
    if args.workers > 1 and args.videos:
        raise SystemExit("--videos records from one process: use --workers 1")
    if args.checkpoint is not None and not Path(args.checkpoint).is_file():
        raise SystemExit(f"policy checkpoint {args.checkpoint} does not exist")
    if not 0.0 <= args.detector_threshold <= 1.0:
        raise SystemExit(f"--detector-threshold must be in [0, 1], got {args.detector_threshold}")
    if args.detector == "model" and not Path(args.detector_checkpoint).is_file():
        raise SystemExit(f"--detector model: no detector checkpoint at {args.detector_checkpoint}")
    name = "expert" if args.policy == "expert" else f"{args.policy}_{args.detector}"
    if args.policy == "ppo" and args.checkpoint is not None:
        name = f"{Path(args.checkpoint).stem}_{args.detector}"
    how = ("_shield" if args.shield else "") + ("_sampled" if args.sample_actions else "")
    return args.out or Path("results/eval") / f"{name}{how}_obstacles{args.obstacles}"


def shield_entry(margin_m: float) -> str:
    """The shield as `config.json` keeps it, e.g. "margin 0.01 m, escape, aside for the station"
    (the shield with its escape, standing aside only for the station's returns: the only one
    there is; folders of earlier shields do not resume)."""
    return f"margin {margin_m} m, escape, aside for the station"


def parse_shield_entry(entry: str | None) -> tuple[bool, float]:
    """(on, margin m) from a `shield_entry` string; None (no entry): no shield."""
    if entry is None:
        return False, Args.shield_margin
    match = re.fullmatch(r"margin ([0-9.]+) m, escape, aside for the station", entry)
    if match is None:
        example = shield_entry(0.01)
        raise ValueError(f"unreadable shield entry {entry!r}: expected e.g. {example!r}")
    return True, float(match[1])


def _config(args: Args) -> dict:
    """What makes two runs the same evaluation (a resumed run must match it): the options and
    the contents of the weights used, so a retrained model under the same name starts afresh."""
    keys = ("policy", "checkpoint", "obstacles", "seed", "detector", "furniture", "time_limit_s")
    config = {k: str(getattr(args, k)) for k in keys}
    # tasks changed in revision 2 (bounded actions, every obstacle placed, odometry): a folder
    # of older tasks is another evaluation
    config["task_revision"] = str(TASK_REVISION)
    if any(args.odometry_noise):
        config["odometry_noise"] = str(tuple(args.odometry_noise))
    if args.policy == "expert":
        config["detector"] = "none"
    if args.shield:  # only then: folders from before the option stay resumable
        config["shield"] = shield_entry(args.shield_margin)
    if args.sample_actions:  # likewise
        config["actions"] = "sampled"
    if args.checkpoint is not None:
        config["checkpoint_sha256"] = file_digest(args.checkpoint)
    if args.detector == "model":
        config["detector_sha256"] = file_digest(args.detector_checkpoint)
        if args.detector_threshold != LEGACY_SCORE_THRESHOLD:  # older folders ran at 0.5
            config["detector_threshold"] = str(args.detector_threshold)
    return config


def config_difference(saved: dict, config: dict) -> dict:
    """{key: (saved, new)} where two `_config`s differ; empty when they are the same
    evaluation. The weights count by their digest: a copy of the checkpoint under another path
    (a run's policy.pt shipped as models/...) resumes the folder."""
    keys = set(saved) | set(config)
    digest = saved.get("checkpoint_sha256")
    if digest is not None and digest == config.get("checkpoint_sha256"):
        keys.discard("checkpoint")
    return {k: (saved.get(k), config.get(k)) for k in sorted(keys) if saved.get(k) != config.get(k)}


def args_from_config(config: dict, **overrides) -> Args:
    """The options a folder's `config.json` (`_config`) records, as `Args` (and `overrides`,
    e.g. the detector checkpoint, which the config keeps only as a digest)."""
    revision = config.get("task_revision", "1")
    if revision != str(TASK_REVISION):
        raise ValueError(f"an evaluation of task revision {revision}, not {TASK_REVISION}")
    shield, margin = parse_shield_entry(config.get("shield"))
    noise = config.get("odometry_noise")
    options = dict(
        policy=config["policy"],
        checkpoint=None if config["checkpoint"] == "None" else Path(config["checkpoint"]),
        obstacles=int(config["obstacles"]),
        seed=int(config["seed"]),
        # the expert's folders say "none": it runs without one
        detector=Args.detector if config["detector"] == "none" else config["detector"],
        furniture=int(config["furniture"]),
        time_limit_s=float(config["time_limit_s"]),
        detector_threshold=float(config.get("detector_threshold", LEGACY_SCORE_THRESHOLD)),
        shield=shield,
        shield_margin=margin,
        sample_actions=config.get("actions") == "sampled",
        odometry_noise=tuple(json.loads(noise.replace("(", "[").replace(")", "]")))
        if noise
        else Args.odometry_noise,
    )
    return Args(**{**options, **overrides})


def make_env(args: Args, policy, out: Path, detector: str) -> gym.Env:
    steps = round(CONTROL_FREQ * args.time_limit_s)
    kwargs = dict(
        furniture=args.furniture, max_episode_steps=steps, odometry_noise=args.odometry_noise
    )
    if detector == "model":
        kwargs["detector_kwargs"] = dict(
            checkpoint=str(args.detector_checkpoint), score_threshold=args.detector_threshold
        )
    reward_mode = "sparse" if detector == "none" else "normalized_dense"
    config = EnvConfig(
        num_envs=1,
        obstacles=args.obstacles,
        reward_mode=reward_mode,
        detector=detector,
        discrete=policy.discrete,
        control_mode=policy.control_mode,
        detection_memory=getattr(policy, "detection_memory", False),
        laser_memory=getattr(policy, "laser_memory", False),
        video_dir=str(out / "videos") if args.videos else None,
        shield=args.shield,
        shield_margin=args.shield_margin,
        obs_mode="rgb" if policy.flat else policy.obs_mode,
    )
    return make_dock_env(config, flat=policy.flat, **kwargs)


def run_task(env: gym.Env, policy, episode: int, seed: int) -> dict:
    obs, _ = env.reset(seed=seed)
    policy.reset(env, seed)
    u = env.unwrapped
    pose = u.agent.base_pose_2d[0].cpu().numpy()
    distance, bearing, offset = start_geometry(pose[:2], float(pose[2]), u.docked_base_xy.cpu())
    steps, total = 0, 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy.act(obs))
        steps += 1
        total += float(reward)
        if bool(terminated) or bool(truncated):
            break
    return dict(
        episode=episode,
        seed=seed,
        initial_distance_m=round(distance, 4),
        initial_bearing_deg=round(bearing, 2),
        initial_heading_offset_deg=round(offset, 2),
        obstacles_placed=int(u.obstacles_placed[0]),
        success=bool(info["success"]),
        collision=bool(info["fail"]),
        steps=steps,
        time_s=steps / u.control_freq,
        **{"return": round(total, 5)},
    )


def main(args: Args) -> dict:
    out = _check(args)
    # checks the file first
    policy = make_policy(args.policy, args.checkpoint, args.device, args.sample_actions)
    with folder_lock(out):
        return _evaluate(args, policy, out)


def _evaluate(args: Args, policy, out: Path) -> dict:
    config_path, csv_path = out / "config.json", out / "episodes.csv"
    config = _config(args)
    if config_path.exists():
        saved = json.loads(config_path.read_text())
        diff = config_difference(saved, config)
        if diff:
            raise SystemExit(f"{out} holds another evaluation {diff}: pick another --out")
        config = saved  # the same weights at another path: the folder keeps its record
    else:
        write_json_atomic(config_path, config)
    recorded = read_episodes(csv_path)
    write_episodes(csv_path, recorded)  # drops a row a kill cut short
    # a smaller --episodes summarizes the first tasks and keeps the rest on file
    rows = [r for r in recorded if r["episode"] < args.episodes]
    done = {r["episode"] for r in rows}
    if done:
        print(f"resuming {out}: {len(done)} of {args.episodes} tasks done", flush=True)
    todo = [i for i in range(args.episodes) if i not in done]
    t0 = time.time()
    for row in _run_tasks(args, policy, out, config["detector"], todo):
        append_episode(csv_path, row)
        rows.append(row)
        rate = np.mean([r["success"] for r in rows])
        print(
            f"task {row['episode'] + 1}/{args.episodes} seed={row['seed']} "
            f"success={row['success']} collision={row['collision']} time={row['time_s']:.1f}s "
            f"start={row['initial_distance_m']:.2f}m/{row['initial_heading_offset_deg']:+.0f}deg "
            f"| success rate {rate:.3f} ({len(rows)} done) | {time.time() - t0:.0f}s elapsed",
            flush=True,
        )
    rows.sort(key=lambda r: r["episode"])
    summary = dict(**summarize(rows), **config, out=str(out))
    kept = len({r["episode"] for r in recorded} - done)
    if kept:  # the folder's summary and heatmap stay those of all its tasks
        print(f"the first {len(rows)} tasks of {len(rows) + kept} on file; {out}/summary.json kept")
    else:
        title = heatmap_title(args, config["detector"], summary["success_rate"], len(rows))
        plot_heatmap(rows, out / "heatmap.png", title)
        write_json_atomic(out / "summary.json", summary)
    print(json.dumps(summary))
    return summary


def heatmap_title(args: Args, detector: str, success_rate: float, tasks: int) -> str:
    """Fig. 6's title: the policy (its file, for a trained one), the shield, the detector in
    the loop (its score threshold, where not the shipped one), the odometry's drift (where
    any), the scenario and the docking rate."""
    who = str(args.checkpoint) if args.policy == "ppo" and args.checkpoint else args.policy
    how = (" through the shield" if args.shield else "") + (
        ", sampled actions" if args.sample_actions else ""
    )
    if detector == "model" and args.detector_threshold != SCORE_THRESHOLD:
        detector = f"{detector} (score {args.detector_threshold:g})"
    distance, turn = args.odometry_noise
    drift = f", odometry drift {distance:g} m/m {turn:g} rad/rad" if distance or turn else ""
    return (
        f"{who}{how}, {detector} detector{drift}, {args.obstacles} obstacles: "
        f"{100 * success_rate:.1f}% of {tasks} tasks"
    )


def _run_tasks(args: Args, policy, out: Path, detector: str, todo: list[int]):
    """Yield each task's row as it finishes: in this process, or in --workers processes (spawned,
    each with its own env and policy; in the order they finish)."""
    if not todo:
        return
    if args.workers == 1 or len(todo) <= 1:
        torch.set_num_threads(1)  # one process, batch 1: more threads only fight the renderer
        env = make_env(args, policy, out, detector)
        for i in todo:
            if args.videos:
                _set_recording(env, i < args.videos)
            yield run_task(env, policy, i, args.seed + i)
        env.close()
        return
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(min(args.workers, len(todo)), _start_worker, (args, out, detector)) as pool:
        yield from pool.imap_unordered(_worker_task, todo)


_worker: tuple = ()  # a --workers process's env, policy and first seed


def _start_worker(args: Args, out: Path, detector: str) -> None:
    global _worker
    torch.set_num_threads(1)
    policy = make_policy(args.policy, args.checkpoint, args.device, args.sample_actions)
    _worker = (make_env(args, policy, out, detector), policy, args.seed)


def _worker_task(episode: int) -> dict:
    env, policy, seed = _worker
    return run_task(env, policy, episode, seed + episode)


def _set_recording(env: gym.Env, on: bool) -> None:
    """Record only the first --videos tasks: switch RecordEpisode's video saving."""
    while env is not None:
        if type(env).__name__ == "RecordEpisode":
            if env.save_video and not on:
                env.flush_video()  # the last recorded task's video
            env._save_video = on  # its public save_video is a read-only property
            return
        env = getattr(env, "env", None)


if __name__ == "__main__":
    main(tyro.cli(Args))
    sys.exit(0)
