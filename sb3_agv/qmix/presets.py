"""The paper's ablation arms that ``QMIX.from_preset`` builds, read from :mod:`sb3_agv.methods`.

An arm fixes two things that must agree: the env's distance reward term (``reward_distance``,
an env setting) and the guided action selection (``guided_exploration``, a model setting),
plus the algorithm (QMIX, or VDN for its sum mixer). The facts live in the project's one
method registry; this module only checks a request against them.
"""

from __future__ import annotations

from os import PathLike
from types import MappingProxyType
from typing import Any, Mapping, Optional, TypeVar

from sb3_agv.envs.grid import GridMap
from sb3_agv.envs.layouts import Layout
from sb3_agv.envs.warehouse import WarehouseEnv, make_env
from sb3_agv.methods import METHODS, QMIX_FAMILY, Method

Model = TypeVar("Model")

#: The arms by name (the QMIX family of :data:`sb3_agv.methods.METHODS`, in the paper's order).
ABLATION_ARMS: Mapping[str, Method] = MappingProxyType({name: METHODS[name] for name in QMIX_FAMILY})


class PresetMismatchError(ValueError):
    """A preset was combined with an env or an argument that contradicts it."""


def ablation_arm(name: str) -> Method:
    """The arm called ``name``.

    Raises:
        ValueError: for a name outside :data:`ABLATION_ARMS`.
    """
    if name not in ABLATION_ARMS:
        raise ValueError(f"unknown preset {name!r}; expected one of {', '.join(ABLATION_ARMS)}")
    return ABLATION_ARMS[name]


def arm_overrides(arm: Method, overrides: dict[str, Any]) -> dict[str, Any]:
    """Constructor arguments for ``arm``: ``overrides`` with ``guided_exploration`` fixed.

    Raises:
        PresetMismatchError: if an override sets another ``guided_exploration`` or mixer.
    """
    if overrides.get("guided_exploration", arm.guided_exploration) != arm.guided_exploration:
        raise PresetMismatchError(f"preset {arm.name!r} fixes guided_exploration={arm.guided_exploration}")
    mixer = (overrides.get("policy_kwargs") or {}).get("mixer")
    expected_mixer = "vdn" if arm.algorithm == "VDN" else "qmix"
    if mixer is not None and mixer != expected_mixer:
        raise PresetMismatchError(f"preset {arm.name!r} uses the {expected_mixer} mixer, policy_kwargs asks for {mixer!r}")
    return {**overrides, "guided_exploration": arm.guided_exploration}


def arm_env(arm: Method, env: Any, env_kwargs: Optional[dict[str, Any]], seed: Optional[int]) -> Any:
    """``env`` built with the arm's ``reward_distance`` when it is what ``make_env`` accepts, else unchanged.

    Raises:
        PresetMismatchError: if ``env_kwargs`` asks for another ``reward_distance``.
        ValueError: if ``env_kwargs`` is given with an env that is already built.
    """
    if isinstance(env, (str, PathLike, GridMap, Layout)):
        env_kwargs = dict(env_kwargs or {})
        if env_kwargs.get("reward_distance", arm.reward_distance) != arm.reward_distance:
            raise PresetMismatchError(
                f"preset {arm.name!r} needs reward_distance={arm.reward_distance!r}, env_kwargs asks for "
                f"{env_kwargs['reward_distance']!r}"
            )
        env_kwargs["reward_distance"] = arm.reward_distance
        env_kwargs.setdefault("seed", seed)
        return make_env(env, **env_kwargs)
    if env_kwargs:
        raise ValueError("env_kwargs only applies when env is a layout name, a map path, a GridMap or a Layout")
    return env


def check_arm_env(arm: Method, env: WarehouseEnv) -> None:
    """Check that a model's env trains with the arm's reward distance.

    Raises:
        PresetMismatchError: if it does not.
    """
    if env.reward_distance != arm.reward_distance:
        raise PresetMismatchError(
            f"preset {arm.name!r} ({arm.label}) needs an env with reward_distance={arm.reward_distance!r}, "
            f"this env has {env.reward_distance!r}; build it with make_env(..., reward_distance={arm.reward_distance!r}) "
            "or pass a layout name and let from_preset build it"
        )


def build_arm(
    cls: type[Model],
    algorithms: Mapping[str, type],
    preset: str,
    env: Any,
    env_kwargs: Optional[dict[str, Any]],
    overrides: dict[str, Any],
) -> Model:
    """The body of ``QMIX.from_preset``: the model of arm ``preset``, built by its class in
    ``algorithms`` (algorithm name -> class), which must be ``cls`` or a subclass.

    Raises:
        PresetMismatchError: if ``cls`` cannot build the arm, or the env or an override
            contradicts it.
        ValueError: unknown preset name.
    """
    arm = ablation_arm(preset)
    algorithm = algorithms[arm.algorithm]
    if not issubclass(algorithm, cls):
        raise PresetMismatchError(f"preset {preset!r} builds {arm.algorithm}, which {cls.__name__} cannot be")
    overrides = arm_overrides(arm, overrides)
    policy = overrides.pop("policy", "QMixPolicy")
    model = algorithm(policy, arm_env(arm, env, env_kwargs, seed=overrides.get("seed")), **overrides)
    check_arm_env(arm, model.env.envs[0])
    return model
