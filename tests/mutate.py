"""``./dev mutate``: how many small mistakes in the pure core would the unit tier catch?

A mutation tester of our own, small on purpose. Each mutant is one change at one place of a target
module (a flipped comparison or arithmetic operator, a dropped minus sign, ``and``/``or`` swapped, a
number changed, True/False swapped); the mapped unit tests run against it and either fail (the mutant
is *killed*) or pass (it *survived*: a mistake nobody would notice). Prints the share killed per file
and every survivor.

Why not mutmut or cosmic-ray: both start a fresh interpreter per mutant (mutmut 3 in a copied
``mutants/`` tree with trampolines in every function); with numpy, scipy, cantools and python-can to
import that is seconds per mutant on a shared two-core host. Here one parent imports the third-party
libraries once and forks a child per mutant; the child serves the mutated module through an import
hook (the file on disk is never touched) and imports the project fresh, so subclasses, registries and
``from x import y`` all see the mutant. A child that runs longer than ``--timeout`` counts as killed
(a mutant that hangs the tests is caught), as in mutmut.

    ./dev mutate                              every target, full run (long: hundreds of mutants)
    ./dev mutate --sample 200 --seed 1        a random sample: an estimate with its 95 % interval
    ./dev mutate plant_emulator/friction/karnopp.py hil/metrics.py
"""

from __future__ import annotations

import argparse
import ast
import copy
import importlib.abc
import importlib.util
import math
import os
import random
import re
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

TARGETS = (
    "plant_emulator/friction",
    "controller/laws",
    "plant_emulator/drive.py",
    "hil/wire/codec.py",
    "hil/metrics.py",
)
PINNED = "tests/unit/test_pinned_from_first_principles.py"
# the unit tests that exercise each area (the rest of the unit tier tests buses, files and tools)
TESTS = {
    "plant_emulator/friction": [
        PINNED,
        "tests/unit/test_friction_defaults.py",
        "tests/unit/test_friction_steady_state_and_symmetry.py",
        "tests/unit/test_friction_state_and_memory.py",
        "tests/unit/test_friction_experiments.py",
        "tests/unit/test_friction_*.py",
    ],
    "controller/laws": [
        PINNED,
        "tests/unit/test_laws_defaults.py",
        "tests/unit/test_pid_difference_equations.py",
        "tests/unit/test_compensator_equations.py",
        "tests/unit/test_statespace_and_rst_equations.py",
        "tests/unit/test_state_feedback_equations.py",
        "tests/unit/test_model_following_equations.py",
        "tests/unit/test_rst_pole_placement.py",
        "tests/unit/test_pole_placement_ackermann.py",
        "tests/unit/test_rst_design.py",
        "tests/unit/test_model_following.py",
        "tests/unit/test_laws_*.py",
    ],
    "plant_emulator/drive.py": [PINNED, "tests/unit/test_drive.py"],
    "hil/wire/codec.py": [
        "tests/unit/test_codec_against_cantools.py",
        PINNED,
        "tests/unit/test_codec.py",
        "tests/unit/test_codec_hostile.py",
    ],
    "hil/metrics.py": ["tests/unit/test_metrics_definitions.py", PINNED, "tests/unit/test_metrics_*.py"],
}
# the test files most likely to catch a mutant of a module, run first (same set as its area's, only
# reordered: with -x a caught mutant stops at the first failing test instead of after the slow ones)
FIRST = {
    "controller/laws/batch": ["tests/unit/test_laws_batch_equals_scalar.py"],
    "controller/laws/pid.py": ["tests/unit/test_pid_difference_equations.py"],
    "controller/laws/cascade.py": [
        "tests/unit/test_model_following_equations.py",
        "tests/unit/test_laws_state_feedback.py",
    ],
    "controller/laws/composite.py": ["tests/unit/test_laws_batch_equals_scalar.py"],
    "controller/laws/model_following.py": ["tests/unit/test_model_following_equations.py"],
    "controller/laws/state_feedback.py": ["tests/unit/test_state_feedback_equations.py"],
    "controller/laws/statespace.py": ["tests/unit/test_statespace_and_rst_equations.py"],
    "controller/laws/rst.py": ["tests/unit/test_statespace_and_rst_equations.py"],
    "controller/laws/rst_design.py": ["tests/unit/test_rst_pole_placement.py", "tests/unit/test_rst_design.py"],
    "controller/laws/placement.py": ["tests/unit/test_pole_placement_ackermann.py"],
    "controller/laws/checks.py": ["tests/unit/test_pole_placement_ackermann.py"],
    "controller/laws/registry.py": ["tests/unit/test_laws_registry.py", "tests/unit/test_rst_design.py"],
    "controller/laws/coulomb_adaptive.py": ["tests/unit/test_compensator_equations.py"],
    "controller/laws/coulomb_feedforward.py": ["tests/unit/test_compensator_equations.py"],
    "controller/laws/dither.py": ["tests/unit/test_compensator_equations.py"],
    "controller/laws/knocker.py": ["tests/unit/test_compensator_equations.py"],
    "controller/laws/lugre_observer.py": ["tests/unit/test_compensator_equations.py"],
    "plant_emulator/friction/experiments.py": ["tests/unit/test_friction_experiments.py"],
    "plant_emulator/friction/stability.py": ["tests/unit/test_friction_stability.py"],
    "plant_emulator/friction/registry.py": ["tests/unit/test_friction_registry.py"],
}
# imported once in the parent so every forked child starts warm
WARM = ("numpy", "scipy.integrate", "scipy.linalg", "scipy.signal", "cantools", "can", "pytest", "_pytest.main")


@dataclass(frozen=True)
class Mutant:
    path: str  # repository-relative file
    index: int  # the index-th mutation point of that file
    line: int
    what: str


# -- mutation points -----------------------------------------------------------------------------

_BINOP = {
    ast.Add: ast.Sub,
    ast.Sub: ast.Add,
    ast.Mult: ast.Div,
    ast.Div: ast.Mult,
    ast.Pow: ast.Mult,
    ast.FloorDiv: ast.Div,
    ast.Mod: ast.Mult,
}
_CMP = {
    ast.Lt: ast.LtE,
    ast.LtE: ast.Lt,
    ast.Gt: ast.GtE,
    ast.GtE: ast.Gt,
    ast.Eq: ast.NotEq,
    ast.NotEq: ast.Eq,
    ast.Is: ast.IsNot,
    ast.IsNot: ast.Is,
    ast.In: ast.NotIn,
    ast.NotIn: ast.In,
}
_SYMBOL = {
    ast.Add: "+",
    ast.Sub: "-",
    ast.Mult: "*",
    ast.Div: "/",
    ast.Pow: "**",
    ast.FloorDiv: "//",
    ast.Mod: "%",
    ast.Lt: "<",
    ast.LtE: "<=",
    ast.Gt: ">",
    ast.GtE: ">=",
    ast.Eq: "==",
    ast.NotEq: "!=",
    ast.Is: "is",
    ast.IsNot: "is not",
    ast.In: "in",
    ast.NotIn: "not in",
}


def _skipped_nodes(tree: ast.AST) -> set[int]:
    """Nodes no mutation should touch: docstrings, annotations, f-strings (messages), ``raise``
    arguments (error texts), ``__all__`` and the like."""
    skip: set[int] = set()

    def mark(node: ast.AST | None) -> None:
        if node is not None:
            for sub in ast.walk(node):
                skip.add(id(sub))

    for node in ast.walk(tree):
        if isinstance(node, ast.JoinedStr):
            mark(node)
        elif isinstance(node, ast.Raise):
            mark(node.exc)
        elif isinstance(node, ast.AnnAssign | ast.arg):
            mark(node.annotation)
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            mark(node.returns)
        elif isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
            mark(node)  # docstrings
    return skip


EXCLUDE = re.compile(r"#\s*no mutate(?:\((?P<what>[^)]*)\))?:\s*(?P<reason>.*)$")


def exclusion(line: str, what: str) -> str | None:
    """The reason a mutant is excluded as equivalent, from a ``# no mutate: reason`` comment on its
    line (every mutant of the line) or ``# no mutate(< -> <=): reason`` (only that one); else None.
    A marker without a reason is an error: an exclusion must say why the mutant changes nothing."""
    m = EXCLUDE.search(line)
    if m is None or (m["what"] is not None and m["what"].strip() != what):
        return None
    if not m["reason"].strip():
        raise SystemExit(f"mutate: '# no mutate' without a reason: {line.strip()}")
    return m["reason"].strip()


def _points(tree: ast.AST, source_lines: list[str], excluded: list | None = None) -> list[tuple[Any, str, Any]]:
    """(node, description, how) for every mutation point, in a fixed order; the points marked
    equivalent are left out (and appended to ``excluded`` as (line, description, reason))."""
    skip = _skipped_nodes(tree)
    out: list[tuple[Any, str, Any]] = []
    for node, what, how in _all_points(tree, skip):
        line = source_lines[node.lineno - 1] if node.lineno <= len(source_lines) else ""
        reason = exclusion(line, what)
        if reason is None:
            out.append((node, what, how))
        elif excluded is not None:
            excluded.append((node.lineno, what, reason))
    return out


def _all_points(tree: ast.AST, skip: set[int]) -> list[tuple[Any, str, Any]]:
    out: list[tuple[Any, str, Any]] = []
    node: Any
    for node in ast.walk(tree):
        if id(node) in skip or not hasattr(node, "lineno"):
            continue
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOP:
            new = _BINOP[type(node.op)]
            out.append((node, f"{_SYMBOL[type(node.op)]} -> {_SYMBOL[new]}", ("binop", new)))
        elif isinstance(node, ast.AugAssign) and type(node.op) in _BINOP:
            new = _BINOP[type(node.op)]
            out.append((node, f"{_SYMBOL[type(node.op)]}= -> {_SYMBOL[new]}=", ("augop", new)))
        elif isinstance(node, ast.Compare):
            for i, op in enumerate(node.ops):
                if type(op) in _CMP:
                    cmp = _CMP[type(op)]
                    out.append((node, f"{_SYMBOL[type(op)]} -> {_SYMBOL[cmp]}", ("cmp", i, cmp)))
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.Not):
            out.append((node, "drop unary " + ("-" if isinstance(node.op, ast.USub) else "not"), ("unary",)))
        elif isinstance(node, ast.BoolOp):
            out.append((node, "and -> or" if isinstance(node.op, ast.And) else "or -> and", ("boolop",)))
        elif isinstance(node, ast.Constant) and type(node.value) in (int, float, bool):
            v: Any = node.value
            changed: float
            if isinstance(v, bool):
                changed = not v
            elif isinstance(v, int):
                changed = v + 1
            elif v == 0.0:
                changed = 1.0
            elif math.isinf(v) or math.isnan(v):
                continue
            else:
                changed = v * 2
            out.append((node, f"{v!r} -> {changed!r}", ("const", changed)))
    return out


def mutation_points(path: Path, excluded: list | None = None) -> list[tuple[int, str]]:
    source = path.read_text()
    tree = ast.parse(source)
    return [(node.lineno, what) for node, what, _ in _points(tree, source.splitlines(), excluded)]


def mutated_code(path: Path, index: int):
    source = path.read_text()
    tree = ast.parse(source)
    points = _points(tree, source.splitlines())
    node: Any
    node, _, how = points[index]
    kind = how[0]
    if kind in ("binop", "augop"):
        node.op = how[1]()
    elif kind == "cmp":
        node.ops[how[1]] = how[2]()
    elif kind == "unary":
        _replace(tree, node, node.operand)
    elif kind == "boolop":
        node.op = ast.Or() if isinstance(node.op, ast.And) else ast.And()
    elif kind == "const":
        node.value = how[1]
    ast.fix_missing_locations(tree)
    return compile(tree, str(path), "exec")


def _replace(tree: ast.AST, old: ast.AST, new: ast.AST) -> None:
    for parent in ast.walk(tree):
        for field, value in ast.iter_fields(parent):
            if value is old:
                setattr(parent, field, copy.copy(new))
                return
            if isinstance(value, list):
                for i, item in enumerate(value):
                    if item is old:
                        value[i] = copy.copy(new)
                        return


# -- running one mutant --------------------------------------------------------------------------


class _MutantFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Serves one module's mutated code; every other module imports from disk as usual."""

    def __init__(self, module: str, path: Path, code) -> None:
        self.module, self.path, self.code = module, path, code

    def find_spec(self, name, path, target=None):
        if name == self.module:
            return importlib.util.spec_from_file_location(name, self.path, loader=self, submodule_search_locations=None)
        return None

    def create_module(self, spec):
        return None

    def exec_module(self, module) -> None:
        exec(self.code, module.__dict__)


def module_name(rel: str) -> str:
    mod = rel[:-3].replace("/", ".")
    return mod[: -len(".__init__")] if mod.endswith(".__init__") else mod


def tests_for(rel: str) -> list[str]:
    for area, patterns in TESTS.items():
        if rel == area or rel.startswith(area + "/"):
            files: list[str] = []
            for pattern in patterns:
                files += sorted(str(p.relative_to(ROOT)) for p in ROOT.glob(pattern))
            files = list(dict.fromkeys(files))
            first = max((k for k in FIRST if rel == k or rel.startswith(k + "/")), key=len, default=None)
            ahead = [f for f in FIRST.get(first, []) if f in files] if first else []
            return ahead + [f for f in files if f not in ahead]
    raise SystemExit(f"mutate: no tests mapped for {rel}")


def run_mutant(m: Mutant | None, tests: list[str], timeout: float) -> tuple[bool, float]:
    """(tests failed, seconds). ``m`` None: the unmutated baseline."""
    start = time.monotonic()
    pid = os.fork()
    if pid == 0:  # child
        try:
            os.chdir(ROOT)
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
            os.dup2(devnull, 2)
            if m is not None:
                path = ROOT / m.path
                sys.meta_path.insert(0, _MutantFinder(module_name(m.path), path, mutated_code(path, m.index)))
            import pytest

            code = pytest.main(["-x", "-q", "-p", "no:cacheprovider", "-p", "no:warnings", "-m", "not slow", *tests])
            os._exit(0 if code == 0 else 1)
        except BaseException:
            os._exit(1)
    deadline = start + timeout
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status) != 0, time.monotonic() - start
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return True, time.monotonic() - start
        time.sleep(0.01)


def target_files(paths: list[str]) -> list[str]:
    out = []
    for p in paths or TARGETS:
        full = ROOT / p
        files = sorted(full.rglob("*.py")) if full.is_dir() else [full]
        out += [str(f.relative_to(ROOT)) for f in files]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="dev mutate", description=__doc__.split("\n\n")[0])
    ap.add_argument("paths", nargs="*", help=f"files or folders (default: {', '.join(TARGETS)})")
    ap.add_argument("--sample", type=int, help="test a random sample of this many mutants")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, help="s per mutant (default: 3 x the baseline + 10)")
    ap.add_argument(
        "--only-from",
        metavar="FILE",
        help="run only the mutants named in FILE, one 'path:line: what' a line (e.g. the survivors of a run)",
    )
    ap.add_argument("--list", action="store_true", help="only list the mutants")
    ap.add_argument(
        "--excluded", action="store_true", help="list the mutants marked equivalent ('# no mutate: reason') and why"
    )
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    mutants = []
    excluded: list[tuple[str, int, str, str]] = []
    for rel in target_files(args.paths):
        marked: list[tuple[int, str, str]] = []
        for i, (line, what) in enumerate(mutation_points(ROOT / rel, marked)):
            mutants.append(Mutant(rel, i, line, what))
        excluded += [(rel, *e) for e in marked]
    total = len(mutants)
    if args.excluded:
        for rel, line, what, reason in excluded:
            print(f"{rel}:{line}: {what}  -- {reason}")
        print(f"{len(excluded)} mutants excluded as equivalent")
        return 0
    if args.only_from:
        text = Path(args.only_from).read_text()
        wanted = {m.group(1) for m in re.finditer(r"(\S+\.py:\d+: .+?)\s*$", text, re.M)}
        mutants = [m for m in mutants if f"{m.path}:{m.line}: {m.what}" in wanted]
        now_equivalent = [e for e in excluded if f"{e[0]}:{e[1]}: {e[2]}" in wanted]
        print(
            f"mutate: {len(wanted)} mutants named in {args.only_from}: {len(mutants)} to run, "
            f"{len(now_equivalent)} now marked equivalent, "
            f"{len(wanted) - len(mutants) - len(now_equivalent)} no longer exist"
        )
        for rel, line, what, reason in now_equivalent:
            print(f"    equivalent: {rel}:{line}: {what}  -- {reason}")
    if args.sample and args.sample < total:
        mutants = sorted(random.Random(args.seed).sample(mutants, args.sample), key=lambda m: (m.path, m.index))
    if args.list:
        for m in mutants:
            print(f"{m.path}:{m.line}: {m.what}")
        print(f"{len(mutants)} of {total} mutants ({len(excluded)} excluded as equivalent)")
        return 0
    for name in WARM:
        __import__(name)
    groups: dict[str, list[Mutant]] = {}
    for m in mutants:
        groups.setdefault(m.path, []).append(m)
    print(
        f"mutate: {len(mutants)} of {total} mutants in {len(groups)} files"
        f" ({len(excluded)} more excluded as equivalent: --excluded lists them with the reason)",
        flush=True,
    )
    killed_all = 0
    survivors: list[Mutant] = []
    per_file: list[tuple[str, int, int]] = []
    baselines: dict[tuple[str, ...], float] = {}  # one clean run per set of tests, not per file
    for rel, ms in groups.items():
        tests = tests_for(rel)
        key = tuple(sorted(tests))  # the same set in another order: the same clean run
        if key not in baselines:
            failed, baselines[key] = run_mutant(None, tests, 3600)
            if failed:
                print(f"{rel}: the tests fail without any mutant: fix them first ({' '.join(tests)})")
                return 2
        base = baselines[key]
        timeout = args.timeout or 3 * base + 10
        killed = 0
        for m in ms:
            caught, _ = run_mutant(m, tests, timeout)
            killed += caught
            if not caught:
                survivors.append(m)
                print(f"    survived: {m.path}:{m.line}: {m.what}", flush=True)
        killed_all += killed
        per_file.append((rel, killed, len(ms)))
        print(f"  {rel:48s} {killed:4d}/{len(ms):<4d} killed  ({base:.0f} s per clean run)", flush=True)
    n = len(mutants)
    share = killed_all / n if n else math.nan
    print(f"\nkilled {killed_all} of {n} mutants: {100 * share:.1f} % ({len(excluded)} excluded as equivalent)", end="")
    if args.sample and n < total:
        half = 1.96 * math.sqrt(share * (1 - share) / n) if n else math.nan
        print(
            f"  (a sample of {n} of {total}; 95 % interval {100 * (share - half):.1f}-"
            f"{100 * min(1.0, share + half):.1f} %)",
            end="",
        )
    print()
    if survivors:
        print("survivors:")
        for m in survivors:
            print(f"  {m.path}:{m.line}: {m.what}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
