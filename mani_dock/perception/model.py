"""The learned pattern detector: torchvision's detection models with a one-class head, the
checkpoint format that carries them, and the env backend that runs one batched."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
import torchvision
from torchvision.models.detection import (
    fasterrcnn_mobilenet_v3_large_320_fpn,
    fasterrcnn_mobilenet_v3_large_fpn,
    ssdlite320_mobilenet_v3_large,
)
from torchvision.models.detection.anchor_utils import AnchorGenerator, DefaultBoxGenerator

from mani_dock.paths import SHIPPED_DETECTOR
from mani_dock.runs import save_atomic
from mani_dock.task.detection import CameraFrame, Detections

CHECKPOINT_FORMAT = "mani_dock.detector/1"
SSD_INPUT_HW = (320, 320)  # what ssdlite320_mobilenet_v3_large resizes every image to
SHIPPED_INPUT_HW = (384, 512)  # models/detector.pt's: the frames' 3:4, upscaled 4x
SHIPPED_ANCHOR_SCALES = (0.06, 0.2, 0.35, 0.5, 0.65, 0.8, 1.0)  # torchvision's, finest lowered
SSD_LEVELS = 6  # SSDlite's feature maps, each with its own default-box scale
SSD_ASPECT_RATIOS = [[2, 3]] * SSD_LEVELS  # torchvision's, which its head is sized for
RPN_SIZES = 5  # torchvision's MobileNet Faster R-CNNs: 5 anchor sizes x 3 ratios on every level
RPN_ASPECT_RATIOS = (0.5, 1.0, 2.0)
# the lowest score that counts as the pattern (torchvision's box_score_thresh at inference):
# on the frames a searching robot sees, 0.5 let furniture through in 1.1-1.5 % of the frames
# without the pattern, 0.8 in none, at a recall of 0.89 for 0.96 (scripts/detector_agreement.py)
SCORE_THRESHOLD = 0.8
CLASS_NAMES = ["charging_pattern"]  # label 1; torchvision keeps 0 for the background
ARCHS = {
    "fasterrcnn_mobilenet_v3_large_fpn": fasterrcnn_mobilenet_v3_large_fpn,
    "fasterrcnn_mobilenet_v3_large_320_fpn": fasterrcnn_mobilenet_v3_large_320_fpn,
    "ssdlite320_mobilenet_v3_large": ssdlite320_mobilenet_v3_large,
}


def check_input_hw(arch: str, input_hw, name: str = "input_hw") -> None:
    """SSDlite's input size must be (height, width) of >= 32 px; other archs do not take one."""
    if not arch.startswith("ssdlite"):
        raise ValueError(f"{name} is SSDlite's; {arch} takes min_size and max_size")
    if len(input_hw) != 2 or min(input_hw) < 32:
        raise ValueError(f"{name} must be a height and a width of >= 32 px, got {input_hw}")


def check_anchor_scales(arch: str, scales, name: str = "anchor_scales") -> None:
    """SSDlite's default-box scales: one per feature map plus the last one's upper neighbour,
    rising, as fractions of the image in (0, 1]."""
    if not arch.startswith("ssdlite"):
        raise ValueError(f"{name} is SSDlite's; {arch} has its own anchor sizes")
    scales = list(scales)
    if len(scales) != SSD_LEVELS + 1:
        raise ValueError(f"{name} needs {SSD_LEVELS + 1} values, got {len(scales)}: {scales}")
    if not all(0 < a < b <= 1 for a, b in zip(scales, scales[1:], strict=False)):
        raise ValueError(f"{name} must rise strictly within (0, 1], got {scales}")


def check_anchor_sizes(arch: str, sizes, name: str = "anchor_sizes") -> None:
    """Faster R-CNN's RPN anchor sizes: 5 rising side lengths in pixels of the resized image."""
    if not arch.startswith("fasterrcnn"):
        raise ValueError(f"{name} is Faster R-CNN's; {arch} takes anchor_scales")
    sizes = list(sizes)
    if len(sizes) != RPN_SIZES:
        raise ValueError(f"{name} needs {RPN_SIZES} values, got {len(sizes)}: {sizes}")
    if not all(0 < a < b for a, b in zip(sizes, sizes[1:], strict=False)):
        raise ValueError(f"{name} must rise strictly from > 0 px, got {sizes}")


def build_model(arch: str, model_kwargs: dict[str, Any] | None = None, weights_backbone=None):
    """A torchvision detector for one class (plus background), by its builder's name.
    `model_kwargs` go to the builder, except SSDlite's `input_hw` (its builder fixes 320 x 320;
    the anchors follow the feature maps of whatever size comes in) and `anchor_scales` (its
    builder's run from 0.2 of the image up, larger than most of our far-away patterns) and
    Faster R-CNN's `anchor_sizes` (its builders' start at 32 px, as large as a near pattern)."""
    if arch not in ARCHS:
        raise ValueError(f"arch={arch!r} is not one of {sorted(ARCHS)}")
    kwargs = dict(model_kwargs or {})
    input_hw = kwargs.pop("input_hw", None)
    if input_hw is not None:
        check_input_hw(arch, input_hw)
    anchor_scales = kwargs.pop("anchor_scales", None)
    if anchor_scales is not None:
        check_anchor_scales(arch, anchor_scales)
    anchor_sizes = kwargs.pop("anchor_sizes", None)
    if anchor_sizes is not None:
        check_anchor_sizes(arch, anchor_sizes)
    model = ARCHS[arch](
        weights=None,
        weights_backbone=weights_backbone,
        num_classes=len(CLASS_NAMES) + 1,
        **kwargs,
    )
    if input_hw is not None:
        model.transform.fixed_size = tuple(int(x) for x in input_hw)
    if anchor_scales is not None:
        # same boxes per location, so the builder's head fits them unchanged
        model.anchor_generator = DefaultBoxGenerator(
            SSD_ASPECT_RATIOS, scales=[float(x) for x in anchor_scales]
        )
    if anchor_sizes is not None:
        # every FPN level gets all sizes, as the builders do: the RPN head fits unchanged
        levels = len(model.rpn.anchor_generator.sizes)
        model.rpn.anchor_generator = AnchorGenerator(
            (tuple(int(x) for x in anchor_sizes),) * levels, (RPN_ASPECT_RATIOS,) * levels
        )
    return model


def save_checkpoint(path: Path, model: torch.nn.Module, arch: str, model_kwargs: dict, extra=None):
    """Write atomically: a temporary file renamed over the target, so a kill never leaves a
    half-written checkpoint under the real name."""
    payload = dict(
        format=CHECKPOINT_FORMAT,
        arch=arch,
        model_kwargs=model_kwargs,
        class_names=CLASS_NAMES,
        torchvision=torchvision.__version__,
        state_dict=model.state_dict(),
        **(extra or {}),
    )
    save_atomic(Path(path), payload)


def load_checkpoint(path: Path, map_location="cpu") -> tuple[torch.nn.Module, dict]:
    """Rebuild the model a checkpoint describes. Loads with `weights_only=True` (no code runs)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"detector checkpoint {path} does not exist")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # corrupt, truncated, or not a torch file
        raise ValueError(f"{path} is not a readable detector checkpoint: {e}") from e
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a mani_dock detector checkpoint ({CHECKPOINT_FORMAT})")
    model = build_model(payload["arch"], payload.get("model_kwargs"))
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as e:
        raise ValueError(f"{path}: weights do not fit arch {payload['arch']!r}: {e}") from e
    return model.eval(), payload


RUNTIMES = ("auto", "torch", "onnxruntime")


def model_detector(checkpoint: Path | str = SHIPPED_DETECTOR, **kwargs) -> ModelDetector:
    """The ``detector="model"`` backend: a checkpoint, by default the shipped models/detector.pt."""
    checkpoint = Path(checkpoint)
    if not checkpoint.is_file():
        raise ValueError(
            f"detector='model': no checkpoint at {checkpoint}; pass "
            "detector_kwargs=dict(checkpoint=PATH) (a checkout ships models/detector.pt)"
        )
    return ModelDetector(checkpoint, **kwargs)


class ModelDetector:
    """Runs a fine-tuned checkpoint on the batch; keeps the best pattern box per frame.

    `runtime="onnxruntime"` runs the model as the paper does inside the simulator: exported to
    ONNX (in memory, at the first frame's size) and run by onnxruntime on one CPU thread, about
    4x faster than torch on the CPU (`eval_detector`'s `onnx_ms_per_image`) with the same boxes
    to 1e-4. "auto": onnxruntime for frames on the CPU, torch for frames on a GPU."""

    needs = "rgb"

    def __init__(
        self,
        checkpoint: Path,
        score_threshold: float = SCORE_THRESHOLD,
        device: str | None = None,
        runtime: str = "auto",
    ):
        if not 0.0 <= score_threshold <= 1.0:
            raise ValueError(f"score_threshold must be in [0, 1], got {score_threshold}")
        if runtime not in RUNTIMES:
            raise ValueError(f"runtime must be one of {RUNTIMES}, got {runtime!r}")
        self.model, self.info = load_checkpoint(checkpoint)
        self.score_threshold = score_threshold
        self.device = device
        self.runtime = runtime
        self._session = None

    def seed(self, seed: int) -> None:  # deterministic
        pass

    def _use_onnxruntime(self, device: torch.device) -> bool:
        return self.runtime == "onnxruntime" or (self.runtime == "auto" and device.type == "cpu")

    def _onnx_session(self, height: int, width: int):
        if self._session is None:
            import io

            from mani_dock.perception.onnx_export import export_onnx, one_thread_session

            buffer = io.BytesIO()
            export_onnx(self.model, buffer, height, width)
            self._session = one_thread_session(buffer.getvalue())
            self._session_hw = (height, width)
        if self._session_hw != (height, width):
            raise ValueError(
                f"frames of {height}x{width} after {self._session_hw[0]}x{self._session_hw[1]}: "
                "the ONNX export has one size (runtime='torch' takes any)"
            )
        return self._session

    @torch.inference_mode()
    def _predict(self, images: torch.Tensor) -> list[dict[str, torch.Tensor]]:
        """torchvision's output dicts for (N, 3, H, W) images in [0, 1]."""
        if not self._use_onnxruntime(images.device):
            self.model.to(images.device)
            return self.model(list(images))
        session = self._onnx_session(*images.shape[-2:])
        outputs = []
        for image in images.cpu().numpy():
            boxes, scores, labels = session.run(None, {"image": image})
            outputs.append(
                dict(
                    boxes=torch.from_numpy(boxes),
                    scores=torch.from_numpy(scores),
                    labels=torch.from_numpy(labels),
                )
            )
        return outputs

    def __call__(self, frame: CameraFrame) -> Detections:
        device = torch.device(self.device) if self.device else frame.rgb.device
        images = frame.rgb.to(device).permute(0, 3, 1, 2).float() / 255.0
        outputs = self._predict(images)
        det = Detections.none(len(outputs), frame.rgb.device)
        for i, out in enumerate(outputs):
            keep = (out["labels"] == 1) & (out["scores"] >= self.score_threshold)
            if keep.any():
                best = out["scores"].masked_fill(~keep, -1).argmax()
                det.found[i] = True
                det.boxes[i] = out["boxes"][best].to(det.boxes.device)
                det.scores[i] = out["scores"][best].to(det.scores.device)
        return det
