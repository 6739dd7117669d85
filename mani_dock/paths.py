"""Where the package's files live, from a checkout or an installed wheel."""

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
# `mani_dock/assets` links to the repository's top-level `assets/` and is copied into wheels.
ASSET_DIR = PACKAGE_DIR / "assets"
GIRAFF_URDF = ASSET_DIR / "robots" / "giraff" / "giraff.urdf"
# the fine-tuned pattern detector shipped in the repository (`detector="model"` by default)
SHIPPED_DETECTOR = PACKAGE_DIR.parent / "models" / "detector.pt"
