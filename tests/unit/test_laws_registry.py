"""build_law: every law and compensator from a scenario table; bad keys and values named."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_laws_sim import DoubleIntegrator, simulate

from controller.laws import (
    PID,
    RST,
    Cascade,
    CompensatedLaw,
    OpenLoop,
    StateFeedbackObserver,
    StateSpaceController,
    build_law,
)
from controller.laws.base import Measurement
from hil.config import ConfigError, Section

H = 0.01
BI = 0.3 * H / 4.0

TABLES = {
    "pid": {"law": "pid", "K": 0.75, "Ti": 6.0, "Td": 2.0, "antiwindup": "tracking", "Tt": 1.0},
    "statespace": {
        "law": "statespace",
        "F": [[1.0]],
        "G": [-BI],
        "H": [BI],
        "C": [1.0],
        "D": -0.3,
        "E": 0.3,
        "aw_poles": [1 - H / 1.5],
        "source": "model",
        "u_min": -0.1,
        "u_max": 0.1,
    },
    "state_feedback": {
        "law": "state_feedback",
        "mass": 1.0,
        "poles": [0.985, 0.985, 0.985],
        "integral": True,
        "observer_poles": [0.92, 0.92],
        "Tt": 0.5,
    },
    "rst": {"law": "rst", "R": [1.0, -1.0], "S": [0.3, BI - 0.3], "T": [0.3, BI - 0.3], "Aaw": [1.0, -(1 - H / 1.5)]},
    "cascade": {
        "law": "cascade",
        "antiwindup": "conditional",
        "outer": {"K": 1.0, "Ti": 4.0, "antiwindup": "tracking", "Tt": 2.0},
        "inner": {"K": 4.0, "Ti": 0.5, "antiwindup": "tracking", "Tt": 0.3},
    },
    "open_loop": {"law": "open_loop", "command": "profile", "profile": {"kind": "ramp", "slope": 0.1, "t1": 10.0}},
}
TYPES = {
    "pid": PID,
    "statespace": StateSpaceController,
    "state_feedback": StateFeedbackObserver,
    "rst": RST,
    "cascade": Cascade,
    "open_loop": OpenLoop,
}


def build(table):
    return build_law(Section(table, "controller"), H)


@pytest.mark.parametrize("name", sorted(TABLES))
def test_every_law_builds_runs_and_reports_the_same_signals_from_the_start(name):
    law = build(TABLES[name])
    assert isinstance(law, TYPES[name]) and law.name == name
    names = set(law.signals())
    assert names
    out = simulate(law, DoubleIntegrator(), lambda t: 1.0, 500, (-0.5, 0.5))
    assert np.all(np.isfinite(out["u"]))
    assert set(law.signals()) == names


def test_observer_form_and_rst_tables_give_the_tracking_pi():
    pi = PID(H, K=0.3, Ti=4.0, antiwindup="tracking", Tt=1.5)
    ref = simulate(pi, DoubleIntegrator(), lambda t: 1.0, 3000, (-0.1, 0.1))
    for name in ("statespace", "rst"):
        out = simulate(build(TABLES[name]), DoubleIntegrator(), lambda t: 1.0, 3000, (-0.1, 0.1))
        np.testing.assert_allclose(out["x"], ref["x"], atol=1e-9, rtol=0, err_msg=name)


def test_open_loop_commands():
    assert build({"law": "open_loop"}).update(3.0, Measurement(1.0, 0.0, 0.0)) == 0.0
    assert build({"law": "open_loop", "command": "reference"}).update(3.0, Measurement(1.0, 0.0, 0.0)) == 3.0
    ramp = build(TABLES["open_loop"])
    assert ramp.update(0.0, Measurement(5.0, 0.0, 0.0)) == pytest.approx(0.5)
    assert ramp.update(0.0, Measurement(50.0, 0.0, 0.0)) == pytest.approx(1.0)


COMP = {
    "dither": {"amplitude": 0.2, "frequency": 20.0, "waveform": "square"},
    "coulomb": {"Fc": 1.0, "sign_of": "reference_velocity", "deadband": 1e-3},
    "adaptive_coulomb": {"k": 5.0, "mass": 1.0, "v_eps": 1e-3},
    "knocker": {"a": 0.3, "tau": 0.02, "hk": 0.1},
    "lugre_observer": {"k": 1.0},
}


def test_compensators_as_table_of_tables_and_as_list_are_the_same():
    base = dict(TABLES["pid"])
    by_table = build(base | {"compensation": COMP})
    by_list = build(base | {"compensation": [{"kind": k, **v} for k, v in COMP.items()]})
    assert isinstance(by_table, CompensatedLaw) and isinstance(by_table.base, PID)
    assert [c.name for c in by_table.compensators] == list(COMP)
    a = simulate(by_table, DoubleIntegrator(), lambda t: 1.0, 300)
    b = simulate(by_list, DoubleIntegrator(), lambda t: 1.0, 300)
    np.testing.assert_array_equal(a["u"], b["u"])
    assert "knocker.sign" in by_table.signals() and "adaptive_coulomb.a_hat" in by_table.signals()


def test_pid_keys_and_defaults_for_the_B1_paper_pid():
    law = build(
        {
            "law": "pid",
            "K": 3.0,
            "Ti": 0.75,
            "Td": 2.0,
            "derivative": "velocity",
            "compensation": {"lugre_observer": {}},
        }
    )
    assert law.base.derivative == "velocity"
    obs = law.compensators[0]
    assert (obs.sigma0, obs.sigma1, obs.sigma2, obs.Fc, obs.Fs, obs.vs, obs.k) == (
        1e5,
        math.sqrt(1e5),
        0.4,
        1.0,
        1.5,
        1e-3,
        0.0,
    )


def with_(name, **changes):
    return TABLES[name] | changes


@pytest.mark.parametrize(
    ("table", "needle"),
    [
        ({"K": 1.0}, "controller.law"),
        (
            with_("pid", compensation={"knocker": {"a": 1.0, "tau": 0.02, "hk": 0.1, "width": 1}}),
            "controller.compensation.knocker.width",
        ),
        (with_("pid", compensation={"knoker": {}}), "controller.compensation.knoker"),
        (with_("pid", compensation=[{"a": 1.0}]), r"controller.compensation[0].kind"),
        (
            with_("pid", compensation={"knocker": {"a": 1.0, "tau": 0.2, "hk": 0.1}}),
            "controller.compensation.knocker.tau",
        ),
        (
            with_("pid", compensation={"dither": {"amplitude": 1.0, "frequency": 80.0}}),
            "controller.compensation.dither.frequency",
        ),
        (with_("pid", compensation={"adaptive_coulomb": {"k": 5.0}}), "controller.compensation.adaptive_coulomb.mass"),
        (with_("pid", compensation={"lugre_observer": {"Fs": 0.5}}), "controller.compensation.lugre_observer.Fs"),
        (with_("statespace", F=[[1.0, 2.0]]), "controller.F"),
        (with_("statespace", F="one"), "controller.F"),
        (with_("statespace", G=[1.0, 2.0]), "controller.G"),
        (with_("statespace", aw_poles=[0.5], aw_gain=[0.1]), "controller.aw_gain"),
        ({"law": "statespace", "G": [1.0], "C": [1.0]}, "controller.F"),
        (with_("state_feedback", Tt=0.0), "controller.Tt"),
        ({k: v for k, v in TABLES["state_feedback"].items() if k != "Tt"}, "controller.Tt"),
        (with_("state_feedback", poles=[0.9, 0.9]), "controller.poles"),
        (with_("state_feedback", L=[1.0, 1.0]), "controller.L"),
        (with_("state_feedback", mass=0.0), "controller.mass"),
        (with_("rst", Aaw=[1.0, 0.1, 0.1]), "controller.Aaw"),
        (with_("rst", R=[0.0, 1.0]), "controller.R"),
        (with_("cascade", antiwindup="clamp"), "controller.antiwindup"),
        (with_("cascade", inner={"K": 4.0, "Kp": 1.0}), "controller.inner.Kp"),
        (with_("cascade", inner={"K": 4.0, "feedback": "position"}), "controller.inner.feedback"),
        (with_("cascade", outer={"K": 1.0, "Ti": -4.0}), "controller.outer.Ti"),
        ({"law": "cascade", "outer": {"K": 1.0}}, "controller.inner"),
        (with_("open_loop", command="profile", profile={"kind": "ramp"}), "controller.profile.slope"),
        (with_("open_loop", command="force"), "controller.command"),
    ],
)
def test_build_law_rejects_bad_tables_naming_the_dotted_key(table, needle):
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.").replace("[", r"\[")):
        build(table)
