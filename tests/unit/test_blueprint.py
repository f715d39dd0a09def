"""The viewer's default layout: the lecture's figures first, one readable legend entry per variant."""

from __future__ import annotations

from typing import Any

from hil.log.layout import SHARED_GROUPS, blueprint_groups, lecture_views
from hil.log.rerun_log import rig_blueprint

VARIANTS = ["no_anti-windup", "Tt=0.1", "Tt=1"]


def _names(series_lines) -> list[str]:
    return [str(n) for n in series_lines.names.as_arrow_array().to_pylist()]


def _visible(series_lines) -> list[bool]:
    return [bool(b) for b in series_lines.visible_series.as_arrow_array().to_pylist()]


def test_first_tab_is_the_lecture_figures_of_the_experiment() -> None:
    bp = rig_blueprint(VARIANTS, blueprint_groups(["e", "P", "I", "D"]), "windup", "position", 80.0)
    tabs = bp.root_container
    assert type(tabs).__name__ == "Tabs"
    names = [c.name for c in tabs.contents]
    assert names[0] == "windup" and "drive & timing" in names
    first = tabs.contents[0].contents
    assert [v.name for v in first] == [lv.title for lv in lecture_views("windup")]
    # timing is not among the first plots
    assert not any("timing" in p for v in first for p in v.contents)


def test_each_variant_has_one_visible_entry_and_the_reference_one_name() -> None:
    groups = blueprint_groups(["e", "P", "I", "D"])
    bp = rig_blueprint(VARIANTS, groups, "windup", "position", 80.0)
    y_view, v_view, u_view = bp.root_container.contents[0].contents
    shown: list[str] = []
    for overrides in y_view.visualizer_overrides.values():
        lines = overrides[0] if isinstance(overrides, list) else overrides
        names, visible = _names(lines), _visible(lines)
        # ctrl/position shares the controller's entity with the layout's other fixed groups
        assert len(names) == sum(len(v) for g, v in groups.items() if g in SHARED_GROUPS and g.startswith("ctrl/"))
        shown += [n for n, vis in zip(names, visible, strict=True) if vis]
    # every variant's measured output under its own name; the common reference under one name
    assert sorted(set(shown)) == sorted(["reference", "no anti-windup", "Tt=0.1", "Tt=1"])
    for view, hidden in ((v_view, "applied"), (u_view, "command")):
        entries = set()
        for overrides in view.visualizer_overrides.values():
            lines = overrides[0] if isinstance(overrides, list) else overrides
            entries |= {n for n, vis in zip(_names(lines), _visible(lines), strict=True) if not vis}
        # one legend entry for the hidden signal, not one per variant; the shared entity's other
        # groups are unnamed (no entry of their own)
        assert entries - {""} == {hidden}


def test_the_law_gets_one_plot_per_variant() -> None:
    bp = rig_blueprint(VARIANTS, blueprint_groups([f"s{i}" for i in range(7)]), "windup")
    law = next(c for c in bp.root_container.contents if c.name == "law")
    assert len(law.contents) == len(VARIANTS)
    assert all(len(v.contents) == 1 for v in law.contents)


def test_a_shared_group_plot_shows_its_own_columns_only() -> None:
    """Groups of the layout share one entity per side; each group's plot still shows exactly its
    series, the side's others hidden and unnamed."""
    groups = blueprint_groups(["e", "P"], ["z"])
    bp = rig_blueprint(VARIANTS, groups, "windup", "position", 80.0)
    plant: Any = next(c for c in bp.root_container.contents if c.name == "plant")
    members = [g for g in groups if g in SHARED_GROUPS and g.startswith("plant/")]
    for view in plant.contents:
        if view.name not in members:
            assert view.name == "plant/friction" and len(view.contents) == len(VARIANTS)
            continue
        assert len(view.contents) == len(VARIANTS)
        for overrides in view.visualizer_overrides.values():
            lines = overrides[0] if isinstance(overrides, list) else overrides
            names, visible = _names(lines), _visible(lines)
            expect = [g == view.name for g in members for _ in groups[g]]
            assert visible == expect
            assert all(n for n, vis in zip(names, visible, strict=True) if vis)
            assert not any(n for n, vis in zip(names, visible, strict=True) if not vis)
