"""Frames of both ODrive profiles decode with ODrive's official DBCs to the same values as with ours.

The official files (tests/data/odrive-cansimple-0.5.6.dbc, the firmware repository's tools/ DBC, and
odrive-cansimple-0.6.10.dbc) name messages ``Axis<n>_<Name>`` with the node id in the frame id, for nodes
0-7; ours hold node 0's messages, decoded by ``frame_id & 0x1F``. The frames are the ones the two sides
really exchange in a run (start-up, periods, a fault, the stop), not hand-built ones.
"""

from __future__ import annotations

from pathlib import Path

import cantools
import pytest

from hil.wire.profile import Frame, ProfileSettings, get_profile
from hil.wire.profiles.odrive_wire import GENERATIONS, Cmd, frame_id
from tests.profile_harness import Exchange, StubPlant, StubStage

DATA = Path(__file__).resolve().parents[1] / "data"
OFFICIAL = {"0.5": DATA / "odrive-cansimple-0.5.6.dbc", "0.6": DATA / "odrive-cansimple-0.6.10.dbc"}


def run_frames(gen: str, node: int) -> list[Frame]:
    prof = get_profile(f"odrive-{gen}")
    s = ProfileSettings(mode="offline", node=node)
    ex = Exchange(prof.make_drive(s), prof.make_master(s), StubPlant(StubStage(0.3, 0.05)))
    ex.run(15, lambda fb: 0.5 - 20 * fb.position)  # starts above the 0.3 limit, then falls below it
    ex.to_drive([Frame(frame_id(node, Cmd.ESTOP))])  # an error in the next heartbeat
    ex.tick(0.2)
    clear = b"" if gen == "0.5" else b"\x01"
    ex.to_drive([Frame(frame_id(node, Cmd.CLEAR_ERRORS), clear)])
    ex.stop()
    return [f for _, f in ex.wire]


@pytest.mark.parametrize("gen", ["0.5", "0.6"])
@pytest.mark.parametrize("node", [0, 3, 7])
def test_every_frame_of_a_run_decodes_the_same_with_the_official_dbc(gen: str, node: int) -> None:
    official = cantools.database.load_file(str(OFFICIAL[gen]))
    ours = cantools.database.load_file(str(GENERATIONS[gen].dbc))
    frames = run_frames(gen, node)
    seen: set[str] = set()
    for f in frames:
        mine = ours.get_message_by_frame_id(f.arbitration_id & 0x1F)
        try:
            theirs = official.get_message_by_frame_id(f.arbitration_id)
        except KeyError:
            # the official 0.5.6 DBC has no Estop message (the firmware handles command 0x02)
            assert (gen, mine.name) == ("0.5", "Estop"), f"0x{f.arbitration_id:03X} missing in the official DBC"
            continue
        assert theirs.name == f"Axis{node}_{mine.name}"
        seen.add(mine.name)
        if f.is_remote_frame:
            assert theirs.length == 8 and f.dlc == 8  # an RTR asks for the message's length
            continue
        assert len(f.data) == theirs.length == mine.length
        a = theirs.decode(f.data, decode_choices=False)
        b = mine.decode(f.data, decode_choices=False)
        assert a == b, f"{mine.name}: official {a} != ours {b}"
    expected = {
        "Heartbeat",
        "Set_Axis_State",
        "Set_Controller_Mode",
        "Set_Input_Torque",
        "Get_Encoder_Estimates",
        "Clear_Errors",
        "Get_Iq" if gen == "0.5" else "Get_Torques",
    } | ({"Estop"} if gen == "0.6" else set())
    assert expected <= seen


@pytest.mark.parametrize("gen", ["0.5", "0.6"])
def test_our_messages_have_the_official_layout(gen: str) -> None:
    """Same signals at the same bits, scale, sign and float type as the official Axis0_ messages."""
    official = cantools.database.load_file(str(OFFICIAL[gen]))
    ours = cantools.database.load_file(str(GENERATIONS[gen].dbc))
    for mine in ours.messages:
        theirs = official.get_message_by_name(f"Axis0_{mine.name}") if mine.name != "Estop" or gen == "0.6" else None
        if theirs is None:
            continue
        assert theirs.frame_id == mine.frame_id and theirs.length == mine.length
        layout = {
            s.name: (s.start, s.length, s.byte_order, s.is_signed, s.is_float, s.scale, s.offset)
            for s in theirs.signals
        }
        assert {
            s.name: (s.start, s.length, s.byte_order, s.is_signed, s.is_float, s.scale, s.offset) for s in mine.signals
        } == layout, mine.name
