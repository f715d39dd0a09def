"""The run's report, drawn by a process made ready while the variants run.

Importing matplotlib costs a second or more, and drawing the figures as much again; both used to
come after the last variant and after the merge of the recordings. :class:`ReportAhead` starts
``python -m hil.run.report_ahead OUT`` at the beginning of a run: it imports matplotlib and the
report module while the variants run, then waits. :meth:`ReportAhead.draw` (once ``summary.json`` is
written) lets it draw ``report.html`` and the figures — the same :func:`hil.run.report.write_report`
as ever — while the runner merges the recordings. Anything unexpected (it failed, it is gone, it
took too long) and the runner draws the report itself, as before: this only moves work in time.

The process dies with the runner (:mod:`hil.process.lifeline`) and at the end of its stdin.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from pathlib import Path

from hil.process.lifeline import child_env


class ReportAhead:
    def __init__(self, out: Path) -> None:
        self.out = out
        self.proc: subprocess.Popen | None = None
        with contextlib.suppress(OSError):
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "hil.run.report_ahead", str(out)],
                stdin=subprocess.PIPE,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                env=child_env(dict(os.environ)),
                start_new_session=True,  # a terminal's Ctrl-C is the runner's to handle
            )

    def draw(self) -> None:
        """Start drawing: summary.json and the traces are written."""
        if self.proc is None or self.proc.stdin is None:
            return
        try:
            self.proc.stdin.write(b"draw\n")
            self.proc.stdin.close()
        except OSError:
            self.cancel()

    def result(self, timeout: float = 120.0) -> Path | None:
        """report.html once drawn; None if it was not (then the runner draws it itself)."""
        if self.proc is None:
            return None
        try:
            code = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.cancel()
            return None
        target = self.out / "report.html"
        return target if code == 0 and target.exists() else None

    def cancel(self) -> None:
        if self.proc is None:
            return
        with contextlib.suppress(OSError, ValueError):
            if self.proc.stdin is not None:
                self.proc.stdin.close()  # end of input: it leaves without drawing
        with contextlib.suppress(OSError):
            try:
                self.proc.wait(2.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(2.0)
        self.proc = None


class NoReport(ReportAhead):
    """A run without a report (--no-report): nothing started, nothing drawn."""

    def __init__(self) -> None:
        self.out = Path()
        self.proc = None


def main(argv: list[str]) -> int:
    from hil.process.lifeline import bind_to_parent

    bind_to_parent()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot

    from hil.run.report import write_report

    if sys.stdin.readline().strip() != "draw":
        return 0  # the run ended without a report to draw
    write_report(Path(argv[0]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
