"""ONNX export of a detector, and a check that onnxruntime agrees with torch."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import torch

from mani_dock.runs import atomic_write


class _BoxesScoresLabels(torch.nn.Module):
    """A detector whose output is (boxes, scores, labels) in that order: torchvision's dicts
    keep their own (SSD: boxes, scores, labels; Faster R-CNN: boxes, labels, scores), and the
    ONNX outputs are named by position."""

    def __init__(self, model: torch.nn.Module):
        super().__init__()
        self.model = model

    def forward(self, images: list[torch.Tensor]):
        out = self.model(images)[0]
        return out["boxes"], out["scores"], out["labels"]


def export_onnx(model: torch.nn.Module, path: Path | io.BytesIO, height: int, width: int):
    """Export for one (3, H, W) float image in [0, 1]; outputs boxes, scores, labels. A path is
    written atomically (a temporary name, then renamed); a BytesIO is filled in memory."""
    if isinstance(path, io.BytesIO):
        _export(model, path, height, width)
        return path
    with atomic_write(Path(path)) as tmp:
        _export(model, str(tmp), height, width)
    return path


def _export(model: torch.nn.Module, target: str | io.BytesIO, height: int, width: int) -> None:
    model.eval()
    torch.onnx.export(
        _BoxesScoresLabels(model),
        ([torch.rand(3, height, width)],),
        target,
        dynamo=False,
        opset_version=17,
        input_names=["image"],
        output_names=["boxes", "scores", "labels"],
    )


def one_thread_session(model: Path | bytes):
    """An onnxruntime CPU session on one thread (as inside one env process), from a file or
    the bytes of an in-memory export."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = 1
    source = model if isinstance(model, bytes) else str(model)
    return ort.InferenceSession(source, options, providers=["CPUExecutionProvider"])


def onnx_ms_per_image(path: Path, images: list[torch.Tensor]) -> float:
    """onnxruntime's time per image on one CPU thread, batch 1 (after one warm-up run)."""
    import time

    session = one_thread_session(path)
    arrays = [image.numpy() for image in images]
    session.run(None, {"image": arrays[0]})
    t0 = time.perf_counter()
    for array in arrays:
        session.run(None, {"image": array})
    return round(1000 * (time.perf_counter() - t0) / len(arrays), 2)


def onnx_max_abs_diff(
    model: torch.nn.Module, path: Path, images: list[torch.Tensor], top: int = 10
) -> float:
    """How far onnxruntime's output is from torch's on `images`: over the `top` best boxes, the
    largest score difference (both sorted) and the largest distance from a box to its nearest
    counterpart (so boxes of equal score may come out in any order)."""
    session = one_thread_session(path)
    worst = 0.0
    model.eval()
    with torch.inference_mode():
        for image in images:
            ref = model([image])[0]
            boxes, scores, _ = session.run(None, {"image": image.numpy()})
            ref_boxes, ref_scores = ref["boxes"].numpy(), ref["scores"].numpy()
            k = min(top, len(scores), len(ref_scores))
            if k == 0:
                if len(scores) != len(ref_scores):
                    return float("inf")
                continue
            best = np.argsort(-scores, kind="stable")[:k]
            worst = max(
                worst,
                float(np.abs(np.sort(scores)[::-1][:k] - np.sort(ref_scores)[::-1][:k]).max()),
            )
            gaps = np.abs(boxes[best][:, None] - ref_boxes[None]).max(-1).min(1)
            worst = max(worst, float(gaps.max()))
    return worst
