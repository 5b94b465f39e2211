"""Load a saved fleet model without knowing its class: the class is read from the SB3 zip."""

from __future__ import annotations

import json
import zipfile
from os import PathLike
from pathlib import Path
from typing import Any, Union


def load_model(path: Union[str, PathLike]) -> Any:
    """Load a QMIX, VDN or MAPPO model saved with ``model.save(path)``.

    A Stable-Baselines3 zip holds a JSON ``data`` entry with the model's attributes: QMIX and
    VDN models record their ``algorithm`` name there, and every model records the module of
    its ``policy_class``, which names the package (``sb3_agv.qmix`` or ``sb3_agv.mappo``)
    whose ``load`` restores it.

    Args:
        path: the ``.zip`` file (the suffix may be left out).

    Returns:
        The model, ready for :func:`sb3_agv.evaluation.evaluate` (it implements ``act``).

    Raises:
        ValueError: the file is missing, is not an SB3 model file, or holds a model that is
            not one of sb3-agv's fleet algorithms.
    """
    path = Path(path)
    if not path.exists() and path.with_suffix(".zip").exists():
        path = path.with_suffix(".zip")
    if not path.is_file():
        raise ValueError(f"model file {str(path)!r} does not exist")
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{path} is not a Stable-Baselines3 model file: {error}") from None
    policy = data.get("policy_class") if isinstance(data, dict) else None
    module = policy.get("__module__", "") if isinstance(policy, dict) else ""
    if data.get("algorithm") in ("QMIX", "VDN") or module.startswith("sb3_agv.qmix"):
        from sb3_agv.qmix import QMIX

        return QMIX.load(path)
    if module.startswith("sb3_agv.mappo"):
        from sb3_agv.mappo import MAPPO

        return MAPPO.load(path)
    raise ValueError(f"{path} holds a model with policy from {module or 'an unknown module'!r}, "
                     "not one of sb3-agv's QMIX, VDN or MAPPO")
