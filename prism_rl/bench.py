"""Benchmarks: ``prism-rl bench NAME [args]`` (or ``python -m prism_rl.bench NAME [args]``).

Each benchmark lives beside the code it measures and exposes ``main(argv)``; this module only
dispatches. Benchmarks measure speed; tests never time.
"""

from __future__ import annotations

import importlib
import sys

#: benchmark name -> "module:function"
BENCHMARKS = {
    "env": "prism_rl.envs.bench:main",
    "transforms": "prism_rl.transforms.bench:main",
    "train": "prism_rl.train.bench:bench_throughput",
    "learning": "prism_rl.train.bench:bench_learning",
    "robustness": "prism_rl.eval.protocol:main",
    "eval": "prism_rl.eval.bench:main",
}


def main(argv: list[str] | None = None) -> None:
    from prism_rl.invocation import invoked_as

    argv = list(sys.argv[1:] if argv is None else argv)
    prog = invoked_as("bench", "prism-rl bench")
    names = ", ".join(sorted(BENCHMARKS))
    if argv[:1] in (["-h"], ["--help"]):
        print(f"usage: {prog} NAME [args] (NAME --help: its options); NAME one of: {names}")
        return
    if not argv or argv[0] not in BENCHMARKS:
        given = f"unknown benchmark {argv[0]!r}; " if argv else ""
        print(f"{prog}: error: {given}usage: {prog} NAME [args]; NAME one of: {names}", file=sys.stderr)
        raise SystemExit(2)
    module, func = BENCHMARKS[argv[0]].split(":")
    getattr(importlib.import_module(module), func)(argv[1:])


if __name__ == "__main__":
    from prism_rl.commands import run

    run("python -m prism_rl.bench", "prism_rl.bench:main")
