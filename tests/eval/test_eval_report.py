"""``prism-report`` on a tiny hand-made sweep directory."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from prism_rl.eval.config import CIConfig, ReportConfig
from prism_rl.eval.episodes import write_json, write_records_csv
from prism_rl.eval.report import load_sweep, table2_rows, write_report
from tests.eval.conftest import make_record


def _job(root, policy, seed, outcomes, setting="train", nav=10.0):
    recs = [make_record(k, o, nav_time=nav + k, path_length=5.0, setting=setting, policy=policy, seed=seed)
            for k, o in enumerate(outcomes)]
    d = root / f"{policy.replace(':', '_')}_{setting}_seed{seed}"
    write_records_csv(d / "records.csv", recs)
    write_json(d / "summary.json", {"policy": policy, "seed": seed, "eval_seed": 7, "setting": setting,
                                    "policy_info": {"frames": 1000}})
    return recs


@pytest.fixture
def sweep(tmp_path):
    root = tmp_path / "sweep"
    s, c, t = "success", "collision_human", "timeout"
    _job(root, "height", 0, [s, s, c, c, t, s, s, c, s, s])  # 0.6 success
    _job(root, "height", 1, [s, c, c, c, t, s, s, c, s, s])  # 0.5
    _job(root, "prism", 0, [s, s, s, c, t, s, s, s, s, s])  # 0.8
    _job(root, "prism", 1, [s, s, c, c, s, s, s, s, s, s])  # 0.8
    _job(root, "prism:z_zeroed", 0, [s, s, c, c, t, s, s, c, s, s])  # 0.6 (one seed)
    _job(root, "height", 0, [s] * 10, setting="more_crowded")
    return root


def test_table2_rows(sweep):
    groups, summaries = load_sweep(sweep)
    assert len(groups) == 6 and len(summaries) == 6
    rows = table2_rows(groups, ReportConfig(ci=CIConfig(bootstrap=300)))
    by = {(r["setting"], r["method"]): r for r in rows}
    # order: settings as in prism_rl.sim.SETTINGS, methods as in METHOD_LABELS, then differences
    assert [(r["setting"], r["method"]) for r in rows] == [
        ("train", "height"), ("train", "prism"), ("train", "prism:z_zeroed"), ("train", "prism - height"),
        ("train", "prism:z_zeroed - prism"), ("more_crowded", "height")]
    h, p = by["train", "height"], by["train", "prism"]
    assert h["success"].estimate == pytest.approx(0.55) and h["seeds"] == 2 and h["episodes"] == 10
    assert p["success"].estimate == pytest.approx(0.8)
    assert h["success"].low <= 0.55 <= h["success"].high
    d = by["train", "prism - height"]
    assert d["kind"] == "difference" and d["success"].estimate == pytest.approx(0.25)
    assert d["collision"].estimate == pytest.approx(0.15 - 0.35)
    # nav time over successes only: per seed mean of (10 + k) over successful k, then mean over seeds
    nav0 = np.mean([10 + k for k in (0, 1, 5, 6, 8, 9)])
    nav1 = np.mean([10 + k for k in (0, 5, 6, 8, 9)])
    assert h["nav_time"].estimate == pytest.approx((nav0 + nav1) / 2)
    z = by["train", "prism:z_zeroed - prism"]
    assert z["seeds"] == 1 and z["success"].estimate == pytest.approx(-0.2)
    full = by["more_crowded", "height"]["success"]
    assert (full.estimate, full.low, full.high) == (1.0, 1.0, 1.0)


def test_written_files(sweep, tmp_path):
    out = write_report(sweep, tmp_path / "rep", config=ReportConfig(ci=CIConfig(bootstrap=200)))
    assert set(out) == {"markdown", "csv", "latex", "per_seed"}  # no training runs: no curves
    per_seed = out["per_seed"].read_text().splitlines()
    assert per_seed[0].startswith("setting,method,seed,episodes,success,collision")
    assert per_seed[1].startswith("train,height,0,10,0.6,")
    assert len(per_seed) == 7
    md = out["markdown"].read_text()
    assert "| train | HEIGHT | 0.55 [" in md and "Δ PRISM − HEIGHT | +0.25 [" in md
    assert "Training budget: height: 1,000 frames" in md
    csv_lines = out["csv"].read_text().splitlines()
    assert csv_lines[0].startswith("setting,kind,method,label,seeds,episodes,ci_method,success,success_low,success_high")
    assert len(csv_lines) == 7
    tex = out["latex"].read_text()
    assert r"\begin{tabular}" in tex and r"$\Delta$ PRISM $-$ HEIGHT" in tex and r"0.55\,{\scriptsize[" in tex
    assert tex.count(r"\\") >= 7


def test_unpaired_episodes_and_duplicates_are_refused(sweep):
    _job(sweep, "prism", 2, ["success"] * 10)
    _job(sweep / "x", "height", 2, ["success"] * 9)  # seed 2: 9 episodes vs 10
    groups, _ = load_sweep(sweep)
    with pytest.raises(ValueError, match=r"train: prism and height \(seed 2\) were not evaluated on the same episodes"):
        table2_rows(groups)
    _job(sweep / "y", "height", 2, ["success"] * 9)
    with pytest.raises(ValueError, match=r"\('train', 'height', 2\) is in both"):
        load_sweep(sweep)


def test_empty_sweep(tmp_path):
    with pytest.raises(FileNotFoundError, match="no records.csv under"):
        load_sweep(tmp_path)


def test_learning_curves_from_the_runs_jsonl_logs(sweep, tmp_path):
    """Curves come from metrics.jsonl / eval.jsonl, so a run with logger=none has them too."""
    pytest.importorskip("matplotlib")
    from prism_rl.eval.report import learning_curves

    runs = []
    for variant, level in (("height", 0.4), ("prism", 0.6)):
        for seed in (0, 1):
            run = tmp_path / "runs" / f"{variant}_train_seed{seed}"
            run.mkdir(parents=True)
            (run / "config.json").write_text(json.dumps({"seed": seed, "logger": "none", "policy": {"variant": variant}}))
            rows = [{"frames": step, "updates": step // 100, "episode/success_rate": level * step / 1000 + 0.1 * seed,
                     "episode/collision_rate": 1 - level} for step in range(0, 1100, 100)]
            (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
            (run / "eval.jsonl").write_text("".join(json.dumps({"frames": f, "success_rate": level}) + "\n"
                                                    for f in (500, 1000)))
            runs.append(run)
    cfg = ReportConfig(curve_tags=["train/episode/success_rate", "train/episode/collision_rate", "eval/success_rate"])
    drawn = learning_curves(runs, tmp_path / "curves.png", cfg)
    assert drawn["train/episode/success_rate"]["prism"]["seeds"] == 2
    assert drawn["train/episode/success_rate"]["prism"]["frames"] == 1000
    assert drawn["train/episode/success_rate"]["prism"]["final_mean"] == pytest.approx(0.65)
    assert drawn["train/episode/collision_rate"]["height"]["final_mean"] == pytest.approx(0.6)
    assert drawn["eval/success_rate"]["height"]["final_mean"] == pytest.approx(0.4)
    assert (tmp_path / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = write_report(sweep, tmp_path / "rep", config=ReportConfig(ci=CIConfig(bootstrap=100)),
                       run_dirs=[tmp_path / "runs"])
    assert out["curves"].is_file()
    with pytest.raises(ValueError, match="curve_tags"):
        ReportConfig(curve_tags=["episode/success_rate"]).validate()


def _corrupt(sweep, edit):
    path = sweep / "prism_train_seed1" / "records.csv"
    lines = path.read_text().splitlines(keepends=True)
    path.write_text(edit(lines))
    return path


@pytest.mark.parametrize("edit, message", [
    (lambda lines: "".join(lines)[:-25], r"line 11: 12 cells, the header has 18 \(a cut or malformed file\)"),
    (lambda lines: "".join(lines[:2] + [lines[2].replace(",1,0,0,0,", ",nan,0,0,0,")] + lines[3:]),
     r"line 3: success='nan' is not an integer"),
    (lambda lines: "".join(lines[:2] + [lines[2].replace(",1,0,0,0,", ",2,0,0,0,")] + lines[3:]),
     r"line 3: success='2' must be 0 or 1"),
    (lambda lines: "".join(lines[:2] + [lines[2].replace("train,prism,", "train,extra,prism,")] + lines[3:]),
     r"line 3: 19 cells, the header has 18"),
    (lambda lines: "".join(lines[:2] + [lines[2].replace(",11.0,", ",abc,", 1)] + lines[3:]),
     r"line 3: nav_time='abc' is not a number"),
])
def test_malformed_records_are_refused_naming_file_and_line(sweep, edit, message, capsys):
    from prism_rl.eval.report import main as report_main

    path = _corrupt(sweep, edit)
    with pytest.raises(ValueError, match=re.escape(str(path)) + ", " + message):
        load_sweep(sweep)
    with pytest.raises(SystemExit) as exit_info:  # the command: a message, no traceback, nothing written
        report_main([str(sweep), "--no-curves"])
    assert exit_info.value.code == 2
    assert f"prism-report: error: {path}, line" in capsys.readouterr().err
    assert not (sweep / "report").exists()


def test_header_only_job_is_left_out_with_a_warning(sweep):
    from prism_rl.eval.report import EmptyJobWarning

    path = _corrupt(sweep, lambda lines: lines[0])
    with pytest.warns(EmptyJobWarning, match=re.escape(f"{path}: no episode records (header only)")):
        groups, _ = load_sweep(sweep)
    assert ("train", "prism", 1) not in groups and ("train", "prism", 0) in groups


def test_malformed_summary_is_refused(sweep):
    path = sweep / "prism_train_seed1" / "summary.json"
    path.write_text('{"policy": "prism", ')
    with pytest.raises(ValueError, match=re.escape(f"{path}: not valid JSON")):
        load_sweep(sweep)


@pytest.mark.parametrize("edit, message", [
    (lambda lines: "".join(lines[:2] + [lines[2].replace(",1,0,0,0,", ",1,1,0,0,")] + lines[3:]),
     r"line 3: success=1, collision_human=1, collision_obstacle=0, timeout=0: exactly one of"),
    (lambda lines: "".join(lines[:2] + [lines[2].replace(",11.0,", ",-11.0,", 1)] + lines[3:]),
     r"line 3: nav_time=-11.0 must be >= 0"),
    (lambda lines: "".join(lines + [lines[5]]), r"line 12: episode=4 is also at line 6 \(a duplicated episode\)"),
], ids=["success and collision", "negative nav_time", "duplicate episode"])
def test_bad_records_are_refused_before_any_report_file(sweep, edit, message, capsys):
    from prism_rl.eval.report import main as report_main

    path = _corrupt(sweep, edit)
    with pytest.raises(SystemExit) as exit_info:
        report_main([str(sweep), "--no-curves"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert re.search(re.escape(f"prism-report: error: {path}, ") + message, err), err
    assert not (sweep / "report").exists()


def test_a_job_without_summary_and_an_out_file_are_refused(sweep, tmp_path, capsys):
    from prism_rl.eval.report import main as report_main

    target = tmp_path / "table.md"
    target.write_text("mine\n")
    with pytest.raises(SystemExit) as exit_info:
        report_main([str(sweep), "--no-curves", "--out", str(target)])
    assert exit_info.value.code == 2
    assert f"prism-report: error: --out {target}: a file, not a folder" in capsys.readouterr().err
    assert target.read_text() == "mine\n"
    (sweep / "prism_train_seed1" / "summary.json").unlink()
    with pytest.raises(SystemExit) as exit_info:
        report_main([str(sweep), "--no-curves"])
    assert exit_info.value.code == 2
    assert (f"prism-report: error: {sweep / 'prism_train_seed1'}: records.csv without summary.json"
            in capsys.readouterr().err)
    assert not (sweep / "report").exists()
