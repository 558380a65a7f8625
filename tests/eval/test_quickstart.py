"""``prism-rl quickstart``: config twin and validation, stage commands, progress relay, and (slow) the
whole run with the smoke budgets."""

from __future__ import annotations

import io
import sys
from dataclasses import asdict
from pathlib import Path

import pytest

from prism_rl.eval.quickstart import (QuickstartConfig, Stage, demo_stages, load_config, run_quickstart, run_stage,
                                      shipped_stages)


def test_yaml_mirrors_the_dataclass_defaults():
    assert asdict(load_config()) == asdict(QuickstartConfig())


def test_smoke_budget_and_overrides():
    cfg = load_config("smoke", ["demo.policy_frames=512", "shipped.seeds=[1]"])
    assert cfg.demo.policy_frames == 512 and cfg.shipped.seeds == (1,) and cfg.demo.dataset_samples == 300


@pytest.mark.parametrize("budget, overrides, message", [
    ("default", ["shipped.episodes=0"], "shipped.episodes=0 must be an integer >= 1"),
    ("default", ["shipped.variants=[height,random]"],
     "shipped.variants=('height', 'random') must be a non-empty list of height, prism, oracle"),
    ("default", ["shipped.seeds=[0,-1]"], "shipped.seeds=(0, -1) must be a non-empty list of integers >= 0"),
    ("default", ["demo.policy_frames=abc"], "demo.policy_frames='abc' must be an integer"),
    ("default", ["shipped.ci_method=z"], "shipped.ci_method='z' unknown; allowed: hierarchical, t"),
    ("default", ["demo.frames=1"], "demo: unknown field(s) ['frames']"),
    ("default", ["shipped.enabled=false", "demo.enabled=false"],
     "demo.enabled=False and shipped.enabled=False: nothing to run"),
    ("default", ["progress_seconds=0"], "progress_seconds=0.0 must be > 0"),
    ("huge", [], "budget='huge' unknown; allowed: default, smoke"),
    ("default", ["demo.seed"], "override 'demo.seed' must be key=value"),
    ("default", ["regime=crowded"], "regime='crowded' unknown; allowed: default, paper"),
    ("smoke", ["demo.policy_minibatches=8"], "demo.policy_minibatches=8 must divide demo.policy_envs=4"),
])
def test_bad_config_names_the_field(budget, overrides, message):
    with pytest.raises(ValueError) as err:
        load_config(budget, overrides)
    assert message in str(err.value)


def test_missing_shipped_checkpoints_are_refused_before_any_work(tmp_path):
    cfg = load_config("smoke", [f"out={tmp_path / 'qs'}", f"shipped.checkpoints={tmp_path / 'none'}"])
    with pytest.raises(ValueError, match=r"shipped\.checkpoints='.*none': .*none is not a folder \(expected a folder "
                                         r"of <variant>_seed<seed>\.pt and encoder\.pt"):
        run_quickstart(cfg, stream=io.StringIO())
    (tmp_path / "empty").mkdir()
    cfg = load_config("smoke", [f"out={tmp_path / 'qs'}", f"shipped.checkpoints={tmp_path / 'empty'}"])
    with pytest.raises(ValueError, match=r"shipped checkpoints missing: .*height_seed0\.pt"):
        run_quickstart(cfg, stream=io.StringIO())
    assert not (tmp_path / "qs").exists()


def _installed(monkeypatch, tmp_path):
    """As from an installed wheel: no source checkout, an empty current directory."""
    import prism_rl.eval.quickstart as quickstart

    monkeypatch.setattr(quickstart, "checkout_root", lambda: None)
    monkeypatch.chdir(tmp_path)
    return quickstart


def test_installed_without_checkpoints_says_where_to_get_them_and_runs_the_demo(tmp_path, monkeypatch):
    quickstart = _installed(monkeypatch, tmp_path)
    ran = []
    monkeypatch.setattr(quickstart, "_run_stages", lambda stages, *args: ran.extend(s.name for s in stages))
    stream = io.StringIO()
    cfg = load_config("smoke", ["out=qs"])
    assert cfg.shipped.checkpoint_dir() == tmp_path / "docs/results/checkpoints"
    run_quickstart(cfg, stream=stream)
    first = stream.getvalue().splitlines()[0]
    assert first.startswith(f"[quickstart] part 1 skipped: no trained checkpoints at {tmp_path}/docs/results/"
                            "checkpoints (shipped.checkpoints=auto")
    assert "get docs/results/checkpoints/ from the prism-rl repository and pass shipped.checkpoints=<that folder>" in first
    assert first.endswith("; running the wiring demo")
    assert ran == [s.name for s in demo_stages(cfg)] and not (tmp_path / "qs" / "shipped").exists()
    assert "the trained result is docs/results/ of the prism-rl repository" in stream.getvalue()
    with pytest.raises(ValueError, match=r"part 1 skipped: .*; demo\.enabled=false: nothing to run"):
        run_quickstart(load_config("smoke", ["out=qs", "demo.enabled=false"]), stream=io.StringIO())


def test_installed_reads_checkpoints_under_the_current_directory(tmp_path, monkeypatch):
    _installed(monkeypatch, tmp_path)
    (tmp_path / "docs/results/checkpoints").mkdir(parents=True)
    cfg = load_config("smoke", ["out=qs"])
    assert cfg.shipped.not_published() is None  # the folder is there: its files are checked
    with pytest.raises(ValueError, match=r"shipped checkpoints missing: .*docs/results/checkpoints/height_seed0\.pt"):
        run_quickstart(cfg, stream=io.StringIO())


def test_out_is_refused_unless_empty_or_the_quickstarts_own(tmp_path):
    from prism_rl.eval.quickstart import MARKER, _prepare_out

    mine = tmp_path / "mine.txt"
    mine.write_text("a user's file")
    cfg = load_config("default", [f"out={tmp_path}"])
    with pytest.raises(FileExistsError, match="was not made by prism-rl quickstart"):
        _prepare_out(cfg, io.StringIO())
    assert mine.read_text() == "a user's file"
    root = tmp_path / "qs"
    (root / "demo" / "eval").mkdir(parents=True)
    (root / "shipped").mkdir()
    (root / MARKER).write_text("")
    _prepare_out(load_config("default", [f"out={root}", "shipped.enabled=false"]), io.StringIO())
    assert (root / "shipped").is_dir() and not (root / "demo").exists()  # only the part about to rerun


def _table_csv(path, rows):
    header = "setting,kind,method,label,seeds,episodes,ci_method,success,success_low,success_high"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join([header] + [f"{st},x,{m},L,{n},{e},t,{v},{lo},{hi}" for st, m, n, e, v, lo, hi in rows]) + "\n")


def test_success_comparison_reads_both_tables(tmp_path):
    from prism_rl.eval.quickstart import success_comparison

    _table_csv(tmp_path / "qs" / "shipped" / "report" / "table2.csv", [
        ("train", "height", 3, 16, 0.5, 0.4, 0.6), ("train", "prism", 3, 16, 0.75, 0.6, 0.9),
        ("train", "prism - height", 3, 16, 0.25, -0.1, 0.6)])
    _table_csv(tmp_path / "ref.csv", [
        ("train", "height", 3, 500, 0.8, 0.7, 0.9), ("train", "prism - height", 3, 500, -0.01, -0.07, 0.06)])
    cfg = load_config("default", [f"out={tmp_path / 'qs'}", f"shipped.reference={tmp_path / 'ref.csv'}"])
    text = success_comparison(cfg)
    assert ("| train | 0.50 (3 x 16) | 0.80 (3 x 500) | 0.75 (3 x 16) | - | +0.25 [-0.10, +0.60] (3 x 16) | "
            "-0.01 [-0.07, +0.06] (3 x 500) |") in text
    assert success_comparison(load_config("default", [f"out={tmp_path / 'qs'}", "shipped.reference="])) is None


def test_stage_commands(tmp_path):
    cfg = load_config("default", [f"out={tmp_path}"])
    shipped = shipped_stages(cfg)
    assert [s.name for s in shipped] == [
        "shipped height, seed 0, 5 settings + videos", "shipped height, seeds 1, 2, 5 settings",
        "shipped prism, seed 0, 5 settings + videos", "shipped prism, seeds 1, 2, 5 settings", "shipped report (Table 2)"]
    first, prism = shipped[0].argv, shipped[2].argv
    assert "render=true" in first and "seed=0" in first and "episodes=16" in first
    assert "env=train,less_crowded,more_crowded,less_constrained,more_constrained" in first
    template = [a for a in first if a.startswith("checkpoint_template=")][0]
    assert template.endswith("docs/results/checkpoints/${variant}_seed${seed}.pt")
    assert not any(a.startswith("encoder_checkpoint=") for a in first)
    assert any(a.startswith("encoder_checkpoint=") and a.endswith("docs/results/checkpoints/encoder.pt") for a in prism)
    assert "seed=1,2" in shipped[1].argv and "render=true" not in shipped[1].argv
    assert shipped[-1].argv[-4:] == ["--ci-method", "t", "--bootstrap", "2000"]
    demo = demo_stages(cfg)
    assert [s.argv[2] for s in demo] == ["prism_rl.train.encoder", "prism_rl.train.ppo", "prism_rl.eval.cli",
                                        "prism_rl.eval.report"]
    assert f"total_frames={cfg.demo.policy_frames}" in demo[1].argv and "env=train" in demo[2].argv
    assert all(str(s.log).startswith(str(tmp_path / "logs")) for s in shipped + demo)


def test_regime_reaches_every_stage_and_picks_its_published_results(tmp_path):
    from prism_rl.eval.quickstart import main

    default = load_config("default", [f"out={tmp_path}"])
    assert default.shipped.checkpoints == "docs/results/checkpoints"
    assert default.shipped.reference == "docs/results/t_interval/table2.csv"
    assert all("regime=default" in s.argv for s in shipped_stages(default)[:-1] + demo_stages(default)[:3])
    cfg = load_config("default", [f"out={tmp_path}", "regime=paper"])
    assert cfg.shipped.checkpoints == "docs/results_paper/checkpoints"
    assert cfg.shipped.reference == "docs/results_paper/t_interval/table2.csv"
    shipped, demo = shipped_stages(cfg), demo_stages(cfg)
    for stage in shipped[:-1] + demo[:3]:  # evaluation, encoder (dataset), policies, evaluation
        assert "regime=paper" in stage.argv and "regime=default" not in stage.argv, stage.name
    for stage in (shipped[-1], demo[-1]):  # the reports require the jobs' regime
        assert stage.argv[stage.argv.index("--regime") + 1] == "paper"
    template = [a for a in shipped[0].argv if a.startswith("checkpoint_template=")][0]
    assert "docs/results_paper/checkpoints/" in template
    # an explicit folder wins over the regime's
    mine = load_config("default", [f"out={tmp_path}", "regime=paper", f"shipped.checkpoints={tmp_path}"])
    assert mine.shipped.checkpoint_dir() == tmp_path
    # --regime is regime=<name>; the paper regime's checkpoints are not published yet -> refused before any work
    if not (Path(__file__).resolve().parents[2] / "docs/results_paper/checkpoints/height_seed0.pt").is_file():
        with pytest.raises(ValueError, match=r"shipped checkpoints missing: .*results_paper/checkpoints/height_seed0"):
            main(["--regime", "paper", "--out", str(tmp_path / "qs")])
        assert not (tmp_path / "qs").exists()


CHILD = """
import sys, time
from tqdm import tqdm
print("[HYDRA] Launching 1 jobs locally", flush=True)
for _ in tqdm(range(6), desc="frames", file=sys.stderr):
    time.sleep(0.1)
print("[prism-eval] job done", flush=True)
print("noise that is only logged", flush=True)
time.sleep(0.6)
"""


def test_run_stage_relays_bars_milestones_and_heartbeats(tmp_path):
    stream = io.StringIO()
    stage = Stage("child", [sys.executable, "-c", CHILD], tmp_path / "logs" / "child.log")
    run_stage(stage, label="1/1", stream=stream, every=0.15, cwd=tmp_path)
    shown = stream.getvalue()
    assert "[quickstart 1/1] [HYDRA] Launching 1 jobs locally" in shown
    assert "[quickstart 1/1] [prism-eval] job done" in shown
    assert "frames:" in shown and "/6 [" in shown  # at least one tqdm status line
    assert "[quickstart 1/1] running, " in shown  # the heartbeat while the child is silent
    assert "[quickstart 1/1] done in" in shown.splitlines()[-1]
    assert "noise" not in shown
    log = stage.log.read_text()
    assert log.startswith(sys.executable) and "noise that is only logged" in log and "6/6" in log


def test_run_stage_failure_names_the_stage_and_shows_the_log_tail(tmp_path):
    stage = Stage("broken", [sys.executable, "-c", "import sys; print('the cause'); sys.exit(3)"], tmp_path / "b.log")
    with pytest.raises(RuntimeError, match=r"(?s)stage 'broken' failed \(exit 3\).*b\.log.*the cause"):
        run_stage(stage, label="1/1", stream=io.StringIO(), every=1.0, cwd=tmp_path)


def test_stages_side_by_side_all_run_and_the_failure_is_raised(tmp_path):
    from prism_rl.eval.quickstart import _run_stages

    ok = [Stage(f"ok{k}", [sys.executable, "-c", f"open({str(tmp_path / f'done{k}')!r}, 'w').write('x')"],
                tmp_path / f"ok{k}.log") for k in range(3)]
    bad = Stage("bad", [sys.executable, "-c", "import sys; sys.exit(4)"], tmp_path / "bad.log")
    stream = io.StringIO()
    with pytest.raises(RuntimeError, match=r"stage 'bad' failed \(exit 4\)"):
        _run_stages([bad, *ok], ["1/4", "2/4", "3/4", "4/4"], stream, 1.0, 2)
    assert all((tmp_path / f"done{k}").is_file() for k in range(3))  # the others still ran to the end
    assert stream.getvalue().count("done in") == 3


@pytest.mark.slow
def test_quickstart_smoke(tmp_path):
    """Both parts with the smoke budgets (a few minutes here): the shipped table comes first and says
    where its checkpoints come from; the demo is labelled as a wiring demo and not printed as a table."""
    out = io.StringIO()
    where = run_quickstart(load_config("smoke", [f"out={tmp_path / 'qs'}"]), stream=out)
    text = out.getvalue()
    shipped_at = text.index("TABLE 2 FROM THE SHIPPED TRAINED CHECKPOINTS")
    assert "2,000,896 PPO frames each" in text and "training seeds 0, 1" in text
    assert text.index("| more_constrained | HEIGHT") > shipped_at
    assert text.index("WIRING DEMO, 256 PPO frames per policy, NOT A RESULT") > shipped_at
    assert text.count("| Environment | Method") == 1  # only the shipped table is printed
    assert "Success here vs docs/results/t_interval/table2.csv" in text
    root = Path(tmp_path / "qs")
    assert len(list((root / "shipped").glob("*/records.csv"))) == 20  # 2 policies x 2 seeds x 5 settings
    assert len(list((root / "shipped").glob("*/videos/episode_0.gif"))) == 10  # seed 0 only
    assert len(list((root / "demo" / "eval").glob("*/records.csv"))) == 2  # height and prism in train
    assert where["shipped Table 2"].is_file() and where["demo table (wiring demo, not a result)"].is_file()
