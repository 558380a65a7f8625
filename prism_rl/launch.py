"""Hydra entry points that refuse a bad config before anything is written.

Hydra creates a job's directory (``.hydra/``, ``<job>.log``) before it calls the task, so a config
checked inside the task is checked too late: a refused run would leave a directory behind (and a
bad ``run_name`` could already have written outside the run folder). :func:`hydra_app` therefore runs
in two steps:

1. **pre-flight**, before Hydra starts: the command line is parsed with Hydra's own parser, every
   job's config is composed the way Hydra will compose it (``-m`` sweeps expanded as Hydra's basic
   sweeper does) and checked by ``validate(values, job_dir)``; the first problem is printed (with
   the job's overrides in a sweep) and the process exits with status 2. Nothing is written.
2. **the job**, inside Hydra: ``validate`` runs again (cheap), then ``task``. When either raises
   while the job directory holds nothing but what Hydra itself put there, those files are removed,
   then the job directory, then the parent folders that did not exist before the pre-flight. What
   the machine cannot do (no CUDA: :class:`~prism_rl.validation.MachineError`; a full disk or a
   file-size limit: :class:`~prism_rl.io.DiskWriteError`) is checked there, on the machine that
   runs the job, and reported as one line ``<command>: error: ...`` with exit status 1.

Commands that only print (``--help``, ``--cfg``, ``--info``, shell completion), a changed config
path (``-cp``, ``-cd``) and other sweepers than Hydra's basic one skip the pre-flight; the job's own
check and clean-up still apply. A ``--config-dir`` (``-cd``: a folder of the user's configs, searched
before the packaged ones) is still checked first: it must exist and hold the primary config or one
of its groups (:func:`check_config_dir`).

The configs are the package's (:func:`prism_rl.config_dir`: ``conf/`` of the repository, shipped as
``prism_rl.conf``), so every command runs from any directory; outputs go under the current one.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from prism_rl import config_dir, register_resolvers

__all__ = ["hydra_app", "with_job_name", "preflight", "job_configs", "check_config_dir", "remove_hydra_files",
           "remove_failed_sweeps", "HYDRA_FILES"]

# a job process of a launcher (joblib, submitit) imports this module before Hydra resolves its output dir
register_resolvers()

#: what Hydra writes into ``<job dir>/.hydra`` before it calls the task
HYDRA_FILES = ("config.yaml", "hydra.yaml", "overrides.yaml")
BASIC_SWEEPER = "hydra._internal.core_plugins.basic_sweeper.BasicSweeper"

#: job or sweep directory -> the nearest ancestor that existed before the pre-flight (clean-up stops there)
_EXISTING_ANCESTOR: dict[str, str] = {}
#: sweep directories of the pre-flight's multirun
_SWEEP_DIRS: list[Path] = []


def _nearest_existing(path: Path) -> Path:
    path = path.absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _job_dir(cfg, multirun: bool) -> Path | None:
    from omegaconf import OmegaConf

    try:
        if multirun:
            return Path(str(OmegaConf.select(cfg, "hydra.sweep.dir"))) / str(OmegaConf.select(cfg, "hydra.sweep.subdir"))
        return Path(str(OmegaConf.select(cfg, "hydra.run.dir")))
    except Exception:  # an interpolation only Hydra's launcher can resolve (e.g. ${hydra.job.num})
        return None


def job_configs(config_name: str, overrides: Sequence[str], multirun: bool, config_dir: str | Path | None = None):
    """Yield ``(job overrides, resolved task config dict, job dir or None)`` for every job Hydra would run
    (``config_dir``: default the packaged configs, :func:`prism_rl.config_dir`).

    Raises Hydra's own errors (unknown config group option, bad override syntax, ...)."""
    from hydra import compose, initialize_config_dir
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from omegaconf import OmegaConf, open_dict

    overrides = list(overrides)
    config_dir = _config_dir() if config_dir is None else config_dir
    with initialize_config_dir(config_dir=str(config_dir), version_base=None):
        jobs = [overrides]
        if multirun:
            base = compose(config_name, overrides=[o for o in overrides if not _is_sweep(o)], return_hydra_config=True)
            if OmegaConf.select(base, "hydra.sweeper._target_") != BASIC_SWEEPER:
                return
            params = OmegaConf.select(base, "hydra.sweeper.params") or {}
            arguments = [f"{k}={v}" for k, v in params.items()] + overrides
            parsed = OverridesParser.create().parse_overrides(arguments)
            jobs = [job for batch in BasicSweeper.split_arguments(parsed, None) for job in batch]
        for job in jobs:
            cfg = compose(config_name, overrides=list(job), return_hydra_config=True)
            job_dir = _job_dir(cfg, multirun)
            if multirun:
                sweep = Path(str(OmegaConf.select(cfg, "hydra.sweep.dir"))).absolute()
                if sweep not in _SWEEP_DIRS:
                    _EXISTING_ANCESTOR[str(sweep)] = str(_nearest_existing(sweep))
                    _SWEEP_DIRS.append(sweep)
            with open_dict(cfg):
                del cfg["hydra"]
            yield list(job), OmegaConf.to_container(cfg, resolve=True), job_dir


def _is_sweep(override: str) -> bool:
    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        return OverridesParser.create().parse_override(override).is_sweep_override()
    except Exception:
        return False


def preflight(prog: str, config_name: str, validate: Callable[[dict, Path | None], Any],
              argv: Sequence[str] | None = None) -> None:
    """Step 1 of :func:`hydra_app`: check every job of ``argv`` before Hydra runs; exit 2 on a problem."""
    from hydra._internal.utils import get_args_parser

    args, _ = get_args_parser().parse_known_args(list(sys.argv[1:] if argv is None else argv))
    if args.config_dir is not None:
        try:
            check_config_dir(args.config_dir, args.config_name or config_name)
        except (FileNotFoundError, ValueError) as err:
            _refuse(prog, str(err))
    if (args.help or args.hydra_help or args.cfg or args.info or args.shell_completion or args.config_path
            or args.config_dir or args.experimental_rerun):
        return
    config_name = args.config_name or config_name
    try:
        for job, values, job_dir in job_configs(config_name, args.overrides, args.multirun):
            if job_dir is not None:
                _EXISTING_ANCESTOR[str(job_dir.absolute())] = str(_nearest_existing(job_dir))
            try:
                validate(values, job_dir)
            except _refusals() as err:
                where = f" (job {' '.join(job)})" if args.multirun and job else ""
                _refuse(prog, f"{err}{where}")
    except Exception as err:  # Hydra's own composition errors: reported before it writes a sweep dir
        from hydra.errors import HydraException
        from omegaconf.errors import OmegaConfBaseException

        if isinstance(err, (HydraException, OmegaConfBaseException)):
            _refuse(prog, str(err))
        raise


def _refusals() -> tuple[type[BaseException], ...]:
    """What the pre-flight reports as ``<command>: error:`` (exit 2): bad values, missing or existing
    files, directories in use, and files that do not load (checkpoints: ``CheckpointError``)."""
    kinds: list[type[BaseException]] = [ValueError, TypeError, FileNotFoundError, FileExistsError]
    checkpoint = sys.modules.get("prism_rl.train.checkpoint")  # loaded whenever one was raised
    if checkpoint is not None:
        kinds.append(checkpoint.CheckpointError)
    return tuple(kinds)


def _job_errors() -> tuple[type[BaseException], ...]:
    """What a job reports as one line ``<command>: error:`` (exit 1) instead of a traceback: the
    machine cannot run it (:class:`~prism_rl.validation.MachineError`), the disk refuses a write
    (:class:`~prism_rl.io.DiskWriteError`: full, quota, file-size limit), or another process took the
    directory between the pre-flight and the job (:class:`~prism_rl.runlock.RunDirLocked`)."""
    from prism_rl.io import DiskWriteError
    from prism_rl.runlock import RunDirLocked
    from prism_rl.validation import MachineError

    return (MachineError, DiskWriteError, RunDirLocked)


def check_config_dir(path: str | os.PathLike, config_name: str) -> Path:
    """``--config-dir``: a folder that exists and holds ``<config_name>.yaml`` or at least one folder of the
    primary config's groups (``env/``, ``policy/``, ...; Hydra searches it before the packaged configs,
    which fill in the rest). Returns it; raises ``FileNotFoundError`` / ``ValueError`` naming the value."""
    from omegaconf import OmegaConf

    folder = Path(path).expanduser()
    if not folder.is_dir():
        raise FileNotFoundError(f"--config-dir={str(path)!r}: {folder.absolute()} is not a folder (expected a "
                                f"folder of Hydra configs: {config_name}.yaml and/or config groups)")
    primary = _config_dir() / f"{config_name}.yaml"
    defaults = OmegaConf.to_container(OmegaConf.load(primary)).get("defaults", []) if primary.is_file() else []
    groups = [next(iter(entry)) for entry in defaults if isinstance(entry, dict)] + ["hydra"]
    if not (folder / f"{config_name}.yaml").is_file() and not any((folder / g).is_dir() for g in groups):
        raise ValueError(f"--config-dir={str(path)!r} holds neither {config_name}.yaml nor any of the config groups "
                         f"{', '.join(g + '/' for g in groups)} (expected a Hydra config tree like the packaged "
                         f"one, {_config_dir()}; its files are searched first, the packaged ones fill in the rest)")
    return folder


def _config_dir() -> Path:
    register_resolvers()
    return config_dir()


def _refuse(prog: str, message: str) -> None:
    print(f"{prog}: error: {message}\n(nothing was written)", file=sys.stderr)
    raise SystemExit(2)


def remove_hydra_files(job_dir: str | os.PathLike, log_name: str) -> bool:
    """Remove what Hydra wrote into ``job_dir`` (``.hydra/`` and ``log_name``) and the directory itself,
    with the parents the pre-flight saw missing, if that is all it holds. Returns whether it did."""
    job_dir = Path(job_dir).absolute()
    if not job_dir.is_dir():
        return False
    hydra = job_dir / ".hydra"
    if not set(os.listdir(job_dir)) <= {".hydra", log_name}:
        return False
    if hydra.is_dir() and not set(os.listdir(hydra)) <= set(HYDRA_FILES):
        return False
    for name in HYDRA_FILES:
        (hydra / name).unlink(missing_ok=True)
    if hydra.is_dir():
        hydra.rmdir()
    (job_dir / log_name).unlink(missing_ok=True)
    job_dir.rmdir()
    _remove_empty_parents(job_dir)
    return True


def _remove_empty_parents(path: Path) -> None:
    """Remove ``path``'s empty parents that did not exist before the pre-flight (none when unknown)."""
    stop = Path(_EXISTING_ANCESTOR.get(str(path), path.parent))
    parent = path.parent
    while len(parent.parts) > len(stop.parts) and parent.is_dir() and not any(parent.iterdir()):
        parent.rmdir()
        parent = parent.parent


def remove_failed_sweeps() -> None:
    """After a failed multirun: remove each sweep directory that holds nothing but Hydra's
    ``multirun.yaml`` and did not exist before the pre-flight."""
    for sweep in _SWEEP_DIRS:
        if str(sweep) == _EXISTING_ANCESTOR.get(str(sweep)) or not sweep.is_dir():
            continue
        if set(os.listdir(sweep)) <= {"multirun.yaml"}:
            (sweep / "multirun.yaml").unlink(missing_ok=True)
            sweep.rmdir()
            _remove_empty_parents(sweep)


def with_job_name(argv: Sequence[str], job_name: str | None) -> list[str]:
    """``argv`` with ``hydra.job.name=<job_name>`` among its overrides, unless it sets one itself.

    It goes right after the first run of overrides: argparse reads the overrides as one run of
    positionals, so one appended after ``a=1 --cfg job`` would be "unrecognized"; with no override
    it goes at the end.
    """
    argv = list(argv)
    if job_name and not any(a.lstrip("+~").startswith("hydra.job.name=") for a in argv):
        def is_override(token: str) -> bool:
            return "=" in token and not token.startswith("-")

        at = next((i for i, a in enumerate(argv) if is_override(a)), len(argv))
        while at < len(argv) and is_override(argv[at]):
            at += 1
        argv.insert(at, f"hydra.job.name={job_name}")
    return argv


def hydra_app(prog: str, config_name: str, validate: Callable[[dict, Path | None], Any],
              task: Callable[[Any, Path], Any], argv: Sequence[str] | None = None, job_name: str | None = None) -> None:
    """Run ``task(validate(values, job_dir), job_dir)`` for every Hydra job of ``conf/<config_name>.yaml``.

    Args:
        prog: the command's name in error messages (``prism-train``).
        config_name: the primary config under ``conf/`` (the packaged configs, :func:`prism_rl.config_dir`).
        validate: ``(resolved config dict without the hydra node, job dir or None) -> config``; raises
            ``ValueError`` / ``TypeError`` / ``FileExistsError`` / ``FileNotFoundError`` naming the field.
        task: runs one job.
        argv: the command line (default ``sys.argv[1:]``).
        job_name: Hydra's job name (the log file ``<job dir>/<job_name>.log``) unless the command line
            sets ``hydra.job.name``; default: Hydra's (the name of this module).
    """
    import hydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import DictConfig, OmegaConf

    argv = with_job_name(list(sys.argv[1:] if argv is None else argv), job_name)
    preflight(prog, config_name, validate, argv)

    @hydra.main(config_path=str(_config_dir()), config_name=config_name, version_base=None)
    def _job(dcfg: DictConfig) -> Any:
        hc = HydraConfig.get()
        job_dir = Path(hc.runtime.output_dir)
        try:
            cfg = validate(OmegaConf.to_container(dcfg, resolve=True), job_dir)
            return task(cfg, job_dir)
        except _job_errors() as err:
            remove_hydra_files(job_dir, f"{hc.job.name}.log")
            print(f"{prog}: error: {err}", file=sys.stderr)
            raise SystemExit(1) from None
        except BaseException:
            remove_hydra_files(job_dir, f"{hc.job.name}.log")
            raise

    saved = sys.argv
    sys.argv = [saved[0], *argv]
    try:
        _job()
    except BaseException:
        remove_failed_sweeps()
        raise
    finally:
        sys.argv = saved
        _SWEEP_DIRS.clear()
