"""The learner protocol (``python -m prism_rl.bench robustness``): its config checks, how it reads a run
(training window, slow seeds), its statistics, and a tiny end-to-end protocol on the real env."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import t as student_t

from prism_rl.eval.protocol import (ProtocolConfig, load_protocol, main, markdown, run_overrides, summarise,
                                    takeoff_frame, window_rates)

TINY = {
    "frames": 128, "window": [64, 128], "slow_threshold": 0.2, "takeoff_success": 0.1, "final_episodes": 3,
    "regime": "paper", "seeds": [0, 1], "arms": ["height", "vis"],
    "common": ["ppo.num_envs=4", "ppo.rollout_steps=16", "ppo.epochs=1", "ppo.minibatches=2", "eval.every=0",
               "progress=false", "logger=none"],
    "configs": {"base": [], "vnorm": ["ppo.reward_scaling=true", "ppo.clip_value=false"]},
}


def test_the_shipped_protocol_loads_and_every_config_composes():
    from prism_rl.train.config import compose_config

    protocol = load_protocol()
    assert protocol.frames == 1_500_000 and protocol.window == [1_250_000, 1_500_000]
    assert {"baseline", "vnorm", "timeaware", "scaled", "combined"} <= set(protocol.configs)
    for name in protocol.configs:
        cfg = compose_config(run_overrides(protocol, name, "oracle_vis", 3))
        assert cfg.total_frames == 1_500_000 and cfg.seed == 3 and cfg.policy.variant == "oracle_vis"
        assert cfg.env["regime"] == "paper" and cfg.resume == "auto"


@pytest.mark.parametrize("field, value, message", [
    ("window", [10, 5], "window=.*first <= last"),
    ("slow_threshold", 1.5, r"slow_threshold=1.5 must lie in \[0, 1\]"),
    ("takeoff_success", 0.0, r"takeoff_success=0.0 must lie in \(0, 1\]"),
    ("arms", ["height", "hieght"], "arms=.*must be policy variants of height, prism, oracle"),
    ("seeds", [0, 0], "seeds=.*distinct"),
    ("frames", 0, "frames=0 must be an integer >= 1"),
])
def test_bad_protocol_names_the_field(field, value, message):
    with pytest.raises(ValueError, match=message):
        ProtocolConfig({**TINY, field: value})
    with pytest.raises(ValueError, match="unknown field.*'episodes'"):
        ProtocolConfig({**TINY, "episodes": 3})


def test_bad_selection_is_refused_before_any_work(tmp_path, capsys):
    path = tmp_path / "p.yaml"
    path.write_text(json.dumps(TINY))
    with pytest.raises(SystemExit, match=r"--configs \['nope'\] unknown; known: base, vnorm"):
        main(["--protocol", str(path), "--configs", "nope", "--runs", str(tmp_path / "runs")])
    with pytest.raises(SystemExit, match=r"--arms \['orcale'\] unknown"):
        main(["--protocol", str(path), "--arms", "orcale", "--runs", str(tmp_path / "runs")])
    assert not (tmp_path / "runs").exists()


def test_window_rates_average_the_rows_inside_the_window():
    rows = [{"frames": f, "episode/success_rate": s, "episode/timeout_rate": 0.1, "episode/collision_human_rate": h}
            for f, s, h in [(50, 0.0, 0.9), (100, 0.2, 0.5), (150, 0.4, 0.3), (200, 0.9, 0.0)]]
    rates = window_rates(rows, [100, 150])
    assert rates == pytest.approx({"success_rate": 0.3, "timeout_rate": 0.1, "collision_human_rate": 0.4})
    assert window_rates(rows, [300, 400]) is None


def test_takeoff_is_the_first_frame_whose_training_success_reaches_the_threshold():
    rows = [{"frames": 10}] + [{"frames": f, "episode/success_rate": s}
                               for f, s in [(50, 0.0), (100, 0.09), (150, 0.1), (200, 0.05), (250, 0.3)]]
    assert takeoff_frame(rows, 0.1) == 150      # reached exactly; a later dip does not move it
    assert takeoff_frame(rows, 0.2) == 250
    assert takeoff_frame(rows, 0.5) is None     # never within the rows


def test_summary_counts_slow_seeds_and_gives_logit_t_and_welch_intervals():
    def run(final, window, takeoff=None):
        return {"takeoff_frames": takeoff, "final_success_rate": final, "final_collision_human_rate": 0.1, "final_collision_obstacle_rate": 0.0,
                "final_timeout_rate": 0.0, "window_success_rate": window, "window_timeout_rate": 0.0,
                "window_collision_human_rate": 0.0, "slow": window <= 0.2}

    runs = {"c": {"height": {0: run(0.8, 0.5, 1_000_000), 1: run(0.6, 0.1), 2: run(0.7, 0.4, 1_250_000)},
                  "oracle": {0: run(0.9, 0.6), 1: run(0.85, 0.5)}}}
    summary = summarise(runs)
    s = summary["c"]
    assert s["height"]["slow_seeds"] == [1] and s["oracle"]["slow_seeds"] == []
    assert s["height"]["takeoff_frames"] == [1_000_000, None, 1_250_000]
    assert "| c | height | 3 (0, 1, 2) | 1 (1) | 1.00, never, 1.25 | 0.700 [" in markdown(summary, ProtocolConfig(TINY), "x")
    from prism_rl.eval.stats import rate_t_interval

    assert s["height"]["final_success_rate"]["mean"] == pytest.approx(0.7)
    ci = s["height"]["final_success_rate"]
    assert (ci["low"], ci["high"]) == pytest.approx(rate_t_interval([0.8, 0.6, 0.7]))
    # rates near 1 keep their interval inside [0, 1] (the plain t interval of these runs past 1)
    near = summarise({"c": {"a": {0: run(1.0, 0.9), 1: run(0.9, 0.9), 2: run(0.86, 0.9)}}})["c"]["a"]
    half = student_t.ppf(0.975, 2) * np.std([1.0, 0.9, 0.86], ddof=1) / np.sqrt(3)
    assert np.mean([1.0, 0.9, 0.86]) + half > 1.0 and near["final_success_rate"]["high"] <= 1.0
    vs = s["oracle"]["vs_height"]
    assert vs["diff"] == pytest.approx(0.175) and vs["low"] < vs["diff"] < vs["high"]
    assert "vs_height" not in s["height"]


def test_tiny_protocol_trains_evaluates_and_reports(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(json.dumps(TINY))
    runs, out = tmp_path / "runs", tmp_path / "out"
    args = ["--protocol", str(path), "--runs", str(runs), "--out", str(out), "--seeds", "0", "1"]
    payload = main(args + ["--configs", "base"])
    for arm in ("height", "vis"):
        for seed in (0, 1):
            ev = json.loads((runs / "base" / f"{arm}_seed{seed}" / "final_eval.json").read_text())
            assert ev["frames"] == 128 and ev["episodes"] == 3
    entry = payload["summary"]["base"]["vis"]
    assert entry["seeds"] == [0, 1] and "vs_height" in entry and len(entry["takeoff_frames"]) == 2
    table = (out / "results.md").read_text()
    assert "| base | height | 2 (0, 1) |" in table and "| base | vis | 2 (0, 1) |" in table
    assert (out / "curves.png").stat().st_size > 0
    header, *rows = (out / "curves.csv").read_text().splitlines()
    assert header == "config,arm,seed,source,frames,success_rate,timeout_rate,collision_human_rate"
    assert all(row.split(",")[:3] in (["base", a, s] for a in ("height", "vis") for s in "01") for row in rows)
    # a second call trains nothing: the finished runs are read as they are
    mtime = (runs / "base" / "height_seed0" / "final_eval.json").stat().st_mtime_ns
    again = main(args + ["--configs", "base", "--report-only"])
    assert (runs / "base" / "height_seed0" / "final_eval.json").stat().st_mtime_ns == mtime
    assert json.dumps(again["summary"]) == json.dumps(payload["summary"])  # NaN-safe comparison
    # the report is the record: with the run directories gone it is rebuilt from results.json and curves.csv
    import shutil

    shutil.rmtree(runs)
    rebuilt = main(args + ["--configs", "base", "--report-only"])
    assert json.dumps(rebuilt["summary"]) == json.dumps(payload["summary"])
    assert (out / "curves.csv").read_text().splitlines()[1:] == rows
    # a record counts only when it was trained as this protocol trains
    from prism_rl.eval.protocol import read_report

    assert read_report(out, ProtocolConfig({**TINY, "configs": {"base": ["ppo.lr=1e-4"]}})) == {}
    assert read_report(out, ProtocolConfig({**TINY, "frames": 256})) == {}


def test_a_report_is_reread_with_this_protocols_window_and_thresholds(tmp_path):
    from prism_rl.eval.protocol import curves_csv, read_report

    curve = [[32, 0.0, 0.5, 0.5], [64, 0.05, 0.5, 0.45], [96, 0.15, 0.4, 0.45], [128, 0.3, 0.3, 0.4]]
    run = {"frames": 128, "final_episodes": 3, "final_success_rate": 1 / 3, "final_collision_human_rate": 1 / 3,
           "final_collision_obstacle_rate": 0.0, "final_timeout_rate": 1 / 3, "curve": curve,
           "eval_curve": [[64, 0.0], [128, 1 / 3]]}
    (tmp_path / "results.json").write_text(json.dumps(
        {"protocol": TINY, "runs": {"base": {"height": {"0": {k: v for k, v in run.items() if "curve" not in k}}}}}))
    (tmp_path / "curves.csv").write_text(curves_csv({"base": {"height": {0: run}}}))
    r = read_report(tmp_path, ProtocolConfig(TINY))["base"]["height"][0]
    assert r["window_success_rate"] == pytest.approx(np.mean([0.05, 0.15, 0.3]), abs=1e-4)  # window [64, 128]
    assert r["slow"] and r["takeoff_frames"] == 96 and r["final_success_rate"] == pytest.approx(1 / 3)
    assert r["eval_curve"] == [[64, 0.0], [128, pytest.approx(1 / 3, abs=1e-4)]]
    other = read_report(tmp_path, ProtocolConfig({**TINY, "window": [96, 128], "takeoff_success": 0.3}))
    other = other["base"]["height"][0]
    assert other["window_success_rate"] == pytest.approx(0.225, abs=1e-4) and not other["slow"]
    assert other["takeoff_frames"] == 128
    (tmp_path / "curves.csv").unlink()  # the table without its curves cannot be re-read
    assert read_report(tmp_path, ProtocolConfig(TINY)) == {}


def test_same_seed_pairs_pool_every_config_and_give_a_sign_test():
    from scipy.stats import binomtest

    from prism_rl.eval.protocol import same_seed_pairs

    def run(final):
        return {"final_success_rate": final}

    runs = {"a": {"height": {0: run(0.5), 1: run(0.4)}, "oracle": {0: run(0.3), 1: run(0.4), 2: run(0.9)}},
            "b": {"height": {0: run(0.6)}, "oracle": {0: run(0.2)}},
            "c": {"oracle": {0: run(0.9)}}}  # no height: no pair
    e = same_seed_pairs(runs)["oracle"]
    assert [p[:2] for p in e["pairs"]] == [["a", 0], ["a", 1], ["b", 0]]
    assert [p[2] for p in e["pairs"]] == pytest.approx([-0.2, 0.0, -0.4])
    assert (e["n"], e["lower"], e["higher"]) == (3, 2, 0)
    assert e["mean_diff"] == pytest.approx(-0.2) and e["low"] < -0.2 < e["high"]
    assert e["sign_p"] == pytest.approx(binomtest(2, 2, 0.5).pvalue)  # the tie left out
    assert "| oracle | 3 | 2 | -0.200 [" in markdown({}, ProtocolConfig(TINY), "x", same_seed_pairs(runs))
    assert same_seed_pairs({"a": {"height": {0: run(0.5)}}}) == {}


def test_a_control_config_is_read_against_its_reference_and_not_pooled():
    from prism_rl.eval.protocol import same_seed_pairs

    def run(final):
        return {"final_success_rate": final, "final_collision_human_rate": 0.1, "final_collision_obstacle_rate": 0.0,
                "final_timeout_rate": 0.0, "window_success_rate": 0.5, "window_timeout_rate": 0.0,
                "window_collision_human_rate": 0.0, "slow": False, "takeoff_frames": 1}

    runs = {"ref": {"height": {0: run(0.6), 1: run(0.5)}, "oracle": {0: run(0.4), 1: run(0.2)}},
            "ctl": {"oracle": {0: run(0.3), 1: run(0.1)}}}
    controls = {"ctl": "ref"}
    s = summarise(runs, controls)
    assert s["ctl"]["oracle"]["vs_height"]["diff"] == pytest.approx(-0.35)     # the reference's height
    assert s["ctl"]["oracle"]["vs_reference"]["diff"] == pytest.approx(-0.1)   # the reference's oracle
    assert "vs_reference" not in s["ref"]["oracle"] and "vs_height" not in summarise(runs)["ctl"]["oracle"]
    pairs = same_seed_pairs(runs, controls)
    assert pairs["oracle"]["n"] == 2 and [p[0] for p in pairs["oracle"]["pairs"]] == ["ref", "ref"]
    assert pairs["oracle (ctl)"]["pairs"] == [["ctl", 0, pytest.approx(-0.3)], ["ctl", 1, pytest.approx(-0.4)]]
    protocol = ProtocolConfig({**TINY, "configs": {"ref": [], "ctl": []}, "controls": controls})
    text = markdown(s, protocol, "x", pairs)
    assert "| ctl | oracle | ref | -0.100 [" in text and "| oracle (ctl) | 2 | 2 | -0.350 [" in text


@pytest.mark.parametrize("controls", [{"nope": "base"}, {"base": "nope"}, {"base": "base"},
                                      {"base": "vnorm", "vnorm": "base"}])
def test_bad_controls_name_the_field(controls):
    with pytest.raises(ValueError, match="controls=.*must map a control config to another, non-control config"):
        ProtocolConfig({**TINY, "controls": controls})
    assert ProtocolConfig(TINY).controls == {}  # optional
