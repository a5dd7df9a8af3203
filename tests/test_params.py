"""Parameter layer: defaults, validation, TOML loading."""
import math

import pytest

from mkrobot.params import Damping, ParamsError, RobotParams, load_params, params_from_mapping


def test_defaults_are_the_papers_values():
    p = RobotParams()
    assert (p.R, p.d, p.l, p.lc, p.rc) == (0.254, 0.225, 0.12, 0.165, 0.035)
    assert (p.mc, p.mo, p.mk, p.k1, p.k2, p.gravity) == (7.0, 0.5, 2.0, 0.05, 0.05, 9.81)


def test_frozen():
    with pytest.raises(AttributeError):
        RobotParams().R = 1.0


def test_partial_file_overrides_defaults(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("R = 0.3\nmc = 9\n")
    p = load_params(f)
    assert p.R == 0.3 and p.mc == 9.0 and p.d == RobotParams().d


@pytest.mark.parametrize("key,value,rule", [
    ("R", 0.0, "positive"), ("d", -1.0, "positive"), ("mc", -7, "positive"),
    ("lc", 0, "positive"), ("k1", -0.01, "non-negative"), ("gravity", -9.81, "non-negative"),
    ("l", math.inf, "finite"), ("mo", math.nan, "finite"), ("mk", True, "number"),
    ("rc", "0.1", "number"),
])
def test_each_rule_names_key_and_rule(key, value, rule):
    with pytest.raises(ParamsError, match=rf"^{key}: .*{rule}"):
        params_from_mapping({key: value})


def test_unknown_key(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("R = 0.3\nradius = 1\n")
    with pytest.raises(ParamsError, match="radius: unknown key"):
        load_params(f)


@pytest.mark.parametrize("text", ["R = = 1", "R = 0.3\nR = 0.4\n", "[table\n"])
def test_malformed_toml(tmp_path, text):
    f = tmp_path / "p.toml"
    f.write_text(text)
    with pytest.raises(ParamsError, match="malformed TOML"):
        load_params(f)


def test_nan_in_toml(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("l = nan\n")
    with pytest.raises(ParamsError, match="l: must be finite"):
        load_params(f)


def test_missing_file(tmp_path):
    with pytest.raises(ParamsError, match="cannot read"):
        load_params(tmp_path / "absent.toml")


@pytest.mark.parametrize("eps", [(-0.01, 0.01), (0.0, 0.01), (math.nan, 0.01), (0.01, math.inf)])
def test_invalid_damping(eps):
    with pytest.raises(ParamsError):
        Damping(*eps)


def test_damping_original_and_robust():
    assert Damping(0, 0).as_tuple() == (0, 0)
    assert Damping().as_tuple() == (0.01, 0.01)
