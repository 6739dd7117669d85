"""The pattern dataset as torchvision detection samples: `(image, {"boxes", "labels", ...})`."""

from __future__ import annotations

from pathlib import Path

import torch
from torchvision import tv_tensors
from torchvision.datasets import CocoDetection, wrap_dataset_for_transforms_v2
from torchvision.transforms import v2

from mani_dock.perception.coco import load_coco


def train_transforms() -> v2.Compose:
    """Photometric changes (the lighting range the generator makes, and beyond), scale changes,
    and left-right flips, which keep three circles in a row a pattern."""
    return v2.Compose(
        [
            v2.ToImage(),
            v2.RandomPhotometricDistort(brightness=(0.5, 1.5), contrast=(0.6, 1.4), p=0.8),
            v2.RandomApply([v2.RandomZoomOut(fill=128, side_range=(1.0, 1.6))], p=0.3),
            v2.RandomApply(
                [
                    v2.RandomResizedCrop(
                        (96, 128), scale=(0.5, 1.0), ratio=(1.2, 1.45), antialias=True
                    )
                ],
                p=0.3,
            ),
            v2.RandomHorizontalFlip(0.5),
            v2.ToDtype(torch.float32, scale=True),
            v2.SanitizeBoundingBoxes(min_size=2),
        ]
    )


def eval_transforms() -> v2.Compose:
    return v2.Compose([v2.ToImage(), v2.ToDtype(torch.float32, scale=True)])


def resolve_annotations(data: Path, split: str) -> tuple[Path, Path]:
    """(images folder, annotation file) for a dataset folder and a split name or JSON path."""
    data = Path(data)
    ann = Path(split) if split.endswith(".json") else data / "annotations" / f"{split}.json"
    images = data / "images"
    if not images.is_dir():
        raise FileNotFoundError(f"{data} has no images/ folder: not a dataset made by gen_dataset")
    doc = load_coco(ann)  # clear errors for missing or non-COCO files
    if not doc["images"]:
        raise ValueError(f"{ann} lists no images")
    return images, ann


class PatternDataset(torch.utils.data.Dataset):
    """COCO images and boxes (xyxy) with label 1 for `charging_pattern`; images without a
    pattern keep empty (0, 4) boxes so the detector learns what is not one."""

    def __init__(self, data: Path, split: str, transforms: v2.Compose | None = None):
        images, ann = resolve_annotations(data, split)
        self.annotation_file = ann
        self.transforms = transforms or eval_transforms()
        self.coco_dataset = wrap_dataset_for_transforms_v2(
            CocoDetection(str(images), str(ann)), target_keys=("boxes", "labels", "image_id")
        )

    def __len__(self) -> int:
        return len(self.coco_dataset)

    def __getitem__(self, index: int):
        image, target = self.coco_dataset[index]
        if "boxes" not in target:  # no annotation in this image
            w, h = image.size
            target["boxes"] = tv_tensors.BoundingBoxes(
                torch.zeros(0, 4), format="XYXY", canvas_size=(h, w)
            )
            target["labels"] = torch.zeros(0, dtype=torch.int64)
        target["image_id"] = int(target["image_id"])
        return self.transforms(image, target)


def collate(batch):
    return tuple(zip(*batch, strict=True))
