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


# --- one schema per component ------------------------------------------------------------------
def test_the_estimator_and_controller_sections_are_their_components_schemas():
    from orca_ctrl.controllers import ControllerSettings
    from orca_ctrl.estimator import EKFSettings

    assert OrcaConfig.model_fields["estimator"].annotation is EKFSettings
    assert OrcaConfig.model_fields["controller"].annotation is ControllerSettings
    # the defaults are the components' own: a default configuration is a default settings object
    assert OrcaConfig().estimator == EKFSettings() and OrcaConfig().controller == ControllerSettings()


def test_todays_keys_load_with_their_meaning():
    """Every [estimator] and [controller] key the schema had keeps its name and meaning."""
    from orca_ctrl import controllers as C
    from orca_ctrl import ekf as E
    from orca_ctrl.estimator import make_estimator
    from orca_ctrl.runtime.service import make_controller

    est_keys = {
        "kind": "ekf",
        "Q_diag": [1e-3, 1e-4, 1e-9, 1e-9, 1e-10, 1e-12, 3e-4, 3e-5],
        "measurement": "strain",
        "R": 4e-9,
        "sigma0_MPa": 180.0,
        "h0": 20.0,
        "T0_C": 30.0,
        "eps0": 0.05,
        "innovation_gate": 16.0,
        "zone_mode": "selector",
    }
    ctl_keys = {
        "kind": "vpi",
        "K_P": -1500.0,
        "K_I": -30.0,
        "V_sat": 1.5,
        "I_max": 6.0,
        "u_min": 0.1,
        "I_clamp": 0.5,
        "drive": "voltage",
    }
    toml = "[estimator]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in est_keys.items())
    toml += "[controller]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in ctl_keys.items())
    cfg = config_from_dict(tomllib.loads(toml))
    est = make_estimator(cfg)
    assert est.settings.Q_diag == tuple(est_keys["Q_diag"])
    assert list(est.W[E.W_Q, : E.N_X]) == est_keys["Q_diag"]
    assert est.c[E.C_R] == 4e-9 and est.c[E.C_GATE] == 16.0
    assert est.x[0] == 30.0 and est.x[6] == 180.0 and est.x[7] == 20.0
    assert est.c[E.C_ZONE_MODE] == E.ZONE_MODE_NAMES.index("selector")
    ctl = make_controller(cfg)
    assert ctl.cp[C.CP_KIND] == C.KIND_NAMES.index("vpi")
    assert (ctl.cp[C.CP_KP], ctl.cp[C.CP_KI], ctl.cp[C.CP_I_CLAMP]) == (-1500.0, -30.0, 0.5)
    assert (ctl.cp[C.CP_U_SAT], ctl.cp[C.CP_U_MIN]) == (1.5, 0.1)
    cur = make_controller(config_from_dict({"controller": {**ctl_keys, "drive": "current"}}))
    assert cur.cp[C.CP_U_SAT] == 6.0


def test_the_filter_settings_can_be_given_in_the_file():
    from orca_ctrl import controllers as C
    from orca_ctrl import ekf as E
    from orca_ctrl.estimator import make_estimator
    from orca_ctrl.runtime.service import make_controller

    cfg = load_config(
        None,
        {
            "estimator": {"jacobian_every": 4, "P0_diag": [2.0, 1.0, 1e-8, 1e-8, 1e-8, 1e-8, 100.0, 50.0]},
            "controller": {"kind": "vpi", "K_TC": 0.4, "gains": {"A": [-5000.0, -200.0]}},
        },
    )
    est = make_estimator(cfg)
    assert est.c[E.C_JAC_EVERY] == 4 and est.P[0, 0] == 2.0 and est.P[6, 6] == 100.0
    ctl = make_controller(cfg)
    assert ctl.cp[C.CP_K_TC] == 0.4 and ctl.cp[C.CP_GAINS + 2 * 2] == -5000.0
    assert config_from_dict(tomllib.loads(to_toml(cfg))) == cfg


@pytest.mark.parametrize(
    "section,key,value,source",
    [
        ("estimator", "model_step_s", 0.002, "plant.dt_s"),
        ("estimator", "drive", "current", "controller.drive"),
        ("estimator", "I_min_A", 0.1, "safety.current_min_A"),
        ("estimator", "y_min", -0.02, "safety.strain_min"),
        ("estimator", "y_max", 0.08, "safety.strain_max"),
        ("controller", "u_sat", 1.0, "V_sat"),
        ("controller", "volts_per_unit", 0.3, "nominal resistance"),
    ],
)
def test_what_the_service_sets_is_not_a_configuration_key(section, key, value, source):
    with pytest.raises(ConfigError) as e:
        config_from_dict({section: {key: value}})
    msg = str(e.value)
    assert f"{section}.{key} = {value!r}" in msg and "set by the service" in msg and source in msg
    assert "allowed: unset" in msg


def test_the_service_passes_what_it_derives():
    from orca_ctrl import ekf as E
    from orca_ctrl.controllers import make_controller
    from orca_ctrl.estimator import make_estimator
    from sim_plant.rig import nominal_resistance

    cfg = load_config(
        None,
        {
            "loop": {"rate_hz": 500.0},
            "plant": {"dt_s": 0.001},
            "safety": {"strain_min": -0.02, "strain_max": 0.08, "current_min_A": 0.3},
            "controller": {"drive": "current", "I_max": 5.0},
        },
    )
    est = make_estimator(cfg)
    assert est.W[E.W_MODEL, 0] == 0.001
    assert (est.c[E.C_Y_MIN], est.c[E.C_Y_MAX]) == (-0.02, 0.08)
    assert est.c[E.C_I_MIN] == 0.3 and est.c[E.C_DRIVE] == E.DRIVE_CURRENT
    assert cfg.estimator.model_step_s is None  # the configuration itself stays as given
    ctl = make_controller(cfg)
    assert ctl.settings.u_sat == 5.0 and ctl.settings.volts_per_unit == nominal_resistance(cfg)
    # the hardware rig has no sim plant: the filter keeps the plant model's own step
    hw = make_estimator(load_config(None, {"rig": {"kind": "hardware"}, "plant": {"dt_s": 0.001}}))
    assert hw.W[E.W_MODEL, 0] == 0.005


def test_the_force_controller_is_not_a_configuration_choice():
    with pytest.raises(ConfigError, match=r"controller\.kind = 'force': allowed one of: 'spi', 'vpi', 'pi'"):
        config_from_dict({"controller": {"kind": "force"}})


def test_one_message_format_for_the_file_and_the_components():
    from orca_ctrl.controllers import make_controller
    from orca_ctrl.estimator import make_estimator

    h0 = "estimator.h0 = -1.0: Input should be greater than 0; allowed range (0.0, 1000.0] (initial estimate of h"
    every = "controller.force_every = 0: Input should be greater than or equal to 1; allowed range [1, 100000]"
    for build, text in (
        (lambda: make_estimator({"h0": -1.0}), h0),
        (lambda: load_config(None, {"estimator": {"h0": -1.0}}), h0),
        (lambda: make_controller({"force_every": 0}), every),
        (lambda: load_config(None, {"controller": {"force_every": 0}}), every),
        (lambda: load_config(None, {"controller": {"u_min": 2.0}}), "controller: u_min (2.0) must be below"),
        (lambda: make_controller({"u_min": 2.0}), "controller: u_min (2.0) must be below"),
    ):
        with pytest.raises(ConfigError) as e:
            build()
        assert text in str(e.value)


def test_the_configuration_imports_no_kernels():
    import subprocess
    import sys

    code = (
        "import sys, orca_ctrl.config; "
        "print(sorted(m for m in ('numpy', 'numba', 'orca_ctrl.ekf', 'orca_ctrl.estimator') if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert r.stdout.strip() == "[]"
