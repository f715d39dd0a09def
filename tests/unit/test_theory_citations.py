"""Every citation in the code resolves inside the repository: each § anchor names a section of
docs/theory.md, and no docstring points at a document the repository does not have."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
THEORY = ROOT / "docs" / "theory.md"
SOURCES = [
    p
    for d in ("hil", "plant_emulator", "controller", "bench", "tests", "scenarios")
    for p in sorted((ROOT / d).rglob("*"))
    if p.suffix in (".py", ".toml")
]
ANCHOR = re.compile(r"§([a-z][a-z0-9-]*)")
# the labels of the old outside reference document ("reference C.11", "B.4", "lecture p. 17")
OUTSIDE = re.compile(r"\breference [A-D](\.\d+)?\b|(?<![\w.])[A-D]\.\d{1,2}\b(?!\.\d)|lecture pp?\. ?\d")


def test_every_anchor_cited_in_the_code_is_a_section_of_the_theory() -> None:
    sections = set(re.findall(r'<a id="([a-z0-9-]+)"></a>', THEORY.read_text()))
    assert len(sections) > 30
    cited: dict[str, list[str]] = {}
    for path in SOURCES:
        for name in ANCHOR.findall(path.read_text()):
            cited.setdefault(name, []).append(str(path.relative_to(ROOT)))
    assert cited, "no § citations found"
    missing = {name: files for name, files in cited.items() if name not in sections}
    assert missing == {}, f"anchors cited but not in docs/theory.md: {missing}"


def test_no_citation_points_outside_the_repository() -> None:
    this = Path(__file__).resolve()
    bad = [
        f"{p.relative_to(ROOT)}:{i}: {line.strip()}"
        for p in SOURCES
        if p.resolve() != this
        for i, line in enumerate(p.read_text().splitlines(), 1)
        if OUTSIDE.search(line)
    ]
    assert bad == []


def test_the_theory_cites_the_original_literature() -> None:
    text = THEORY.read_text()
    entries = text[text.index('<a id="references"></a>') :].split("\n- ")[1:]  # one per reference
    for author, year in [
        ("Åström, K. J. and Hägglund", "1995"),
        ("Åström, K. J. and Wittenmark", "1997"),
        ("Canudas de Wit, C., Olsson", "1995"),
        ("Olsson, H., Åström", "1998"),
        ("Armstrong-Hélouvry, B., Dupont", "1994"),
        ("Karnopp", "1985"),
        ("Dahl", "1968"),
        ("Haessig, D. A. and Friedland", "1991"),
        ("Bliman", "1995"),
        ("Hägglund, T.", "2002"),
        ("Rabinowicz", "1951"),
        ("Stribeck", "1902"),
    ]:
        entry = next((e for e in entries if e.startswith(author)), "")
        assert year in entry, (author, year)
