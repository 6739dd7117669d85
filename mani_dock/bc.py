"""Offline behaviour cloning of the expert's demonstrations into the paper's policy network.

    python -m mani_dock.expert --episodes 300 --action-noise 0.3 --seed 60000 \
        --control-mode pd_base_vel_tilt_pos --record data/demos/dart_tilt_pos.npz
    python -m mani_dock.bc --demos data/demos/dart_tilt_pos.npz --exp-name bc_dart
    python -m mani_dock.evaluate --checkpoint runs/bc_dart/policy.pt --episodes 100
    python -m mani_dock.ppo --init-from runs/bc_dart/policy.pt ...   # fine-tune with PPO

The same `DockingAgent` PPO trains (continuous actions), fitted by ML-Agents' BC loss
(`DockingAgent.bc_loss`) on minibatches of demonstrated steps; the last `--val-fraction` of the
steps (the last episodes recorded) are held out and their loss is reported every epoch. The
policy's std is set to the held-out error of its mean, so PPO explores around what BC learnt.
Writes runs/NAME/policy.pt (the format `mani_dock.evaluate` and `mani_dock.ppo --init-from`
read), ckpt.pt after every epoch (`--resume` continues from it) and TensorBoard logs
(losses/bc_loss, losses/val_bc_loss).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import tyro
from torch.utils.tensorboard import SummaryWriter

from mani_dock.learning.agent import DockingAgent
from mani_dock.learning.demos import load_demos
from mani_dock.learning.envs import EnvConfig, make_dock_env
from mani_dock.learning.obs_spec import ObsSpec
from mani_dock.learning.policies import network_options, policy_payload
from mani_dock.runs import (
    arg_strings,
    check_resumed_options,
    check_run_folder,
    pick_device,
    save_atomic,
    seed_everything,
    start_run_folder,
)


@dataclass
class Args:
    demos: tuple[Path, ...] = (Path("data/demos/dart_tilt_pos.npz"),)
    """demonstrations (python -m mani_dock.expert --record PATH); several files are one set"""
    exp_name: str = "bc"
    """run name: runs/<exp_name>/"""
    seed: int = 0
    epochs: int = 20
    batch_size: int = 256
    learning_rate: float = 3e-4
    weight_decay: float = 1e-4
    val_fraction: float = 0.1
    """the last steps of the file (its last episodes) held out to measure the fit"""
    near_range_m: float = 0.0
    """> 0: give the network the laser's proximity within this range (DockingAgent)"""
    near_weight: float = 0.0
    """draw steps with a laser return within --near-range-m (1 + this) times as often"""
    runs_dir: Path = Path("runs")
    resume: bool = False
    device: str = "auto"


# what a resumed run may change (more epochs, where it runs); every other option is the run's
# and is refused on --resume if it differs
RESUMABLE_ARGS = ("resume", "epochs", "device", "runs_dir", "exp_name")

MIN_STD = 0.1  # of half the action range: PPO fine-tuning needs some exploration left


def split(steps: int, val_fraction: float) -> tuple[slice, slice]:
    """Train and held-out slices of `steps` demonstrated steps (held-out = the tail)."""
    n_val = int(round(steps * val_fraction))
    if steps - n_val <= 0:
        raise ValueError(
            f"{steps} steps leave nothing to train on with val_fraction {val_fraction}"
        )
    return slice(0, steps - n_val), slice(steps - n_val, steps)


def step_weights(state: torch.Tensor, ranges: list[tuple[int, int]], args: Args):
    """How often each training step is drawn: (1 + near_weight) where the laser (or its
    memory: the state's `ranges` columns) has a return within near_range_m (an obstacle to get
    round), else 1; None for uniform epochs."""
    if args.near_weight == 0:
        return None
    columns = torch.cat([state[:, a:b] for a, b in ranges], 1)
    near = columns.min(1).values < args.near_range_m
    return 1.0 + args.near_weight * near.float()


@torch.no_grad()
def mean_squared_error(agent: DockingAgent, demos: dict, rows: slice, batch: int) -> torch.Tensor:
    """(A,): the mean squared error of the policy's mean per action over `rows`, in half action
    ranges. Its sum is the BC loss; its root is the std a Gaussian policy fitted by maximum
    likelihood would have."""
    squares = torch.zeros_like(agent.log_std)
    for start in range(rows.start, rows.stop, batch):
        i = slice(start, min(start + batch, rows.stop))
        obs = {"rgb": demos["rgb"][i], "state": demos["state"][i]}
        squares += (agent.mean_error(obs, demos["actions"][i]) ** 2).sum(0)
    return squares / (rows.stop - rows.start)


def main(args: Args) -> dict:
    if args.epochs <= 0 or args.batch_size <= 0 or args.learning_rate <= 0:
        raise SystemExit("--epochs, --batch-size and --learning-rate must be positive")
    if not 0 <= args.val_fraction < 1:
        raise SystemExit(f"--val-fraction must be in [0, 1), got {args.val_fraction}")
    if args.near_range_m < 0 or args.near_weight < 0:
        raise SystemExit("--near-range-m and --near-weight must be >= 0")
    if args.near_weight > 0 and args.near_range_m == 0:
        raise SystemExit("--near-weight needs --near-range-m > 0 (what counts as near)")
    run = args.runs_dir / args.exp_name
    ckpt_path = run / "ckpt.pt"
    check_run_folder(ckpt_path, args.resume, "a new --exp-name")
    device = pick_device(args.device)
    seed_everything(args.seed)
    demos = load_demos(args.demos, device)
    try:
        train_rows, val_rows = split(len(demos["actions"]), args.val_fraction)
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    spec = ObsSpec.from_dict(demos["meta"]["obs_spec"])
    control_mode, memory, laser_memory = spec.control_mode, spec.detection_memory, spec.laser_memory
    # the env tells the action box and checks the demos' observations are what it gives
    env = make_dock_env(
        EnvConfig(
            num_envs=1,
            detector="oracle",
            control_mode=control_mode,
            detection_memory=memory,
            laser_memory=laser_memory,
        )
    )
    obs_space = env.unwrapped.single_observation_space  # FlattenRGBD updates the base env's
    action_space = env.unwrapped.single_action_space
    env.close()
    env_spec = ObsSpec.of_space(obs_space, **spec.options())
    if env_spec != spec:
        raise SystemExit(
            f"--demos observations differ from the env's: {spec.differences(env_spec)}"
        )
    network = network_options(args.near_range_m, laser_memory, spec.state[0])
    agent = DockingAgent(spec.rgb[:2], spec.state[0], action_space, **network).to(device)
    agent.state_norm.update(demos["state"][train_rows])
    optimizer = torch.optim.AdamW(
        agent.parameters(), lr=args.learning_rate, weight_decay=args.weight_decay
    )
    start_epoch = 0
    if args.resume:
        state = torch.load(ckpt_path, map_location=device, weights_only=True)
        older = {"near_range_m": "0.0", "near_weight": "0.0"}  # runs from before the options
        check_resumed_options(state["args"], arg_strings(args), RESUMABLE_ARGS, older)
        agent.load_state_dict(state["agent"])
        optimizer.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["torch_rng"])
        start_epoch = state["epoch"]
        print(f"resuming {run} at epoch {start_epoch}", flush=True)
    else:
        start_run_folder(run, arg_strings(args))
    writer = SummaryWriter(str(run), purge_step=start_epoch)
    saved_args = arg_strings(args)
    # the std is fitted on the held-out steps (the training ones when none are held out)
    fit_rows = val_rows if val_rows.stop > val_rows.start else train_rows
    n_train = train_rows.stop
    weights = step_weights(demos["state"][train_rows], agent.range_columns(), args)
    val_loss = float("nan")
    t0 = time.perf_counter()
    for epoch in range(start_epoch, args.epochs):
        agent.train()
        order = (
            torch.randperm(n_train, device=device)
            if weights is None
            else torch.multinomial(weights, n_train, replacement=True)
        )
        total = 0.0
        for start in range(0, n_train, args.batch_size):
            idx = order[start : start + args.batch_size]
            obs = {"rgb": demos["rgb"][idx], "state": demos["state"][idx]}
            loss = agent.bc_loss(obs, demos["actions"][idx])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += loss.item() * len(idx)
        train_loss = total / n_train
        agent.eval()
        mse = mean_squared_error(agent, demos, fit_rows, args.batch_size)
        if fit_rows is val_rows:
            val_loss = float(mse.sum())
        with torch.no_grad():
            agent.log_std.copy_(mse.sqrt().clamp(min=MIN_STD).log())
        writer.add_scalar("losses/bc_loss", train_loss, epoch + 1)
        writer.add_scalar("losses/val_bc_loss", val_loss, epoch + 1)
        print(
            json.dumps(
                dict(
                    epoch=epoch + 1,
                    bc_loss=train_loss,
                    val_bc_loss=val_loss,
                    elapsed_s=round(time.perf_counter() - t0, 1),
                )
            ),
            flush=True,
        )
        save_atomic(run / "policy.pt", policy_payload(agent, saved_args, spec))
        save_atomic(
            ckpt_path,
            dict(
                agent=agent.state_dict(),
                optimizer=optimizer.state_dict(),
                epoch=epoch + 1,
                torch_rng=torch.get_rng_state(),
                args=saved_args,
                obs_spec=spec.to_dict(),
            ),
        )
    writer.close()
    summary = dict(
        run=str(run), epochs=args.epochs, steps=len(demos["actions"]), val_bc_loss=val_loss
    )
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main(tyro.cli(Args))
    sys.exit(0)
