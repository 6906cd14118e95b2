"""Typed scenario parameters: conversion, ranges, choices, unknown names, immutability."""
import json
import pickle

import pytest

from smamuscle import catalog
from smamuscle.params import Param, ParameterError, Parameters

SPECS = (Param("n_units", int, 50, "units", minimum=1),
         Param("y_ref", float, 30.0, "reference", unit="N", minimum=0.0, maximum=100.0),
         Param("step_s", float, 0.002, "step", unit="s", above=0.0),
         Param("mode", str, "a", "mode", choices=("a", "b")),
         Param("flag", bool, False, "flag"))


def test_values_are_typed_and_defaults_apply():
    p = Parameters(SPECS, {"y_ref": 12, "mode": "b"})
    assert p.y_ref == 12.0 and isinstance(p.y_ref, float) and p.n_units == 50 and p["mode"] == "b"
    assert p.changed() == {"y_ref": 12.0, "mode": "b"}
    assert p.with_settings(["n_units=7", "flag=true", "step_s=1e-3"]).as_dict() == {
        "n_units": 7, "y_ref": 12.0, "step_s": 0.001, "mode": "b", "flag": True}


@pytest.mark.parametrize("setting,words", [
    ("n_units=0", "n_units=0 is not allowed: it must be an integer >= 1"),
    ("n_units=2.5", "an integer"),
    ("n_units=true", "an integer"),
    ("y_ref=101", "<= 100 (N)"),
    ("y_ref=inf", "a finite number"),
    ("y_ref=ten", "y_ref=ten"),
    ("step_s=0", "> 0"),
    ("mode=c", "one of a, b"),
    ("flag=maybe", "true or false"),
    ("y_rf=3", "unknown parameter 'y_rf'; did you mean y_ref?"),
    ("zzz=3", "valid names: n_units, y_ref, step_s, mode, flag"),
    ("y_ref", "NAME=VALUE"),
])
def test_bad_settings_name_the_parameter_the_value_and_the_range(setting, words):
    with pytest.raises(ParameterError, match=None) as error:
        Parameters(SPECS).with_settings([setting])
    assert words in str(error.value)


def test_a_whole_float_is_an_integer_but_a_bool_is_not():
    p = Parameters(SPECS)
    assert p.with_values(n_units=3.0).n_units == 3
    with pytest.raises(ParameterError):
        p.with_values(n_units=True)


def test_immutable_hashable_and_picklable():
    p = Parameters(SPECS)
    with pytest.raises(AttributeError):
        p.n_units = 3
    assert p == Parameters(SPECS) and hash(p) == hash(Parameters(SPECS)) and p != p.with_values(n_units=2)
    assert pickle.loads(pickle.dumps(p)) == p


def test_a_default_must_be_allowed_and_other_defaults_are_checked():
    with pytest.raises(ParameterError):
        Param("n", int, 0, "n", minimum=1)
    p = Parameters(SPECS).with_defaults(y_ref=5.0)
    assert p.y_ref == 5.0 and p.spec("y_ref").default == 5.0
    with pytest.raises(ParameterError, match="unknown parameter"):
        Parameters(SPECS).with_defaults(nope=1)


def test_describe_is_json_ready():
    info = json.loads(json.dumps(Parameters(SPECS).describe()))
    assert info["y_ref"] == {"default": 30.0, "unit": "N", "help": "reference", "type": "float",
                             "minimum": 0.0, "maximum": 100.0}
    assert info["mode"]["choices"] == ["a", "b"]


@pytest.mark.parametrize("name", catalog.names())
def test_every_scenario_declares_the_common_parameters_with_help(name):
    p = catalog.load(name).parameters
    reference = "y_ref" if "y_ref" in p else "amplitude_deg"        # a sine of angles: its amplitude
    assert {"n_units", reference, "sensor_noise_sd"} <= set(p)
    assert p.spec("sensor_noise_sd").unit == p.spec(reference).unit
    if "kalman" in name or "staircase" in name:
        assert p.spec("process_noise").choices == ("estimated", "bound")
    if name.startswith("sma-"):
        assert {"control_period_s", "physics_step_s", "heater_current_A", "hold_temperature_C",
                "ambient_temperature_C", "latency_periods", "diameter_cv", "length_cv",
                "temperature_sd_K", "n_threads"} <= set(p)
    assert all(spec.help for spec in p.specs)


def test_an_old_name_still_sets_and_reads_its_parameter():
    specs = (Param("latency_periods", int, 0, "lag", minimum=0, aliases=("sensor_latency_periods",)),)
    p = Parameters(specs)
    for changed in (p.with_settings(["sensor_latency_periods=2"]), p.with_values(sensor_latency_periods=2),
                    p.with_defaults(sensor_latency_periods=2), Parameters(specs, {"sensor_latency_periods": 2})):
        assert changed.latency_periods == changed.sensor_latency_periods == changed["sensor_latency_periods"] == 2
        assert changed.as_dict() == {"latency_periods": 2}
    assert p.spec("sensor_latency_periods").name == "latency_periods"
    assert p.describe()["latency_periods"]["aliases"] == ["sensor_latency_periods"]
    for values in ({"sensor_latency_periods": 2, "latency_periods": 1},
                   {"latency_periods": 1, "sensor_latency_periods": 2}):
        with pytest.raises(ParameterError, match="set twice.*sensor_latency_periods is its old name"):
            Parameters(specs, values)


@pytest.mark.physics
def test_physics_scenarios_take_the_common_latency_name_and_the_old_one():
    sma = catalog.load("sma-kalman")
    assert sma.with_settings(["sensor_latency_periods=1"]).parameters == \
        sma.with_settings(["latency_periods=1"]).parameters


def test_with_parameters_names_the_scenario_in_errors():
    with pytest.raises(ParameterError, match="^paper-kalman: unknown parameter 'nunits'"):
        catalog.load("paper-kalman").with_parameters(nunits=3)
