"""The synthetic pattern dataset: COCO validity, label geometry, determinism, resume, refusals."""

import filecmp
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from pycocotools.coco import COCO
from torchvision.ops import box_iou

from mani_dock.gen_dataset import Generate, generate, main

SMALL = [
    "--num-images",
    "8",
    "--seed",
    "3",
    "--width",
    "64",
    "--height",
    "48",
    "--images-per-room",
    "3",
]


def _args(out: Path, **kw) -> Generate:
    base = dict(out=out, num_images=8, seed=3, width=64, height=48, images_per_room=3)
    return Generate(**{**base, **kw})


def _same_tree(a: Path, b: Path) -> None:
    files_a = sorted(
        p.relative_to(a) for p in a.rglob("*") if p.is_file() and p.name != "preview.png"
    )
    files_b = sorted(
        p.relative_to(b) for p in b.rglob("*") if p.is_file() and p.name != "preview.png"
    )
    assert files_a == files_b
    mismatch = [f for f in files_a if not filecmp.cmp(a / f, b / f, shallow=False)]
    assert not mismatch, mismatch


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "ds"
    generate(_args(out))
    return out


def test_coco_output_loads_and_boxes_lie_inside(reference):
    for split in ("train", "val"):
        coco = COCO(str(reference / "annotations" / f"{split}.json"))
        assert coco.getCatIds(catNms=["charging_pattern"]) == [1]
        for ann in coco.dataset["annotations"]:
            im = coco.imgs[ann["image_id"]]
            x, y, w, h = ann["bbox"]
            assert (
                x >= 0
                and y >= 0
                and x + w <= im["width"]
                and y + h <= im["height"]
                and w > 0
                and h > 0
            )
    train = json.loads((reference / "annotations" / "train.json").read_text())
    assert (
        train["info"]["generator"]["seed"] == 3
        and "min_visible_fraction" in train["info"]["generator"]
    )
    n = len(train["images"]) + len(
        json.loads((reference / "annotations" / "val.json").read_text())["images"]
    )
    assert n == 8
    assert len(train["annotations"]) >= len(
        train["images"]
    )  # several patterns per image on average


def test_labels_match_the_patterns_projected_corners():
    from mani_dock.gen_dataset import _make_scene

    scene = _make_scene(_args(Path("unused"), width=128, height=96))
    scene.reset(seed=0, options=dict(reconfigure=True))
    checked = 0
    for seed in range(12):
        scene.arrange(seed)
        _, labels = scene.render_labelled(0.3, 4.0)
        for lab in labels:
            x, y, w, h = lab["bbox"]
            px0, py0, px1, py1 = lab["projected_box"]
            inside = px0 > 1 and py0 > 1 and px1 < 127 and py1 < 95
            if lab["visible_fraction"] > 0.9 and inside and w > 8:
                iou = box_iou(
                    torch.tensor([[x, y, x + w, y + h]]), torch.tensor([lab["projected_box"]])
                )
                assert iou.item() > 0.75, lab
                checked += 1
    scene.close()
    assert checked >= 5


def test_same_seed_same_bytes(reference, tmp_path):
    generate(_args(tmp_path / "again"))
    _same_tree(reference, tmp_path / "again")


def test_shards_then_merge_equal_one_run(reference, tmp_path):
    out = tmp_path / "sharded"
    generate(_args(out, num_shards=2, shard_index=1))
    assert not (out / "annotations").exists()  # incomplete: nothing assembled yet
    generate(_args(out, num_shards=2, shard_index=0))
    _same_tree(reference, out)


def test_killed_run_resumes_to_the_same_result(reference, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "mani_dock.gen_dataset", "--out", str(out), *SMALL]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    deadline = time.time() + 240
    while time.time() < deadline and len(list((out / "labels").glob("*.json"))) < 3:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    made = len(list((out / "labels").glob("*.json")))
    assert 3 <= made < 8, made
    assert not (out / "annotations").exists()
    generate(_args(out))
    _same_tree(reference, out)


def test_a_truncated_image_is_made_again(reference, tmp_path):
    out = tmp_path / "cut"
    shutil.copytree(reference, out)
    shutil.rmtree(out / "annotations")  # as a run that has not assembled yet
    image = out / "images" / "000002.png"
    image.write_bytes(image.read_bytes()[:200])
    generate(_args(out))
    _same_tree(reference, out)


def test_refuses_bad_input(reference, tmp_path):
    with pytest.raises(SystemExit, match="other options"):
        generate(_args(reference, seed=4))
    (tmp_path / "stuff").mkdir()
    (tmp_path / "stuff" / "notes.txt").write_text("mine")
    with pytest.raises(SystemExit, match="not a dataset"):
        generate(_args(tmp_path / "stuff"))
    with pytest.raises(SystemExit, match="num-images"):
        main(["--out", str(tmp_path / "x"), "--num-images", "0"])
    with pytest.raises(SystemExit, match="val-fraction"):
        main(["--out", str(tmp_path / "x"), "--val-fraction", "1.5"])
    assert not (tmp_path / "x").exists()


def test_preview_draws_a_contact_sheet(reference, tmp_path):
    out = main(["preview", str(reference), "--out", str(tmp_path / "sheet.png"), "--count", "4"])
    import cv2

    sheet = cv2.imread(str(out))
    assert sheet.shape == (2 * 48, 4 * 2 * 64, 3)
