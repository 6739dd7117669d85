"""Fig. 5 from TensorBoard logs."""

import json

import numpy as np
import pytest
from torch.utils.tensorboard import SummaryWriter

from mani_dock.plot import Args, main, read_scalars, window_means


def test_window_means():
    ends, means = window_means(np.array([0, 5, 12, 31]), np.array([1.0, 3.0, 5.0, 7.0]), 10)
    assert ends.tolist() == [10, 20, 40] and means.tolist() == [2.0, 5.0, 7.0]
    with pytest.raises(ValueError):
        window_means(np.array([1]), np.array([1.0]), 0)


def test_plot_reads_runs(tmp_path, capsys):
    for name, score in (("ppo", -0.5), ("shaped", 1.0)):
        writer = SummaryWriter(str(tmp_path / name))
        for step in range(0, 30_000, 2500):
            writer.add_scalar("train/return", score, step)
            writer.add_scalar("train/episode_len", 100.0, step)
            writer.add_scalar("train/success_once", float(score > 0 and step >= 10_000), step)
            writer.add_scalar("train/detected", float(step >= 20_000), step)
            if step % 12_500 == 0 and name == "shaped":
                writer.add_scalar("eval/success_once", step / 25_000, step)  # every 5th
        writer.close()
    out = tmp_path / "fig5.png"
    main(Args(runs=[tmp_path / "ppo", tmp_path / "shaped"], out=out))
    curves = json.loads(capsys.readouterr().out.splitlines()[-1])["curves"]
    assert curves["shaped"]["score"] == [1.0, 1.0, 1.0] and curves["ppo"]["steps"][-1] == 30_000
    assert curves["shaped"]["docked"] == [0.0, 1.0, 1.0] and curves["ppo"]["docked"] == [0.0] * 3
    assert curves["ppo"]["detected"] == [0.0, 0.0, 1.0]
    assert curves["ppo"]["entropy"] == [] and curves["ppo"]["entropy_steps"] == []
    assert curves["shaped"]["eval_docked"] == [0.0, 0.5, 1.0] and curves["ppo"]["eval_docked"] == []
    assert curves["shaped"]["eval_docked_steps"] == [10_000, 20_000, 30_000]
    assert out.stat().st_size > 0
    with pytest.raises(SystemExit, match="no TensorBoard"):
        main(Args(runs=[tmp_path / "missing"], out=out))


def test_a_resumed_run_counts_the_episodes_after_its_checkpoint_once(tmp_path, caplog):
    """Killed at step 12k with its checkpoint at 10k: the resumed writer (purge_step=10k)
    logs 10k-20k again, and only those count, without TensorBoard's warning of the drop."""
    killed = SummaryWriter(str(tmp_path), filename_suffix=".a")
    for step in range(0, 12_000, 1000):
        killed.add_scalar("train/success_once", 0.0, step)
    killed.close()
    resumed = SummaryWriter(str(tmp_path), purge_step=10_000, filename_suffix=".b")
    for step in range(10_000, 20_000, 1000):
        resumed.add_scalar("train/success_once", 1.0, step)
    resumed.close()
    steps, values = read_scalars(tmp_path, "train/success_once")
    assert steps.tolist() == list(range(0, 20_000, 1000))
    assert values.tolist() == [0.0] * 10 + [1.0] * 10
    assert not [r for r in caplog.records if "Purging" in r.getMessage()]


def test_plot_draws_earlier_curves_beside_runs(tmp_path, capsys):
    new = tmp_path / "new"
    writer = SummaryWriter(str(new))
    for step in range(0, 20_000, 5000):
        writer.add_scalar("train/return", 0.5, step)
        writer.add_scalar("train/episode_len", 50.0, step)
        writer.add_scalar("train/success_once", 1.0, step)
    writer.close()

    def plot(**kwargs):
        main(Args(runs=[new], out=tmp_path / "fig.png", **kwargs))
        return json.loads(capsys.readouterr().out.splitlines()[-1])["curves"]

    first = tmp_path / "first.json"
    first.write_text("a log line\n" + json.dumps(dict(window=10_000, curves=plot(labels=["old"]))))
    curves = plot(curves_from=[first])
    assert list(curves) == ["old", "new"] and curves["old"] == curves["new"]
    with pytest.raises(SystemExit, match="one label"):
        plot(labels=["old"], curves_from=[first])
    assert list(plot(labels=["old"], curves_from=[first], drop=["old"])) == ["old"]
    with pytest.raises(SystemExit, match="no such curve"):
        plot(curves_from=[first], drop=["other"])
    with pytest.raises(SystemExit, match="binned per 10000"):
        plot(curves_from=[first], window=5000)
    (tmp_path / "bad.json").write_text("not json")
    with pytest.raises(SystemExit, match="not the JSON output"):
        plot(curves_from=[tmp_path / "bad.json"])
