"""The run contract's pieces: atomic writes and folder locks."""

from __future__ import annotations

import json

import pytest

from mani_dock.runs import atomic_write, write_json_atomic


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
