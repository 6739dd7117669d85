"""train_detector and eval_detector end to end on a tiny dataset (SSDlite: the quickest arch)."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from mani_dock import eval_detector, train_detector
from mani_dock.perception.metrics import match_detections
from mani_dock.perception.model import load_checkpoint

TINY = dict(
    arch="ssdlite320_mobilenet_v3_large",
    batch_size=2,
    workers=0,
    max_iters_per_epoch=2,
    warmup_iters=2,
    threads=1,  # the killed subprocess and the in-process resume must sum in the same order
    input_hw=(96, 128),  # the env frames at their own size
)


def _train(data, out, **kw):
    threads = torch.get_num_threads()
    try:
        return train_detector.main(train_detector.Args(data=data, out=out, **{**TINY, **kw}))
    finally:
        torch.set_num_threads(threads)  # leave the other tests their threads


@pytest.fixture(scope="module")
def two_epoch_run(tiny_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "a"
    _train(tiny_dataset, out, epochs=2)
    return out


def test_training_writes_loadable_checkpoints(two_epoch_run, capsys):
    model, info = load_checkpoint(two_epoch_run / "best.pt")
    assert info["arch"] == "ssdlite320_mobilenet_v3_large"
    assert model.transform.fixed_size == (96, 128)  # rebuilt at the size it was trained at
    state = torch.load(two_epoch_run / "last.pt", weights_only=True)
    assert state["epoch"] == 2
    assert (two_epoch_run / "args.json").is_file() and any((two_epoch_run / "tb").iterdir())


def test_backbone_weights_say_what_happens(tiny_dataset, tmp_path, capsys):
    _train(tiny_dataset, tmp_path / "scratch", epochs=1, backbone_weights="none")
    assert "training from scratch" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="no such file"):
        _train(
            tiny_dataset, tmp_path / "x", epochs=1, backbone_weights=str(tmp_path / "missing.pth")
        )


def test_killed_training_resumes_exactly(tiny_dataset, two_epoch_run, tmp_path):
    out = tmp_path / "b"
    cmd = [
        sys.executable,
        "-m",
        "mani_dock.train_detector",
        "--data",
        str(tiny_dataset),
        "--out",
        str(out),
        "--epochs",
        "2",
    ]
    for key, value in TINY.items():
        cmd += [
            f"--{key.replace('_', '-')}",
            *map(str, value if isinstance(value, tuple) else [value]),
        ]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    deadline = time.time() + 900  # a loaded machine is slow to write the first epoch
    while time.time() < deadline and not (out / "last.pt").exists():
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    state = torch.load(out / "last.pt", weights_only=True)
    if state["epoch"] == 2:
        pytest.skip("the run finished before it could be killed")
    _train(tiny_dataset, out, epochs=2, resume=True)
    a = torch.load(two_epoch_run / "final.pt", weights_only=True)["state_dict"]
    b = torch.load(out / "final.pt", weights_only=True)["state_dict"]
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_refusals(tiny_dataset, two_epoch_run, tmp_path):
    with pytest.raises(SystemExit, match="--resume"):
        _train(tiny_dataset, two_epoch_run, epochs=2)
    with pytest.raises(SystemExit, match="epochs"):
        _train(tiny_dataset, two_epoch_run, epochs=3, resume=True)
    with pytest.raises(SystemExit, match="input_hw"):
        _train(tiny_dataset, two_epoch_run, epochs=2, input_hw=(320, 320), resume=True)
    for changed in (dict(optimizer="sgd"), dict(lr=50.0)):  # refused, not ignored
        with pytest.raises(SystemExit, match=f"made with {next(iter(changed))}="):
            _train(tiny_dataset, two_epoch_run, epochs=2, resume=True, **changed)
    with pytest.raises(SystemExit, match="--input-hw is SSDlite's"):
        _train(tiny_dataset, tmp_path / "e", epochs=1, arch="fasterrcnn_mobilenet_v3_large_320_fpn")
    (tmp_path / "notcoco" / "images").mkdir(parents=True)
    (tmp_path / "notcoco" / "annotations").mkdir()
    (tmp_path / "notcoco" / "annotations" / "train.json").write_text('{"hello": 1}')
    with pytest.raises(ValueError, match="not a COCO"):
        _train(tmp_path / "notcoco", tmp_path / "c", epochs=1)
    with pytest.raises(FileNotFoundError, match="images"):
        _train(tmp_path / "empty", tmp_path / "d", epochs=1)
    assert not any((tmp_path / x).exists() for x in "cde")


def test_eval_reports_map_speed_and_onnx(tiny_dataset, two_epoch_run, tmp_path, capsys):
    result = eval_detector.main(
        eval_detector.Args(
            checkpoint=two_epoch_run / "best.pt",
            data=tiny_dataset,
            split="train",
            timing_images=3,
            onnx_check=True,
            export_onnx=tmp_path / "det.onnx",
            results=tmp_path / "res.json",
        )
    )
    for key in ("map50", "map", "images", "ms_per_image", "onnx_max_abs_diff", "onnx_ms_per_image"):
        assert key in result
    assert 0.0 <= result["map50"] <= 1.0 and result["images"] == 6 and result["ms_per_image"] > 0
    boxes = len(
        json.loads((tiny_dataset / "annotations" / "train.json").read_text())["annotations"]
    )
    assert sum(band["boxes"] for band in result["map50_by_area"].values()) == boxes
    assert (tmp_path / "det.onnx").stat().st_size > 1e6
    # an untrained model scores every box alike, so NMS may keep other boxes among equals:
    # this checks that onnxruntime runs the export and gives boxes and scores of the same kind
    assert result["onnx_max_abs_diff"] < 64
    assert json.loads((tmp_path / "res.json").read_text()) == json.loads(
        capsys.readouterr().out.strip().splitlines()[-1]
    )
    # --onnx-check alone exports to a scratch file: nothing is left beside the checkpoint
    alone = eval_detector.main(
        eval_detector.Args(
            checkpoint=two_epoch_run / "best.pt",
            data=tiny_dataset,
            split="train",
            timing_images=1,
            onnx_check=True,
        )
    )
    assert "onnx_ms_per_image" in alone and "onnx" not in alone
    assert not list(two_epoch_run.glob("*.onnx"))


def test_anchor_scales_and_init_from(tiny_dataset, two_epoch_run, tmp_path, capsys):
    scales = (0.06, 0.2, 0.35, 0.5, 0.65, 0.8, 1.0)
    out = tmp_path / "fine"
    _train(
        tiny_dataset,
        out,
        epochs=1,
        anchor_scales=scales,
        init_from=two_epoch_run / "best.pt",
        lr=1e-12,  # so the copied weights barely move
    )
    printed = capsys.readouterr().out
    assert "init: " in printed and "from scratch" not in printed
    model, info = load_checkpoint(out / "final.pt")
    assert model.anchor_generator.scales == list(scales)  # rebuilt with the run's anchors
    # the weights (not BatchNorm's running statistics, which training updates at any lr)
    start = dict(load_checkpoint(two_epoch_run / "best.pt")[0].named_parameters())
    fine = dict(model.named_parameters())
    assert fine.keys() == start.keys()
    assert all(torch.allclose(fine[k], start[k], atol=1e-6) for k in start)
    with pytest.raises(SystemExit, match="anchor_scales"):  # the first option that differs
        _train(tiny_dataset, out, epochs=1, resume=True, lr=1e-12, anchor_scales=(0.1, *scales[1:]))
    with pytest.raises(SystemExit, match="7 values"):
        _train(tiny_dataset, tmp_path / "f", epochs=1, anchor_scales=(0.1, 0.2))
    with pytest.raises(SystemExit, match="rise"):
        _train(tiny_dataset, tmp_path / "g", epochs=1, anchor_scales=scales[::-1])
    with pytest.raises(SystemExit, match="is a ssdlite320"):
        _train(
            tiny_dataset,
            tmp_path / "h",
            epochs=1,
            arch="fasterrcnn_mobilenet_v3_large_320_fpn",
            input_hw=None,
            init_from=two_epoch_run / "best.pt",
        )
    with pytest.raises(SystemExit, match="pick one"):
        _train(tiny_dataset, out, epochs=1, resume=True, init_from=two_epoch_run / "best.pt")
    assert not any((tmp_path / x).exists() for x in "fgh")


def test_faster_rcnn_anchor_sizes_and_proposals(tiny_dataset, tmp_path):
    frcnn = dict(arch="fasterrcnn_mobilenet_v3_large_fpn", input_hw=None, min_size=96)
    sizes = (8, 16, 32, 64, 128)
    out = tmp_path / "frcnn"
    _train(
        tiny_dataset,
        out,
        epochs=1,
        anchor_sizes=sizes,
        rpn_proposals=(64, 32),
        box_batch_size=16,
        **frcnn,
    )
    model, _ = load_checkpoint(out / "final.pt")  # rebuilt as trained
    assert all(level == sizes for level in model.rpn.anchor_generator.sizes)
    assert model.rpn._post_nms_top_n == dict(training=64, testing=32)
    assert model.roi_heads.fg_bg_sampler.batch_size_per_image == 16
    with pytest.raises(SystemExit, match="anchor_sizes"):
        _train(tiny_dataset, out, epochs=1, resume=True, **frcnn)
    with pytest.raises(SystemExit, match="5 values"):
        _train(tiny_dataset, tmp_path / "a", epochs=1, anchor_sizes=(8, 16), **frcnn)
    with pytest.raises(SystemExit, match="Faster R-CNN's"):
        _train(tiny_dataset, tmp_path / "b", epochs=1, anchor_sizes=sizes)
    with pytest.raises(SystemExit, match="--box-batch-size is Faster R-CNN's"):
        _train(tiny_dataset, tmp_path / "c", epochs=1, box_batch_size=16)
    with pytest.raises(SystemExit, match="positive"):
        _train(tiny_dataset, tmp_path / "d", epochs=1, rpn_proposals=(0, 32), **frcnn)
    assert not any((tmp_path / x).exists() for x in "abcd")


def test_map50_by_area_bands(tiny_dataset):
    from mani_dock.perception.coco import load_coco
    from mani_dock.perception.metrics import area_bands, map50_by_area

    bands = area_bands([150, 600])
    assert bands == {"<150": [0.0, 150], "150-600": [150, 600], ">=600": [600, 1e10]}
    for bad in ([], [600, 150], [0, 10], [5, 5]):
        with pytest.raises(ValueError, match="increasing"):
            area_bands(bad)
    annotations = tiny_dataset / "annotations" / "train.json"
    truth = load_coco(annotations)["annotations"]
    perfect = [
        dict(image_id=a["image_id"], category_id=a["category_id"], bbox=a["bbox"], score=1.0)
        for a in truth
    ]
    edges = sorted(a["area"] for a in truth)
    split = area_bands([(edges[0] + edges[-1]) / 2])  # a band on each side of the middle
    found = map50_by_area(annotations, perfect, split)
    assert sum(b["boxes"] for b in found.values()) == len(truth)
    assert all(b["map50"] == 1.0 for b in found.values() if b["boxes"])
    small = [d for d, a in zip(perfect, truth, strict=True) if a["area"] >= edges[-1]]
    missed = map50_by_area(annotations, small, split)  # only the largest found
    assert missed[next(iter(split))]["map50"] == 0.0


def test_faster_rcnn_exports_scores_as_scores(tmp_path):
    """torchvision's Faster R-CNN returns boxes, labels, scores (SSD: boxes, scores, labels);
    the export must name each output by what it holds, whatever the arch."""
    import numpy as np

    from mani_dock.perception.model import build_model
    from mani_dock.perception.onnx_export import export_onnx, one_thread_session

    torch.manual_seed(0)
    model = build_model("fasterrcnn_mobilenet_v3_large_fpn", dict(min_size=96, max_size=128))
    model.eval()
    image = torch.rand(3, 96, 128)
    with torch.inference_mode():
        ref = model([image])[0]
    assert len(ref["scores"]) > 0  # an untrained head still scores its proposals
    export_onnx(model, tmp_path / "frcnn.onnx", 96, 128)
    boxes, scores, labels = one_thread_session(tmp_path / "frcnn.onnx").run(
        None, {"image": image.numpy()}
    )
    assert scores.dtype == np.float32 and labels.dtype == np.int64
    assert np.allclose(np.sort(scores)[::-1][:5], ref["scores"][:5].numpy(), atol=1e-4)
    assert boxes.shape == (len(scores), 4) and set(labels.tolist()) <= {1}


def test_match_detections_is_greedy_by_score():
    labelled = [dict(bbox=[0, 0, 10, 10]), dict(bbox=[50, 50, 10, 10])]
    detections = [
        dict(bbox=[1, 1, 10, 10], score=0.6),  # IoU 0.68 with the first: a duplicate, unmatched
        dict(bbox=[0, 0, 10, 10], score=0.9),  # the first, exactly
        dict(bbox=[80, 80, 5, 5], score=0.95),  # on nothing
    ]
    found, unmatched = match_detections(labelled, detections)
    assert found == [True, False]
    assert unmatched[0] == 0.0 and abs(unmatched[1] - 81 / 119) < 1e-6
    assert match_detections(labelled, []) == ([False, False], [])
    assert match_detections([], detections[:1]) == ([], [0.0])
