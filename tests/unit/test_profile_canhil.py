"""The canhil profile's node id and registry: the drive's own frames move with the node, bus-wide ones
stay, a node whose frames would collide is refused naming them; an unknown profile names the known."""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import pytest

from hil.wire.codec import FrameError
from hil.wire.profile import ProfileError, get_profile, registered_profiles
from hil.wire.profiles.canhil import CanhilCodec


@pytest.mark.parametrize("node", [1, 3, 15, 127])
def test_node_id_moves_the_drives_frames_as_canopen_does(node: int) -> None:
    c = CanhilCodec(node=node)
    assert (c.cmd.frame_id, c.fb.frame_id, c.status.frame_id, c.drive_hb.frame_id) == (
        0x100 + node,
        0x180 + node,
        0x280 + node,
        0x700 + node,
    )
    assert (c.sync.frame_id, c.ctrl_hb.frame_id) == (0x080, 0x710)  # bus-wide
    # and the encoding itself does not depend on the node, but for the E2E CRC (byte 7), which covers
    # the frame id: a command meant for another node fails this node's check
    mine, theirs = c.encode_cmd(0.05, 7, True), CanhilCodec().encode_cmd(0.05, 7, True)
    assert mine[:7] == theirs[:7]
    assert (mine[7] == theirs[7]) == (node == 1)


@pytest.mark.parametrize(
    ("node", "message"),
    [
        (16, "Drive_Heartbeat 0x710, Controller_Heartbeat 0x710"),
        (0, "must be 1..127, got 0"),
        (128, "must be 1..127, got 128"),
    ],
)
def test_a_node_id_that_does_not_fit_is_refused(node: int, message: str) -> None:
    with pytest.raises(FrameError, match=message):
        CanhilCodec(node=node)


def test_canhil_is_registered_without_an_installed_entry_point() -> None:
    assert registered_profiles()["canhil"] == "hil.wire.profiles.canhil:PROFILE"
    prof = get_profile("canhil")
    assert prof.name == "canhil" and prof.default_node == 1 and prof.dbc is not None and prof.dbc.is_file()
    with pytest.raises(ProfileError, match=r"no drive profile 'canhill' \(registered: .*canhil"):
        get_profile("canhill")


def test_the_registry_is_read_again_when_a_package_comes_or_goes(tmp_path: Path, monkeypatch) -> None:
    """registered_profiles keeps its answer (it opens every installed distribution's metadata) only
    while the import path and its folders stay the same: a package installed into a folder on the path,
    or a folder put on the path, is seen at the next call; one removed is gone."""
    site = tmp_path / "site"
    site.mkdir()
    monkeypatch.syspath_prepend(str(site))
    assert "mini" not in registered_profiles()
    dist = site / "miniprof-0.1.dist-info"  # what installing a package does to the folder
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: miniprof\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[canhil.profiles]\nmini = miniprof:PROFILE\n")
    os.utime(site, ns=(time.time_ns(), time.time_ns() + 1_000_000_000))  # (coarse file system clocks)
    assert registered_profiles()["mini"] == "miniprof:PROFILE"
    assert registered_profiles() is not registered_profiles()  # a copy each time: callers may change it
    shutil.rmtree(dist)
    os.utime(site, ns=(time.time_ns(), time.time_ns() + 2_000_000_000))
    assert "mini" not in registered_profiles()
    other = tmp_path / "other"
    shutil.copytree(tmp_path / "site", other)
    (other / "miniprof-0.1.dist-info").mkdir()
    (other / "miniprof-0.1.dist-info" / "METADATA").write_text("Metadata-Version: 2.1\nName: miniprof\nVersion: 0.1\n")
    (other / "miniprof-0.1.dist-info" / "entry_points.txt").write_text("[canhil.profiles]\nmini = miniprof:PROFILE\n")
    monkeypatch.syspath_prepend(str(other))  # a new folder on the path
    assert "mini" in registered_profiles()
