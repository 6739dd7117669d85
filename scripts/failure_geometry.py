"""How a policy's failed tasks end: where crashes touch, and where time-outs stand.

    .venv/bin/python scripts/failure_geometry.py --eval results/eval/bc_near_oracle_obstacles2
    .venv/bin/python scripts/failure_geometry.py --eval results/eval/bc_near_oracle_obstacles0

Replays the failed tasks of a finished `mani_dock.evaluate` run (the same checkpoint, seeds and
options, from its config.json: deterministic policy, seeded episodes, so the same failures on
the machine that ran it; on another machine (CPU, library build) trajectories can drift and
the line says `replayed: false`). Runs through the shield and with the detector in the loop
(`--shield`, `--detector model` with `--detector-checkpoint` the detector they ran) replay as
they ran.
At each crash it names the station if the base is pressing on its body, else finds the point
of the nearest obstacle, furniture piece or wall the base touches; and the bearing of that point
from the laser (which sees +-90 degrees from the front edge of the base), and through the shield
whether it stood aside for the station at the last command (`LaserShield.standing_aside`) and
the detected pattern's fill of its docked view (`pattern_fill`); at each time-out, how
far the robot is from its docked pose, how far off it heads, and how far it moved in the last
10 s. Prints a line per task and, last, JSON with the counts.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import torch
import tyro

from mani_dock.evaluate import Args as EvalArgs
from mani_dock.evaluate import args_from_config, make_env, make_policy
from mani_dock.learning.evaluation import read_episodes
from mani_dock.runs import file_digest
from mani_dock.task import geometry
from mani_dock.task.shield import LaserShield

KINDS = ("station", "obstacle", "furniture", "wall")


@dataclass
class Args:
    eval: Path
    """an evaluate --out folder (config.json, episodes.csv)"""
    limit: int = 0
    """replay only the first N failed tasks (0: all)"""
    detector_checkpoint: Path = EvalArgs.detector_checkpoint
    """the detector a `--detector model` folder ran (checked against its config's digest)"""


def touched(u) -> tuple[str, torch.Tensor]:
    """The name and nearest point (2,) of what the robot's base hit: the station's body when it
    presses on it (the point is then the docking point), else the closest box or wall."""
    base = u.agent.base_pose_2d[:1]
    push = u.scene.get_pairwise_contact_forces(u.agent.base_link, u.station)[:1]
    if float(torch.linalg.norm(push)) > u.collision_force_threshold:
        return "station", u.dock_xy.cpu()
    best = (math.inf, "", None)
    for name, actors, halves in (
        ("furniture", u.furniture, u.furniture_half),
        ("obstacle", u.obstacles, u.obstacle_half),
    ):
        for k, actor in enumerate(actors):
            centre = actor.pose.p[:1]
            if float(centre[0, 2]) < -1:  # parked under the floor
                continue
            q = actor.pose.q[:1]
            yaw = 2 * torch.atan2(q[:, 3], q[:, 0])
            half = halves[0:1, k, :2]
            near = geometry.nearest_point_on_box(base[:, :2], centre[:, :2], yaw, half)
            d = float(torch.linalg.norm(near - base[:, :2]))
            best = min(best, (d, name, near[0]), key=lambda b: b[0])
    lo, hi = u.room_min[0], u.room_max[0]
    x, y = float(base[0, 0]), float(base[0, 1])
    walls = [
        (x - lo[0], (lo[0], y)),
        (hi[0] - x, (hi[0], y)),
        (y - lo[1], (x, lo[1])),
        (hi[1] - y, (x, hi[1])),
    ]
    d, point = min(walls, key=lambda w: float(w[0]))
    if float(d) < best[0]:
        best = (float(d), "wall", torch.tensor([float(point[0]), float(point[1])]))
    return best[1], best[2]


def main(args: Args) -> dict:
    config_path, csv_path = args.eval / "config.json", args.eval / "episodes.csv"
    if not config_path.is_file() or not csv_path.is_file():
        raise SystemExit(f"{args.eval} is not an evaluate --out folder (config.json and a CSV)")
    config = json.loads(config_path.read_text())
    detector = config.get("detector")
    if config.get("policy") != "ppo" or detector not in ("oracle", "model"):
        raise SystemExit(f"{args.eval}: replays policy checkpoints, oracle or model detector")
    try:
        eval_args = args_from_config(config, detector_checkpoint=args.detector_checkpoint)
    except ValueError as e:
        raise SystemExit(f"{config_path}: {e}") from e
    failed = [r for r in read_episodes(csv_path) if not r["success"]]
    if args.limit:
        failed = failed[: args.limit]
    if detector == "model" and file_digest(eval_args.detector_checkpoint) != config.get(
        "detector_sha256"
    ):
        raise SystemExit(
            f"{args.eval} ran another detector than {eval_args.detector_checkpoint}: "
            "name the one it ran with --detector-checkpoint"
        )
    policy = make_policy("ppo", eval_args.checkpoint, "cpu", eval_args.sample_actions)
    torch.set_num_threads(1)
    env = make_env(eval_args, policy, args.eval, detector)
    agent = env.unwrapped.agent
    offset = agent.laser_link.pose.p[0, :2] - agent.base_pose_2d[0, :2]
    shield = env
    while shield is not None and not isinstance(shield, LaserShield):
        shield = getattr(shield, "env", None)
    rows, timeouts = [], []
    for row in failed:
        obs, _ = env.reset(seed=row["seed"])
        policy.reset(env, row["seed"])
        u = env.unwrapped
        steps, trail = 0, []
        while True:
            # what the shield made of the detection the last command was chosen on
            fill = float(shield.pattern_fill()[0]) if shield else None
            aside = bool(shield.standing_aside()[0]) if shield else None
            obs, _, terminated, truncated, info = env.step(policy.act(obs))
            steps += 1
            trail.append(u.agent.base_pose_2d[0, :2].clone())
            if bool(terminated) or bool(truncated):
                break
        pose = u.agent.base_pose_2d[0]
        replayed = bool(info["fail"]) == row["collision"] and steps == row["steps"]
        if not row["collision"]:
            to_dock = u.docked_base_xy - pose[:2]
            moved = trail[-1] - trail[max(0, len(trail) - 1 - 10 * u.control_freq)]
            timeouts.append(
                dict(
                    seed=row["seed"],
                    replayed=replayed,
                    dock_distance_m=round(float(torch.linalg.norm(to_dock)), 2),
                    heading_off_deg=round(
                        math.degrees(float(geometry.wrap_angle(u.docking_heading - pose[2]))), 1
                    ),
                    moved_last_10s_m=round(float(torch.linalg.norm(moved)), 2),
                )
            )
            print(json.dumps(timeouts[-1]), flush=True)
            continue
        what, point = touched(u)
        laser = u.agent.laser_link.pose.p[0, :2]
        bearing = math.degrees(
            float(geometry.wrap_angle(torch.atan2(*(point - laser).flip(0)) - pose[2]))
        )
        rows.append(
            dict(
                seed=row["seed"],
                replayed=replayed,
                touched=what,
                laser_bearing_deg=round(bearing, 1),
                outside_laser_field=abs(bearing) > 90.0,
                side="left" if bearing > 0 else "right",
                **(dict(shield_stood_aside=aside, pattern_fill=round(fill, 2)) if shield else {}),
            )
        )
        print(json.dumps(rows[-1]), flush=True)
    env.close()
    outside = [r for r in rows if r["outside_laser_field"]]
    stuck = [t for t in timeouts if t["moved_last_10s_m"] < 0.05]
    summary = dict(
        eval=str(args.eval),
        crashes=len(rows),
        timeouts=len(timeouts),
        replayed_exactly=sum(r["replayed"] for r in rows + timeouts),
        touched={k: sum(r["touched"] == k for r in rows) for k in KINDS},
        outside_laser_field=len(outside),
        outside_on_the_right=sum(r["side"] == "right" for r in outside),
        laser_offset_m=round(float(torch.linalg.norm(offset)), 3),
        crashes_with_the_shield_standing_aside=sum(bool(r.get("shield_stood_aside")) for r in rows),
        timeouts_standing_still=len(stuck),
        their_dock_distance_m=sorted(t["dock_distance_m"] for t in stuck),
        their_heading_off_deg=sorted(t["heading_off_deg"] for t in stuck),
    )
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main(tyro.cli(Args))
