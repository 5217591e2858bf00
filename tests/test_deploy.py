"""The deploy files are real configuration: zenoh accepts the remote config, and its
access control denies by default and lets viewers publish nothing."""
import json
from pathlib import Path

import zenoh

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"
CI_SYSTEM_PACKAGES = ["apt-get update -q", "DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium"]


def test_remote_zenoh_config_parses_and_denies_by_default():
    c = zenoh.Config.from_file(str(DEPLOY / "zenoh-remote.json5"))
    acl = json.loads(c.get_json("access_control"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    viewer_rules = [rid for p in acl["policies"] if "viewers" in p["subjects"] for rid in p["rules"]]
    for rid in viewer_rules:
        r = rules[rid]
        # a viewer may not send samples (spoof telemetry) nor send commands
        assert not ("put" in r["messages"] and "ingress" in r["flows"]), rid
        assert not any(k.startswith("orca/*/cmd") for k in r["key_exprs"]), rid


def test_systemd_unit_runs_the_service_and_stops_with_sigterm():
    unit = (DEPLOY / "orca-ctrl.service").read_text()
    assert "ExecStart=" in unit and "orca-ctrl run" in unit
    assert "KillSignal=SIGTERM" in unit or "KillSignal" not in unit     # default is SIGTERM


def test_ci_runs_exactly_the_readme_test_command():
    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text(encoding="utf-8")
    block = readme.split("Set up and run the tests:", 1)[1]
    cmd = next(line.strip() for line in block.splitlines() if line.strip())
    ci = [ln.strip() for ln in (root / ".ci" / "run").read_text(encoding="utf-8").splitlines()
          if ln.strip() and not ln.startswith("#") and not ln.startswith(("set ", "cd "))]
    # before it only the system package the browser test needs (the README's command is the test run)
    assert ci == [*CI_SYSTEM_PACKAGES, cmd]
