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


def onnx_max_abs_diff(model: torch.nn.Module, path: Path, images: list[torch.Tensor]) -> float:
    """Largest difference between torch's and onnxruntime's boxes and scores on `images`
    (infinite when they disagree on how many boxes there are)."""
    import onnxruntime as ort

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    worst = 0.0
    model.eval()
    with torch.inference_mode():
        for image in images:
            ref = model([image])[0]
            boxes, scores, labels = session.run(None, {"image": image.numpy()})
            if boxes.shape != tuple(ref["boxes"].shape):
                return float("inf")
            # the best `top` boxes, by score: equal scores may come out in another order
            top = min(10, len(scores))
            mine, theirs = (
                np.argsort(-scores, kind="stable")[:top],
                torch.argsort(-ref["scores"], stable=True)[:top],
            )
            worst = max(
                worst, float(np.abs(boxes[mine] - ref["boxes"][theirs].numpy()).max(initial=0.0))
            )
            worst = max(
                worst, float(np.abs(scores[mine] - ref["scores"][theirs].numpy()).max(initial=0.0))
            )
    return worst
