"""Benchmarks: ``python -m prism_rl.bench NAME [args]``.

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
}


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in BENCHMARKS:
        names = ", ".join(sorted(BENCHMARKS))
        raise SystemExit(f"usage: python -m prism_rl.bench NAME [args]; NAME one of: {names}")
    module, func = BENCHMARKS[argv[0]].split(":")
    getattr(importlib.import_module(module), func)(argv[1:])


if __name__ == "__main__":
    main()
