"""Reference-based detectors (gt_twin/twin/reference_monitor.py, docs/monitoring.md)."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest

from gt_twin.gap.data import BagData
from gt_twin.twin import arl as ARL
from gt_twin.twin import detectors as DET
from gt_twin.twin import reference_monitor as RM
from gt_twin.twin.monitoring import OK, WARN

ROOT = Path(__file__).resolve().parents[1]
CHANNELS = ("T3", "P3", "T7", "P7", "n")
LEVELS = np.array([606.0, 1.228e6, 825.0, 1.053e5, 314.16])  # SI, measured values


def _mc_run_lengths(step, n: int, rng: np.random.Generator, max_k: int = 20000) -> float:
    state = None
    alive = np.ones(n, dtype=bool)
    rl = np.zeros(n)
    for k in range(1, max_k):
        state, hit = step(state, rng)
        hit &= alive
        rl[hit] = k
        alive &= ~hit
        if not alive.any():
            break
    return float(rl.mean())


def test_arl_formulas_match_monte_carlo():
    """Thresholds solved for ARL0 = 300 blocks give ~300 in simulation (measured 311, 302,
    300 with 4000 runs; 3000 runs here, sd of the mean ~2 %; tolerance 10 %)."""
    rng = np.random.default_rng(5)
    lam, n = 0.05, 3000
    L = ARL.solve_threshold(300, lambda x: ARL.ewma_arl(x, lam), 1.0, 8.0)
    se = math.sqrt(lam / (2 - lam))

    def ewma(E, r):
        E = (1 - lam) * (np.zeros(n) if E is None else E) + lam * r.standard_normal(n)
        return E, np.abs(E) > L * se

    H = ARL.solve_threshold(300, lambda x: ARL.mewma_arl(x, lam, 5), 1.0, 80.0)

    def mewma(E, r):
        E = (1 - lam) * (np.zeros((n, 5)) if E is None else E) + lam * r.standard_normal((n, 5))
        return E, (E ** 2).sum(axis=1) * (2 - lam) / lam > H

    h = ARL.solve_threshold(300, lambda x: ARL.cusum_arl(x, 0.5), 0.5, 60.0)

    def cusum(S, r):
        cp, cm = (np.zeros(n), np.zeros(n)) if S is None else S
        x = r.standard_normal(n)
        cp, cm = np.maximum(0, cp + x - 0.5), np.maximum(0, cm - x - 0.5)
        return (cp, cm), np.maximum(cp, cm) > h

    for name, step in (("ewma", ewma), ("mewma", mewma), ("cusum", cusum)):
        arl = _mc_run_lengths(step, n, rng)
        assert abs(arl / 300 - 1) < 0.10, (name, arl)


def test_offset_arl_and_sidak():
    f = lambda d: ARL.ewma_arl(5.0, 0.05, 101, d)  # noqa: E731
    assert ARL.offset_arl(f, 0.0) == pytest.approx(f(0.0))
    assert ARL.offset_arl(f, 0.3) < f(0.0)  # day-to-day offsets shorten the ARL
    cfg = DET.MonitorConfig()
    assert DET.thresholds(cfg, 5, 0.3).ewma[0] > DET.thresholds(cfg, 5, 0.0).ewma[0]
    # Sidak: C channels at the per-channel ARL give the unit ARL (geometric run lengths)
    a = ARL.channel_arl(1000.0, 5)
    assert 1 - (1 - 1 / a) ** 5 == pytest.approx(1 / 1000.0, rel=1e-9)


def synth(seed: int, hours: float = 3.0, step: tuple[int, float, float] | None = None
          ) -> tuple[BagData, np.ndarray]:
    """A 1 Hz island-mode series: load and IGV cycling, residuals = smooth function of the
    load + AR(1) noise (phi 0.6 at 1 Hz) + white; ``step`` (channel, from s, size) adds a
    step to one channel's residual."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, hours * 3600.0, 1.0)
    ph = rng.uniform(0, 2 * math.pi)
    ngen = 100e6 + 20e6 * np.sin(2 * math.pi * t / 2400.0 + ph)
    igv = np.radians(72.0 + 8.0 * np.sin(2 * math.pi * t / 2400.0 + ph))
    T0 = 288.0 + 0.2 * np.sin(2 * math.pi * t / 7200.0)
    U = np.column_stack([T0, np.full(t.size, 101325.0), np.full(t.size, 7.5), ngen, igv])
    L = ngen / 120e6
    R = np.empty((t.size, 5))
    for j in range(5):
        a = np.zeros(t.size)
        e = rng.standard_normal(t.size) * 2e-4
        for k in range(1, t.size):
            a[k] = 0.6 * a[k - 1] + e[k]
        R[:, j] = 1e-3 * (j + 1) * (L - 0.8) ** 2 + a + rng.standard_normal(t.size) * 2e-4
    if step is not None:
        j, t0, size = step
        R[t >= t0, j] += size
    Y = np.tile(LEVELS, (t.size, 1))
    return BagData(tu=t, U=U, ty=t, Y=Y, mode="island"), R


@functools.lru_cache(maxsize=1)
def _model() -> RM.ReferenceModel:
    refs = []
    for s in (1, 2):
        bag, R = synth(s)
        refs.append((bag, R, bag.ty >= 60.0))
    return RM.learn_model(refs, CHANNELS, source="synthetic")


def test_whitened_residual_of_a_new_healthy_period_is_near_standard_normal():
    model = _model()
    bag, R = synth(3)
    rows = bag.ty >= 60.0
    X, Y, tb = RM.block_features(bag, bag.ty[rows], R[rows], model.discrepancy)
    out = RM.run_blocks(model, X, Y, tb, DET.MonitorConfig())
    z = out["z"]
    assert np.all(np.abs(z.mean(axis=0)) < 0.35), z.mean(axis=0)
    assert np.all((z.std(axis=0) > 0.6) & (z.std(axis=0) < 1.4)), z.std(axis=0)
    for m in ("ewma", "cusum"):
        assert out[m].max() == OK, m
    assert out["mewma"].max() == OK


def test_a_step_on_one_channel_is_named_with_its_size_and_start():
    """+0.2 % on T7 (about 5 block sd) from 5400 s: the EWMA warns on T7 only, the alarm
    says T7, when, and the size in K (0.002 x 825 K = 1.65 K: the mean excess over the
    alarm within 20 %; at the raise one block's, within 50 %)."""
    model = _model()
    bag, R = synth(4, hours=3.0, step=(2, 5400.0, 2e-3))
    mon = _stream(model, bag, R)
    raised = [h for h in mon.alarms.history if h["event"] == "raised" and h["source"] != "unit"]
    assert raised and raised[0]["source"] == "T7", mon.alarms.history[:3]
    first = raised[0]
    assert 5400.0 <= first["since_s"] <= 5400.0 + 600.0
    assert first["unit"] == "K"
    assert 0.5 * 1.65 <= first["size"] <= 1.5 * 1.65, first
    assert mon.alarms.active["T7"].size == pytest.approx(1.65, rel=0.2)
    assert "T7" in first["text"] and "since" in first["text"]
    assert mon.views["T7"].level >= WARN
    assert all(mon.views[c].level == OK for c in CHANNELS if c != "T7")


def _stream(model, bag, R, cfg=None) -> RM.ReferenceMonitor:
    mon = RM.ReferenceMonitor(CHANNELS, model, cfg)
    mon.set_origin(0)
    for k in range(bag.tu.size):
        ns = int(round(bag.tu[k] * 1e9))
        mon.add_input(ns, bag.U[k, 0], bag.U[k, 3], bag.U[k, 4])
        if bag.ty[k] >= 60.0:
            mon.add_residual(ns, dict(zip(CHANNELS, R[k].tolist(), strict=True)),
                             dict(zip(CHANNELS, bag.Y[k].tolist(), strict=True)))
    return mon


def _stream_and_batch(model, bag, R, atol: float):
    """The streaming monitor and the batch blocks on the same bag: equal z (to ``atol``);
    returns (monitor, batch output, block times)."""
    mon = _stream(model, bag, R)
    rows = bag.ty >= 60.0
    X, Y, tb = RM.block_features(bag, bag.ty[rows], R[rows], model.discrepancy)
    out = RM.run_blocks(model, X, Y, tb, DET.MonitorConfig())
    # the last block waits for inputs 2.5 s beyond it (centred smoothing): one fewer
    assert mon.blocks == tb.size - 1
    np.testing.assert_allclose(mon.z, out["z"][mon.blocks - 1], atol=atol)
    return mon, out, tb


def test_streaming_monitor_equals_the_batch_blocks():
    model = _model()
    bag, R = synth(6, hours=1.0, step=(1, 2400.0, 3e-3))
    mon, out, tb = _stream_and_batch(model, bag, R, atol=1e-9)
    # the default method: the MEWMA raises, on the channels carrying its signal
    first_batch = tb[np.flatnonzero(out["mewma_channels"][:, 1] >= WARN)[0]]
    first_stream = next(h["t_s"] for h in mon.alarms.history if h["source"] == "P3")
    # the batch block time is its mean (1 Hz: the 3rd of 5 rows), the stream its last row
    assert first_stream == pytest.approx(first_batch + 2.0, abs=1e-6)


def test_mewma_decides_and_names_the_channels_carrying_its_signal():
    """Default method ``mewma``: a channel is in alarm only while the unit's MEWMA is, at
    its level, and the stepped channel is the one named; the per-channel EWMA stays
    reported beside it. With ``method="ewma"`` the channel levels are the EWMA's."""
    assert DET.MonitorConfig().method == "mewma"
    model = _model()
    bag, R = synth(11, hours=2.0, step=(3, 3600.0, 2.5e-3))  # +0.25 % on P7 from 3600 s
    rows = bag.ty >= 60.0
    X, Y, tb = RM.block_features(bag, bag.ty[rows], R[rows], model.discrepancy)
    out = RM.run_blocks(model, X, Y, tb, DET.MonitorConfig())
    ch, unit = out["mewma_channels"], out["mewma"]
    assert unit.max() >= WARN and ch[:, 3].max() >= WARN
    assert np.all(ch <= unit[:, None])  # never above the unit's level
    assert np.all((ch == OK) | (ch == unit[:, None]))  # named channels carry its level
    assert ch[tb < 3600.0].max() == OK
    k = np.flatnonzero(unit >= WARN)[0]
    assert ch[k, 3] == unit[k] and tb[k] >= 3600.0  # P7 named at the raise
    mon = _stream(model, bag, R)
    raised = [h for h in mon.alarms.history if h["event"] == "raised"]
    assert {h["source"] for h in raised} >= {"unit", "P7"}, raised
    unit_raise = next(h for h in raised if h["source"] == "unit")
    assert "P7" in unit_raise["channels"] and "P7" in unit_raise["text"]
    p7 = next(h for h in raised if h["source"] == "P7")
    assert p7["method"] == "mewma" and p7["t_s"] >= unit_raise["t_s"]
    ew = _stream(model, bag, R, DET.MonitorConfig(method="ewma"))
    assert any(h["source"] == "P7" and h["method"] == "ewma" for h in ew.alarms.history)
    # a channel whose EWMA is past its WARN threshold but that the MEWMA does not name says
    # so at OK level (shown, not raised)
    assert "T3" not in mon.alarms.active
    assert mon.message("T3") == "residual as the reference's at this operating point"
    mon.det.scores["ewma"][0] = mon.det.thr_ch[0].ewma[0] + 1.0
    assert "not named by the unit's MEWMA (not an alarm)" in mon.message("T3")
    assert mon.views["T3"].level == OK


def test_relearn_is_refused_in_alarm_and_accepted_when_clean():
    model = _model()
    cfg = DET.MonitorConfig(relearn_s=1200.0)
    bag, R = synth(7, hours=1.5, step=(0, 2700.0, 4e-3))
    mon = _stream(model, bag, R, cfg)
    assert mon.alarms.in_alarm()
    ok, why = mon.relearn("test")
    assert not ok and "in alarm" in why and "T3" in why
    clean = RM.ReferenceMonitor(CHANNELS, model, cfg)
    bag2, R2 = synth(8, hours=1.0)
    clean = _stream(model, bag2, R2, cfg)
    assert not clean.alarms.in_alarm()
    ok, why = clean.relearn("test")
    assert ok, why
    assert clean.relearns == 1 and clean.source.startswith("re-learned")


def test_without_reference_the_monitor_learns_on_its_first_window():
    cfg = DET.MonitorConfig(learn_s=1800.0)
    bag, R = synth(9, hours=1.5)
    mon = _stream(None, bag, R, cfg)
    assert not mon.learning and mon.model is not None
    assert mon.learned_at_s == pytest.approx(1860.0, abs=10.0)


def test_alarms_message_is_json_with_active_and_history():
    import json

    model = _model()
    bag, R = synth(10, hours=1.0, step=(2, 1800.0, 4e-3))
    mon = _stream(model, bag, R)
    version, text = RM.alarms_message(mon, "/unit1/twin_node", "unit1")
    body = json.loads(text)
    assert version > 0 and body["hardware_id"] == "unit1"
    assert any(a["source"] == "T7" for a in body["active"])
    assert body["history"][0]["event"] == "raised"
    assert RM.alarms_message(None, "x", "y") is None
    assert RM.relearn_request(None)[0] is False


def test_replay_with_a_learned_reference_keeps_a_healthy_bag_out_of_error():
    """bags/steps (grid) with ``--reference learn``: no ERROR after the 600 s window
    (measured: no WARN either; docs/monitoring.md)."""
    from gt_twin.twin.replay import replay

    res = replay(ROOT / "bags" / "steps", reference="learn", report=False)
    s = res.summary()
    assert s["monitor"]["source"] == "first window"
    assert all(v["ERROR"] == 0.0 for v in s["alarm_s"].values()), s["alarm_s"]


def test_node_relearn_service_and_reference_parameter():
    """twin_node: ``~/relearn`` (std_srvs/Trigger) answers with a reason; a reference that
    is not there, or an unknown ``reference_method``, is one line at start (SystemExit), no
    traceback."""
    import os

    rclpy = pytest.importorskip("rclpy")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger

    from gt_twin.nodes.twin_node import TwinNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=80 + os.getpid() % 20)
    ex = SingleThreadedExecutor(context=ctx)
    nodes = []
    try:
        node = TwinNode(context=ctx, namespace="unit9")
        nodes.append(node)
        client_node = rclpy.create_node("relearn_client", context=ctx)
        nodes.append(client_node)
        ex.add_node(node)
        ex.add_node(client_node)
        cli = client_node.create_client(Trigger, "/unit9/twin_node/relearn")
        assert cli.wait_for_service(timeout_sec=10.0)
        fut = cli.call_async(Trigger.Request())
        ex.spin_until_future_complete(fut, timeout_sec=10.0)
        resp = fut.result()
        assert resp is not None and resp.success is False
        assert "no reference detectors" in resp.message
        bad = TwinNode("twin_bad", context=ctx, defer_start=True,
                       parameter_overrides=[Parameter("reference",
                                                      value="/nonexistent/ref_bag")])
        nodes.append(bad)
        with pytest.raises(SystemExit, match="twin_node: reference: .*no such bag"):
            bad.start()
        assert node.get_parameter("reference_method").value == "mewma"
        odd = TwinNode("twin_odd", context=ctx, defer_start=True,
                       parameter_overrides=[Parameter("reference", value="bags/case_a_ref"),
                                            Parameter("reference_method", value="hotelling")])
        nodes.append(odd)
        with pytest.raises(SystemExit, match="reference_method 'hotelling': use 'mewma'"):
            odd.start()
    finally:
        ex.shutdown()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_mewma_shifted_arl_matches_monte_carlo():
    """Runger & Prabhu's 2-D chain: the MEWMA ARL (p = 5, lambda 0.05) with a mean shift of
    norm 0.5 in simulation (4000 runs; measured 42.03 chain vs 42.35 simulated; tolerance
    8 %); at d -> 0 it approaches the 1-D in-control chain from below (the boundary cells:
    measured 0.94 of it at H = 15, 0.65 at H = 32)."""
    lam, n = 0.05, 4000
    H = 15.0
    chain = ARL.mewma_arl_shift(H, lam, 5, 0.5)
    rng = np.random.default_rng(11)
    mu = np.array([0.3, 0.4, 0.0, 0.0, 0.0])  # norm 0.5, not along one axis

    def step(E, r):
        E = (1 - lam) * (np.zeros((n, 5)) if E is None else E) + lam * (
            r.standard_normal((n, 5)) + mu)
        return E, (E ** 2).sum(axis=1) * (2 - lam) / lam > H

    mc = _mc_run_lengths(step, n, rng)
    assert abs(chain / mc - 1) < 0.08, (chain, mc)
    assert 0.5 < ARL.mewma_arl_shift(H, lam, 5, 1e-9) / ARL.mewma_arl(H, lam, 5) <= 1.0


def test_mewma_threshold_over_offsets_holds_the_false_alarm_rate_in_simulation():
    """Days with offsets delta ~ N(0, diag(sd^2)) (whitened units): the threshold solved for
    an offset-averaged ARL0 of 300 blocks gives ~1/300 alarms per block over many such days
    (Monte-Carlo: 1500 days of 3000 blocks, restart after each alarm; measured 0.97 x the
    target at H = 43.9; tolerance 15 %), and the in-control threshold alone (H = 14.2) gives
    several times more (measured 9.2 x)."""
    lam = 0.05
    sd = np.array([0.3, 0.2, 0.4, 0.1, 0.25])
    nodes = ARL.mewma_offset_nodes(sd, np.eye(5))
    H = ARL.solve_threshold_log(300.0, lambda x: ARL.mewma_offset_arl(x, lam, 5, nodes),
                               ARL.solve_threshold(300.0, lambda x: ARL.mewma_arl(x, lam, 5),
                                                  1.0, 80.0), 200.0)
    H0 = ARL.solve_threshold(300.0, lambda x: ARL.mewma_arl(x, lam, 5), 1.0, 80.0)
    rng = np.random.default_rng(12)
    days, T = 1500, 3000
    delta = rng.standard_normal((days, 5)) * sd[None, :]

    def rate(h: float) -> float:
        E = np.zeros((days, 5))
        alarms = 0
        for _ in range(T):
            E = (1 - lam) * E + lam * (rng.standard_normal((days, 5)) + delta)
            hit = (E ** 2).sum(axis=1) * (2 - lam) / lam > h
            alarms += int(hit.sum())
            E[hit] = 0.0
        return alarms / (days * T)

    r = rate(H)
    assert abs(r * 300.0 - 1) < 0.15, (H, r * 300.0)
    assert rate(H0) * 300.0 > 2.0


def test_coverage_gate_holds_outside_the_reference_and_says_why():
    """The reference (synth: load 100 +/- 20 MW) does not cover 60 MW: blocks there are held
    (no raise although a 0.4 % step on T3 starts there), /diagnostics says
    'held: load ... MW below the reference's 80.0 to 120.0 MW'; back inside the range the
    held step is seen."""
    model = _model()
    bag, R = synth(13, hours=1.0)
    t = bag.tu
    low = (t >= 1200.0) & (t < 2400.0)
    bag.U[low, 3] = 60e6  # load outside the reference's 80-120 MW
    R[t >= 1500.0, 0] += 4e-3
    mon = RM.ReferenceMonitor(CHANNELS, model)
    mon.set_origin(0)
    texts = []
    for k in range(t.size):
        ns = int(round(t[k] * 1e9))
        mon.add_input(ns, bag.U[k, 0], bag.U[k, 3], bag.U[k, 4])
        if t[k] >= 60.0:
            mon.add_residual(ns, dict(zip(CHANNELS, R[k].tolist(), strict=True)),
                             dict(zip(CHANNELS, bag.Y[k].tolist(), strict=True)))
        if 1800.0 <= t[k] < 1801.0:
            texts.append(mon.message("T3"))
    assert mon.held_blocks >= (2400 - 1200) / RM.BLOCK_S - 40  # the inputs' edges settle
    raised = [h for h in mon.alarms.history if h["event"] == "raised"]
    assert raised and min(h["t_s"] for h in raised) >= 2400.0, raised[:2]
    assert any(h["source"] == "T3" for h in raised)
    import re

    m = re.match(r"held: load (\d+\.\d) MW below the reference's (\d+\.\d) to (\d+\.\d) MW",
                 texts[0])
    assert m, texts
    assert float(m.group(1)) == pytest.approx(60.0, abs=0.5)
    assert float(m.group(2)) == pytest.approx(80.0, abs=1.0)
    assert float(m.group(3)) == pytest.approx(120.0, abs=1.0)
    # batch: the same blocks held, and no gate -> the step is seen while at 60 MW
    rows = bag.ty >= 60.0
    X, Y, tb = RM.block_features(bag, bag.ty[rows], R[rows], model.discrepancy)
    T0 = RM.block_t0(bag, bag.ty[rows])
    out = RM.run_blocks(model, X, Y, tb, DET.MonitorConfig(), T0)
    assert out["held"][(tb > 1300) & (tb < 2300)].all()
    assert not out["held"][tb < 1100].any()
    free = RM.run_blocks(model, X, Y, tb, DET.MonitorConfig(gate=False), T0)
    assert not free["held"].any() and free["ewma"][(tb >= 1500) & (tb < 2400), 0].max() >= WARN


def test_offset_sd_bound_covers_the_true_sd_at_its_confidence() -> None:
    """The offset sd's upper bound from k leave-one-out offsets is at least the true sd in
    the stated fraction of draws (Monte-Carlo: 20000 sets of k normal offsets, sd 1)."""
    rng = np.random.default_rng(5)
    for k, conf in ((2, 0.8), (4, 0.8), (4, 0.5)):
        d = rng.standard_normal((20000, k))
        est = np.sqrt(np.mean(d * d, axis=1))
        cover = np.mean(DET.offset_sd_bound(est, k, conf) >= 1.0)
        assert abs(cover - conf) < 0.015, (k, conf, cover)  # MC se 0.003-0.004
    x = np.array([0.2, 0.0])
    assert np.array_equal(DET.offset_sd_bound(x, 0, 0.8), x)
    assert np.array_equal(DET.offset_sd_bound(x, 3, 0.0), x)


def test_load_lag_is_the_first_order_step_response_and_starts_soaked() -> None:
    """DM.load_lag of a load step (1 Hz): 1 - exp(-t / tau) after the step (the closed
    form of a first-order lag), the first value held before it (soaked)."""
    from gt_twin.gap import discrepancy as DM

    t = np.arange(0.0, 4000.0, 1.0)
    L = np.where(t >= 1000.0, 1.0, 0.5)
    y = DM.load_lag(t, L, 300.0)
    assert np.all(y[t < 1000.0] == 0.5)
    after = t >= 1000.0
    want = 0.5 + 0.5 * (1.0 - np.exp(-(t[after] - 999.0) / 300.0))
    np.testing.assert_allclose(y[after], want, atol=1e-12)


SOAK_GAIN = 2e-2  # T7 residual per unit of L - lag(L): 3.3e-3 just after a 20 MW move


def _soak_bag(seed: int, hours: float = 3.0) -> tuple[BagData, np.ndarray]:
    """The synthetic series with load moves of +-20 MW every 20-40 min (held between) and a
    T7 residual of SOAK_GAIN x (L - lag_900 s(L)) (heat soakage of the exhaust casing) on
    top."""
    bag, R = synth(seed, hours)
    rng = np.random.default_rng([seed, 77])
    t = bag.tu
    ngen = np.full(t.size, 100e6)
    k = 0.0
    while k < t[-1]:
        k += rng.uniform(1200.0, 2400.0)
        ngen[t >= k] += rng.choice([-20e6, 20e6])
    ngen = np.clip(ngen, 70e6, 130e6)
    bag.U[:, 3] = ngen
    R[:, 2] += _soak_term(bag)[:, 2]
    return bag, R


def _soak_term(bag: BagData) -> np.ndarray:
    """The soak residual (N, 5) of :func:`_soak_bag`: on T7 only."""
    L = bag.U[:, 3] / 120e6
    a = math.exp(-1.0 / 900.0)
    lag = np.empty(L.size)
    lag[0] = L[0]
    for i in range(1, L.size):
        lag[i] = a * lag[i - 1] + (1.0 - a) * L[i]
    out = np.zeros((L.size, 5))
    out[:, 2] = SOAK_GAIN * (L - lag)
    return out


def test_soak_feature_learns_a_900_s_lag_the_load_changes_cannot() -> None:
    """A T7 residual following L - lag_900(L): with the soak features (300, 900 s) the
    discrepancy's held-out error on T7 falls to that of the same series without the soak
    term (measured 1.003x; tolerance 1.15x) and is 4.5x lower than without the features
    (required > 2.5x), and the streaming monitor (lag state kept from the first input) gives
    the batch z."""
    refs = [(b, R, b.ty >= 60.0) for b, R in (_soak_bag(s) for s in (21, 22, 23))]
    plain = RM.learn_model(refs, CHANNELS, lags=())
    soak = RM.learn_model(refs, CHANNELS, lags=(300.0, 900.0))
    assert soak.discrepancy.names[-2:] == ["soak300s", "soak900s"]
    e0 = plain.discrepancy.models["T7"].cv_rmse
    e1 = soak.discrepancy.models["T7"].cv_rmse
    floor = RM.learn_model([(b, _soak_bag(s)[1] - _soak_term(b), r) for s, (b, _, r)
                            in zip((21, 22, 23), refs, strict=True)], CHANNELS,
                           lags=()).discrepancy.models["T7"].cv_rmse  # without the soak
    assert e1 < 1.15 * floor, (e1, floor)
    assert e0 > 2.5 * e1, (e0, e1)
    bag, R = _soak_bag(24, hours=1.0)
    _stream_and_batch(soak, bag, R, atol=1e-6)


def test_slow_wander_estimates_the_variance_of_a_slow_component() -> None:
    """Held-out z = white N(0, 1) + a component constant over each 10 min window (sd 0.3 on
    channel 1, none on channel 0): the window-mean estimator gives sd 0.3 (within 0.06;
    Monte-Carlo se ~0.02 with 200 windows) and ~0 on the white channel (< 0.07)."""
    rng = np.random.default_rng(31)
    n_win = int(RM.SLOW_WINDOW_S / RM.BLOCK_S)
    K = 200 * n_win
    tb = np.arange(K) * RM.BLOCK_S
    z = rng.standard_normal((K, 2))
    z[:, 1] += np.repeat(0.3 * rng.standard_normal(200), n_win)
    acc, n = RM.slow_wander(z, tb)
    assert n.size == 200
    sd = np.sqrt(np.maximum(acc / n.size, 0.0))
    assert sd[0] < 0.07, sd
    assert abs(sd[1] - 0.3) < 0.06, sd


def test_slow_wander_enters_the_thresholds_as_a_further_offset() -> None:
    """With ``slow_wander`` the channel thresholds are those of the combined offset sd
    sqrt(bound(offset)^2 + slow^2) (the rule of docs/monitoring.md item 4), wider than
    without; off, the slow sd is ignored (MEWMA offsets off: its chain is slow to solve)."""
    off = np.array([0.3, 0.0])
    slow = np.array([0.1, 0.2])
    ch = ["a", "b"]
    kw = {"mewma_offsets": False}
    on = DET.BlockDetectors(ch, np.eye(2), DET.MonitorConfig(slow_wander=True, **kw), off, 4,
                           slow)
    no = DET.BlockDetectors(ch, np.eye(2), DET.MonitorConfig(slow_wander=False, **kw), off, 4,
                           slow)
    bound = off * math.sqrt(4 / 1.6488)  # chi2_0.2(4) = 1.6488 (tables)
    np.testing.assert_allclose(no.offset_sd_used, bound, rtol=1e-3)
    np.testing.assert_allclose(on.offset_sd_used, np.hypot(bound, slow), rtol=1e-3)
    for j in range(2):
        want = DET.thresholds(DET.MonitorConfig(), 2, float(np.hypot(bound[j], slow[j])))
        assert on.thr_ch[j].ewma == want.ewma
        assert on.thr_ch[j].ewma[0] > no.thr_ch[j].ewma[0]


P0_GAIN, HUM_GAIN = 1.5e-6, -0.1  # P7 residual per Pa of P0 and per kg/kg of humidity
AMB_DAYS = ((100.0e3, 0.0127), (101.7e3, 0.0156), (100.0e3, 0.0134), (101.3e3, 0.0213))


def _ambient_bag(seed: int, p0: float, hum: float, hours: float = 3.0
                 ) -> tuple[BagData, np.ndarray]:
    """The synthetic series on a day of ambient pressure ``p0`` (Pa, drifting 50 Pa/h) and
    humidity ratio ``hum`` (kg/kg, +-0.5 g/kg over 2 h, in ``extras``), with a P7 residual
    of P0_GAIN (P0 - 101325) + HUM_GAIN (hum - 0.010) on top (the day offset of session 7's
    unit 4; sizes of the order measured there in block sd)."""
    bag, R = synth(seed, hours)
    t = bag.tu
    P0 = p0 + 50.0 * t / 3600.0
    w = hum + 5e-4 * np.sin(2 * math.pi * t / 7200.0)
    bag.U[:, 1] = P0
    bag.extras = {"humidity": w}
    R[:, 3] += P0_GAIN * (P0 - 101325.0) + HUM_GAIN * (w - 0.010)
    return bag, R


def test_ambient_features_carry_a_day_offset_that_follows_p0_and_humidity() -> None:
    """Four reference days of different P0 and humidity, a test day drier and at higher P0
    than any of them (103 kPa, 8 g/kg: outside their range, as unit 4's dry days): without
    the ambient features the test day's P7 z has a large mean (the day offset), with them
    (linear, not clamped) it is near 0; the day-offset sd is the larger of the two models'
    leave-one-out RMS; the streaming monitor, given P0 and humidity, gives the batch z;
    without a humidity input it holds and says why."""
    refs = [(b, R, b.ty >= 60.0) for b, R in
            (_ambient_bag(31 + i, p, h) for i, (p, h) in enumerate(AMB_DAYS))]
    plain = RM.learn_model(refs, CHANNELS, ambient=())
    amb = RM.learn_model(refs, CHANNELS)
    assert amb.discrepancy.ambient == ("P0", "humidity")
    assert amb.discrepancy.names[-2:] == ["P0", "humidity"]
    bag, R = _ambient_bag(40, 103.0e3, 0.008)
    rows = bag.ty >= 60.0
    zm = {}
    for name, m in (("plain", plain), ("ambient", amb)):
        X, Y, tb = RM.block_features(bag, bag.ty[rows], R[rows], m.discrepancy)
        zm[name] = RM.run_blocks(m, X, Y, tb, DET.MonitorConfig(gate=False))["z"].mean(axis=0)
    # measured mean P7 z: 1.60 without, 0.07 with the ambient features (3 h days)
    assert zm["plain"][3] > 1.0, zm
    assert abs(zm["ambient"][3]) < 0.4, zm
    # the leave-one-day-out P7 offset sd: measured 0.23 with, 0.46 without the features;
    # the thresholds take the larger (ambient_offset "max"), "fit" the features' own
    fit = amb.offset_sd_ambient
    assert fit is not None and fit[3] < 0.7 * plain.offset_sd[3], (fit, plain.offset_sd)
    assert np.all(amb.offset_sd >= fit)
    assert amb.offset_sd[3] == pytest.approx(plain.offset_sd[3], rel=0.2)
    assert plain.offset_sd_ambient is None
    own = RM.learn_model(refs, CHANNELS, ambient_offset="fit")
    np.testing.assert_allclose(own.offset_sd, fit)
    # streaming, P0 and humidity given: the batch z (gate on: the test day is in its load
    # range; ambient T0 is the same)
    mon = RM.ReferenceMonitor(CHANNELS, amb)
    mon.set_origin(0)
    short = bag.ty < 3600.0  # the first hour's residuals (inputs a little beyond)
    X, Y, tb = RM.block_features(bag, bag.ty[rows & short], R[rows & short], amb.discrepancy)
    out = RM.run_blocks(amb, X, Y, tb, DET.MonitorConfig())
    for k in np.flatnonzero(bag.tu <= 3700.0):
        ns = int(round(bag.tu[k] * 1e9))
        mon.add_input(ns, bag.U[k, 0], bag.U[k, 3], bag.U[k, 4], bag.U[k, 1],
                      bag.extras["humidity"][k])
        if 60.0 <= bag.ty[k] < 3600.0:
            mon.add_residual(ns, dict(zip(CHANNELS, R[k].tolist(), strict=True)),
                             dict(zip(CHANNELS, bag.Y[k].tolist(), strict=True)))
    assert mon.blocks == tb.size - 1
    np.testing.assert_allclose(mon.z, out["z"][mon.blocks - 1], atol=1e-6)
    # the same stream without the humidity input: held, one line naming it
    bare = RM.ReferenceMonitor(CHANNELS, amb)
    for k in np.flatnonzero(bag.ty <= 600.0):
        ns = int(round(bag.tu[k] * 1e9))
        bare.add_input(ns, bag.U[k, 0], bag.U[k, 3], bag.U[k, 4], bag.U[k, 1])
        if bag.ty[k] >= 60.0:
            bare.add_residual(ns, dict(zip(CHANNELS, R[k].tolist(), strict=True)),
                              dict(zip(CHANNELS, bag.Y[k].tolist(), strict=True)))
    assert bare.blocks == 0 and bare.held_blocks > 50
    assert bare.held == "held: no humidity input (the reference's discrepancy uses it)"


def test_ambient_features_left_out_when_the_references_do_not_span_them() -> None:
    """A constant P0 and no humidity channel (the synthetic references of the other tests):
    no ambient feature, each named in the notes."""
    d = _model().discrepancy
    assert d.ambient == ()
    assert "P0" not in d.names and "humidity" not in d.names
    assert any(n.startswith("P0 not a feature") for n in d.notes)
    assert any(n.startswith("humidity not a feature") for n in d.notes)
