"""roser_lib: SAC and the ROSER components (OS, R, R-star, ER, U2P), as the book teaches them.

Public entry point used by the chapters::

    from roser_lib import make_env, preset, train
    run = train(preset("sac", "demo", env="gym:Pendulum-v1", seed=0))
"""
from __future__ import annotations

from importlib import import_module

__version__ = "0.1.0"

# Lazy exports: `import roser_lib` stays cheap; simulators and torch load on first use.
_EXPORTS = {
    "make_env": "envs", "list_envs": "envs",
    "preset": "presets", "Config": "config", "diff": "config", "PRESETS": "presets",
    "train": "trainer", "load_run": "trainer", "Run": "trainer", "load_agent": "policy",
    "run_mode": "mode",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module 'roser_lib' has no attribute {name!r}")
