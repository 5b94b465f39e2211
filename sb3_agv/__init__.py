"""sb3-agv: multi-AGV path planning in warehouses, in the style of Stable-Baselines3.

``QMIX``, ``VDN`` and ``MAPPO`` are imported on first use, so ``import sb3_agv`` and the
warehouse world stay free of torch.
"""

from importlib import import_module

from sb3_agv.envs import make_env

__version__ = "0.1.0"

_LAZY = {"QMIX": "sb3_agv.qmix", "VDN": "sb3_agv.qmix", "MAPPO": "sb3_agv.mappo"}


def __getattr__(name):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'sb3_agv' has no attribute {name!r}")


__all__ = ["QMIX", "VDN", "MAPPO", "make_env", "__version__"]
