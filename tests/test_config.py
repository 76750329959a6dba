"""Config models: SPEC §3 defaults, error messages that name the key, overrides,
element scaling and TOML round trips."""

import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tribocell.config import (
    DEFAULT_PARTICLE_RADIUS,
    Config,
    ConfigError,
    apply_overrides,
    config_from_dict,
    load_config,
    parse_value,
)

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_defaults_are_the_spec_table():
    c = Config().resolve()
    assert c.interface.mu == 0.1
    assert c.loading.pressure == 1.0
    assert c.loading.velocity == 10.0
    assert c.loading.passes == 3.0
    assert c.loading.top == "rigid"
    assert c.loading.steps_per_pass == c.solver.steps_per_pass
    assert c.slave.texture.rms == 0.3
    assert c.master.texture.rms == 0.0
    assert c.slave.shear_modulus == 5.0
    assert c.master.shear_modulus == 0.625
    assert c.slave.shear_modulus / c.master.shear_modulus == 8
    assert c.slave.bulk_ratio == c.master.bulk_ratio == 12
    assert c.slave.height == c.master.height == 0.6
    assert c.cell.width == 1.0
    assert math.isclose(c.period, 0.1)
    assert c.master.elements == (45, 81)  # SPEC [45, 27] "or finer": see DEFAULT_ELEMENTS
    assert c.slave.elements == (12, 18)  # SPEC [4, 3] is not converged: see DEFAULT_ELEMENTS
    assert c.slave.material == c.master.material == "ogden_type"
    assert c.master.particle is None and c.master.particles == []
    assert c.dynamics.density is None


def test_default_particle():
    c = Config().with_overrides({"master.particle.mr": 8}).resolve()
    p = c.master.particle
    assert (p.mr, p.alpha, p.shift, p.material) == (8, 0.0, 0.0, "ogden_type")
    # VF 0.25 of the default master cell
    r = p.radius_in(c.cell.width, c.master.height)
    assert math.isclose(math.pi * r**2 / (1.0 * 0.6), 0.25)
    assert p.centre(c.cell.width) == (0.5, 0.3)


def test_particle_radius_fixed_when_cell_changes_unless_vf_given():
    wide = Config().with_overrides({"master.particle.mr": 8, "cell.width": 2.0}).resolve()
    assert wide.master.particle.radius == DEFAULT_PARTICLE_RADIUS
    by_vf = Config().with_overrides({"master.particle.mr": 8, "master.particle.vf": 0.1,
                                     "cell.width": 2.0}).resolve()
    assert by_vf.master.particle.radius is None
    assert math.isclose(by_vf.master.particle.radius_in(2.0, 0.6), math.sqrt(0.1 * 1.2 / math.pi))
    with pytest.raises(ConfigError, match="too large"):
        Config().with_overrides({"master.particle": {"mr": 8, "vf": 0.25}, "cell.width": 2.0})


@pytest.mark.parametrize(
    "override, key, fragment",
    [
        ("slave.shear_modulus=-1", "slave.shear_modulus", "greater than 0"),
        ("master.shear_modulus=0", "master.shear_modulus", "greater than 0"),
        ("interface.mu=-0.1", "interface.mu", "greater than or equal to 0"),
        ("interface.mu=3", "interface.mu", "less than or equal to 2"),
        ("slave.texture.rms=0.5", "slave.texture.rms", "allowed 0 ≤ rms < 0.424"),
        ("master.texture.rms=-0.1", "master.texture.rms", "greater than or equal to 0"),
        ("interface.mu=abc", "interface.mu", "valid number"),
        ("loading.passes=true", "loading.passes", "valid number"),
        ('loading.pressure="1"', "loading.pressure", "valid number"),
        ("master.particle={mr=8, alpha=1.5}", "master.particle.alpha", "less than or equal to 1"),
        ("master.particle={mr=8, alpha=-1.01}", "master.particle.alpha", "greater than or equal to -1"),
        ("master.particle.alpha=0.5", "master.particle.mr", "required"),
        ("master.particle={mr=8, vf=0.2, radius=0.1}", "master.particle", "not both"),
        ("master.particle={mr=8, shift=0.3}", "master.particle", "shift"),
        ("slave.elements=[0, 3]", "slave.elements[0]", "greater than or equal to 1"),
        ("slave.elements=[4, 3, 2]", "slave.elements", "at most 2"),
        ("slave.bulk_ratio=0.5", "slave.bulk_ratio", "> 2/3"),
        ("loading.top=plate", "loading.top", "'rigid' or 'traction'"),
        ("loading.direction=0", "loading.direction", "1 or -1"),
        ("loading.steps_per_pass=2", "loading.steps_per_pass", "greater than or equal to 4"),
        ("loading.steady_from=-1", "loading.steady_from", "greater than or equal to 0"),
        ("loading.steady_from=3", "loading.steady_from", "allowed 0 ≤ steady_from < passes"),
        ("solver.degree=5", "solver.degree", "less than or equal to 4"),
        ("solver.newton_tol=0.1", "solver.newton_tol", "less than or equal to 0.01"),
        ("solver.max_correction=-0.5", "solver.max_correction", "greater than or equal to 0"),
        ("solver.damping=-1", "solver.damping", "greater than or equal to 0"),
        ("dynamics.density=0", "dynamics.density", "greater than 0"),
        ("dynamics.error_tol=2", "dynamics.error_tol", "less than or equal to 1"),
        ("solver.gradient_regularization=-1", "solver.gradient_regularization", "greater than or equal to 0"),
        ("solver.cavity_barrier=-1", "solver.cavity_barrier", "greater than or equal to 0"),
        ("solver.cavity_barrier_j=1", "solver.cavity_barrier_j", "less than 1"),
        ("cell.width=nan", "cell.width", "finite"),
        ("cell.foo=1", "cell.foo", "unknown config key"),
        ("master.particle.colour=1", "master.particle.colour", "unknown config key"),
        ("interface.mu.x=1", "interface.mu.x", "not a table"),
    ],
)
def test_bad_value_is_named(override, key, fragment):
    with pytest.raises(ConfigError) as info:
        load_config(None, [override])
    assert key in str(info.value)
    assert fragment in str(info.value)


def test_rms_message_is_exact():
    with pytest.raises(ConfigError) as info:
        load_config(None, ["slave.texture.rms=0.5"])
    assert (
        "slave.texture.rms = 0.5 µm: amplitude √2·rms = 0.707 µm must be below slave.height"
        " = 0.6 µm (allowed 0 ≤ rms < 0.424)" in str(info.value)
    )


def test_every_field_error_is_listed():
    with pytest.raises(ConfigError) as info:
        config_from_dict({"interface": {"mu": -1}, "slave": {"shear_modulus": -5}, "bogus": 1,
                          "master": {"texture": {"rms": 0.5}}})
    msg = str(info.value)
    assert "master.texture.rms = 0.5 µm" in msg
    assert "interface.mu" in msg and "(got -1)" in msg
    assert "slave.shear_modulus" in msg and "(got -5)" in msg
    assert "bogus: unknown key" in msg


def test_unknown_key_in_file(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[interface]\nmu = 0.2\nnu = 0.3\n")
    with pytest.raises(ConfigError, match=r"interface\.nu: unknown key"):
        load_config(path)


def test_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[interface\nmu = 1")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_config(bad)


def test_particle_forms_exclusive_and_non_overlapping():
    with pytest.raises(ConfigError, match="not both"):
        config_from_dict({"master": {"particle": {"mr": 2}, "particles": [{"mr": 2}]}})
    with pytest.raises(ConfigError, match=r"master\.particles\[0\] and master\.particles\[1\] overlap"):
        config_from_dict({"master": {"particles": [{"mr": 2, "alpha": -1}, {"mr": 3, "alpha": 1}]}})
    two = config_from_dict({"master": {"particles": [{"mr": 2, "alpha": -0.5}, {"mr": 3, "alpha": 0.5}]}})
    assert [p.mr for p in two.master.all_particles] == [2, 3]


def test_parse_value():
    assert parse_value("0.2") == 0.2
    assert parse_value("3") == 3 and isinstance(parse_value("3"), int)
    assert parse_value("[8, 6]") == [8, 6]
    assert parse_value("true") is True
    assert parse_value('"rigid"') == "rigid"
    assert parse_value("traction") == "traction"
    assert parse_value("1e-6") == 1e-6
    assert parse_value("{mr = 8}") == {"mr": 8}


def test_overrides_build_nested_tables_and_leave_input_alone():
    raw = {"interface": {"mu": 0.1}}
    out = apply_overrides(raw, ["interface.mu=0.2", "master.texture.rms=0.04", "master.particle.mr=8"])
    assert raw == {"interface": {"mu": 0.1}}
    assert out == {"interface": {"mu": 0.2}, "master": {"texture": {"rms": 0.04}, "particle": {"mr": 8}}}
    with pytest.raises(ConfigError, match="dotted.key=VALUE"):
        apply_overrides({}, ["interface.mu"])


def test_load_config_overrides(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[interface]\nmu = 0.3\n[master.texture]\nrms = 0.04\n")
    c = load_config(path, ["interface.mu=0.2", "slave.elements=[8, 6]", "loading.top=traction"])
    assert c.interface.mu == 0.2
    assert c.master.texture.rms == 0.04
    assert c.slave.elements == (8, 6)
    assert c.loading.top == "traction"


def test_element_scaling():
    c = Config().with_overrides({"cell.width": 2.0, "master.height": 0.9, "slave.height": 0.3,
                                "slave.texture.rms": 0.1}).resolve()
    assert c.master.elements == (round(45 * 1.5), 2 * 81)  # 67.5 rounds half up to 68
    assert c.master.elements == (68, 162)
    assert c.slave.elements == (6, 36)  # 12 · 0.3/0.6, 18 · 2
    tiny = Config().with_overrides({"cell.width": 0.02, "slave.height": 0.02,
                                    "slave.texture.rms": 0.002}).resolve()
    assert tiny.slave.elements == (1, 1)  # never below one element
    given = Config().with_overrides({"cell.width": 2.0, "master.elements": [10, 20]}).resolve()
    assert given.master.elements == (10, 20)  # used as is


def test_resolve_is_idempotent_and_keeps_given_steps():
    c = Config().with_overrides({"loading.steps_per_pass": 96, "master.particle.mr": 0.25}).resolve()
    assert c.loading.steps_per_pass == 96
    assert c.resolve() == c


def test_config_is_immutable():
    with pytest.raises(Exception):
        Config().interface.mu = 0.3  # type: ignore[misc]


@pytest.mark.parametrize(
    "overrides",
    [
        {},
        {"master.particle": {"mr": 8, "alpha": 0.5, "vf": 0.2}},
        {"master.particles": [{"mr": 2, "alpha": -0.5, "radius": 0.1}, {"mr": 0.5, "alpha": 0.5}],
         "dynamics.density": 1e-6, "loading.direction": -1, "slave.elements": [8, 6]},
    ],
)
def test_toml_round_trip(overrides):
    c = Config().with_overrides(overrides)
    for cfg in (c, c.resolve()):
        assert Config.from_toml(cfg.to_toml()) == cfg


@settings(max_examples=60, deadline=None)
@given(
    mu=st.floats(-1, 3, allow_nan=False),
    rms=st.floats(0, 1),
    alpha=st.floats(-2, 2),
    width=st.floats(0.1, 20),
)
def test_random_inputs_either_fail_cleanly_or_round_trip(mu, rms, alpha, width):
    try:
        c = Config().with_overrides({"interface.mu": mu, "slave.texture.rms": rms,
                                     "master.particle": {"mr": 2.0, "alpha": alpha},
                                     "cell.width": width}).resolve()
    except ConfigError as exc:
        assert "invalid config" in str(exc)
        return
    assert 0 <= c.interface.mu <= 2 and -1 <= c.master.particle.alpha <= 1
    assert Config.from_toml(c.to_toml()) == c


def test_example_default_is_the_default_cell():
    assert load_config(EXAMPLES / "default.toml") == Config()


def test_example_10um():
    c = load_config(EXAMPLES / "cell_10um.toml").resolve()
    assert c.cell.width == 10.0
    assert c.slave.height == c.master.height == 6.0
    assert c.slave.texture.rms == 0.3 and c.master.texture.rms == 0.0
    assert math.isclose(c.period, 1.0)
    assert c.master.elements == (45, 54) and c.slave.elements == (4, 6)
