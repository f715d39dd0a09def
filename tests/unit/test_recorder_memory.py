"""The recorder's memory stays bounded on long runs (issue 15, the soak): no per-chunk footer
metadata in a node's sink, and no spare-block pool that keeps the largest backlog ever seen."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import rerun_bindings

from hil.log import rerun_log
from hil.log.recording import read_scalars
from hil.log.rerun_log import LiveSpec, RigRecorder, merge_recordings
from hil.process.node_io import NodeOptions, make_recorder

GROUPS = {"plant/x": ["x"]}


def test_a_recording_without_footer_reads_back_and_merges(tmp_path: Path) -> None:
    path = tmp_path / "plant.rrd"
    rec = RigRecorder("plant", "rec-1", path, LiveSpec(), GROUPS, 0.002, footer=False)
    for k in range(300):
        rec.append(k, {"plant/x": (0.5 * k,)})
    rec.close()
    assert not rerun_bindings.check_for_rrd_footer(str(path))
    merged = merge_recordings([path], tmp_path / "recording.rrd")
    cycles, values = read_scalars(merged, "plant/x")
    np.testing.assert_array_equal(cycles, np.arange(300))
    np.testing.assert_array_equal(values.ravel(), 0.5 * np.arange(300))


def test_node_recorders_stream_without_footer(tmp_path: Path) -> None:
    opts = NodeOptions(mode="realtime", bus="virtual:x", out_dir=tmp_path, recording_id="rec-2")
    rec = make_recorder("plant", opts, GROUPS, 0.002)
    try:
        assert rec._footer is False
    finally:
        rec.close()
    assert not rerun_bindings.check_for_rrd_footer(str(tmp_path / "plant.rrd"))


def test_the_spare_block_pool_does_not_keep_a_backlog(tmp_path: Path, monkeypatch) -> None:
    """A worker that falls behind makes the loop allocate blocks; once it catches up, only the
    pool's own few spare blocks stay."""
    rec = RigRecorder("plant", "rec-3", tmp_path / "p.rrd", LiveSpec(), GROUPS, 0.002, block=10, footer=False)
    release = threading.Event()
    send = rec._send_rows

    def slow_send(cycles, values):
        release.wait(10)  # the worker is stuck (a loaded machine) until released
        send(cycles, values)

    monkeypatch.setattr(rec, "_send_rows", slow_send)
    for k in range(10 * 40):  # 40 blocks while the worker is stuck: 37 allocated by the loop
        rec.append(k, {"plant/x": (float(k),)})
    release.set()
    rec.close()
    assert rec._pool.qsize() <= rerun_log._POOL_BLOCKS
