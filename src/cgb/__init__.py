"""cgb: the ChangingGrounding benchmark and the Mem-ChangingGrounder agent.

3D visual grounding in changing indoor scenes: a robot remembers an earlier
scan of a room (RGB-D frames + poses), objects have moved since, and it must
box the object a query describes in today's room while paying for every look.
"""

from __future__ import annotations

from cgb.version import __version__

_API = ("load_benchmark", "evaluate", "Benchmark", "Results")
__all__ = ["__version__", *_API]


def __getattr__(name: str):  # the API loads on first use: `import cgb` stays light
    if name in _API:
        from cgb import api

        return getattr(api, name)
    raise AttributeError(f"module 'cgb' has no attribute {name!r}")
