"""docs/results.md is made from results/eval, and each row's command describes its folder."""

import json
import shlex
from pathlib import Path

import tyro
from scripts_loader import load_script

from mani_dock import evaluate
from mani_dock.runs import file_digest

results_table = load_script("results_table")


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


def _table_of_one_folder(tmp_path, monkeypatch, summary: dict | None = None) -> str:
    """The table of one evaluation folder with no episodes on file, and `summary` if given."""
    folder = tmp_path / "eval" / "run"
    folder.mkdir(parents=True)
    config = evaluate._config(evaluate.Args(checkpoint=Path("models/bc_sd.pt")))
    (folder / "config.json").write_text(json.dumps(config))
    (folder / "episodes.csv").write_text("")
    if summary is not None:
        (folder / "summary.json").write_text(json.dumps(summary))
    monkeypatch.setattr(results_table, "ROOT", tmp_path)
    return results_table.table(tmp_path / "eval")


def test_an_unfinished_folder_is_listed_without_figures(tmp_path, monkeypatch):
    assert "0 on file, unfinished" in _table_of_one_folder(tmp_path, monkeypatch)


def test_a_folder_where_nothing_docked_is_listed_without_a_time(tmp_path, monkeypatch):
    summary = dict(episodes=2, success_rate=0.0, collision_rate=1.0, mean_time_s=None)
    text = _table_of_one_folder(tmp_path, monkeypatch, summary)
    assert "| 2 | 0.0 (0.0-" in text
    assert "| none docked |" in text


def test_a_folder_of_weights_since_replaced_names_their_digest(tmp_path, monkeypatch):
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "p.pt").write_bytes(b"the weights shipped today")
    monkeypatch.setattr(results_table, "ROOT", tmp_path)
    config = evaluate._config(evaluate.Args(checkpoint=Path("models/bc_sd.pt")))
    config["checkpoint"] = "models/p.pt"
    config["checkpoint_sha256"] = "0123456789abcdef"
    assert results_table.earlier_weights(config) == "01234567"
    assert "--checkpoint <models/p.pt at 01234567>" in results_table.command(config, 4, "x")
    config["checkpoint_sha256"] = file_digest(tmp_path / "models" / "p.pt")
    assert results_table.earlier_weights(config) is None
    assert "--checkpoint models/p.pt " in results_table.command(config, 4, "x")


def test_docs_results_is_current():
    assert results_table.main(results_table.Args(check=True)) == 0


def test_a_shipped_models_default_folder_holds_its_evaluation(monkeypatch):
    """`evaluate --checkpoint models/X.pt` without --out resumes the folder on file (the
    README's commands), never refused as another evaluation."""
    root = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(root)
    checked = 0
    for config_path in sorted((root / "results/eval").glob("*/config.json")):
        config = json.loads(config_path.read_text())
        if not config.get("checkpoint", "").startswith("models/"):
            continue
        args = evaluate.args_from_config(config)
        args.out = None
        if evaluate._check(args) != config_path.parent.relative_to(root):
            continue  # made with its own --out
        difference = evaluate.config_difference(config, evaluate._config(args))
        assert difference == {}, config_path.parent
        checked += 1
    assert checked >= 10
