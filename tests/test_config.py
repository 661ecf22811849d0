"""The task config: defaults from SPEC, TOML loading, overrides and clear errors."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fpctl.config import MAX_OVERRIDE_CHARS, Config, ConfigError, check_field, describe_fields, split_override


def test_defaults_are_spec():
    c = Config()
    assert (c.wall.x, c.wall.stiffness, c.wall.damping, c.wall.f_max) == (0.72, 2000.0, 50.0, 60.0)
    assert (c.task.dt, c.task.substeps, c.task.duration, c.task.n_steps) == (0.01, 10, 5.0, 500)
    assert (c.task.target_force, c.task.contact_threshold, c.task.target_y) == (-15.0, 0.5, 0.26)
    r = c.reward
    assert (r.w_p, r.w_F, r.distance, r.progress, r.force, r.contact_bonus) == (0.5, 0.5, 30.0, 80.0, 0.05, 8.0)
    assert (r.height, r.safety_penalty, r.safety_fraction, r.smooth) == (15.0, 10.0, 0.92, 0.005)
    i = c.init
    assert (i.x_range, i.y_range, i.curriculum_prob) == ((0.35, 0.50), (0.55, 0.70), 0.4)
    assert (i.near_wall_d_range, i.near_wall_y_range) == ((0.005, 0.03), (0.20, 0.50))
    assert c.arm.gravity == -9.81 and c.wall.model == "paper"


def test_toml_roundtrip(tmp_path):
    import tomli_w

    c = Config().with_overrides(["wall.stiffness=5000", "init.x_range=[0.4, 0.45]", 'wall.model="hunt_crossley"'])
    p = tmp_path / "c.toml"
    p.write_bytes(tomli_w.dumps(c.to_dict()).encode())
    assert Config.from_toml(p) == c
    assert c.wall.stiffness == 5000.0 and c.init.x_range == (0.4, 0.45) and c.wall.model == "hunt_crossley"


def test_bare_word_override_is_a_string():
    assert Config().with_overrides(["wall.model=hunt_crossley"]).wall.model == "hunt_crossley"


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        ({"wall": {"stifness": 1}}, "wall.stifness: unknown key"),
        ({"walls": {}}, "walls: unknown section"),
        ({"wall": {"stiffness": -1}}, "wall.stiffness: must be > 0 (N/m), got -1"),
        ({"wall": {"stiffness": "hard"}}, "wall.stiffness: must be a number (N/m)"),
        ({"wall": {"model": "spring"}}, "wall.model: must be one of 'paper', 'hunt_crossley'"),
        ({"reward": {"w_p": 1.5}}, "reward.w_p: must be >= 0 and <= 1"),
        ({"task": {"substeps": 2.5}}, "task.substeps: must be an integer"),
        ({"task": {"duration": 5.005}}, "task.duration: must be a whole number of control periods"),
        ({"init": {"x_range": [0.5, 0.4]}}, "init.x_range: low must be below high"),
        ({"init": {"x_range": [0.5]}}, "init.x_range: must be a pair"),
        ({"task": {"randomize_target": 1}}, "task.randomize_target: must be true or false"),
        ({"wall": {"x": float("nan")}}, "wall.x: must be finite"),
        ({"wall": 3}, "wall: must be a table"),
    ],
)
def test_bad_values_name_the_field(data, needle):
    with pytest.raises(ConfigError) as err:
        Config.from_dict(data)
    assert needle in str(err.value)


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ("wall.stiffness", "expected section.field=value"),
        ("stiffness=3", "overrides are section.field=value"),
        ("wall.k=3", "wall.k: unknown key"),
        ("task.dt=0", "task.dt: must be >= 0.0001"),
    ],
)
def test_bad_overrides(override, needle):
    with pytest.raises(ConfigError, match=needle):
        Config().with_overrides([override])


def test_missing_and_broken_files(tmp_path):
    with pytest.raises(ConfigError, match="config file not found"):
        Config.from_toml(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[wall\nx=1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        Config.from_toml(bad)


def test_frozen():
    with pytest.raises(AttributeError):
        Config().wall.x = 1.0  # type: ignore[misc]


def test_describe_fields_covers_every_field():
    rows = describe_fields()
    d = Config().to_dict()
    assert {(r["section"], r["name"]) for r in rows} == {(s, k) for s, v in d.items() for k in v}
    assert all(r["doc"] for r in rows)
    units = {(r["section"], r["name"]): r["unit"] for r in rows}
    assert units[("wall", "stiffness")] == "N/m" and units[("task", "dt")] == "s"


_FIELDS = [f"{r['section']}.{r['name']}" for r in describe_fields()]


@settings(max_examples=300)
@given(key=st.sampled_from(_FIELDS), value=st.one_of(
    st.integers(-5, 5), st.integers(), st.integers(-(10**400), 10**400), st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1.0, 1.0), st.booleans(), st.sampled_from(["paper", "hunt_crossley", "up", "down", "auto", "", "x"]),
    st.lists(st.floats(-1.0, 1.0), max_size=3), st.tuples(st.floats(0.0, 0.5), st.floats(0.5, 1.0))))
def test_check_field_is_an_override_of_the_defaults(key, value):
    """What a scenario's values are checked with: the same verdict, value and message as a whole config's."""
    section, _, name = key.partition(".")
    try:
        expected = getattr(getattr(Config().with_overrides({key: value}), section), name)
    except ConfigError as exc:
        with pytest.raises(ConfigError) as got:
            check_field(key, value)
        assert str(got.value) == str(exc)
    else:
        assert check_field(key, value) == expected


def test_overrides_are_one_line_of_bounded_length():
    assert split_override("wall.x = 0.7") == ("wall.x", 0.7)
    assert split_override("arm.posture=" + "j=1," * 500)[1] == "j=1," * 500  # long, under the cap: a bare word
    with pytest.raises(ConfigError, match=f"longer than {MAX_OVERRIDE_CHARS} characters"):
        split_override("arm.posture=" + "x" * MAX_OVERRIDE_CHARS)
    with pytest.raises(ConfigError, match="must be one line"):
        split_override("wall.x=0.7\nwall.stiffness=5")
    with pytest.raises(ConfigError, match=r"override wall.x: line 1: arrays and tables nested deeper than 32"):
        split_override("wall.x=" + "[" * 33 + "]" * 33)
    assert split_override("wall.x=" + "[" * 32 + "]" * 32)[0] == "wall.x"  # at the cap: parsed (and later refused)


def test_the_plant_is_declared_once_and_every_list_of_its_fields_derives_from_it():
    """``param(..., plant=True)`` marks what a scenario may change; the scenario's fields, the wall's compiled
    parameters and the symbolic wall come from those marks, in the config's order."""
    import dataclasses

    import casadi as ca

    from fpctl.config import WallConfig, plant_fields
    from fpctl.contact import WALL_PARAMETERS, ContactLaw
    from fpctl.scenario import PLANT_FIELDS

    assert PLANT_FIELDS == plant_fields() and list(plant_fields()) == ["arm", "wall", "sensor", "actuator"]
    assert plant_fields()["actuator"] == ("delay", "torque_noise")  # speed_limit is a drive the task chooses
    assert WALL_PARAMETERS == tuple(f for f in plant_fields()["wall"] if f != "model")
    assert set(plant_fields()["wall"]) == {f.name for f in dataclasses.fields(WallConfig)}
    law = ContactLaw(WallConfig(stiffness=3000.0, x=0.7))
    p = ca.SX.sym("p", len(WALL_PARAMETERS))
    fx = ca.Function("fx", [p], [law.symbolic(0.71, 0.0, 0.0, p)[0]])
    assert float(fx(law.parameters())) == pytest.approx(law.force(0.71, 0.0, 0.0, 0.0)[0]) == pytest.approx(-30.0)
