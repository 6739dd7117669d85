"""The run contract's pieces: atomic writes, folder locks, resume refusals."""

from __future__ import annotations

import json

import pytest
import torch

from mani_dock.runs import (
    atomic_write,
    check_resumed_options,
    compact_optimizer_state,
    write_json_atomic,
)


def test_atomic_write_renames_on_success_and_leaves_nothing_on_failure(tmp_path):
    path = tmp_path / "sub" / "figure.png"
    with atomic_write(path) as tmp:
        assert tmp.suffix == ".png" and tmp.parent == path.parent and tmp != path
        tmp.write_bytes(b"new")
    assert path.read_bytes() == b"new"
    with pytest.raises(RuntimeError), atomic_write(path) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("killed half way")
    assert path.read_bytes() == b"new"  # the old file stands
    assert sorted(p.name for p in path.parent.iterdir()) == ["figure.png"]


def test_write_json_atomic_round_trips(tmp_path):
    write_json_atomic(tmp_path / "a.json", {"b": 1, "a": [1.5]})
    assert json.loads((tmp_path / "a.json").read_text()) == {"a": [1.5], "b": 1}


def test_a_resume_is_refused_on_any_run_defining_option():
    saved = {"lr": "0.001", "seed": "0", "epochs": "2"}
    check_resumed_options(saved, {**saved, "epochs": "4"}, ("epochs",), {})  # more epochs: fine
    with pytest.raises(SystemExit, match="made with lr=0.001, not 50.0"):
        check_resumed_options(saved, {**saved, "lr": "50.0"}, ("epochs",), {})
    # an option the run predates had its older value; any other missing one is a difference
    check_resumed_options(saved, {**saved, "size": "320"}, (), {"size": "320"})
    with pytest.raises(SystemExit, match="made with size=None, not 320"):
        check_resumed_options(saved, {**saved, "size": "320"}, (), {})


def test_a_compact_optimizer_state_resumes_adam_within_bfloat16_rounding():
    torch.manual_seed(0)
    net = torch.nn.Linear(64, 32)
    adam = torch.optim.Adam(net.parameters(), lr=1e-3)
    for _ in range(300):  # past bfloat16's exact integers: the step count must stay exact
        adam.zero_grad()
        net(torch.randn(8, 64)).square().mean().backward()
        adam.step()
    compact = compact_optimizer_state(adam.state_dict())
    moments = compact["state"][0]
    assert moments["exp_avg"].dtype == torch.bfloat16 and moments["step"] == 300
    again = torch.optim.Adam(net.parameters(), lr=1e-3)
    again.load_state_dict(compact)
    for kept, loaded in zip(adam.state.values(), again.state.values(), strict=True):
        assert loaded["exp_avg"].dtype == torch.float32 and float(loaded["step"]) == 300
        for key in ("exp_avg", "exp_avg_sq"):
            assert torch.allclose(loaded[key], kept[key], rtol=1e-2, atol=0)
    assert adam.state_dict()["state"][0]["exp_avg"].dtype == torch.float32  # left as it was
