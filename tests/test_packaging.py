import os
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_carries_the_robot_and_the_shipped_models(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp_path), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    (wheel,) = tmp_path.glob("mani_dock-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "mani_dock/assets/robots/giraff/giraff.urdf" in names
    assert {
        f"mani_dock/models/{m}.pt" for m in ("detector", "ppo_paper", "ppo_shield", "bc_sd")
    } <= set(names)
    # installed alone, away from the checkout, the wheel builds detector="model" from its copy
    target = tmp_path / "site"
    install = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target)]
    out = subprocess.run([*install, str(wheel)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    probe = (
        "import mani_dock; from mani_dock.paths import SHIPPED_DETECTOR; "
        "from mani_dock.task.detection import make_detector; "
        "print(make_detector('model').info['arch'], SHIPPED_DETECTOR)"
    )
    run = subprocess.run(
        [sys.executable, "-c", probe],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(target)},
    )
    assert run.returncode == 0, run.stderr
    arch, path = run.stdout.split()
    assert arch.startswith("ssdlite") and Path(path).is_relative_to(target)
