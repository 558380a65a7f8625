"""Bad input, table-driven: every bad value fails at once with a message naming the field and what is
allowed, and a refused command leaves no file behind (:mod:`prism_rl.validation`, :mod:`prism_rl.launch`)."""

from __future__ import annotations

import math

import pytest

from prism_rl.validation import ConfigError

NAN, INF = math.nan, math.inf

#: ``CrowdNavEnv(**kwargs)`` / ``make_config(**kwargs)``: (kwargs, the message must contain)
ENV_CASES = [
    ({"dt": INF}, "dt=inf must be finite"),
    ({"dt": NAN}, "dt=nan must be finite"),
    ({"dt": 0.0}, "dt=0.0 must be > 0"),
    ({"dt": "abc"}, "dt='abc' must be a finite number"),
    ({"dt": True}, "dt=True must be a finite number"),
    ({"time_limit": 0.05}, "time_limit=0.05 must be >= dt=0.1"),
    ({"reward_collision": NAN}, "reward_collision=nan must be finite"),
    ({"reward_goal": -INF}, "reward_goal=-inf must be finite"),
    ({"time_horizon": (10, 2)}, "time_horizon=(10.0, 2.0) must be a pair (aggressive, cautious) with aggressive > 0"),
    ({"time_horizon": (0, 2)}, "time_horizon=(0.0, 2.0) must be a pair (aggressive, cautious) with aggressive > 0"),
    ({"safety_buffer": (-1, -1)}, "safety_buffer=(-1.0, -1.0) must be a pair (aggressive, cautious) with aggressive >= 0"),
    ({"neighbor_dist": (NAN, NAN)}, "neighbor_dist=(nan, nan) must be a list of 2 finite numbers"),
    ({"neighbor_dist": (5,)}, "neighbor_dist=(5,) must be a list of 2 finite numbers"),
    ({"stiffness_range": (0.2, 1.5)}, "stiffness_range=(0.2, 1.5) must be a pair (min, max) with min >= 0 and max <= 1"),
    ({"box_side_min": 3.0, "box_side_max": 1.0}, "box_side_min=3.0 must be <= box_side_max=1.0"),
    ({"box_side_min": 0.0}, "box_side_min=0.0 must be > 0"),
    ({"box_shrink": 1.5}, "box_shrink=1.5 must be in (0, 1]"),
    ({"goal_tolerance": 100.0}, "goal_tolerance=100.0 must be < the smallest goal_distance=5.0"),
    ({"goal_distance": (20, 30)}, "goal_distance=(20.0, 30.0) min must be <= 11.087 m"),
    ({"goal_distance": (6, 5)}, "goal_distance=(6.0, 5.0) must be a pair (min, max) with min > 0 and min <= max"),
    ({"num_humans": [5]}, "num_humans=[5] must be a list of 2 integers"),
    ({"num_humans": 5}, "num_humans=5 must be a list of 2 integers"),
    ({"num_humans": (2.5, 4)}, "num_humans=(2.5, 4) must be a list of 2 integers"),
    ({"num_humans": (-1, 3)}, "num_humans=(-1, 3) must be a pair (min, max) with min >= 0"),
    ({"num_humans": (5, 20)}, "num_humans=(5, 20) max must be <= max_humans=14"),
    ({"num_boxes": (5, 2)}, "num_boxes=(5, 2) must be a pair (min, max) with min >= 0 and min <= max"),
    ({"lidar_rays": 90.5}, "lidar_rays=90.5 must be an integer"),
    ({"lidar_rays": "90"}, "lidar_rays='90' must be an integer"),
    ({"lidar_rays": 0}, "lidar_rays=0 must be an integer > 0"),
    ({"lidar_range": -1.0}, "lidar_range=-1.0 must be > 0"),
    ({"robot_visible_fraction": 1.2}, "robot_visible_fraction=1.2 must be in [0, 1]"),
    ({"robot_radius": 5.0}, "robot_box_clearance=0.4 + robot_radius=5.0 must be < arena_size / 2 = 4.5"),
    ({"circle_radius": 6.0}, "circle_radius=6.0 must be < arena_size / 2 = 4.5"),
    ({"human_max_neighbors": -1}, "human_max_neighbors=-1 must be an integer >= 0"),
    ({"action_space": "joystick"}, "action_space='joystick' unknown; allowed: discrete, continuous"),
    ({"action_dv": (0.1, 0.2)}, "action_dv=(0.1, 0.2) must be a list of 3 finite numbers"),
    ({"setting": "crowded"}, "setting='crowded' is unknown; valid settings: train, less_crowded"),
    ({"tile_spacing": 5.0}, "tile_spacing=5.0 must be >= arena_size + 2 * wall_thickness + 1"),
    ({"spin_penalty": -0.1}, "spin_penalty=-0.1 must be >= 0"),
    ({"num_envs": 0}, "num_envs=0 must be an integer >= 1"),
    ({"num_envs": 2.0}, "num_envs=2.0 must be an integer >= 1"),
    ({"seed": "abc"}, "seed='abc' must be null or an integer >= 0"),
    ({"device": "gpu"}, "device='gpu' unknown; allowed: cpu, cuda, cuda:<index>"),
]


@pytest.mark.parametrize("kwargs, message", ENV_CASES, ids=[str(k) for k, _ in ENV_CASES])
def test_crowd_nav_env_and_sim_config_refuse_bad_values(kwargs, message):
    from prism_rl.envs import CrowdNavEnv
    from prism_rl.sim import SimConfig, make_config

    with pytest.raises(ConfigError) as err:
        CrowdNavEnv(**{"num_envs": 1, **kwargs})
    assert message in str(err.value)
    sim_kwargs = {k: v for k, v in kwargs.items() if k not in ("num_envs", "seed", "device")}
    if sim_kwargs:  # the dataclass itself refuses the same value with the same message
        with pytest.raises(ConfigError) as err:
            SimConfig(**sim_kwargs) if "setting" not in sim_kwargs else make_config(**sim_kwargs)
        assert message in str(err.value)


def test_every_problem_is_reported_at_once():
    from prism_rl.sim import make_config

    with pytest.raises(ConfigError) as err:
        make_config(dt="abc", v_max=None, lidar_rays=1.5)
    assert str(err.value).splitlines() == ["3 bad config values:", "  dt='abc' must be a finite number",
                                           "  v_max=None must be a finite number", "  lidar_rays=1.5 must be an integer"]


def test_unknown_env_option_names_close_matches():
    from prism_rl.envs import CrowdNavEnv

    with pytest.raises(TypeError, match=r"unknown env option\(s\) \['lidar_ray'\] \(did you mean lidar_rays"):
        CrowdNavEnv(lidar_ray=90)


def test_sim_config_accepts_what_yaml_gives():
    from prism_rl.sim import config_from_mapping

    cfg = config_from_mapping({"setting": "more_crowded", "num_humans": [10, 14], "time_horizon": [1, 5],
                               "lidar_rays": 90.0, "name": "ignored"})
    assert cfg.num_humans == (10, 14) and cfg.time_horizon == (1.0, 5.0) and cfg.lidar_rays == 90
    assert isinstance(cfg.lidar_rays, int) and isinstance(cfg.time_horizon[0], float)
    with pytest.raises(ConfigError, match=r"^env\.dt=inf must be finite$"):
        config_from_mapping({"setting": "train", "dt": INF})


# ----------------------------------------------------------------------------- commands
#: ``prism-eval`` overrides refused before Hydra writes anything: (overrides, the message must contain)
EVAL_CASES = [
    (["variant=goal", "eval_seed=abc"], "eval_seed='abc' must be an integer"),
    (["variant=goal", "seed=-1"], "seed=-1 must be an integer >= 0"),
    (["variant=goal", "episodes=0"], "episodes=0 must be an integer >= 1"),
    (["variant=goal", "episodes=1.5"], "episodes=1.5 must be an integer"),
    (["variant=goal", "deterministic=yes"], "deterministic='yes' must be true or false"),
    (["variant=goal", "render=maybe"], "render='maybe' must be true or false"),
    (["variant=goal", "num_threads=0"], "num_threads=0 must be null or an integer >= 1"),
    (["variant=goal", "device=gpu"], "device='gpu' unknown; allowed: cpu, cuda, cuda:<index>"),
    (["variant=bogus"], "variant='bogus' unknown; allowed: height, prism, oracle, oracle_vis, vis, random, goal"),
    (["variant=goal", "ablation=z_zeroed"], "ablation='z_zeroed' needs variant=prism"),
    (["variant=height"], "checkpoint="),
    (["variant=goal", "+env.dt=inf"], "env.dt=inf must be finite"),
    (["variant=goal", "env.num_humans=[5]"], "env.num_humans=[5] must be a list of 2 integers"),
    (["variant=goal", "+env.time_horizon=[10,2]"], "env.time_horizon=(10.0, 2.0) must be a pair (aggressive, cautious)"),
    (["variant=goal", "+env.lidar_beams=3"], "env: unknown env option(s) ['lidar_beams']"),
    (["variant=goal", "render_options.every=0"], "render.every=0 must be an integer >= 1"),
    (["variant=goal", "goal_policy.heading_gain=nan"], "goal_policy.heading_gain=nan must be finite"),
    (["variant=goal", "sweep_name=.."], "sweep_name='..' must be a plain name"),
    (["variant=goal", "sweep_name=a/b"], "sweep_name='a/b' must be a plain name"),
    (["variant=goal", "sweep_name="], "sweep_name='' must be a non-empty name"),
    (["variant=goal", "env=nonexistent"], "nonexistent"),
    (["-m", "variant=goal,random", "episodes=2,0"], "episodes=0 must be an integer >= 1 (job variant=goal episodes=0"),
]


def _refused(main, argv, tmp_path, capsys) -> str:
    """Run a command in-process; it must exit with status 2 in the pre-flight and write nothing."""
    from prism_rl import launch

    def never(*args, **kwargs):
        pytest.fail(f"{argv}: the pre-flight let it through; Hydra started the job")

    before = sorted(tmp_path.rglob("*"))
    with pytest.MonkeyPatch.context() as mp, pytest.raises(SystemExit) as exit_info:
        mp.setattr(launch, "run_job_task", never)
        main(argv)
    assert exit_info.value.code == 2
    assert sorted(tmp_path.rglob("*")) == before, "a refused command wrote files"
    return capsys.readouterr().err


@pytest.mark.parametrize("overrides, message", EVAL_CASES, ids=[" ".join(o) for o, _ in EVAL_CASES])
def test_prism_eval_refuses_before_writing(overrides, message, tmp_path, capsys):
    from prism_rl.eval.cli import eval_main

    err = _refused(eval_main, [*overrides, f"outputs={tmp_path / 'out'}"], tmp_path, capsys)
    assert f"prism-eval: error: " in err and message in err


@pytest.mark.parametrize("multirun", [False, True])
def test_a_job_that_fails_inside_hydra_leaves_nothing_behind(multirun, tmp_path, capsys, monkeypatch):
    """A job that fails after Hydra made the job directory (here: the machine cannot run it): what
    Hydra wrote is removed again, with the folders it created, and the error is one line, exit 2."""
    import torch

    from prism_rl.eval.cli import eval_main

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    argv = [*(["-m"] if multirun else []), "variant=goal", "device=cuda", "episodes=2", f"outputs={tmp_path / 'out'}"]
    with pytest.raises(SystemExit) as exit_info:
        eval_main(argv)
    assert exit_info.value.code == 2
    assert sorted(tmp_path.rglob("*")) == []
    err = capsys.readouterr().err
    assert "prism-eval: error: device='cuda' but this machine has no CUDA device" in err
    assert "Traceback" not in err


def test_a_corrupt_checkpoint_is_refused_in_the_preflight(tmp_path, capsys):
    from prism_rl.eval.cli import eval_main

    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    err = _refused(eval_main, ["variant=height", f"checkpoint={bad}", "episodes=2", f"outputs={tmp_path / 'out'}"],
                   tmp_path, capsys)
    assert f"prism-eval: error: refusing to load {bad}: not a plain-tensor checkpoint" in err


#: ``prism-train`` overrides refused before Hydra writes anything
TRAIN_CASES = [
    (["ppo.lr=abc"], "ppo.lr='abc' must be a finite number"),
    (["ppo.lr=-1e-3"], "ppo.lr=-0.001 must be > 0"),
    (["ppo.gamma=1.5"], "ppo.gamma=1.5 must be in (0, 1]"),
    (["ppo.minibatches=3"], "ppo.minibatches=3 must divide ppo.num_envs=32"),
    (["ppo.clip_value=maybe"], "ppo.clip_value='maybe' must be true or false"),
    (["env.num_humans=[5]"], "env.num_humans=[5] must be a list of 2 integers"),
    (["progress=yes"], "progress='yes' must be true or false"),
    (["eval.seed=abc"], "eval.seed='abc' must be an integer"),
    (["eval.seed=0"], "eval.seed=0 must differ from seed=0"),
    (["resume=maybe"], "resume='maybe' unknown; allowed: false, true, auto"),
    (["resume=true"], "resume=true but there is no checkpoint to continue"),
    (["run_name="], "run_name='' must be a non-empty name"),
    (["run_name=.."], "run_name='..' must be a plain name"),
    (["run_name=a/b"], "run_name='a/b' must be a plain name"),
    (["total_frames=1.5"], "total_frames=1.5 must be an integer"),
    (["total_frames=0"], "total_frames=0 must be an integer >= 1"),
    (["seed=-1"], "seed=-1 must be an integer >= 0"),
    (["device=gpu"], "device='gpu' unknown; allowed: cpu, cuda, cuda:<index>"),
    (["collector=fast"], "collector='fast' unknown; allowed: sync, async"),
    (["torch_threads=-1"], "torch_threads=-1 must be an integer >= 0"),
    (["learner_threads=-2"], "learner_threads=-2 must be an integer >= 0"),
    (["collector=multi", "collector_workers=0"], "collector_workers=0 must be an integer >= 1"),
    (["collector_workers=2"], "collector_workers=2 needs collector=async, multi or ray"),
    (["collector=multi", "collector_workers=3"], "ppo.num_envs=32 must be divisible by collector_workers=3"),
    (["+env.dt=inf"], "env.dt=inf must be finite"),
    (["+env.reward_collision=nan"], "env.reward_collision=nan must be finite"),
    (["+env.time_horizon=[10,2]"], "env.time_horizon=(10.0, 2.0) must be a pair (aggressive, cautious)"),
    (["+env.safety_buffer=[-1,-1]"], "env.safety_buffer=(-1.0, -1.0) must be a pair (aggressive, cautious)"),
    (["+env.neighbor_dist=[nan,nan]"], "env.neighbor_dist=[nan, nan] must be a list of 2 finite numbers"),
    (["+env.box_side_min=3", "+env.box_side_max=1"], "env.box_side_min=3.0 must be <= box_side_max=1.0"),
    (["+env.goal_tolerance=100"], "env.goal_tolerance=100.0 must be < the smallest goal_distance=5.0"),
    (["+env.lidar_rays=10"], "env.lidar_rays=10 is too few rays for the policy's LiDAR Conv1d stack"),
    (["policy.lidar_rays=90"], "policy.lidar_rays=90 differs from env.lidar_rays=180"),
    (["+env.action_space=continuous"], "policy.action_head='discrete' needs env.action_space='discrete'"),
    (["+env.lidar_beams=3"], "env: unknown env option(s) ['lidar_beams']"),
    (["policy.gru_hidden=0"], "policy.gru_hidden=0 must be an integer > 0"),
    (["policy.lidar_scale=nan"], "policy.lidar_scale=nan must be finite"),
    (["policy=prism"], "policy=prism needs encoder.checkpoint=<path of a phase-1 encoder>"),
    (["policy=prism", "encoder.checkpoint=/no/such.pt"], "encoder.checkpoint='/no/such.pt': no such file"),
    (["policy=prism", "encoder.untrained=true", "+prism.every=0"], "StyleEncoder: every must be an int >= 1"),
    (["policy=prism", "encoder.untrained=true", "+prism.bogus=1"], "prism={'bogus': 1} has unknown option(s)"),
    (["policy=prism", "encoder.untrained=true", "+encoder.config.d_model=abc"], "PrismEncoderConfig.d_model='abc'"),
    (["-m", "seed=0,1", "ppo.lr=0.1,abc"], "ppo.lr='abc' must be a finite number (job seed=0 ppo.lr=abc"),
]


@pytest.mark.parametrize("overrides, message", TRAIN_CASES, ids=[" ".join(o) for o, _ in TRAIN_CASES])
def test_prism_train_refuses_before_writing(overrides, message, tmp_path, capsys):
    from prism_rl.train.ppo import main

    argv = [*overrides, f"hydra.run.dir={tmp_path / 'run'}", f"hydra.sweep.dir={tmp_path / 'sweep'}"]
    err = _refused(main, argv, tmp_path, capsys)
    assert "prism-train: error: " in err and message in err


def _refused_in_job(main, argv, tmp_path, capsys) -> str:
    """Run a command in-process; the pre-flight lets it through (it does not judge this machine), the
    job refuses it in one line, exit 2, and what Hydra wrote is removed again."""
    from prism_rl import launch

    started = []
    real = launch.run_job_task

    def job(app, dcfg):
        started.append(app.prog)
        return real(app, dcfg)

    before = sorted(tmp_path.rglob("*"))
    with pytest.MonkeyPatch.context() as mp, pytest.raises(SystemExit) as exit_info:
        mp.setattr(launch, "run_job_task", job)
        main(argv)
    assert exit_info.value.code == 2 and started, (exit_info.value.code, started)
    assert sorted(tmp_path.rglob("*")) == before, "a refused job left files behind"
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


def test_prism_train_checks_the_machine_in_the_job(tmp_path, capsys):
    """CPU cores are the machine's that runs the job: the pre-flight passes, the job refuses."""
    from prism_rl.train.ppo import main

    argv = ["collector=multi", "collector_workers=1024", "ppo.num_envs=1024", "ppo.minibatches=4",
            f"hydra.run.dir={tmp_path / 'run'}"]
    err = _refused_in_job(main, argv, tmp_path, capsys)
    assert "prism-train: error: collector=multi with collector_workers=1024" in err
    assert "runs 1024 busy processes or threads on this machine's" in err


def test_prism_train_refuses_collector_ray_without_ray(tmp_path, capsys):
    import importlib.util

    if importlib.util.find_spec("ray") is not None:
        pytest.skip("ray is installed")
    from prism_rl.train.ppo import main

    argv = ["collector=ray", "collector_workers=2", f"hydra.run.dir={tmp_path / 'run'}"]
    assert "collector=ray needs the ray package, which is not installed" in _refused_in_job(main, argv, tmp_path,
                                                                                          capsys)


def test_prism_train_refuses_an_existing_run_without_resume(tmp_path, capsys):
    from prism_rl.train.ppo import main

    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "last.pt").write_bytes(b"x")
    err = _refused(main, [f"hydra.run.dir={run}"], tmp_path, capsys)
    assert "last.pt exists: pass resume=true (or resume=auto)" in err


#: ``prism-train-encoder`` overrides refused before anything is written
ENCODER_CASES = [
    (["epochs=0"], "epochs=0 must be an integer >= 1"),
    (["seed=abc"], "seed='abc' must be an integer"),
    (["optim.lr=nan"], "optim.lr=nan must be finite"),
    (["optim.betas=[0.9]"], "optim.betas=[0.9] must be a list of 2 finite numbers"),
    (["schedule.name=step"], "schedule.name='step' unknown; allowed: cosine, linear, constant"),
    (["objective.recon_weight=inf"], "objective.recon_weight=inf must be finite"),
    (["encoder.d_model=abc"], "encoder.d_model='abc' must be an integer"),
    (["+encoder.T=10"], "encoder.T=10 must equal data.history=30"),
    (["recon_units=metres"], "recon_units='metres' unknown; allowed: raw, standardized"),
    (["progress=yes"], "progress='yes' must be true or false"),
    (["+data.env.dt=inf"], "data.env.dt=inf must be finite"),
    (["data.split=[0.5,0.2,0.2]"], "data.split=(0.5, 0.2, 0.2) must be three fractions"),
    (["data.path=/no/such/dataset", "data.build_if_missing=false"], "no interaction dataset at /no/such/dataset"),
]


@pytest.mark.parametrize("overrides, message", ENCODER_CASES, ids=[" ".join(o) for o, _ in ENCODER_CASES])
def test_prism_train_encoder_refuses_before_writing(overrides, message, tmp_path, capsys):
    from prism_rl.train.encoder import main

    argv = [f"data.path={tmp_path / 'data'}", "data.build_if_missing=true", *overrides,
            f"hydra.run.dir={tmp_path / 'run'}"]
    err = _refused(main, argv, tmp_path, capsys)
    assert "prism-train-encoder: error: " in err and message in err


#: ``prism-build-interactions`` overrides refused before anything is written
DATA_CASES = [
    (["data.num_samples=0"], "data.num_samples=0 must be an integer >= 1"),
    (["data.num_envs=two"], "data.num_envs='two' must be an integer"),
    (["data.interaction_radius=-1"], "data.interaction_radius=-1.0 must be > 0 or null"),
    (["data.behaviour.epsilon=2"], "data.behaviour.epsilon=2.0 must be in [0, 1]"),
    (["data.behaviour.heading_noise_corr=nan"], "data.behaviour.heading_noise_corr=nan must be finite"),
    (["data.overwrite=maybe"], "data.overwrite='maybe' must be true or false"),
    (["data.setting=crowded"], "data.env.setting='crowded' is unknown"),
    (["+data.env.time_horizon=[10,2]"], "data.env.time_horizon=(10.0, 2.0) must be a pair (aggressive, cautious)"),
    (["+data.behaviour.eps=0.1"], "unknown data.behaviour option(s) ['eps']"),
]


@pytest.mark.parametrize("overrides, message", DATA_CASES, ids=[" ".join(o) for o, _ in DATA_CASES])
def test_prism_build_interactions_refuses_before_writing(overrides, message, tmp_path, capsys):
    from prism_rl.data.interactions import main

    err = _refused(main, [f"data.path={tmp_path / 'data'}", *overrides, f"hydra.run.dir={tmp_path / 'run'}"],
                   tmp_path, capsys)
    assert "prism-build-interactions: error: " in err and message in err


def test_prism_build_interactions_never_overwrites_silently(tmp_path, capsys):
    from prism_rl.data.interactions import main

    (tmp_path / "data").mkdir()
    err = _refused(main, [f"data.path={tmp_path / 'data'}", f"hydra.run.dir={tmp_path / 'run'}"], tmp_path, capsys)
    assert "exists; pass overwrite=True (data.overwrite=true) to rebuild it" in err


def test_a_scene_that_cannot_be_placed_is_a_config_error(tmp_path, capsys):
    from prism_rl.eval.cli import eval_main
    from prism_rl.sim import env_config

    with pytest.raises(ConfigError, match=r"env.num_boxes=\(60, 60\) with env.num_humans=\(5, 9\) cannot be placed"):
        env_config({"setting": "train", "num_boxes": [60, 60]})
    err = _refused(eval_main, ["variant=goal", "env.num_boxes=[60,60]", f"outputs={tmp_path / 'out'}"], tmp_path, capsys)
    assert "cannot be placed" in err


@pytest.mark.parametrize("argv, expected", [
    (["-m", "a=1", "--cfg", "job"], ["-m", "a=1", "hydra.job.name=x", "--cfg", "job"]),
    (["a=1", "b=2", "--cfg", "job"], ["a=1", "b=2", "hydra.job.name=x", "--cfg", "job"]),
    (["--cfg", "job", "a=1"], ["--cfg", "job", "a=1", "hydra.job.name=x"]),
    (["-m"], ["-m", "hydra.job.name=x"]),
    (["--cfg", "job"], ["--cfg", "job", "hydra.job.name=x"]),
    (["a=1", "hydra.job.name=mine"], ["a=1", "hydra.job.name=mine"]),  # the user's own wins
])
def test_the_job_name_goes_among_the_overrides(argv, expected):
    from prism_rl.launch import with_job_name

    assert with_job_name(argv, "x") == expected


def test_an_option_after_the_overrides_parses(capsys):
    """`prism-train <overrides> --cfg job` prints the composed job instead of an argparse error."""
    from prism_rl.train.ppo import main

    main(["policy=oracle", "seed=5", "--cfg", "job"])
    out = capsys.readouterr().out
    assert "variant: oracle" in out and "seed: 5" in out
