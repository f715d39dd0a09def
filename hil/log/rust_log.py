"""Rerun's native log in the rig's node processes: every warning but one notice we chose to get.

A node records with ``FileSink(write_footer=False)`` (hil.process.node_io: a footer would keep every
chunk's metadata in memory for as long as the node records). rerun-sdk 0.41 answers that choice with a
WARN from its Rust side, ``re_log_encoding::rrd::file_sink``, each time such a sink is set: one line in
every node's log of every variant, saying only what we asked for (the merged ``recording.rrd`` that
``hil run`` writes has its footer).

Rerun's Rust log takes its filter from ``RUST_LOG`` once, when ``rerun`` is imported (``warn`` when
unset, in the Python SDK), so :func:`node_rust_log` adds one directive: that module at ``error``. Its
real failures (a write or a flush that failed) are errors and still print; every other target keeps
its warnings; a ``RUST_LOG`` that already names the module is left as it is.
"""

from __future__ import annotations

import os
import sys

FOOTER_NOTICE_TARGET = "re_log_encoding::rrd::file_sink"
SDK_DEFAULT = "warn"  # what the Python SDK prints without RUST_LOG


def node_rust_log(rust_log: str | None) -> str:
    """The RUST_LOG for a node, from the one it was given (None: unset)."""
    base = (rust_log or "").strip().strip(",") or SDK_DEFAULT
    if f"{FOOTER_NOTICE_TARGET}=" in base:
        return base  # the user chose for this module
    return f"{base},{FOOTER_NOTICE_TARGET}=error"


def quiet_footer_notice() -> None:
    """Set this process's RUST_LOG (and its children's) before Rerun is imported; after, too late."""
    if "rerun" in sys.modules:
        return  # its filter is set already; changing the variable now would only mislead children
    os.environ["RUST_LOG"] = node_rust_log(os.environ.get("RUST_LOG"))
