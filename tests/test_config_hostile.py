"""Configuration an adversarial user writes: binary files, deep nesting, a directory or a device
as --config, a file or /proc as --log, booleans for numbers.  Each is a ConfigError (exit 2)
naming the field or the file and the allowed range; none crashes or hangs."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from helpers import cli

from orca_ctrl.config import (
    MAX_CONFIG_BYTES,
    ConfigError,
    check_log_dir,
    config_from_dict,
    load_config,
)

ROOT = Path(__file__).resolve().parents[1]


def test_binary_toml_is_refused_naming_the_byte(tmp_path):
    p = tmp_path / "bin.toml"
    p.write_bytes(b"[loop]\nrate_hz = 200\n\xff\xfe\x00\x01")
    with pytest.raises(ConfigError, match=r"not a text \(UTF-8\) file: byte 0xff"):
        load_config(p)


def test_deep_nesting_is_refused_with_the_allowed_depth(tmp_path):
    p = tmp_path / "deep.toml"
    p.write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")  # RecursionError in tomllib
    with pytest.raises(ConfigError, match=r"nested 5000 deep; allowed range \[0, 16\]"):
        load_config(p)
    p.write_text("x = " + "{a = " * 40 + "1" + "}" * 40 + "\n")
    with pytest.raises(ConfigError, match="nested 40 deep"):
        load_config(p)


def test_brackets_in_strings_and_comments_do_not_count(tmp_path):
    p = tmp_path / "ok.toml"
    p.write_text('# [[[[[[[[[[[[[[[[[[[[[[[[\n[rig]\nid = "a"\nsupply_resource = "[[[[[[[[[[[[[[[[[[[[[[["\n')
    assert load_config(p).rig.supply_resource.startswith("[[[")


def test_directory_and_devices_are_refused_unread(tmp_path):
    with pytest.raises(ConfigError, match="is a directory"):
        load_config(tmp_path)
    with pytest.raises(ConfigError, match="not a regular file"):
        load_config("/dev/zero")  # read without a bound: it never ends
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match="not a regular file"):
        load_config(fifo)  # opened non-blocking: no writer, no hang


def test_oversized_file_is_refused(tmp_path):
    p = tmp_path / "big.toml"
    p.write_text("# " + "x" * MAX_CONFIG_BYTES + "\n")
    with pytest.raises(ConfigError, match=rf"allowed size \[0, {MAX_CONFIG_BYTES}\] bytes"):
        load_config(p)


@pytest.mark.parametrize(
    "section,key,value",
    [
        ("loop", "rate_hz", True),  # a bool is not the number 1
        ("safety", "max_T1_C", False),
        ("controller", "V_sat", "2.0"),
        ("plant", "n_sheath", 32.5),
        ("rig", "hil_port", True),
    ],
)
def test_booleans_and_strings_are_not_numbers(section, key, value):
    with pytest.raises(ConfigError) as e:
        config_from_dict({section: {key: value}})
    msg = str(e.value)
    assert f"{section}.{key} = {value!r}" in msg and "allowed range" in msg


def test_an_int_is_still_a_float():
    assert config_from_dict({"loop": {"rate_hz": 100}}).loop.rate_hz == 100.0


def test_log_dir_checked_before_the_run(tmp_path):
    f = tmp_path / "a-file"
    f.write_text("")
    for bad, match in (
        (f, "is a file"),
        (f / "sub", "has a file in its path"),
        ("/proc/self", "under /proc"),
        ("/sys/kernel", "under /sys"),
    ):
        with pytest.raises(ConfigError, match=match) as e:
            check_log_dir(bad)
        assert "logging.dir (--log)" in str(e.value) and "allowed" in str(e.value)
    assert check_log_dir(tmp_path / "new" / "runs") == str(tmp_path / "new" / "runs")
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        try:
            with pytest.raises(ConfigError, match="not writable"):
                check_log_dir(ro / "runs")
        finally:
            ro.chmod(0o700)


def test_commands_on_a_non_loopback_endpoint_need_access_control():
    with pytest.raises(ConfigError, match=r"telemetry.listen = 'tcp/0.0.0.0:7447'.*access control"):
        config_from_dict({"telemetry": {"commands_enabled": True, "listen": "tcp/0.0.0.0:7447"}})
    for ok in ("tcp/127.0.0.1:7447", "tcp/[::1]:7447", "tcp/localhost:7447", "tcp/127.0.0.2:1"):
        config_from_dict({"telemetry": {"commands_enabled": True, "listen": ok}})
    # telemetry only (no commands) on the network: allowed
    config_from_dict({"telemetry": {"listen": "tcp/0.0.0.0:7447"}})


def test_tick_gap_limit_above_the_period():
    with pytest.raises(ConfigError, match=r"safety.max_tick_gap_s = 0.01 s.*allowed range \(0.015, 60\] s"):
        config_from_dict({"loop": {"rate_hz": 100.0}, "safety": {"max_tick_gap_s": 0.01}})
    config_from_dict({"loop": {"rate_hz": 1.0}})  # unset: three periods at 1 Hz


@pytest.mark.parametrize(
    "setup,args,match",
    [
        ("dir", ["--config", "{tmp}"], "is a directory"),
        ("none", ["--config", "/dev/zero"], "not a regular file"),
        ("bin", ["--config", "{tmp}/bin.toml"], "not a text"),
        ("bool", ["--config", "{tmp}/bool.toml"], "loop.rate_hz = True"),
        ("file", ["--log", "{tmp}/f"], "is a file"),
        ("none", ["--log", "/proc/self"], "under /proc"),
    ],
)
def test_cli_exits_2_naming_the_field(tmp_path, setup, args, match):
    (tmp_path / "bin.toml").write_bytes(b"\x00\xff\xfe")
    (tmp_path / "bool.toml").write_text("[loop]\nrate_hz = true\n")
    (tmp_path / "f").write_text("")
    args = [a.format(tmp=tmp_path) for a in args]
    r = cli("run", "--pace", "fast", "--duration", "0.1", "--no-zenoh", "--json", *args)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert match in r.stderr and "Traceback" not in r.stderr and r.stdout == ""
