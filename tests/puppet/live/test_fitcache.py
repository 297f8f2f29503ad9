"""The fitted-model cache: a capture fitted once opens from the cache after, the same model and coefficients;
a damaged entry is fitted again; the cache can be turned off; another file is another entry."""

from __future__ import annotations

import shutil

import numpy as np

from puppet.live.stage import open_stage
from puppet.resources import default_capture_path


def _entries(folder):
    return sorted(p.name for p in folder.glob("*.npz"))


def test_a_capture_fitted_once_opens_from_the_cache(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("FACEPUPPET_CACHE", str(cache))
    capture = tmp_path / "performance.csv"
    shutil.copy(default_capture_path(), capture)
    first = open_stage(str(capture))
    entries = _entries(cache)
    assert len(entries) == 2  # the model and the coefficients
    again = open_stage(str(capture))
    assert _entries(cache) == entries
    np.testing.assert_array_equal(again.scores, first.scores)
    np.testing.assert_array_equal(again.model.components, first.model.components)
    np.testing.assert_array_equal(again.model.rig_components, first.model.rig_components)
    assert again.rate == first.rate and np.array_equal(again.head, first.head)
    assert again.model.hash() == first.model.hash()
    # a damaged entry is fitted again and rewritten
    for name in entries:
        (cache / name).write_bytes(b"torn")
    third = open_stage(str(capture))
    np.testing.assert_array_equal(third.scores, first.scores)
    assert (cache / entries[0]).stat().st_size > 100
    # other bytes, another entry
    text = capture.read_text(encoding="utf-8").splitlines()
    capture.write_text("\n".join(text[:-200]) + "\n", encoding="utf-8")
    fewer = open_stage(str(capture))
    assert len(_entries(cache)) == 4 and len(fewer.scores) == len(first.scores) - 200


def test_the_cache_can_be_turned_off(tmp_path, monkeypatch):
    monkeypatch.setenv("FACEPUPPET_CACHE", "off")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    capture = tmp_path / "performance.csv"
    shutil.copy(default_capture_path(), capture)
    open_stage(str(capture))
    assert not list(tmp_path.rglob("*.npz"))
