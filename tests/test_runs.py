"""The run contract's pieces: atomic writes, folder locks, resume refusals."""

from __future__ import annotations

import json

import pytest

from mani_dock.runs import atomic_write, check_resumed_options, write_json_atomic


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
