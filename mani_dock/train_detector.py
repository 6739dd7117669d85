"""Fine-tune a torchvision detector on the synthetic pattern images (the paper's section 2.3).

    python -m mani_dock.train_detector --data data/patterns --out runs/detector
    python -m mani_dock.train_detector --data data/patterns --out runs/detector --resume

Writes RUN/args.json, RUN/last.pt (everything to resume), RUN/best.pt (the detector checkpoint
with the best validation mAP@0.5, loadable by the env's `model` backend), TensorBoard logs in
RUN/tb. A killed run resumes at its last finished epoch, exactly as if never stopped.
"""

from __future__ import annotations

import json
import math
import random
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import tyro
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from mani_dock.perception.data import PatternDataset, collate, eval_transforms, train_transforms
from mani_dock.perception.metrics import coco_map, predict
from mani_dock.perception.model import (
    ARCHS,
    SHIPPED_ANCHOR_SCALES,
    SHIPPED_INPUT_HW,
    SSD_INPUT_HW,
    build_model,
    check_anchor_scales,
    check_anchor_sizes,
    check_input_hw,
    load_checkpoint,
    save_checkpoint,
)
from mani_dock.runs import (
    arg_strings,
    check_resumed_options,
    check_run_folder,
    pick_device,
    save_atomic,
    seed_everything,
    write_json_atomic,
)


@dataclass
class Args:
    data: Path
    """dataset folder made by gen_dataset (images/, annotations/train.json, val.json)"""
    out: Path
    """run folder for checkpoints and logs"""
    arch: Literal[
        "fasterrcnn_mobilenet_v3_large_fpn",
        "fasterrcnn_mobilenet_v3_large_320_fpn",
        "ssdlite320_mobilenet_v3_large",
    ] = "ssdlite320_mobilenet_v3_large"
    """builder: the shipped detector's (the paper's: fasterrcnn_mobilenet_v3_large_fpn)"""
    epochs: int = 40
    batch_size: int = 8
    optimizer: Literal["adamw", "sgd"] = "adamw"
    lr: float = 1e-3
    """peak learning rate (after warm-up), cosine decay to zero"""
    weight_decay: float = 1e-4
    warmup_iters: int = 300
    min_size: int = 320
    """Faster R-CNN resizes the image's short side to this (our 96 px frames are upscaled)"""
    input_hw: tuple[int, int] | None = None
    """SSDlite's input size (height width); None: the shipped detector's 384 512, the frames'
    3:4 upscaled 4x (torchvision's is 320 320; 96 128 runs the frames at their own size, about
    6x cheaper and less accurate)"""
    anchor_sizes: tuple[int, ...] | None = None
    """Faster R-CNN's RPN anchor sizes, 5 rising side lengths in pixels of the resized image
    (every FPN level gets all); None: torchvision's 32 .. 512, larger than most patterns"""
    rpn_proposals: tuple[int, int] | None = None
    """Faster R-CNN's proposals kept (before and after the RPN's NMS) in training and in testing;
    None: the builder's (2000 2000 and 1000 1000; the 320 arch tests with 150)"""
    box_batch_size: int | None = None
    """Faster R-CNN's proposals sampled per image for the box head's loss; None: torchvision's
    512, most of them background when an image holds one or two patterns"""
    anchor_scales: tuple[float, ...] | None = None
    """SSDlite's default-box scales, 7 rising fractions of the image (one per feature map and
    a last upper one); None: the shipped detector's 0.06 0.2 0.35 .. 1.0 (torchvision's 0.2 ..
    0.95 are too large for far-away patterns)"""
    init_from: Path | None = None
    """start from this detector checkpoint's weights (same arch; every tensor whose shape fits),
    e.g. to fine-tune a shipped model with new anchor scales or input size"""
    backbone_weights: str = "imagenet"
    """'imagenet' (torchvision's weights, from the cache or a download), 'none', or a file"""
    val_split: str = "val"
    """split name or COCO JSON path to validate on"""
    val_every: int = 1
    """epochs between validations"""
    workers: int = 2
    """data-loading processes"""
    seed: int = 0
    resume: bool = False
    """continue RUN/last.pt"""
    amp: bool = True
    """mixed precision (GPU only)"""
    device: str = "auto"
    threads: int = 0
    """torch CPU threads (0: torch's default)"""
    max_iters_per_epoch: int = 0
    """cap iterations per epoch (0: the whole training set); for smoke tests"""


# what a resumed run may change (where it runs, how often it validates); every other option
# is the run's and is refused on --resume if it differs
RESUMABLE_ARGS = ("resume", "out", "val_every", "workers", "device", "threads")


def model_kwargs(args: Args) -> dict:
    if args.arch.startswith("fasterrcnn"):
        kwargs = dict(min_size=args.min_size, max_size=2 * args.min_size)
        if args.anchor_sizes is not None:
            kwargs["anchor_sizes"] = list(args.anchor_sizes)
        if args.rpn_proposals is not None:
            train, test = args.rpn_proposals
            kwargs.update(
                rpn_pre_nms_top_n_train=train,
                rpn_post_nms_top_n_train=train,
                rpn_pre_nms_top_n_test=test,
                rpn_post_nms_top_n_test=test,
            )
        if args.box_batch_size is not None:
            kwargs["box_batch_size_per_image"] = args.box_batch_size
        return kwargs
    kwargs: dict = {}
    if args.input_hw is not None and tuple(args.input_hw) != SSD_INPUT_HW:
        kwargs["input_hw"] = list(args.input_hw)
    if args.anchor_scales is not None:
        kwargs["anchor_scales"] = list(args.anchor_scales)
    return kwargs


def with_arch_defaults(args: Args) -> Args:
    """`args` with SSDlite's unset input size and default-box scales set to the shipped
    detector's, so a run records (and a resume compares) the values it trained with."""
    if not args.arch.startswith("ssdlite"):
        return args
    return replace(
        args,
        input_hw=SHIPPED_INPUT_HW if args.input_hw is None else tuple(args.input_hw),
        anchor_scales=SHIPPED_ANCHOR_SCALES if args.anchor_scales is None else args.anchor_scales,
    )


def load_init_weights(model: torch.nn.Module, path: Path, arch: str) -> None:
    """Copy a detector checkpoint's tensors into `model`; refuse another arch, or nothing fit."""
    try:
        source, payload = load_checkpoint(path)
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(f"--init-from: {e}") from None
    if payload["arch"] != arch:
        raise SystemExit(f"--init-from {path} is a {payload['arch']}, this run a {arch}")
    own = model.state_dict()
    fits = {k: v for k, v in source.state_dict().items() if k in own and own[k].shape == v.shape}
    if not fits:
        raise SystemExit(f"--init-from {path}: no tensor fits this model")
    model.load_state_dict(fits, strict=False)
    print(f"init: {len(fits)} of {len(own)} tensors from {path}", flush=True)


def resolve_backbone_weights(spec: str, arch: str, init_from: Path | None = None):
    """The backbone weights to build with, saying in one line what happens."""
    from torchvision.models import MobileNet_V3_Large_Weights

    start = f"the weights come from {init_from}" if init_from else "training from scratch"
    if spec == "none":
        print(f"backbone: no pretrained weights requested; {start}", flush=True)
        return None, None
    if spec == "imagenet":
        weights = MobileNet_V3_Large_Weights.IMAGENET1K_V1
        try:
            weights.get_state_dict(progress=False, check_hash=True)
        except Exception as e:  # offline, no cache
            print(
                f"backbone: ImageNet weights unavailable ({type(e).__name__}: {str(e)[:80]}); "
                + start,
                flush=True,
            )
            return None, None
        print(f"backbone: ImageNet weights {weights}", flush=True)
        return weights, None
    path = Path(spec)
    if not path.is_file():
        raise SystemExit(f"--backbone-weights {spec}: no such file (or use 'imagenet' / 'none')")
    if not arch.startswith("fasterrcnn"):
        raise SystemExit("--backbone-weights PATH is supported for the fasterrcnn archs only")
    print(f"backbone: MobileNetV3-Large weights from {path}", flush=True)
    return None, path


def load_backbone_file(model, path: Path) -> None:
    state = torch.load(path, map_location="cpu", weights_only=True)
    state = state.get("state_dict", state)
    body = {k.removeprefix("features."): v for k, v in state.items() if k.startswith("features.")}
    result = model.backbone.body.load_state_dict(body, strict=False)
    loaded = len(body) - len(result.unexpected_keys)
    if loaded == 0:
        raise SystemExit(f"{path}: no MobileNetV3-Large 'features.*' weights found")
    print(f"backbone: loaded {loaded} tensors", flush=True)


def lr_factor(step: int, warmup: int, total: int) -> float:
    if step < warmup:
        return (step + 1) / warmup
    progress = (step - warmup) / max(1, total - warmup)
    return 0.5 * (1 + math.cos(math.pi * min(progress, 1.0)))


def rng_state() -> dict:
    np_state = np.random.get_state()
    return dict(
        torch=torch.get_rng_state(),
        numpy=[np_state[0], torch.from_numpy(np_state[1].astype(np.int64)), *np_state[2:]],
        python=list(random.getstate()[1]),
        python_version=random.getstate()[0],
    )


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    kind, keys, pos, has_gauss, gauss = state["numpy"]
    np.random.set_state((kind, keys.numpy().astype(np.uint32), pos, has_gauss, gauss))
    random.setstate((state["python_version"], tuple(state["python"]), None))


def main(args: Args) -> dict:
    if args.epochs <= 0 or args.batch_size <= 0 or args.lr <= 0:
        raise SystemExit("--epochs, --batch-size and --lr must be positive")
    if args.arch not in ARCHS:
        raise SystemExit(f"--arch {args.arch} is not one of {sorted(ARCHS)}")
    if args.input_hw is not None:
        try:
            check_input_hw(args.arch, args.input_hw, name="--input-hw")
        except ValueError as exc:
            raise SystemExit(str(exc)) from None
    if args.anchor_scales is not None:
        try:
            check_anchor_scales(args.arch, args.anchor_scales, name="--anchor-scales")
        except ValueError as exc:
            raise SystemExit(str(exc)) from None
    args = with_arch_defaults(args)
    if args.anchor_sizes is not None:
        try:
            check_anchor_sizes(args.arch, args.anchor_sizes, name="--anchor-sizes")
        except ValueError as exc:
            raise SystemExit(str(exc)) from None
    frcnn_only = dict(rpn_proposals=args.rpn_proposals, box_batch_size=args.box_batch_size)
    for name, value in frcnn_only.items():
        if value is not None and not args.arch.startswith("fasterrcnn"):
            raise SystemExit(f"--{name.replace('_', '-')} is Faster R-CNN's, not {args.arch}'s")
    if args.rpn_proposals is not None and min(args.rpn_proposals) <= 0:
        raise SystemExit(f"--rpn-proposals must be positive, got {args.rpn_proposals}")
    if args.box_batch_size is not None and args.box_batch_size <= 0:
        raise SystemExit(f"--box-batch-size must be positive, got {args.box_batch_size}")
    if args.init_from is not None:
        if args.resume:
            raise SystemExit("--init-from starts a run; --resume continues one: pick one")
        if not args.init_from.is_file():
            raise SystemExit(f"--init-from {args.init_from}: no such file")
    train_set = PatternDataset(args.data, "train", train_transforms())
    val_set = PatternDataset(args.data, args.val_split, eval_transforms())
    last = args.out / "last.pt"
    check_run_folder(last, args.resume, "pick another --out")
    device = pick_device(args.device)
    if args.threads:
        torch.set_num_threads(args.threads)
    seed_everything(args.seed)

    state = None
    if args.resume:
        state = torch.load(last, map_location="cpu", weights_only=True)
        # runs from before these options had torchvision's input size, the others the defaults
        older = arg_strings(Args(args.data, args.out)) | {"input_hw": str(SSD_INPUT_HW)}
        check_resumed_options(state["args"], arg_strings(args), RESUMABLE_ARGS, older)
        weights, weights_path = None, None  # the checkpoint has every weight
        print(f"resuming {args.out} at epoch {state['epoch']}", flush=True)
    else:
        weights, weights_path = resolve_backbone_weights(
            args.backbone_weights, args.arch, args.init_from
        )
    model = build_model(args.arch, model_kwargs(args), weights_backbone=weights)
    if weights_path is not None:
        load_backbone_file(model, weights_path)
    if args.init_from is not None:
        load_init_weights(model, args.init_from, args.arch)
    model.to(device)
    params = [p for p in model.parameters() if p.requires_grad]
    if args.optimizer == "adamw":
        optimizer = torch.optim.AdamW(params, lr=args.lr, weight_decay=args.weight_decay)
    else:
        optimizer = torch.optim.SGD(
            params, lr=args.lr, momentum=0.9, weight_decay=args.weight_decay
        )
    iters = math.ceil(len(train_set) / args.batch_size)
    if args.max_iters_per_epoch:
        iters = min(iters, args.max_iters_per_epoch)
    total = iters * args.epochs
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda s: lr_factor(s, args.warmup_iters, total)
    )
    use_amp = args.amp and device.type == "cuda"
    scaler = torch.amp.GradScaler(device.type, enabled=use_amp)
    start_epoch, best = 0, -1.0
    if state is not None:
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        scaler.load_state_dict(state["scaler"])
        set_rng_state(state["rng"])
        start_epoch, best = state["epoch"], state["best_map50"]
    else:
        args.out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(args.out / "args.json", arg_strings(args))
    writer = SummaryWriter(str(args.out / "tb"), purge_step=start_epoch * iters)
    history = []
    for epoch in range(start_epoch, args.epochs):
        model.train()
        # one generator per epoch: the shuffle and the augmentations replay exactly on resume
        loader = torch.utils.data.DataLoader(
            train_set,
            batch_size=args.batch_size,
            shuffle=True,
            collate_fn=collate,
            num_workers=args.workers,
            generator=torch.Generator().manual_seed(args.seed * 1000 + epoch),
            persistent_workers=False,
        )
        bar = tqdm(loader, total=iters, desc=f"epoch {epoch + 1}/{args.epochs}", unit="it")
        t0 = time.perf_counter()
        for it, (images, targets) in enumerate(bar):
            if it >= iters:
                break
            images = [im.to(device) for im in images]
            targets = [
                {"boxes": t["boxes"].to(device), "labels": t["labels"].to(device)} for t in targets
            ]
            with torch.autocast(device.type, enabled=use_amp):
                losses = model(images, targets)
                loss = sum(losses.values())
            if not torch.isfinite(loss):
                raise SystemExit(
                    f"loss became {loss.item()} at epoch {epoch + 1}, iteration {it}: lower --lr"
                )
            optimizer.zero_grad(set_to_none=True)
            scaler.scale(loss).backward()
            scaler.step(optimizer)
            scaler.update()
            scheduler.step()
            step = epoch * iters + it
            writer.add_scalar("losses/total", loss.item(), step)
            for name, value in losses.items():
                writer.add_scalar(f"losses/{name}", value.item(), step)
            writer.add_scalar("charts/learning_rate", scheduler.get_last_lr()[0], step)
            bar.set_postfix(loss=f"{loss.item():.3f}")
        writer.add_scalar("time/epoch_seconds", time.perf_counter() - t0, epoch)
        record = dict(epoch=epoch + 1)
        if (epoch + 1) % args.val_every == 0 or epoch + 1 == args.epochs:
            detections, _ = predict(model, val_set, device)
            record.update(coco_map(val_set.annotation_file, detections))
            writer.add_scalar("eval/map50", record["map50"], epoch + 1)
            writer.add_scalar("eval/map", record["map"], epoch + 1)
            if record["map50"] > best:
                best = record["map50"]
                save_checkpoint(
                    args.out / "best.pt",
                    model,
                    args.arch,
                    model_kwargs(args),
                    extra=dict(
                        epoch=epoch + 1,
                        val_map50=record["map50"],
                        val_map=record["map"],
                        image_size=[val_set[0][0].shape[-1], val_set[0][0].shape[-2]],
                    ),
                )
        save_checkpoint(
            args.out / "final.pt", model, args.arch, model_kwargs(args), extra=dict(epoch=epoch + 1)
        )
        save_atomic(
            last,
            dict(
                model=model.state_dict(),
                optimizer=optimizer.state_dict(),
                scheduler=scheduler.state_dict(),
                scaler=scaler.state_dict(),
                epoch=epoch + 1,
                best_map50=best,
                rng=rng_state(),
                args=arg_strings(args),
            ),
        )
        history.append(record)
        print(json.dumps(record), flush=True)
    writer.close()
    summary = dict(out=str(args.out), epochs=args.epochs, best_map50=best, history=history)
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main(tyro.cli(Args))
    sys.exit(0)
