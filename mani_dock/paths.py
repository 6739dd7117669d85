"""Where the package's files live, from a checkout or an installed wheel."""

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
# `mani_dock/assets` links to the repository's top-level `assets/` and is copied into wheels.
ASSET_DIR = PACKAGE_DIR / "assets"
GIRAFF_URDF = ASSET_DIR / "robots" / "giraff" / "giraff.urdf"
# `mani_dock/models` links to the repository's `models/` and is copied into wheels likewise
MODEL_DIR = PACKAGE_DIR / "models"
# the fine-tuned pattern detector shipped with the package (`detector="model"` by default)
SHIPPED_DETECTOR = MODEL_DIR / "detector.pt"
