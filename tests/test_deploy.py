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


# --- the access control, live: only the service publishes its keys ------------------------------
def _free_port():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _client(port, user=None, pw=None):
    k = zenoh.Config()
    k.insert_json5("mode", '"client"')
    k.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    k.insert_json5("scouting/multicast/enabled", "false")
    if user:
        k.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": pw}))
    return zenoh.open(k)


def _observe(port, observer, publishers, rig="lab"):
    """Each publisher puts on state and event and declares the liveliness token; what the
    observer receives, and the tokens it sees."""
    import time

    # one subscriber per key: the deploy ACL lets viewers subscribe to those keys, not orca/<rig>/**
    subs = [observer.declare_subscriber(f"orca/{rig}/{k}", zenoh.handlers.FifoChannel(256))
            for k in ("state", "event")]
    time.sleep(0.4)
    tokens = {}
    for name, sess in publishers.items():
        for key in ("state", "event"):
            sess.put(f"orca/{rig}/{key}", name)
    time.sleep(0.3)
    seen_tokens = {}
    for name, sess in publishers.items():
        tokens[name] = sess.liveliness().declare_token(f"orca/{rig}/alive")
        time.sleep(0.3)
        seen_tokens[name] = len([r for r in observer.liveliness().get(f"orca/{rig}/alive", timeout=1) if r.ok])
    got = set()
    for sub in subs:
        while (s := sub.try_recv()) is not None:
            got.add((str(s.key_expr).rsplit("/", 1)[1], s.payload.to_string()))
    for t in tokens.values():
        t.undeclare()
    return got, seen_tokens


def test_deploy_acl_lets_only_the_service_publish_its_keys(tmp_path):
    port = _free_port()
    users = tmp_path / "users.txt"
    users.write_text("orca-ctrl:svc-pw\nviewer:view-pw\noperator:op-pw\n")
    c = zenoh.Config.from_file(str(DEPLOY / "zenoh-remote.json5"))
    c.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    c.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(users)))
    c.insert_json5("transport/auth/usrpwd/password", json.dumps("svc-pw"))   # the CHANGE-me one
    with zenoh.open(c):
        svc = _client(port, "orca-ctrl", "svc-pw")
        viewer = _client(port, "viewer", "view-pw")
        operator = _client(port, "operator", "op-pw")
        observer = _client(port, "viewer", "view-pw")
        try:
            # a viewer or an operator publishing under the service's keys reaches no one;
            # the tokens are declared in order: viewer, operator (none seen), then the service
            got, tokens = _observe(port, observer, {"viewer": viewer, "operator": operator, "service": svc})
            assert got == {("state", "service"), ("event", "service")}
            assert tokens == {"viewer": 0, "operator": 0, "service": 1}
        finally:
            for s in (svc, viewer, operator, observer):
                s.close()


def test_default_session_refuses_other_processes_publishing_under_the_service_keys():
    from orca_ctrl.telemetry import make_zenoh_config

    port = _free_port()
    with zenoh.open(make_zenoh_config(f"tcp/127.0.0.1:{port}", rig_id="lab")) as svc:
        attacker, observer = _client(port), _client(port)
        try:
            got, tokens = _observe(port, observer, {"attacker": attacker, "service": svc})
            assert got == {("state", "service"), ("event", "service")}
            assert tokens == {"attacker": 0, "service": 1}
            # commands still reach the service from a local operator
            sub = svc.declare_subscriber("orca/lab/cmd/stop", zenoh.handlers.FifoChannel(8))
            import time

            time.sleep(0.3)
            attacker.put("orca/lab/cmd/stop", "{}")
            time.sleep(0.3)
            assert sub.try_recv() is not None
        finally:
            attacker.close()
            observer.close()


def test_systemd_unit_has_the_deadman_and_the_watchdog():
    unit = (DEPLOY / "orca-ctrl.service").read_text()
    lines = [ln.strip() for ln in unit.splitlines() if ln.strip() and not ln.startswith("#")]
    assert "Type=notify" in lines and "NotifyAccess=main" in lines
    wd = next(ln for ln in lines if ln.startswith("WatchdogSec="))
    assert 0 < float(wd.split("=", 1)[1].rstrip("s")) <= 5
    post = next(ln for ln in lines if ln.startswith("ExecStopPost="))
    assert "orca-ctrl safe-off" in post and "--config /etc/orca-ctrl/orca.toml" in post
    start = next(ln for ln in lines if ln.startswith("ExecStart="))
    assert start.split("--config")[1].split()[0] == post.split("--config")[1].split()[0]   # the same supply
    assert "Restart=no" in lines


def test_commands_beyond_loopback_need_access_control_in_the_zenoh_file(tmp_path):
    import pytest

    from orca_ctrl.telemetry import check_command_exposure

    check_command_exposure(zenoh.Config.from_file(str(DEPLOY / "zenoh-remote.json5")), "deploy")   # has the ACL
    open_file = tmp_path / "open.json5"
    open_file.write_text('{mode: "peer", listen: {endpoints: ["tcp/0.0.0.0:7447"]}}')
    with pytest.raises(ValueError, match=r"tcp/0.0.0.0:7447 .* without access control"):
        check_command_exposure(zenoh.Config.from_file(str(open_file)), str(open_file))
    local = tmp_path / "local.json5"
    local.write_text('{mode: "peer", listen: {endpoints: ["tcp/127.0.0.1:7447"]}}')
    check_command_exposure(zenoh.Config.from_file(str(local)), str(local))
