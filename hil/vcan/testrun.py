"""The test runner behind `./dev test`: the lint step, the host tier, then the vcan tier on real SocketCAN.

    python -m hil.vcan.testrun [--tier all|lint|host|vcan] [--allow-no-vcan] [--vcan-timeout S] [PYTEST ARGS...]

0. lint: ``ruff format --check``, ``ruff check`` and ``mypy`` over the repository (:mod:`hil.vcan.lint`).
1. host tier: ``pytest -m "not vcan"`` on this machine.
2. vcan tier: ``pytest -m vcan`` natively when vcan0 exists or can be created, else inside a user-mode
   Linux guest through :func:`hil.vcan.iface.vcan_exec` (same files, same venv).

``--tier all`` (the default, what CI runs) runs all three; ``--tier host`` skips the lint step (quick
local runs). One summary line per step. The exit status is non-zero when lint found anything, when a
tier failed, when a tier collected no tests (pytest exit 5), or when the vcan tier could not run at
all: always under CI=true, otherwise unless --allow-no-vcan is given (and then it still says so
loudly). PYTEST ARGS go to both tiers; a ``-m EXPR`` of yours is combined with the tier's marker.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from hil.vcan import iface as vcan
from hil.vcan import lint

TIERS = ("all", "lint", "host", "vcan")
USAGE = """\
usage: ./dev test [--tier all|lint|host|vcan] [--allow-no-vcan] [--vcan-timeout S] [PYTEST ARGS...]

The lint step (ruff format --check, ruff check, mypy), the host tier (pytest -m "not vcan") on this
machine, then the vcan tier (pytest -m vcan) on real SocketCAN: natively where vcan0 exists or can be
made, else in a user-mode Linux guest.

  --tier all|lint|host|vcan
                        which steps to run (default: all; host skips the lint step)
  --allow-no-vcan       outside CI, accept that the vcan tier cannot run here (it still says so)
  --vcan-timeout S      give the guest's test run this long (default: 600)
  PYTEST ARGS           go to pytest in both tiers (e.g. -x, -k NAME, tests/unit); a -m EXPR is
                        combined with the tier's marker; `python -m pytest --help` for pytest's own

As root on Debian/Ubuntu the vcan tier's system packages are installed first (before the host tier,
whose tests of the guest tool need them) when missing
(user-mode-linux can-utils kmod iproute2, gcc on CPUs with AMX); as a normal user the command to
install them is printed. Exit status: non-zero when a tier failed, collected no tests, or could
not run (always under CI=true; otherwise unless --allow-no-vcan)."""
NO_TESTS = 5  # pytest's "no tests collected"


@dataclass
class Options:
    tier: str = "all"
    allow_no_vcan: bool = False
    marker: str | None = None
    vcan_timeout: float = 600.0


@dataclass
class TierResult:
    name: str
    state: str  # "passed", "failed", "no tests", "not run"
    where: str = ""
    exit_code: int | None = None
    seconds: float = 0.0
    counts: dict[str, int] = field(default_factory=dict)
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.state == "passed"


def parse_args(argv: Sequence[str]) -> tuple[Options, list[str]]:
    """Split our options (and a pytest -m) from the arguments passed through to pytest."""
    opts, rest = Options(), []
    args = list(argv)
    i = 0

    def value(flag: str) -> str:
        nonlocal i
        a = args[i]
        if a.startswith(flag + "=") or (flag == "-m" and len(a) > 2):
            return a.split("=", 1)[1] if a.startswith(flag + "=") else a[2:]
        i += 1
        if i >= len(args):
            raise SystemExit(f"hil.vcan.testrun: {flag} needs a value")
        return args[i]

    while i < len(args):
        a = args[i]
        if a == "--":
            rest += args[i:]
            break
        if a in ("-h", "--help"):  # ours, not pytest's (use `python -m pytest --help` for that)
            with contextlib.suppress(BrokenPipeError):
                print(USAGE, flush=True)
            raise SystemExit(0)
        if a == "--allow-no-vcan":
            opts.allow_no_vcan = True
        elif a == "--tier" or a.startswith("--tier="):
            opts.tier = value("--tier")
            if opts.tier not in TIERS:
                raise SystemExit(f"hil.vcan.testrun: --tier must be one of {', '.join(TIERS)}")
        elif a == "--vcan-timeout" or a.startswith("--vcan-timeout="):
            opts.vcan_timeout = float(value("--vcan-timeout"))
        elif a == "-m" or (a.startswith("-m") and not a.startswith("--")):
            opts.marker = value("-m")
        else:
            rest.append(a)
        i += 1
    return opts, rest


def marker_for(tier: str, user_marker: str | None) -> str:
    own = "vcan" if tier == "vcan" else "not vcan"
    return f"({user_marker}) and {own}" if user_marker else own


def _counts(xml_path: Path) -> dict[str, int]:
    try:
        root = ET.parse(xml_path).getroot()
    except (OSError, ET.ParseError):
        return {}
    suites = [root] if root.tag == "testsuite" else root.findall("testsuite")
    c = {k: sum(int(s.get(k, 0)) for s in suites) for k in ("tests", "failures", "errors", "skipped")}
    c["passed"] = c["tests"] - c["failures"] - c["errors"] - c["skipped"]
    return c


def _pytest_cmd(tier: str, opts: Options, args: Sequence[str], xml_path: Path) -> list[str]:
    return [
        sys.executable,
        "-m",
        "pytest",
        "-m",
        marker_for(tier, opts.marker),
        f"--junitxml={xml_path}",
        *args,
    ]


def _result(name: str, where: str, rc: int, seconds: float, xml_path: Path) -> TierResult:
    state = "passed" if rc == 0 else "no tests" if rc == NO_TESTS else "failed"
    return TierResult(name, state, where, rc, seconds, _counts(xml_path))


def _banner(text: str) -> None:
    print(f"\n{'=' * 20} {text} {'=' * 20}", flush=True)


def run_host_tier(opts: Options, args: Sequence[str], tmp: Path) -> TierResult:
    xml_path = tmp / "host.xml"
    cmd = _pytest_cmd("host", opts, args, xml_path)
    _banner(f"host tier: pytest -m {marker_for('host', opts.marker)!r}")
    t0 = time.monotonic()
    rc = subprocess.run(cmd).returncode
    return _result("host", "on this machine", rc, time.monotonic() - t0, xml_path)


def run_lint_step() -> TierResult:
    _banner("lint: " + ", ".join(c.name for c in lint.checks()))
    ok, line, seconds = lint.run_lint()
    if ok:
        return TierResult("lint", "passed", "on this machine", 0, seconds, reason=line)
    return TierResult("lint", "failed", "on this machine", 1, seconds, reason=line)


def _choose_vcan_backend() -> tuple[str | None, str]:
    """(backend, explanation): "native" if vcan0 exists or can be made here, "uml" if the guest works."""
    native_problem = ""
    if vcan.native_socketcan_available():
        try:
            vcan.vcan_up("vcan0")
            return "native", "native vcan0"
        except vcan.VcanError as e:
            native_problem = f"native: {e}; "
    st = vcan.vcan_status()
    if st.uml:
        return "uml", "in a user-mode Linux guest"
    why = st.uml_reason if not st.shim_note or "no C compiler" not in st.shim_note else st.shim_note
    return None, f"{native_problem or st.native_reason + '; '}user-mode Linux: {why}"


def run_vcan_tier(opts: Options, args: Sequence[str], tmp: Path) -> TierResult:
    backend, where = _choose_vcan_backend()
    if backend is None:
        _banner("vcan tier: NOT RUN (no SocketCAN here, see the summary)")
        return TierResult("vcan", "not run", reason=where)
    xml_path = tmp / "vcan.xml"
    cmd = _pytest_cmd("vcan", opts, args, xml_path)
    note = " (CANHIL_IN_UML=1: timing there is not representative)" if backend == "uml" else ""
    _banner(f"vcan tier: pytest -m {marker_for('vcan', opts.marker)!r}, {where}{note}")
    env = dict(os.environ, CANHIL_REQUIRE_VCAN="1")  # in this tier a missing vcan0 is a failure
    t0 = time.monotonic()
    try:
        rc = vcan.vcan_exec(cmd, ifaces=("vcan0",), timeout=opts.vcan_timeout, env=env, backend=backend)
    except vcan.VcanTimeout as e:
        return TierResult("vcan", "failed", where, None, time.monotonic() - t0, reason=str(e))
    except vcan.VcanError as e:
        return TierResult("vcan", "failed", where, None, time.monotonic() - t0, reason=f"guest failed: {e}")
    return _result("vcan", where, rc, time.monotonic() - t0, xml_path)


def summary_line(r: TierResult, opts: Options | None = None) -> str:
    if r.state == "not run":
        if os.environ.get("CI") == "true":
            tail = "CI=true: the vcan tier must run, so this is a failure"
        elif opts is not None and opts.allow_no_vcan:
            tail = "allowed by --allow-no-vcan"
        else:
            tail = "this is a failure; pass --allow-no-vcan to accept it outside CI"
        return f"!!! {r.name} tier: NOT RUN - the SocketCAN tests did not run: {r.reason} ({tail}) !!!"
    if r.name == "lint":
        verdict = "PASSED" if r.ok else "FAILED (fix the findings above)"
        return f"lint: {verdict} - {r.reason} in {r.seconds:.1f} s"
    c = r.counts
    parts = [f"{c[k]} {k}" for k in ("passed", "failures", "errors", "skipped") if c.get(k)]
    text = (", ".join(parts) or "0 tests") if c else "no junit report"
    code = f"pytest exit {r.exit_code}" if r.exit_code is not None else r.reason
    extra = " - pytest collected no tests" if r.state == "no tests" else ""
    return f"{r.name} tier: {r.state.upper()}{extra} - {text} in {r.seconds:.1f} s, {r.where} ({code})"


def main(argv: Sequence[str] | None = None) -> int:
    opts, args = parse_args(sys.argv[1:] if argv is None else argv)
    results: list[TierResult] = []
    with tempfile.TemporaryDirectory(prefix="canhil-testrun-") as tmp:
        # before the host tier too: its tests of the user-mode Linux tool need the guest's packages
        # (under CI they fail without them), so a clean machine installs them first, not halfway
        if opts.tier in ("all", "host", "vcan") and not vcan.native_socketcan_available():
            from hil.vcan import syspkgs

            syspkgs.ensure()  # as root: installs them; else prints the one command and why
        if opts.tier in ("all", "lint"):
            results.append(run_lint_step())
        if opts.tier in ("all", "host"):
            results.append(run_host_tier(opts, args, Path(tmp)))
        if opts.tier in ("all", "vcan"):
            results.append(run_vcan_tier(opts, args, Path(tmp)))
    _banner("canhil test summary")
    failed = False
    for r in results:
        print(summary_line(r, opts), flush=True)
        if r.state == "not run":
            failed |= os.environ.get("CI") == "true" or not opts.allow_no_vcan
        else:
            failed |= not r.ok
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
