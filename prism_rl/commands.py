"""One front door: ``prism-rl <verb> [args]`` (or ``python -m prism_rl <verb>``) runs every command.

:data:`COMMANDS` is the table: verb -> the function that runs it (``module:function``, called with the
arguments after the verb), a one-line summary and, for Hydra commands, the primary config under
``conf/``. ``prism-rl --help`` lists the verbs; ``prism-rl <verb> --help`` is the command's own help
(for a Hydra command, Hydra's: its config groups under ``conf/`` with their options, then the config).
The older console scripts of ``[project.scripts]`` are aliases of verbs (:data:`ALIASES`), as are
``python -m prism_rl.bench`` and ``python -m prism_rl.eval.publish``.

A command whose optional dependencies are not installed says in one line which extra installs them
(``pip install prism-rl`` is the core alone: transforms, models, keys) instead of ending in a
traceback. Every entry point logs to the console: the library's ``logging`` records at INFO (what a
command reports as it goes; inside a Hydra job, Hydra's console and job-log handlers take them).
"""

from __future__ import annotations

import difflib
import importlib
import importlib.util
import logging
import sys
from collections.abc import Sequence
from typing import NamedTuple

from prism_rl.invocation import invoked_as, invoked_under

__all__ = ["COMMANDS", "ALIASES", "EXTRAS", "Command", "invoked_as", "main", "run", "setup_logging"]


class Command(NamedTuple):
    """One verb of ``prism-rl``."""

    target: str             #: ``module:function``, called with the arguments after the verb
    summary: str            #: one line for ``prism-rl --help``
    config: str | None = None  #: the primary Hydra config under ``conf/`` (None: an argparse command)


#: verb -> what runs it, in the order of the pipeline
COMMANDS: dict[str, Command] = {
    "rollout": Command("prism_rl.cli:rollout_main", "random-policy episodes in CrowdNavEnv, each outcome printed"),
    "quickstart": Command("prism_rl.eval.quickstart:main",
                          "Table 2 of the shipped checkpoints, then a from-scratch wiring demo (conf/quickstart/)"),
    "build-interactions": Command("prism_rl.data.interactions:main",
                                  "phase 1: the interaction dataset (data.* of conf/train_encoder.yaml)",
                                  "train_encoder"),
    "train-encoder": Command("prism_rl.train.encoder:main", "phase 1: train the PRISM style encoder",
                             "train_encoder"),
    "encoder-report": Command("prism_rl.eval.table1:main", "phase 1: Table 1 and the t-SNE figure from encoder runs"),
    "encoder-stats": Command("prism_rl.train.style_stats:main",
                             "add the statistics of z to an encoder checkpoint (policy.input_scaling=standard)"),
    "train": Command("prism_rl.train.ppo:main", "phase 2: train a navigation policy with PPO", "train"),
    "eval": Command("prism_rl.eval.cli:eval_main", "evaluate a policy on fixed paired episodes", "evaluate"),
    "report": Command("prism_rl.eval.report:main", "Table 2 and learning curves from evaluation jobs"),
    "publish": Command("prism_rl.eval.publish:main", "copy a finished Table 2 with its runs into docs/"),
    "headroom": Command("prism_rl.headroom.cli:headroom_main",
                        "the model-predictive headroom probe, one cell per Hydra job", "headroom"),
    "headroom-report": Command("prism_rl.headroom.cli:report_main", "the headroom table and figure from probe cells"),
    "bench": Command("prism_rl.bench:main", "benchmarks: env, transforms, train, learning, robustness, eval"),
}

#: the older command names -> their verb (``prism-train ARGS`` is ``prism-rl train ARGS``)
ALIASES: dict[str, str] = {
    "prism-train": "train",
    "prism-eval": "eval",
    "prism-report": "report",
    "prism-train-encoder": "train-encoder",
    "prism-build-interactions": "build-interactions",
    "prism-encoder-report": "encoder-report",
    "python -m prism_rl.bench": "bench",
    "python -m prism_rl.eval.publish": "publish",
    "python -m prism_rl.eval.report": "report",
    "python -m prism_rl.eval.table1": "encoder-report",
    "python -m prism_rl.data": "build-interactions",
}

#: optional top-level module -> the extra a command asks for (``train`` holds ``sim``; ray: ``collector=ray``)
EXTRAS = {
    "pybullet": "train", "pyrvo": "train", "gymnasium": "train",
    "hydra": "train", "omegaconf": "train", "tensorboard": "train", "tqdm": "train", "matplotlib": "train",
    "scipy": "train", "sklearn": "train",
    "ray": "distributed",
}


def setup_logging() -> None:
    """The library's log records at INFO on the console (stderr), message only: what a command reports
    as it goes. Hydra's jobs replace the root handlers with their console and job-log ones."""
    root = logging.getLogger()
    if not root.handlers:
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("%(message)s"))
        root.addHandler(handler)
    if logging.getLogger("prism_rl").level == logging.NOTSET:
        logging.getLogger("prism_rl").setLevel(logging.INFO)


def run(prog: str, target: str, argv: Sequence[str] | None = None) -> None:
    """Import ``target`` (``module:function``) and call it with ``argv`` (default: ``sys.argv[1:]``); a
    missing optional dependency exits with ``<prog>: needs <module> ... pip install 'prism-rl[<extra>]'``
    (any other error propagates). An integer result is the exit status."""
    module, _, name = target.partition(":")
    argv = list(sys.argv[1:] if argv is None else argv)
    setup_logging()
    try:
        function = getattr(importlib.import_module(module), name)
        result = function(argv)
    except ModuleNotFoundError as err:
        missing = (err.name or "").split(".")[0]
        if missing not in EXTRAS or importlib.util.find_spec(missing) is not None:
            raise
        extra = EXTRAS[missing]
        raise SystemExit(f"{prog}: needs {missing}, which is not installed; it comes with prism-rl's '{extra}' "
                         f"extra: pip install 'prism-rl[{extra}]'") from None
    if isinstance(result, int) and not isinstance(result, bool):
        raise SystemExit(result)


def usage() -> str:
    """``prism-rl --help``: every verb with its summary, then the aliases."""
    width = max(map(len, COMMANDS))
    lines = ["usage: prism-rl <verb> [args]      (prism-rl <verb> --help: the verb's options or config groups)",
             "", "verbs:"]
    lines += [f"  {verb:<{width}}  {command.summary}" + (f"  [Hydra: conf/{command.config}.yaml]"
                                                        if command.config else "")
              for verb, command in COMMANDS.items()]
    lines += ["", "aliases (the same commands under their older names):"]
    alias_width = max(map(len, ALIASES))
    lines += [f"  {alias:<{alias_width}}  = prism-rl {verb}" for alias, verb in ALIASES.items()]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    """``prism-rl <verb> [args]``: the verb's command with the arguments after it."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return
    verb, rest = argv[0], argv[1:]
    if verb not in COMMANDS:
        close = difflib.get_close_matches(verb, list(COMMANDS), n=3)
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        print(f"prism-rl: error: unknown verb {verb!r}{hint}; allowed: {', '.join(COMMANDS)}", file=sys.stderr)
        raise SystemExit(2)
    _run_verb(verb, f"prism-rl {verb}", rest)


def _run_verb(verb: str, name: str, argv: Sequence[str] | None = None) -> None:
    """:func:`run` ``verb``'s command under ``name`` (:func:`~prism_rl.invocation.invoked_as` gives it
    while the command runs)."""
    with invoked_under(verb, name):
        run(name, COMMANDS[verb].target, argv)


def _alias(name: str) -> None:
    _run_verb(ALIASES[name], name)


# ------------------------------------------------------------------ console scripts ([project.scripts])
def prism_rl() -> None:
    main()


def prism_build_interactions() -> None:
    _alias("prism-build-interactions")


def prism_train_encoder() -> None:
    _alias("prism-train-encoder")


def prism_encoder_report() -> None:
    _alias("prism-encoder-report")


def prism_train() -> None:
    _alias("prism-train")


def prism_eval() -> None:
    _alias("prism-eval")


def prism_report() -> None:
    _alias("prism-report")
