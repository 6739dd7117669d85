"""docs/results.md is made from results/eval, and each row's command describes its folder."""

import importlib.util
import json
import shlex
import sys
from pathlib import Path

import tyro

from mani_dock import evaluate

ROOT = Path(__file__).resolve().parent.parent
spec = importlib.util.spec_from_file_location("results_table", ROOT / "scripts/results_table.py")
results_table = importlib.util.module_from_spec(spec)
sys.modules["results_table"] = results_table  # its dataclass looks itself up there
spec.loader.exec_module(results_table)


def test_a_rows_command_gives_back_its_folders_config(tmp_path):
    for options in (
        dict(obstacles=2, shield=True, detector="model", odometry_noise=(0.02, 0.0175)),
        dict(shield=True, shield_margin=0.05, furniture=3, time_limit_s=50.0),
        dict(detector="model", detector_threshold=0.8),
        dict(detector="model", detector_threshold=0.5),
    ):
        args = evaluate.Args(checkpoint=Path("models/bc_sd.pt"), seed=7, episodes=4, **options)
        config = evaluate._config(args)
        line = results_table.command(config, 4, "results/eval/x")
        words = shlex.split(line)
        assert words[:3] == ["python", "-m", "mani_dock.evaluate"]
        again = tyro.cli(evaluate.Args, args=words[3:])
        assert evaluate._config(again) == config
        assert again.episodes == 4 and again.out == Path("results/eval/x")


def test_an_unfinished_folder_is_listed_without_figures(tmp_path):
    folder = tmp_path / "eval" / "run"
    folder.mkdir(parents=True)
    config = evaluate._config(evaluate.Args(checkpoint=Path("models/bc_sd.pt")))
    (folder / "config.json").write_text(json.dumps(config))
    (folder / "episodes.csv").write_text("")
    results_table.ROOT = tmp_path
    try:
        text = results_table.table(tmp_path / "eval")
    finally:
        results_table.ROOT = ROOT
    assert "0 on file, unfinished" in text


def test_docs_results_is_current():
    assert results_table.main(results_table.Args(check=True)) == 0
