"""Hydra entry points that refuse a bad config before anything is written.

Hydra creates a job's directory (``.hydra/``, ``<job>.log``) before it calls the task, so a config
checked inside the task is checked too late: a refused run would leave a directory behind (and a
bad ``run_name`` could already have written outside the run folder). :func:`hydra_app` therefore
checks in two places, both through Hydra's public API:

1. **the pre-flight**, a :class:`hydra.experimental.callback.Callback` (:class:`Preflight`, the
   config group option ``hydra/callbacks=prism_preflight`` that :func:`hydra_app` selects) that runs
   on the machine where the command is typed, before any directory exists:
   ``on_run_start`` checks the one job's composed config, ``on_multirun_start`` composes every job of
   the sweep (with ``hydra.compose``, so ``--config-dir`` / ``--config-path`` count) and checks each
   with ``validate(values, job_dir)``. Hydra's basic sweeper runs the cartesian product of the sweep
   overrides (``hydra.sweeper.params`` and the command line's), so every one of its jobs is checked;
   for any other sweeper (Optuna, Nevergrad, ...) the jobs are chosen while it runs, so each value of
   each discrete sweep (``a,b``, ``choice``, ``range``, ``glob``) is checked over the fixed overrides,
   and continuous ones (``interval``) are checked in the job. The first problem is printed as
   ``<command>: error: ...`` (with the job's overrides in a sweep) and the process exits with status 2.
   Nothing is written. What depends on the machine that runs the job is not checked here: CUDA,
   CPU cores, a Ray cluster (``check_machine``), and, with a launcher that runs jobs elsewhere
   (Slurm, anything but Hydra's basic launcher, joblib and submitit's local one), files that are
   missing here (a ``FileNotFoundError`` is logged as a warning and checked in the job).
2. **the job**, inside Hydra, on the machine that runs it: ``validate`` runs again (cheap), then
   ``check_machine(config)``, then ``task``. A refusal of either (a bad value, a missing file, this
   machine cannot run it: :class:`~prism_rl.validation.MachineError`) is one line
   ``<command>: error: ...`` with exit status 2; a full disk or a file-size limit
   (:class:`~prism_rl.io.DiskWriteError`) and a directory another process took
   (:class:`~prism_rl.runlock.RunDirLocked`) are one line with exit status 1. When the job directory
   then holds nothing but what Hydra itself put there, those files are removed, then the job
   directory, then the parent folders that did not exist before the pre-flight.

Commands that only print (``--help``, ``--cfg``, ``--info``, shell completion) start no job and no
pre-flight. A ``--config-dir`` (``-cd``: a folder of the user's configs, searched before the packaged
ones) is checked first: it must exist and hold the primary config or one of its groups
(:func:`check_config_dir`). A command line that picks its own ``hydra/callbacks=<option>`` keeps the
pre-flight when that option lists ``prism_preflight`` in its defaults.

The configs are the package's (:func:`prism_rl.config_dir`: ``conf/`` of the repository, shipped as
``prism_rl.conf``), so every command runs from any directory; outputs go under the current one.
"""

from __future__ import annotations

import argparse
import itertools
import logging
import os
import sys
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from prism_rl import config_dir, register_resolvers

try:  # the train extra; without it no Hydra command runs (prism_rl.commands names the extra)
    from hydra.experimental.callback import Callback as _Callback
except ModuleNotFoundError:  # pragma: no cover - the core install
    _Callback = object  # type: ignore[assignment,misc]

__all__ = ["hydra_app", "Preflight", "App", "with_job_name", "with_preflight", "sweep_jobs", "check_config_dir",
           "remove_hydra_files", "remove_failed_sweeps", "HYDRA_FILES", "CALLBACK_OPTION", "LOCAL_LAUNCHERS"]

log = logging.getLogger(__name__)

# a job process of a launcher (joblib, submitit) imports this module before Hydra resolves its output dir
register_resolvers()

#: what Hydra writes into ``<job dir>/.hydra`` before it calls the task
HYDRA_FILES = ("config.yaml", "hydra.yaml", "overrides.yaml")
#: the ``hydra/callbacks`` option that registers :class:`Preflight` (``conf/hydra/callbacks/``)
CALLBACK_OPTION = "prism_preflight"
#: launchers (class names) that run every job on the machine where the command is typed
LOCAL_LAUNCHERS = ("BasicLauncher", "JoblibLauncher", "LocalLauncher")

#: job or sweep directory -> the nearest ancestor that existed before the pre-flight (clean-up stops there)
_EXISTING_ANCESTOR: dict[str, str] = {}
#: sweep directories of the pre-flight's multirun
_SWEEP_DIRS: list[Path] = []


@dataclass
class App:
    """What :func:`hydra_app` runs, for :class:`Preflight` and the job."""

    prog: str
    validate: Callable[[dict, Path | None], Any]
    task: Callable[[Any, Path], Any]
    check_machine: Callable[[Any], Any] | None = None


#: the command this process runs (set by :func:`hydra_app`; :class:`Preflight` does nothing without one)
_APP: App | None = None
#: whether Hydra got as far as the pre-flight or a job (else a failure is its own: the command line)
_STARTED: list[bool] = []


# ============================================================================ the pre-flight
class Preflight(_Callback):
    """Hydra callback: every job of the command is checked before Hydra writes anything (module docstring)."""

    def on_run_start(self, config, **kwargs: Any) -> None:
        _STARTED.append(True)
        if _APP is None:
            return
        job_dir = _job_dir(config, multirun=False)
        if job_dir is not None:
            _EXISTING_ANCESTOR[str(job_dir.absolute())] = str(_nearest_existing(job_dir))
        _check_job(_APP, config, job_dir, where="", local=_is_local(config))

    def on_multirun_start(self, config, **kwargs: Any) -> None:
        _STARTED.append(True)
        if _APP is None:
            return
        from omegaconf import OmegaConf

        sweep = Path(str(OmegaConf.select(config, "hydra.sweep.dir"))).absolute()
        if sweep not in _SWEEP_DIRS:
            _EXISTING_ANCESTOR[str(sweep)] = str(_nearest_existing(sweep))
            _SWEEP_DIRS.append(sweep)
        config_name = kwargs.get("config_name") or OmegaConf.select(config, "hydra.job.config_name")
        try:
            jobs = sweep_jobs(config)
        except _hydra_errors() as err:
            _refuse(_APP.prog, str(err))
        hydra_overrides = [o for o in _raw_overrides(config, "hydra.overrides.hydra") if not o.startswith("hydra.mode=")]
        local = _is_local(config)
        from hydra import compose

        for job in jobs:
            try:
                cfg = compose(config_name, overrides=[*hydra_overrides, *job], return_hydra_config=True)
            except _hydra_errors() as err:
                _refuse(_APP.prog, f"{err} (job {' '.join(job)})")
            job_dir = _job_dir(cfg, multirun=True)
            if job_dir is not None:
                _EXISTING_ANCESTOR[str(job_dir.absolute())] = str(_nearest_existing(job_dir))
            _check_job(_APP, cfg, job_dir, where=f" (job {' '.join(job)})" if job else "", local=local)


def _raw_overrides(config, key: str) -> list[str]:
    """The command line's overrides under ``key`` as typed: an interpolation in a value
    (``run_name=${policy.variant}_seed${seed}``) stays one, for each job to resolve with its own
    values, instead of being resolved against the sweep's config (which has none of the swept values)."""
    from omegaconf import OmegaConf

    node = OmegaConf.select(config, key)
    return [str(o) for o in (OmegaConf.to_container(node, resolve=False) if node is not None else [])]


def sweep_jobs(config) -> list[list[str]]:
    """The task overrides of the jobs the pre-flight checks for a multirun ``config`` (Hydra's composed
    config in ``MULTIRUN`` mode): the sweeper's ``params`` and the command line's task overrides,
    expanded as Hydra's basic sweeper expands them (the cartesian product of the discrete sweeps; a
    later override of a key replaces an earlier one). For another sweeper, one job per value of each
    discrete sweep over the fixed overrides; continuous sweeps are left to the job."""
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from omegaconf import OmegaConf

    loader = GlobalHydra.instance().config_loader() if GlobalHydra.instance().is_initialized() else None
    parser = OverridesParser.create(config_loader=loader)
    target = str(OmegaConf.select(config, "hydra.sweeper._target_") or "")
    basic = target.rsplit(".", 1)[-1] == "BasicSweeper"
    params = OmegaConf.select(config, "hydra.sweeper.params")
    arguments: list = []
    if params:
        try:
            arguments = parser.parse_overrides([f"{k}={v}" for k, v in OmegaConf.to_container(params).items()])
        except Exception:  # a sweeper whose params are not in Hydra's override grammar: checked in the job
            if basic:
                raise
            arguments = []
    arguments += parser.parse_overrides(_raw_overrides(config, "hydra.overrides.task"))
    choices: OrderedDict[str, list[str]] = OrderedDict()
    for override in arguments:
        key = override.get_key_element()
        if not override.is_sweep_override():
            choices[key] = [f"{key}={override.get_value_element_as_str()}"]
        elif override.is_discrete_sweep():
            choices[key] = [f"{key}={value}" for value in override.sweep_string_iterator()]
        elif basic:  # Hydra's basic sweeper refuses it too, with this message
            from hydra.errors import HydraException

            raise HydraException(f"BasicSweeper does not support sweep type : {override.value_type.name}")
        else:
            choices.pop(key, None)
    if basic:
        return [list(job) for job in itertools.product(*choices.values())]
    fixed = [values[0] for values in choices.values() if len(values) == 1]
    swept = [(key, values) for key, values in choices.items() if len(values) > 1]
    if not swept:
        return [fixed]
    jobs = []
    for key, values in swept:
        others = [v[0] for k, v in choices.items() if k != key]
        jobs += [[*others, value] for value in values]
    return jobs


def _check_job(app: App, cfg, job_dir: Path | None, where: str, local: bool) -> None:
    """``app.validate`` on one composed job (``cfg`` with its ``hydra`` node); a refusal exits 2."""
    from omegaconf import OmegaConf, open_dict

    cfg = cfg.copy()
    try:
        with open_dict(cfg):
            del cfg["hydra"]
        values = OmegaConf.to_container(cfg, resolve=True)
    except _hydra_errors() as err:
        _refuse(app.prog, f"{err}{where}")
    try:
        app.validate(values, job_dir)
    except FileNotFoundError as err:
        if local:
            _refuse(app.prog, f"{err}{where}")
        log.warning("%s: %s%s: not found here; the job checks it on the machine that runs it", app.prog, err, where)
    except _refusals() as err:
        _refuse(app.prog, f"{err}{where}")


def _is_local(cfg) -> bool:
    """Whether ``cfg``'s launcher runs its jobs on this machine (:data:`LOCAL_LAUNCHERS`)."""
    from omegaconf import OmegaConf

    target = str(OmegaConf.select(cfg, "hydra.launcher._target_") or "")
    return target.rsplit(".", 1)[-1] in LOCAL_LAUNCHERS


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


def _hydra_errors() -> tuple[type[BaseException], ...]:
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    return (HydraException, OmegaConfBaseException)


def _refusals() -> tuple[type[BaseException], ...]:
    """What a check reports as ``<command>: error:`` (exit 2): bad values, missing or existing files,
    directories in use, files that do not load (checkpoints: ``CheckpointError``) and, in the job, a
    machine that cannot run it (:class:`~prism_rl.validation.MachineError`)."""
    from prism_rl.validation import MachineError

    kinds: list[type[BaseException]] = [ValueError, TypeError, FileNotFoundError, FileExistsError, MachineError]
    checkpoint = sys.modules.get("prism_rl.train.checkpoint")  # loaded whenever one was raised
    if checkpoint is not None:
        kinds.append(checkpoint.CheckpointError)
    return tuple(kinds)


def _job_errors() -> tuple[type[BaseException], ...]:
    """What a running job reports as one line ``<command>: error:`` instead of a traceback: the machine
    cannot run it (:class:`~prism_rl.validation.MachineError`, exit 2), the disk refuses a write
    (:class:`~prism_rl.io.DiskWriteError`: full, quota, file-size limit; exit 1), or another process took
    the directory between the pre-flight and the job (:class:`~prism_rl.runlock.RunDirLocked`, exit 1)."""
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
    groups = []
    for entry in defaults:  # "env: train", "optional schema@_here_: train", "regime@data.env: default"
        if isinstance(entry, dict):
            group = next(iter(entry)).split()[-1].split("@")[0]
            if (_config_dir() / group).is_dir() and group not in groups:  # a folder of configs, not a schema
                groups.append(group)
    groups.append("hydra")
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


# ============================================================================ clean-up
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


# ============================================================================ the command line
def _insert_override(argv: Sequence[str], override: str) -> list[str]:
    """``argv`` with ``override`` right after its first run of overrides: argparse reads the overrides
    as one run of positionals, so one appended after ``a=1 --cfg job`` would be "unrecognized"; with no
    override it goes at the end."""
    argv = list(argv)

    def is_override(token: str) -> bool:
        return "=" in token and not token.startswith("-")

    at = next((i for i, a in enumerate(argv) if is_override(a)), len(argv))
    while at < len(argv) and is_override(argv[at]):
        at += 1
    argv.insert(at, override)
    return argv


def with_job_name(argv: Sequence[str], job_name: str | None) -> list[str]:
    """``argv`` with ``hydra.job.name=<job_name>`` among its overrides, unless it sets one itself
    (placed as :func:`_insert_override` says)."""
    argv = list(argv)
    if job_name and not any(a.lstrip("+~").startswith("hydra.job.name=") for a in argv):
        argv = _insert_override(argv, f"hydra.job.name={job_name}")
    return argv


def with_preflight(argv: Sequence[str]) -> list[str]:
    """``argv`` with ``hydra/callbacks=prism_preflight`` (:class:`Preflight`) among its overrides, unless
    it picks a ``hydra/callbacks`` option itself."""
    argv = list(argv)
    if not any(a.lstrip("+~").startswith("hydra/callbacks=") for a in argv):
        argv = _insert_override(argv, f"hydra/callbacks={CALLBACK_OPTION}")
    return argv


def _config_dir_arg(argv: Sequence[str]) -> tuple[str | None, str | None]:
    """``(--config-dir, --config-name)`` of a Hydra command line (``None`` where absent)."""
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("--config-dir", "-cd")
    parser.add_argument("--config-name", "-cn")
    args, _ = parser.parse_known_args(list(argv))
    return args.config_dir, args.config_name


def hydra_app(prog: str, config_name: str, validate: Callable[[dict, Path | None], Any],
              task: Callable[[Any, Path], Any], argv: Sequence[str] | None = None, job_name: str | None = None,
              check_machine: Callable[[Any], Any] | None = None) -> None:
    """Run ``task(validate(values, job_dir), job_dir)`` for every Hydra job of ``conf/<config_name>.yaml``.

    Args:
        prog: the command's name in error messages (``prism-train``).
        config_name: the primary config under ``conf/`` (the packaged configs, :func:`prism_rl.config_dir`).
        validate: ``(resolved config dict without the hydra node, job dir or None) -> config``; raises
            ``ValueError`` / ``TypeError`` / ``FileExistsError`` / ``FileNotFoundError`` naming the field.
            It must not judge the machine: it runs in the pre-flight, where the command is typed.
        task: runs one job.
        argv: the command line (default ``sys.argv[1:]``).
        job_name: Hydra's job name (the log file ``<job dir>/<job_name>.log``) unless the command line
            sets ``hydra.job.name``; default: Hydra's (the name of this module).
        check_machine: ``(config) -> None``, run in the job before ``task``, on the machine that runs it
            (CUDA, CPU cores, ...); raises :class:`~prism_rl.validation.MachineError` or ``ValueError``.
    """
    global _APP
    import hydra

    argv = list(sys.argv[1:] if argv is None else argv)
    given_dir, given_name = _config_dir_arg(argv)
    if given_dir is not None:
        try:
            check_config_dir(given_dir, given_name or config_name)
        except (FileNotFoundError, ValueError) as err:
            _refuse(prog, str(err))
    argv = with_preflight(with_job_name(argv, job_name))
    if ("--help" in argv or "-h" in argv) and not any(a.startswith("hydra.help.app_name=") for a in argv):
        argv = _insert_override(argv, f"hydra.help.app_name='{prog}'")
    app = App(prog, validate, task, check_machine)

    @hydra.main(config_path=str(_config_dir()), config_name=config_name, version_base=None)
    def _job(dcfg) -> Any:
        return run_job_task(app, dcfg)

    saved, _APP = sys.argv, app
    sys.argv = [saved[0], *argv]
    _STARTED.clear()
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level  # Hydra configures logging; restored afterwards
    try:
        _job()
    except SystemExit as exit_:
        remove_failed_sweeps()
        if exit_.code == 1 and not _STARTED:  # Hydra's own report: the command line does not compose
            print(f"{prog}: error: the command line does not compose (Hydra's message above)\n(nothing was written)",
                  file=sys.stderr)
            raise SystemExit(2) from None
        raise
    except BaseException:
        remove_failed_sweeps()
        raise
    finally:
        sys.argv, _APP = saved, None
        _SWEEP_DIRS.clear()
        for handler in root.handlers[:]:
            if handler not in handlers:
                root.removeHandler(handler)
                handler.close()
        for handler in handlers:
            if handler not in root.handlers:
                root.addHandler(handler)
        root.setLevel(level)


def run_job_task(app: App, dcfg) -> Any:
    """One Hydra job of :func:`hydra_app`, on the machine that runs it: ``validate``, ``check_machine``,
    then ``task``; a refusal is one line (exit 2) and leaves nothing behind (module docstring)."""
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    _STARTED.append(True)
    hc = HydraConfig.get()
    job_dir = Path(hc.runtime.output_dir)
    log_name = f"{hc.job.name}.log"
    try:
        cfg = app.validate(OmegaConf.to_container(dcfg, resolve=True), job_dir)
        if app.check_machine is not None:
            app.check_machine(cfg)
    except _refusals() as err:
        remove_hydra_files(job_dir, log_name)
        print(f"{app.prog}: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    except BaseException:
        remove_hydra_files(job_dir, log_name)
        raise
    try:
        return app.task(cfg, job_dir)
    except _job_errors() as err:
        from prism_rl.validation import MachineError

        remove_hydra_files(job_dir, log_name)
        print(f"{app.prog}: error: {err}", file=sys.stderr)
        raise SystemExit(2 if isinstance(err, MachineError) else 1) from None
    except BaseException:
        remove_hydra_files(job_dir, log_name)
        raise
