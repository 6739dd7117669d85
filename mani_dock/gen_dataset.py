"""Synthetic, labelled images of the charging pattern, in COCO detection format.

    python -m mani_dock.gen_dataset --out data/patterns --num-images 2000 --seed 0
    python -m mani_dock.gen_dataset preview data/patterns      # contact sheet with the boxes
    python -m mani_dock.gen_dataset merge data/patterns        # after shards made elsewhere

Same seed and options, same bytes. Killed and run again with the same arguments, it carries on
where it stopped. `--shard-index I --num-shards K` splits the work by rooms across processes or
machines; `--workers P` runs P shards here and merges. Output:
DIR/images/*.png, DIR/annotations/{train,val}.json (category `charging_pattern`).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
import tyro
from tqdm import tqdm

from mani_dock.perception.coco import coco_document, load_coco, split_ids
from mani_dock.runs import atomic_write, write_json_atomic

GENERATOR_VERSION = 2  # bump when the same options would make other images


@dataclass
class Generate:
    out: Path
    """output directory"""
    num_images: int = 2000
    """images to make (the paper's set: 2000, about 5 patterns each)"""
    seed: int = 0
    val_fraction: float = 0.1
    """share of images in annotations/val.json"""
    width: int = 128
    """image width; the head camera's by default"""
    height: int = 96
    fov_deg: float = 60.0
    """horizontal field of view, the head camera's by default"""
    images_per_room: int = 10
    """images made in one procedural room before the next"""
    boards: int = 10
    """extra pattern boards per room, beside the station's own"""
    distractors: int = 6
    """look-alike objects per room (two or four circles, dots, posters, balls, rings)"""
    min_visible_fraction: float = 0.3
    """a pattern less visible than this (occluded or cut by the border) gets no box"""
    min_box_px: float = 4.0
    """a box narrower or shorter than this many pixels is dropped"""
    shard_index: int = 0
    num_shards: int = 1
    workers: int = 1
    """shards to run in parallel on this machine (then merged)"""

    def options(self) -> dict:
        """What determines the dataset's content (not where or how it is computed)."""
        d = asdict(self)
        for k in ("out", "shard_index", "num_shards", "workers"):
            d.pop(k)
        return dict(generator_version=GENERATOR_VERSION, **d)


@dataclass
class Preview:
    dir: tyro.conf.Positional[Path]
    out: Path | None = None
    """PNG to write; default DIR/preview.png"""
    count: int = 16
    split: str = "train"


@dataclass
class Merge:
    dir: tyro.conf.Positional[Path]


def _seed(*parts: int) -> int:
    return int(np.random.SeedSequence(list(parts)).generate_state(1)[0] % (2**31 - 1))


def _validate(args: Generate) -> None:
    if args.num_images <= 0:
        raise SystemExit(f"--num-images must be positive, got {args.num_images}")
    if not 0.0 <= args.val_fraction < 1.0:
        raise SystemExit(f"--val-fraction must be in [0, 1), got {args.val_fraction}")
    if args.width <= 0 or args.height <= 0:
        raise SystemExit(f"--width/--height must be positive, got {args.width}x{args.height}")
    if args.images_per_room <= 0:
        raise SystemExit(f"--images-per-room must be positive, got {args.images_per_room}")
    if not 0 <= args.shard_index < args.num_shards:
        raise SystemExit(f"--shard-index must be in [0, {args.num_shards}), got {args.shard_index}")
    if args.workers < 1 or (args.workers > 1 and args.num_shards > 1):
        raise SystemExit("--workers must be >= 1, and > 1 only without --num-shards")
    if not 0.0 <= args.min_visible_fraction <= 1.0 or args.min_box_px < 0:
        raise SystemExit("--min-visible-fraction must be in [0, 1] and --min-box-px >= 0")


def _claim_directory(args: Generate) -> None:
    """Refuse a non-empty directory made with other options; record ours in a new one."""
    manifest = args.out / "generator.json"
    options = args.options()
    if args.out.exists() and any(args.out.iterdir()):
        if not manifest.is_file():
            raise SystemExit(
                f"{args.out} is not empty and is not a dataset: refusing to write into it"
            )
        theirs = json.loads(manifest.read_text())
        if theirs != options:
            diff = sorted(k for k in set(theirs) | set(options) if theirs.get(k) != options.get(k))
            raise SystemExit(
                f"{args.out} holds a dataset made with other options (differs in: "
                f"{', '.join(diff)}); choose another --out or the same options"
            )
        return
    write_json_atomic(manifest, options)


def _label_path(out: Path, i: int) -> Path:
    return out / "labels" / f"{i:06d}.json"


def _image_name(i: int) -> str:
    return f"{i:06d}.png"


def _png_complete(path: Path) -> bool:
    """Whether a PNG file ends with its IEND chunk: a file cut short (a full disk, a copy
    stopped half-way) does not, and its image is made again."""
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            if f.tell() < 20:
                return False
            f.seek(-12, os.SEEK_END)
            return f.read(12)[4:8] == b"IEND"
    except OSError:
        return False


def _done(out: Path, i: int) -> bool:
    return _label_path(out, i).is_file() and _png_complete(out / "images" / _image_name(i))


def _shard_images(args: Generate) -> list[int]:
    rooms = math.ceil(args.num_images / args.images_per_room)
    mine = [g for g in range(rooms) if g % args.num_shards == args.shard_index]
    return [
        i
        for g in mine
        for i in range(
            g * args.images_per_room, min((g + 1) * args.images_per_room, args.num_images)
        )
    ]


def _make_scene(args: Generate):
    import mani_dock  # noqa: F401
    from mani_dock.perception.dataset_scene import PatternDatasetScene, SceneRanges

    return PatternDatasetScene(
        ranges=SceneRanges(boards=args.boards, distractors=args.distractors),
        camera_width=args.width,
        camera_height=args.height,
        camera_fov_deg=args.fov_deg,
        start_distance=(0.6, 4.0),
        start_bearing_deg=(-80.0, 80.0),
    )


def arranged_scenes(args: Generate, images: list[int]):
    """Yield (i, scene) with the scene arranged as image i of the dataset `args` describes (its
    room rebuilt when i's differs from the last one's)."""
    scene = _make_scene(args)
    room = None
    for i in images:
        g = i // args.images_per_room
        if g != room:
            scene.reset(seed=_seed(args.seed, 1, g), options=dict(reconfigure=True))
            room = g
        scene.arrange(_seed(args.seed, 2, i))
        yield i, scene


def _generate_shard(args: Generate, show_progress: bool = True) -> int:
    images = _shard_images(args)
    todo = [i for i in images if not _done(args.out, i)]
    if not todo:
        return 0
    (args.out / "images").mkdir(parents=True, exist_ok=True)
    bar = tqdm(
        total=len(images), initial=len(images) - len(todo), unit="img", disable=not show_progress
    )
    for i, scene in arranged_scenes(args, todo):
        rgb, labels = scene.render_labelled(args.min_visible_fraction, args.min_box_px)
        image = dict(
            id=i,
            file_name=_image_name(i),
            width=args.width,
            height=args.height,
            room=i // args.images_per_room,
            light_level=round(float(scene.light_levels[0]), 4),
        )
        anns = [
            dict(
                image_id=i,
                bbox=[round(v, 2) for v in lab["bbox"]],
                visible_fraction=lab["visible_fraction"],
            )
            for lab in labels
        ]
        path = args.out / "images" / image["file_name"]
        with atomic_write(path) as tmp:
            cv2.imwrite(str(tmp), rgb[..., ::-1])
        write_json_atomic(
            _label_path(args.out, i), dict(image=image, annotations=anns)
        )  # last: marks done
        bar.update(1)
    bar.close()
    scene.close()
    return len(todo)


def merge(out: Path) -> dict:
    """Assemble annotations/{train,val}.json from the per-image labels, once all exist."""
    manifest = out / "generator.json"
    if not manifest.is_file():
        raise SystemExit(f"{out} is not a dataset made by gen_dataset (no generator.json)")
    options = json.loads(manifest.read_text())
    n = options["num_images"]
    missing = [i for i in range(n) if not _done(out, i)]
    if missing:
        raise SystemExit(
            f"{out}: {len(missing)} of {n} images are not made yet (first: {missing[0]})"
        )
    val = split_ids(n, options["val_fraction"], options["seed"])
    parts = {"train": ([], []), "val": ([], [])}
    for i in range(n):
        label = json.loads(_label_path(out, i).read_text())
        images, anns = parts["val" if i in val else "train"]
        images.append(label["image"])
        anns.extend(label["annotations"])
    info = dict(description="mani_dock synthetic charging-pattern images", generator=options)
    counts = {}
    for split, (images, anns) in parts.items():
        write_json_atomic(
            out / "annotations" / f"{split}.json",
            coco_document(images, anns, {**info, "split": split}),
        )
        counts[split] = dict(images=len(images), annotations=len(anns))
    return counts


def generate(args: Generate) -> dict:
    _validate(args)
    _claim_directory(args)
    t0 = time.perf_counter()
    if args.workers > 1:
        flags = [
            item
            for name, value in asdict(args).items()
            if name not in ("workers", "shard_index", "num_shards")
            for item in (f"--{name.replace('_', '-')}", str(value))
        ]
        base = [
            sys.executable,
            "-m",
            "mani_dock.gen_dataset",
            *flags,
            "--num-shards",
            str(args.workers),
        ]
        procs = [
            subprocess.Popen([*base, "--shard-index", str(k)], stdout=subprocess.DEVNULL)
            for k in range(args.workers)
        ]
        codes = [p.wait() for p in procs]
        if any(codes):
            raise SystemExit(f"a worker failed (exit codes {codes}); run again to resume")
        made = args.num_images
    else:
        made = _generate_shard(args)
    seconds = time.perf_counter() - t0
    summary = dict(
        out=str(args.out),
        images_made=made,
        seconds=round(seconds, 2),
        images_per_s=round(made / seconds, 2) if made else None,
    )
    if all(_done(args.out, i) for i in range(args.num_images)):
        summary["splits"] = merge(args.out)
    print(json.dumps(summary))
    return summary


def preview(args: Preview) -> Path:
    """A contact sheet of the first images with their boxes, for checking labels by eye."""
    doc = load_coco(args.dir / "annotations" / f"{args.split}.json")
    boxes: dict[int, list] = {}
    for ann in doc["annotations"]:
        boxes.setdefault(ann["image_id"], []).append(ann["bbox"])
    tiles = []
    for im in doc["images"][: args.count]:
        img = cv2.imread(str(args.dir / "images" / im["file_name"]))
        img = cv2.resize(img, (img.shape[1] * 2, img.shape[0] * 2), interpolation=cv2.INTER_NEAREST)
        for x, y, w, h in boxes.get(im["id"], []):
            cv2.rectangle(
                img, (int(2 * x), int(2 * y)), (int(2 * (x + w)), int(2 * (y + h))), (0, 255, 0), 1
            )
        tiles.append(img)
    if not tiles:
        raise SystemExit(f"{args.dir}: no images in the {args.split} split")
    cols = 4
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    sheet = np.concatenate(
        [np.concatenate(tiles[r : r + cols], 1) for r in range(0, len(tiles), cols)], 0
    )
    out = args.out or args.dir / "preview.png"
    with atomic_write(out) as tmp:
        cv2.imwrite(str(tmp), sheet)
    print(f"wrote {out}")
    return out


def main(argv: list[str] | None = None):
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "preview":
        return preview(tyro.cli(Preview, args=argv[1:]))
    if argv and argv[0] == "merge":
        counts = merge(tyro.cli(Merge, args=argv[1:]).dir)
        print(json.dumps(counts))
        return counts
    return generate(tyro.cli(Generate, args=argv))


if __name__ == "__main__":
    main()
