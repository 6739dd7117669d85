"""ONNX export of a detector, and a check that onnxruntime agrees with torch."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch


def export_onnx(model: torch.nn.Module, path: Path, height: int, width: int) -> Path:
    """Export for one (3, H, W) float image in [0, 1]; outputs boxes, scores, labels."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    example = torch.rand(3, height, width)
    model.eval()
    torch.onnx.export(
        model,
        ([example],),
        str(tmp),
        dynamo=False,
        opset_version=17,
        input_names=["image"],
        output_names=["boxes", "scores", "labels"],
    )
    os.replace(tmp, path)
    return path


def onnx_max_abs_diff(
    model: torch.nn.Module, path: Path, images: list[torch.Tensor], top: int = 10
) -> float:
    """How far onnxruntime's output is from torch's on `images`: over the `top` best boxes, the
    largest score difference (both sorted) and the largest distance from a box to its nearest
    counterpart (so boxes of equal score may come out in any order)."""
    import onnxruntime as ort

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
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
