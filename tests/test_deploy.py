"""The deploy files are real configuration: zenoh accepts the remote config, and its
access control denies by default and lets viewers publish nothing."""

import json
from pathlib import Path

import zenoh
from helpers import free_port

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
    assert "KillSignal=SIGTERM" in unit or "KillSignal" not in unit  # default is SIGTERM


def test_ci_runs_exactly_the_readme_test_command():
    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text(encoding="utf-8")
    block = readme.split("Set up and run the tests:", 1)[1]
    cmd = next(line.strip() for line in block.splitlines() if line.strip())
    ci = [
        ln.strip()
        for ln in (root / ".ci" / "run").read_text(encoding="utf-8").splitlines()
        if ln.strip() and not ln.startswith("#") and not ln.startswith(("set ", "cd "))
    ]
    # before it only the system package the browser test needs (the README's command is the test run)
    assert ci == [*CI_SYSTEM_PACKAGES, cmd]


# --- the access control, live: only the service publishes its keys ------------------------------
def _client(port, user=None, pw=None):
    k = zenoh.Config()
    k.insert_json5("mode", '"client"')
    k.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    k.insert_json5("scouting/multicast/enabled", "false")
    if user:
        k.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": pw}))
    return zenoh.open(k)


def _until(pred, timeout_s=15.0, what="condition", every=None):
    """pred()'s first truthy value within timeout_s (``every()`` is called between tries)."""
    import time

    t_end = time.monotonic() + timeout_s
    while True:
        v = pred()
        if v:
            return v
        assert time.monotonic() < t_end, f"{what}: not within {timeout_s} s"
        if every is not None:
            every()
        time.sleep(0.05)


def _drain(subs, into):
    for sub in subs:
        while (s := sub.try_recv()) is not None:
            into.add((str(s.key_expr).rsplit("/", 1)[1], s.payload.to_string()))
    return into


def _observe(observer, service, denied, rig="lab", can_command=()):
    """The ``denied`` sessions (name -> session) each put on state and event and declare the
    liveliness token, then the ``service`` does.  Returns what the observer received and the
    tokens it saw after each declaration.

    Nothing is judged absent after a sleep: each denied session follows what it sent with a
    round trip through the node that enforces the access control (a liveliness query, which
    that node answers only after everything the session sent before it), and those in
    ``can_command`` also with a put on a command key they may publish, awaited at the
    service.  Only then does the service publish, and its samples, the last on the observer's
    link, are awaited: a denied sample let through would have arrived before them."""
    subs = [observer.declare_subscriber(f"orca/{rig}/{k}", zenoh.handlers.FifoChannel(256)) for k in ("state", "event")]
    got: set = set()
    # the observer's subscriptions are in place once a probe from the service arrives
    _until(
        lambda: ("state", "probe") in _drain(subs, got),
        what="the observer subscribed",
        every=lambda: service.put(f"orca/{rig}/state", "probe"),
    )
    markers = service.declare_subscriber(f"orca/{rig}/cmd/marker", zenoh.handlers.FifoChannel(256))

    def marked(name):
        while (m := markers.try_recv()) is not None:
            if m.payload.to_string() == name:
                return True
        return False

    def round_trip(sess):
        list(sess.liveliness().get(f"orca/{rig}/alive", timeout=5))

    for name, sess in denied.items():
        for key in ("state", "event"):
            sess.put(f"orca/{rig}/{key}", name)
        round_trip(sess)
        if name in can_command:
            _until(
                lambda name=name: marked(name),
                what=f"{name}'s allowed put",
                every=lambda sess=sess, name=name: sess.put(f"orca/{rig}/cmd/marker", name),
            )
    tokens, seen_tokens = {}, {}

    def alive():
        return len([r for r in observer.liveliness().get(f"orca/{rig}/alive", timeout=2) if r.ok])

    for name, sess in denied.items():
        tokens[name] = sess.liveliness().declare_token(f"orca/{rig}/alive")
        round_trip(sess)
        seen_tokens[name] = alive()
    for key in ("state", "event"):
        service.put(f"orca/{rig}/{key}", "service")
    _until(lambda: {("state", "service"), ("event", "service")} <= _drain(subs, got), what="the service's samples")
    tokens["service"] = service.liveliness().declare_token(f"orca/{rig}/alive")
    seen_tokens["service"] = _until(alive, what="the service's token")
    for t in tokens.values():
        t.undeclare()
    markers.undeclare()
    got.discard(("state", "probe"))
    return got, seen_tokens


def test_deploy_acl_lets_only_the_service_publish_its_keys(tmp_path):
    port = free_port()
    users = tmp_path / "users.txt"
    users.write_text("orca-ctrl:svc-pw\nviewer:view-pw\noperator:op-pw\n")
    c = zenoh.Config.from_file(str(DEPLOY / "zenoh-remote.json5"))
    c.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    c.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(users)))
    c.insert_json5("transport/auth/usrpwd/password", json.dumps("svc-pw"))  # the CHANGE-me one
    with zenoh.open(c):
        svc = _client(port, "orca-ctrl", "svc-pw")
        viewer = _client(port, "viewer", "view-pw")
        operator = _client(port, "operator", "op-pw")
        observer = _client(port, "viewer", "view-pw")
        try:
            # a viewer or an operator publishing under the service's keys reaches no one;
            # the tokens are declared in order: viewer, operator (none seen), then the service
            got, tokens = _observe(observer, svc, {"viewer": viewer, "operator": operator}, can_command=("operator",))
            assert got == {("state", "service"), ("event", "service")}
            assert tokens == {"viewer": 0, "operator": 0, "service": 1}
        finally:
            for s in (svc, viewer, operator, observer):
                s.close()


def test_default_session_refuses_other_processes_publishing_under_the_service_keys():
    from orca_ctrl.runtime.telemetry import make_zenoh_config

    port = free_port()
    with zenoh.open(make_zenoh_config(f"tcp/127.0.0.1:{port}", rig_id="lab")) as svc:
        attacker, observer = _client(port), _client(port)
        try:
            got, tokens = _observe(observer, svc, {"attacker": attacker}, can_command=("attacker",))
            assert got == {("state", "service"), ("event", "service")}
            assert tokens == {"attacker": 0, "service": 1}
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
    assert start.split("--config")[1].split()[0] == post.split("--config")[1].split()[0]  # the same supply
    assert "Restart=no" in lines


def test_commands_beyond_loopback_need_access_control_in_the_zenoh_file(tmp_path):
    import pytest

    from orca_ctrl.runtime.telemetry import check_command_exposure

    check_command_exposure(zenoh.Config.from_file(str(DEPLOY / "zenoh-remote.json5")), "deploy")  # has the ACL
    open_file = tmp_path / "open.json5"
    open_file.write_text('{mode: "peer", listen: {endpoints: ["tcp/0.0.0.0:7447"]}}')
    with pytest.raises(ValueError, match=r"tcp/0.0.0.0:7447 .* without access control"):
        check_command_exposure(zenoh.Config.from_file(str(open_file)), str(open_file))
    local = tmp_path / "local.json5"
    local.write_text('{mode: "peer", listen: {endpoints: ["tcp/127.0.0.1:7447"]}}')
    check_command_exposure(zenoh.Config.from_file(str(local)), str(local))
