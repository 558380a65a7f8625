"""The name a command runs under, for its usage and error lines (``<name>: error: ...``).

``prism-rl <verb>`` and the older aliases (``prism-train``) start the same functions;
:func:`prism_rl.commands.main` and the aliases record here, while the command runs, the name the
user typed, and each command asks :func:`invoked_as` for it.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["invoked_as", "invoked_under", "bench_prog"]

#: verb -> the name it was started under (set only while that command runs)
_INVOKED: dict[str, str] = {}


def invoked_as(verb: str, default: str) -> str:
    """The name ``verb`` was started under (``prism-rl train`` from the front door, ``prism-train`` from
    the alias), or ``default`` when its function is called directly."""
    return _INVOKED.get(verb, default)


@contextmanager
def invoked_under(verb: str, name: str) -> Iterator[None]:
    """While the block runs, :func:`invoked_as` gives ``name`` for ``verb``."""
    before = _INVOKED.get(verb)
    _INVOKED[verb] = name
    try:
        yield
    finally:
        if before is None:
            del _INVOKED[verb]
        else:
            _INVOKED[verb] = before


def bench_prog(name: str) -> str:
    """Benchmark ``name``'s name: ``prism-rl bench <name>`` from the front door, else ``python -m prism_rl.bench <name>``."""
    return f"{invoked_as('bench', 'python -m prism_rl.bench')} {name}"
