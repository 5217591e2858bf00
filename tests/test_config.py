"""Configuration: defaults, the example file, strict keys, messages naming field/value/range, CLI exit 2."""

import json
import tomllib
from pathlib import Path

import pytest
from helpers import cli

from orca_ctrl.config import ConfigError, OrcaConfig, config_from_dict, load_config, to_json, to_toml

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "deploy" / "orca.example.toml"


def test_defaults_are_the_spec_values():
    c = OrcaConfig()
    assert c.loop.rate_hz == 200.0 and c.loop.pace == "realtime"
    assert c.rig.kind == "sim" and c.rig.id == "sim"
    assert c.telemetry.listen == "tcp/127.0.0.1:7447"
    assert c.telemetry.commands_enabled is False
    assert (c.controller.K_P, c.controller.K_I, c.controller.V_sat, c.controller.I_clamp) == (-2000.0, -40.0, 2.0, 0.6)
    assert c.actuator.length_mm == 100.0 and c.actuator.diameter_mm == 0.65 and c.actuator.sigma_MPa == 200.0
    assert c.logging.flush_s <= 1.0


def test_every_field_has_a_description():
    def walk(model, prefix=""):
        for name, f in model.model_fields.items():
            assert f.description or isinstance(getattr(f.annotation, "model_fields", None), dict), f"{prefix}{name}"
            ann = f.annotation
            if isinstance(ann, type) and hasattr(ann, "model_fields"):
                walk(ann, f"{prefix}{name}.")

    walk(OrcaConfig)


def test_example_file_loads_and_matches_defaults_where_given():
    c = load_config(EXAMPLE)
    raw = tomllib.loads(EXAMPLE.read_text())
    assert c.controller.K_P == raw["controller"]["K_P"]
    assert c.safety.max_T2_C == raw["safety"]["max_T2_C"]
    assert c.rig.supply_resource == "ASRL/dev/ttyACM0::INSTR"


def test_dump_round_trips_through_toml_and_json():
    c = load_config(
        EXAMPLE,
        {
            "loop": {"cpu_affinity": [0]},
            "rig": {"daq_channels": [{"name": "force", "physical": "cDAQ1Mod1/ai0", "scale": 33.3}]},
        },
    )
    again = config_from_dict(tomllib.loads(to_toml(c)))
    assert again == c
    assert config_from_dict(json.loads(to_json(c))) == c


@pytest.mark.parametrize("section,key", [("loop", "bogus"), ("", "nonsense"), ("plant.mismatch", "h_fctor")])
def test_unknown_key_rejected(section, key):
    data: dict = {key: 1}
    for part in reversed([p for p in section.split(".") if p]):
        data = {part: data}
    with pytest.raises(ConfigError) as e:
        config_from_dict(data)
    assert key in str(e.value) and "unknown key" in str(e.value)


def test_out_of_range_names_field_value_and_range():
    with pytest.raises(ConfigError) as e:
        config_from_dict({"loop": {"rate_hz": 5000}})
    msg = str(e.value)
    assert "loop.rate_hz" in msg and "5000" in msg and "[1.0, 2000.0]" in msg and "Hz" in msg


def test_choice_error_lists_the_choices():
    with pytest.raises(ConfigError) as e:
        config_from_dict({"rig": {"kind": "robot"}})
    assert "rig.kind" in str(e.value) and "'sim', 'hil', 'hardware'" in str(e.value)


def test_cross_field_limits_checked():
    with pytest.raises(ConfigError) as e:
        config_from_dict({"controller": {"V_sat": 4.0}, "safety": {"max_voltage_V": 3.0}})
    assert "V_sat" in str(e.value) and "max_voltage_V" in str(e.value)


def test_sim_delay_beyond_the_staleness_limit_is_refused_with_the_allowed_range():
    # 11 ticks at 200 Hz = 55 ms > stale_s 50 ms: every reading would be stale
    with pytest.raises(ConfigError) as e:
        config_from_dict({"plant": {"delay_ticks": 11}})
    msg = str(e.value)
    assert "plant.delay_ticks = 11" in msg and "safety.stale_s = 0.05" in msg and "[0, 10]" in msg
    config_from_dict({"plant": {"delay_ticks": 10}})
    config_from_dict({"plant": {"delay_ticks": 11}, "safety": {"stale_s": 0.06}})
    config_from_dict({"plant": {"delay_ticks": 11}, "rig": {"kind": "hardware"}})  # no sim delay there


def test_hil_supply_channel_other_than_1_is_refused_and_the_cli_exits_2(tmp_path):
    # the twin follows output 1 and safe-off switches rig.supply_channel: they must agree
    for kw in ({}, {"hil_external": True, "hil_port": 9000}):
        with pytest.raises(ConfigError) as e:
            config_from_dict({"rig": {"kind": "hil", "supply_channel": 2, **kw}})
        assert "rig.supply_channel = 2" in str(e.value) and "allowed one of: 1" in str(e.value)
        assert config_from_dict({"rig": {"kind": "hil", "supply_channel": 1, **kw}}).rig.supply_channel == 1
    assert config_from_dict({"rig": {"kind": "hardware", "supply_channel": 2}}).rig.supply_channel == 2
    p = tmp_path / "c.toml"
    p.write_text('[rig]\nkind = "hil"\nsupply_channel = 2\n')
    for args in (
        ("run", "--config", str(p), "--duration", "1", "--no-zenoh", "--json"),
        ("safe-off", "--config", str(p), "--json"),
    ):
        r = cli(*args)
        assert r.returncode == 2 and "rig.supply_channel" in r.stderr and r.stdout == "", (args, r.stderr)


def test_actuator_model_rejection_is_reported():
    # The plant's own Actuator must accept the truth (with mismatch applied).
    with pytest.raises(ConfigError) as e:
        config_from_dict({"actuator": {"h": 150.0}, "plant": {"mismatch": {"h_factor": 2.0}}})
    assert "h" in str(e.value) and "300" in str(e.value)


def test_bad_toml_and_missing_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[loop\nrate_hz = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(p)
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "missing.toml")


def test_cli_bad_config_exits_2_naming_the_field(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[safety]\nmax_T1_C = 900\n")
    r = cli("run", "--config", str(p), "--pace", "fast", "--duration", "1", "--no-zenoh", "--json")
    assert r.returncode == 2, r.stderr
    assert "safety.max_T1_C" in r.stderr and "900" in r.stderr and "[0.0, 300.0]" in r.stderr
    assert r.stdout == ""


def test_cli_unknown_key_and_bad_options_exit_2(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[telemetry]\ncommand_enabled = true\n")
    r = cli("run", "--config", str(p), "--no-zenoh")
    assert r.returncode == 2 and "telemetry.command_enabled" in r.stderr
    r = cli("run", "--pace", "slow", "--no-zenoh")
    assert r.returncode == 2 and "--pace" in r.stderr
    r = cli("run", "--inject", "boom@1", "--pace", "fast", "--no-zenoh")
    assert r.returncode == 2 and "boom@1" in r.stderr
    import importlib.util

    if importlib.util.find_spec("drivers.hardware_rig") is None:  # the hardware builder lands separately
        r = cli("run", "--rig", "hardware", "--pace", "fast", "--no-zenoh", "--duration", "1")
        assert r.returncode == 2 and "rig.kind = 'hardware'" in r.stderr


# --- rig.daq_channels: scaling and names validated in the model (exit 2, not a traceback) ---------
@pytest.mark.parametrize(
    "field,value",
    [
        ("scale", 0.0),
        ("scale", -30.0),
        ("scale", float("nan")),
        ("scale", float("inf")),
        ("offset", float("nan")),
        ("offset", float("-inf")),
    ],
)
def test_daq_channel_scale_and_offset_finite(field, value):
    ch = {"name": "force", "physical": "cDAQ1Mod1/ai0", field: value}
    with pytest.raises(ConfigError, match=rf"rig\.daq_channels\.0\.{field} = "):
        load_config(None, {"rig": {"daq_channels": [ch]}})


def test_daq_channel_names_are_those_the_hardware_rig_measures():
    with pytest.raises(ConfigError, match=r"rig\.daq_channels\.0\.name = 'strain'.*'force', 'current', 'voltage'"):
        load_config(None, {"rig": {"daq_channels": [{"name": "strain", "physical": "cDAQ1Mod1/ai3"}]}})
    two = [{"name": "force", "physical": "cDAQ1Mod1/ai0"}, {"name": "force", "physical": "cDAQ1Mod1/ai1"}]
    with pytest.raises(ConfigError, match=r"rig\.daq_channels.*\['force'\] given more than once"):
        load_config(None, {"rig": {"daq_channels": two}})
    ok = load_config(
        None, {"rig": {"daq_channels": [{"name": "force", "physical": "a/ai0", "scale": 33.3, "offset": -0.2}]}}
    )
    assert ok.rig.daq_channels[0].scale == 33.3


@pytest.mark.parametrize(
    "line,field,allowed",
    [
        ("scale = 0.0", "rig.daq_channels.0.scale", "allowed range (0.0, 1000000000.0]"),
        ("scale = nan", "rig.daq_channels.0.scale", "allowed range (0.0, 1000000000.0]"),
        ("scale = inf", "rig.daq_channels.0.scale", "allowed range (0.0, 1000000000.0]"),
        ("offset = nan", "rig.daq_channels.0.offset", "allowed range [-1000000000.0, 1000000000.0]"),
        ('name = "strain"', "rig.daq_channels.0.name", "allowed one of: 'force', 'current', 'voltage'"),
    ],
)
def test_cli_run_bad_daq_channel_exits_2(tmp_path, line, field, allowed):
    p = tmp_path / "bad.toml"
    base = {"name": '"force"', "physical": '"cDAQ1Mod1/ai0"'}
    key = line.split(" = ")[0]
    base[key] = line.split(" = ")[1]
    p.write_text(
        '[rig]\nkind = "hardware"\n\n[[rig.daq_channels]]\n' + "".join(f"{k} = {v}\n" for k, v in base.items())
    )
    r = cli("run", "--config", str(p), "--no-zenoh", "--json")
    assert r.returncode == 2, r.stderr
    assert r.stdout == "" and "Traceback" not in r.stderr
    assert field in r.stderr and allowed in r.stderr


# --- estimator.measurement and the filter's view of the actuator ------------------------------------
def test_estimator_measurement_field_validated_and_passed_to_the_filter():
    from orca_ctrl import ekf as E
    from orca_ctrl.estimator import DEFAULT_R, make_estimator

    assert load_config().estimator.measurement == "strain"
    with pytest.raises(ConfigError, match=r"estimator\.measurement = 'voltage'.*'strain', 'resistance', 'force'"):
        load_config(None, {"estimator": {"measurement": "voltage"}})
    for m in ("strain", "resistance", "force"):
        rig = {"kind": "hardware"} if m == "force" else {}  # the sim rig has no load cell
        est = make_estimator(load_config(None, {"estimator": {"measurement": m}, "rig": rig}))
        assert est.settings.measurement == m
        assert est.c[E.C_KIND] == E.MEAS_NAMES.index(m)
        assert est.c[E.C_R] == DEFAULT_R[m]  # R unset: the kind's own default, not strain's
    cfg = load_config(
        None,
        {
            "estimator": {"measurement": "force", "R": 4e-4},
            "rig": {"kind": "hardware"},
            "safety": {"force_min_N": -2.0, "force_max_N": 5.0},
        },
    )
    with pytest.raises(ConfigError, match=r"estimator\.measurement = 'force' needs a load cell"):
        load_config(None, {"estimator": {"measurement": "force"}})
    est = make_estimator(cfg)
    assert est.c[E.C_R] == 4e-4 and (est.c[E.C_Y_MIN], est.c[E.C_Y_MAX]) == (-2.0, 5.0)
    est = make_estimator(
        load_config(None, {"estimator": {"measurement": "resistance"}, "safety": {"current_min_A": 0.2}})
    )
    assert est.c[E.C_I_MIN] == 0.2


def test_filter_actuator_built_from_the_same_fields_as_the_plant():
    import numpy as np

    from orca_ctrl.estimator import make_estimator
    from sim_plant.actuator import Actuator
    from sim_plant.physics import layout as L
    from sim_plant.rig import actuator_kwargs

    cfg = load_config(
        None,
        {"actuator": {"k_matrix": 0.65, "R_leads": 0.3}, "plant": {"mismatch": {"h_factor": 2.0, "sigma_factor": 0.9}}},
    )
    est = make_estimator(cfg)
    nominal = Actuator(**actuator_kwargs(cfg, for_plant=False)).to_params()
    assert np.array_equal(est.p, nominal)
    assert est.p[L.P_R_LEADS] == 0.3
    plain = make_estimator(load_config()).p
    assert not np.array_equal(est.p, plain)  # k_matrix/R_leads reached the filter
    # the filter takes the nominal view: the plant's mismatch factors stay the plant's
    assert est.actuator == Actuator(**actuator_kwargs(cfg, for_plant=False))
    assert est.actuator.h == 15.0 and est.actuator.sigma == 200.0
    assert est.actuator != Actuator(**actuator_kwargs(cfg, for_plant=True))


def test_eps0_is_the_passthrough_estimators_and_documented_so():
    from orca_ctrl.config import EstimatorConfig
    from orca_ctrl.factory import make_passthrough_estimator
    from orca_ctrl.interfaces import X_EPS

    desc = EstimatorConfig.model_fields["eps0"].description
    assert "passthrough" in desc and "EKF does not take it" in desc
    est = make_passthrough_estimator(load_config(None, {"estimator": {"kind": "passthrough", "eps0": 0.04}}))
    est.reset()
    assert est.x[X_EPS] == 0.04
