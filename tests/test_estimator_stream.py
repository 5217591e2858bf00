"""The long-run studies through the service: a protocol's streamed metrics see every tick the
loop ran, each record's estimate against the truth of the same record; the per-tick trace
(NEES, health flag) has one entry a tick; the stream is refused off the fast pace."""

from __future__ import annotations

import numpy as np
import pytest

from orca_ctrl import ekf as E
from orca_ctrl.bench.estimator import LongRun, long_run, scene_run
from orca_ctrl.runtime.records import C_STATE0, C_TRUE0, COL


def test_the_long_run_stream_sees_every_tick():
    r = long_run(40.0 / 3600.0, chunk_s=20.0)
    assert len(r["per_hour"]) == 2
    assert r["nan_ticks"] == 0 and r["spd_failures"] == 0
    # 8 000 ticks of 5 ms in batches of 200: 40 checks (the last batch flushed at the end)
    assert r["spd_checks"] == 40
    for c in r["per_hour"]:
        assert 0.0 < c["T1"]["mean"] <= c["T1"]["max"]
    assert 0.0 < r["innovation_mean_max"] < 1.0


def test_the_stream_folds_each_batch_into_its_chunk():
    p = LongRun(40.0 / 3600.0, 20.0, 0.005)
    rows = np.zeros((3, len(COL)))
    rows[:, COL["tick"]] = (3999, 4000, 4001)
    rows[:, C_STATE0] = (1.0, 2.0, 3.0)  # T1 estimate
    rows[:, C_TRUE0] = (0.5, 0.0, 0.0)  # T1 truth

    class Est:
        k = np.zeros(E.N_K)

        @staticmethod
        def compiled_stage():
            W = np.zeros((200, 8))
            return (W,)

    est = Est()
    est.k[E.K_BIAS] = -0.3
    p.stream(rows, est)
    assert p.count.tolist() == [1.0, 2.0]
    assert p.sum[0, 0] == 0.5 and p.sum[1, 0] == 5.0 and p.max[1, 0] == 3.0
    assert p.spd_checks == 1 and p.spd_failures == 1  # a zero covariance is not positive definite
    # the health option's mean, read once a batch, kept in size: the largest of the run
    assert p.innovation_mean_max == 0.3
    est.k[E.K_BIAS] = 0.1
    p.stream(rows[:0], est)
    assert p.innovation_mean_max == 0.3
    est.k[E.K_BIAS] = 0.45
    p.stream(rows[:0], est)
    assert p.innovation_mean_max == 0.45


def test_the_trace_has_one_entry_a_tick():
    from orca_ctrl.scenes.wire_track import validate_params

    params = validate_params({"low": 1.0, "high": 3.0, "period": 4.0, "activation": 1.0, "cycles": 1})
    r = scene_run(params, with_nees=True)
    n = round(4.0 / 0.005)
    assert r["t"].shape == (n,) and r["nees"].shape == (n,) and r["diverged"].shape == (n,)
    assert np.all(np.isfinite(r["nees"])) and np.all(r["nees"] >= 0.0)
    assert np.isfinite(r["nis"]).sum() > n // 2


def test_a_streaming_protocol_needs_the_fast_pace():
    from orca_ctrl.config import config_from_dict
    from orca_ctrl.runtime.service import run_protocol

    cfg = config_from_dict(
        {
            "loop": {"pace": "realtime"},
            "rig": {"kind": "sim"},
            "telemetry": {"enabled": False},
            "logging": {"enabled": False},
        }
    )
    with pytest.raises(ValueError, match="loop.pace must be 'fast'"):
        run_protocol(cfg, LongRun(1.0 / 3600.0, 1.0, 0.005), duration_s=1.0, telemetry=False, install_signals=False)
