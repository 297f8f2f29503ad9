"""Exports of a take made on the realistic head: markers files carry the paper's 39 markers sampled on it."""

from __future__ import annotations

import numpy as np
import pytest

from puppet.capture.formats import read_capture
from puppet.capture.layout import DEFAULT_LAYOUT
from puppet.export import export_take
from puppet.takes.take import Take


@pytest.fixture(scope="module")
def stage():
    from puppet.live.stage import open_stage

    return open_stage()


def test_a_head_take_exports_the_papers_39_markers_in_mm(stage, tmp_path):
    model = stage.model
    take = Take(np.arange(30) / 30.0, stage.scores[:30], metadata={"rate": 30.0, "model_sha256": model.hash()})
    out = export_take(take, tmp_path / "head.trc", model, progress=False)
    cap = read_capture(out)
    assert sorted(cap.names) == sorted(DEFAULT_LAYOUT.names) and cap.units == "mm" and cap.n_frames == 30
    verts = model.metadata["rig"]["markers"]
    first = model.reconstruct(stage.scores[0].astype(np.float64), dtype=np.float64).reshape(-1, 3)
    want = np.stack([first[verts[n]] for n in cap.names]) * 10.0
    np.testing.assert_allclose(cap.frames[0], want, atol=1e-3)
