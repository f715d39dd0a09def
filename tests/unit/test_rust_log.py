"""Node logs carry Rerun's warnings, but not the notice about the footer the nodes chose to leave out."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from hil.log.rust_log import FOOTER_NOTICE_TARGET, node_rust_log

ROOT = Path(__file__).resolve().parents[2]


def test_the_filter_mutes_one_module_below_error_and_keeps_what_was_given() -> None:
    assert node_rust_log(None) == f"warn,{FOOTER_NOTICE_TARGET}=error"  # the SDK's default level
    assert node_rust_log("") == f"warn,{FOOTER_NOTICE_TARGET}=error"
    assert node_rust_log("debug,re_grpc=trace") == f"debug,re_grpc=trace,{FOOTER_NOTICE_TARGET}=error"
    chosen = f"info,{FOOTER_NOTICE_TARGET}=debug"
    assert node_rust_log(chosen) == chosen  # the user asked for this module: as given


SINK = """
import sys
from hil.log.rust_log import quiet_footer_notice
quiet_footer_notice()
import rerun as rr
st = rr.RecordingStream("t")
st.set_sinks(rr.FileSink(sys.argv[1], write_footer=False))
st.log("a/\\\\q", rr.Scalars(1.0))  # an unknown escape: a WARN of another Rerun module
st.flush()
"""


def test_a_footerless_sink_prints_no_notice_while_other_warnings_still_print(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("RUST_LOG", None)
    res = subprocess.run(
        [sys.executable, "-c", SINK, str(tmp_path / "x.rrd")], env=env, capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr
    assert "write_footer" not in res.stderr
    assert "Unknown escape sequence" in res.stderr and "WARN" in res.stderr
