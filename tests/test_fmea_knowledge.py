"""FMEA knowledge: the packaged file's content, its validation, user extension, matching."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from enginehealth import COMPONENTS
from enginehealth.errors import ConfigError
from enginehealth.inference.risk.knowledge import (
    DEFAULT_KNOWLEDGE_PATH,
    Signature,
    kind_fit,
    load_knowledge,
)

# ---------------------------------------------------------------- the packaged knowledge


def test_every_component_has_modes_with_full_fields():
    k = load_knowledge()
    assert tuple(k.components) == COMPONENTS
    for c in COMPONENTS:
        modes = k.components[c].modes
        assert modes, c
        for m in modes:
            assert m.component == c
            assert c in m.signature.components, m.id
            assert 1 <= m.severity <= 10 and 1 <= m.detection <= 10
            assert sorted(m.actions) == [1, 2, 3, 4, 5]
            assert all(m.actions.values())
            assert m.signature.kind in ("amplitude", "spread", "both")


def test_the_studys_failure_modes_and_the_issues_list_are_present():
    names = " | ".join(m.name.lower() for m in load_knowledge().modes())
    for needle in ("piston slap", "crankshaft loosened", "ring and liner wear", "bearing wear",
                   "lubrication failure", "misalignment", "fatigue", "cam lobe wear",
                   "backlash growth", "valve clearance", "spring fatigue", "valve float"):
        assert needle in names, needle


def test_the_studys_actions_are_kept():
    """domain.md section 5: the source paper's recommended actions."""
    k = load_knowledge()
    slap = k.mode("piston_slap").action(1).lower()
    assert "assembly and torque" in slap
    assert "inspect and recalibrate the piston installation" in slap
    loose = k.mode("crankshaft_loosened").action(1).lower()
    assert "assembly and torque" in loose
    assert "end play" in loose and "bearings" in loose
    assert "lubricant that suits the engine" in loose
    lub = k.mode("crankshaft_lubrication_failure").action(1).lower()
    assert "lubrication" in lub and "lubricant that suits the engine" in lub


def test_piston_slap_shows_where_the_study_saw_the_piston_fault():
    """The study (one revolution plotted over 0-360 deg): the piston fault thickens the
    waveform from about 135 deg to 360 deg, i.e. 135-360 and 495-720 deg of the cycle."""
    sig = load_knowledge().mode("piston_slap").signature
    assert sig.sector_indices() == frozenset({3, 4, 5, 6, 7, 11, 12, 13, 14, 15})


def test_crankshaft_loosened_shows_after_each_dead_centre():
    """Bearing load reverses near 0, 180, 360 and 540 deg: the first sector after each."""
    sig = load_knowledge().mode("crankshaft_loosened").signature
    assert sig.sector_indices() == frozenset({0, 4, 8, 12})


def test_sector_indices_by_construction():
    # [0, 90) covers sectors 0 and 1; a range ending on a boundary does not touch the next
    assert Signature(("piston",), ((0.0, 90.0),), "amplitude").sector_indices() == {0, 1}
    assert Signature(("piston",), ((0.0, 720.0),), "spread").sector_indices() == set(range(16))
    assert Signature(("piston",), ((100.0, 101.0),), "spread").sector_indices() == {2}


# ---------------------------------------------------------------- matching


def test_piston_amplitude_anomaly_in_135_to_360_is_slap_or_ring_wear():
    k = load_knowledge()
    for kind in ("amplitude", "both"):
        m = k.match("piston", kind, sectors=[3, 4, 5, 6, 7])
        assert m is not None and m.mode.id in ("piston_slap", "ring_liner_wear"), kind


def test_crankshaft_spread_anomaly_is_loosened_bearing_or_lubrication():
    k = load_knowledge()
    wanted = ("crankshaft_loosened", "main_bearing_wear", "crankshaft_lubrication_failure")
    for sectors in ([], [0, 1], [0, 1, 8, 9], list(range(16)), [5]):
        for kind in ("spread", "both"):
            m = k.match("crankshaft", kind, sectors=sectors)
            assert m is not None and m.mode.id in wanted, (kind, sectors, m)


def test_no_anomaly_matches_nothing():
    assert load_knowledge().match("piston", "none", sectors=[3]) is None


def test_kind_fit_prefers_same_kind_and_never_crosses_amplitude_with_spread():
    assert kind_fit("amplitude", "amplitude") == 1.0
    assert kind_fit("amplitude", "spread") == 0.0
    assert kind_fit("spread", "amplitude") == 0.0
    assert 0.0 < kind_fit("both", "amplitude") < kind_fit("both", "spread") < 1.0


def test_match_only_considers_modes_of_a_fitting_kind():
    k = load_knowledge()
    m = k.match("crankshaft", "amplitude", sectors=list(range(16)))
    assert m is not None and m.mode.signature.kind in ("amplitude", "both")


# ---------------------------------------------------------------- validation and extension


def _mode(**over):
    base = {
        "id": "test_mode", "name": "Test mode", "cause": "c", "local_effect": "l",
        "end_effect": "e", "severity": 5, "detection": 5,
        "signature": '{ components = ["piston"], sectors_deg = [[0, 90]], kind = "spread" }',
        "actions": None,
    }
    base.update(over)
    return base


def _write(tmp_path: Path, mode: dict, component: str = "piston", extra_mode_lines: str = "",
           actions: str | None = None) -> Path:
    lines = [f"[[components.{component}.modes]]"]
    for key, value in mode.items():
        if key == "actions" or value is _OMIT:
            continue
        if key == "signature":
            lines.append(f"signature = {value}")
        elif isinstance(value, str):
            lines.append(f"{key} = {value!r}".replace("'", '"'))
        else:
            lines.append(f"{key} = {value}")
    lines.append(extra_mode_lines)
    lines.append(f"[components.{component}.modes.actions]")
    lines.append(actions if actions is not None
                 else "\n".join(f'{i} = "act {i}"' for i in range(1, 6)))
    p = tmp_path / "user_fmea.toml"
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return p


_OMIT = object()


def test_user_file_adds_a_mode_and_replaces_one_by_id(tmp_path):
    p = _write(tmp_path, _mode())
    k = load_knowledge(p)
    assert k.mode("test_mode").component == "piston"
    assert k.sources[-1] == str(p)
    n_default = len(load_knowledge().modes())
    assert len(k.modes()) == n_default + 1

    p2 = _write(tmp_path, _mode(id="piston_slap", name="Slap, our words"))
    k2 = load_knowledge(p2)
    assert k2.mode("piston_slap").name == "Slap, our words"
    assert len(k2.modes()) == n_default
    # still first among the piston modes: replaced in place
    assert k2.components["piston"].modes[0].id == "piston_slap"


@pytest.mark.parametrize(
    ("mode", "extra", "actions", "needle"),
    [
        (_mode(colour="red"), "", None, "colour"),
        (_mode(cause=_OMIT), "", None, "cause"),
        (_mode(severity=11), "", None, "severity"),
        (_mode(severity=0), "", None, "severity"),
        (_mode(detection="high"), "", None, "detection"),
        (_mode(id="Bad Id"), "", None, "id"),
        (_mode(signature='{ components = ["pistn"], sectors_deg = [[0, 90]], kind = "spread" }'),
         "", None, "signature.components"),
        (_mode(signature='{ components = ["piston"], sectors_deg = [[90, 45]], kind = "spread" }'),
         "", None, "signature.sectors_deg"),
        (_mode(signature='{ components = ["piston"], sectors_deg = [[0, 800]], kind = "spread" }'),
         "", None, "signature.sectors_deg"),
        (_mode(signature='{ components = ["piston"], sectors_deg = [[0, 90]], kind = "loud" }'),
         "", None, "signature.kind"),
        (_mode(signature='{ components = ["piston"], kind = "spread" }'),
         "", None, "sectors_deg"),
        (_mode(), "", '1 = "a"\n2 = "b"\n3 = "c"\n4 = "d"\n6 = "f"', "actions"),
        (_mode(), "", '1 = "a"\n2 = "b"\n3 = "c"\n4 = "d"', "risk level 5"),
        (_mode(id="crankshaft_loosened"), "", None, "crankshaft_loosened"),
    ],
)
def test_bad_knowledge_names_file_and_key(tmp_path, mode, extra, actions, needle):
    p = _write(tmp_path, mode, extra_mode_lines=extra, actions=actions)
    with pytest.raises(ConfigError) as err:
        load_knowledge(p)
    msg = str(err.value)
    assert str(p) in msg
    assert "components.piston.modes[0]" in msg
    assert needle in msg


def test_unknown_component_and_top_level_key_are_rejected(tmp_path):
    p = tmp_path / "k.toml"
    p.write_text('[components.turbocharger]\ndescription = "x"\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"k\.toml: components: unknown key 'turbocharger'"):
        load_knowledge(p)
    p.write_text('colour = 1\n[components.piston]\ndescription = "x"\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"k\.toml: unknown key 'colour'"):
        load_knowledge(p)


def test_unreadable_and_invalid_toml_name_the_file(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match="nope.toml: cannot read"):
        load_knowledge(missing)
    bad = tmp_path / "bad.toml"
    bad.write_text("[components\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="bad.toml: invalid TOML"):
        load_knowledge(bad)


def test_packaged_file_is_plain_toml_with_only_known_tables():
    data = tomllib.loads(DEFAULT_KNOWLEDGE_PATH.read_text(encoding="utf-8"))
    assert set(data) == {"version", "components"}
    assert set(data["components"]) == set(COMPONENTS)
