"""Environments: the mpe2 adapter, the numpy twin proven equal to it, and batched backends over both.

``TwinParallelEnv`` and its factory ``parallel_env`` (from ``pettingzoo_env``: the twin as a PettingZoo
ParallelEnv) are exported lazily, so importing the twin alone does not import PettingZoo.
"""

_PETTINGZOO_EXPORTS = ("TwinParallelEnv", "parallel_env")
__all__ = list(_PETTINGZOO_EXPORTS)


def __getattr__(name: str):
    if name in _PETTINGZOO_EXPORTS:
        from marlguard.generator.envs import pettingzoo_env

        return getattr(pettingzoo_env, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
