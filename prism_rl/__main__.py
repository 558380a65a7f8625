"""``python -m prism_rl <verb> [args]``: the same front door as ``prism-rl`` (:mod:`prism_rl.commands`)."""

from prism_rl.commands import prism_rl

if __name__ == "__main__":
    prism_rl()
