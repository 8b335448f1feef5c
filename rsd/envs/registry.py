"""Your own environments: :func:`register` makes any Gymnasium env with ``Box`` observations and actions trainable
by every method, from Python and from the command line (docs/envs.md, "Your own environment").

An env is known by a name. It is one of the built-in envs (:data:`rsd.envs.ENV_NAMES`), a name given to
:func:`register`, a ``module:callable`` spec, which is imported and registered under that spec on first use, or a
name an installed package offers through the ``rsd.envs`` entry-point group (:data:`ENTRY_POINT_GROUP`).
A run folder records the name and the modules to import (``env`` and ``env_import`` in config.json), so
``rsd eval``, ``rsd video``, ``rsd.load`` and ``--resume`` rebuild the env in a new process without the script
that trained it.

What the training loop needs from an env beyond Gymnasium's API is the coordinates CoverCoords counts:
``coverage(obs, info)`` returns them for one step (1 or 2 values; one coordinate is counted on a line), and
``cell_size`` is the side of a counted cell. The wrapper :class:`CoverageInfo` puts them into ``info["xy"]``,
rescales the policy's actions from [-1, 1] to the env's action bounds, and refuses what cannot be trained on
(a non-``Box`` space, a coverage of the wrong shape or with NaN, an episode that terminates).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

#: ``coverage(obs, info) -> array [k]`` (k = 1 or 2): the coordinates CoverCoords counts for one step.
Coverage = Callable[[Any, dict[str, Any]], Any]
#: ``goals(seed) -> (states [G, obs] or None, coordinates [G, k])``: zero-shot goals and where each one lies
#: (states None: each goal state is the start observation with its first k values replaced by the coordinates).
Goals = Callable[[int], tuple[Any, Any]]


class EnvError(ValueError):
    """An env that cannot be registered or built, naming the env and what is wrong."""


def first_two(obs: Any, info: dict[str, Any]) -> NDArray[np.float64]:
    """The default coverage: the first two observation values."""
    return np.asarray(obs, dtype=np.float64).reshape(-1)[:2]


@dataclass(frozen=True)
class EnvSpec:
    """A registered env: how to make it, what CoverCoords counts on it, and what its evaluation scores. The
    built-in envs are registered the same way (``builtin=True``), so every env is one of these."""

    name: str
    #: A callable returning a ``gymnasium.Env``, or a Gymnasium id such as ``"HalfCheetah-v5"``.
    make: Callable[[], gymnasium.Env[Any, Any]] | str
    coverage: Coverage = first_two
    cell_size: float = 1.0
    #: The skill dimension ``skill_dim = 0`` (auto) resolves to; None: the user must give it.
    skill_dim: int | None = None
    #: Episode length the presets use (``max_path_length``); None: the preset's.
    max_path_length: int | None = None
    #: The module that called :func:`register` ("__main__" for a script, which a new process cannot import).
    origin: str = ""
    #: ``goals(seed) -> (states [G, obs], coordinates [G, k])``: goal states for zero-shot evaluation and the
    #: coverage coordinates of each; None: zero-shot goal reaching is skipped on this env.
    goals: Goals | None = None
    #: A goal counts as reached within this distance of its coordinates (default: ``cell_size``).
    goal_threshold: float | None = None
    #: The tasks the env reports as completed (``env.unwrapped.tasks_done``, one bool per task, set since the
    #: last reset): the kitchen's. An env with tasks is scored by the tasks its skills complete instead of
    #: CoverCoords (it has no floor to cover).
    tasks: tuple[str, ...] = ()
    #: One of rsd's own envs (:data:`rsd.envs.ENV_NAMES`): a ``D4RLFrameEnv`` that reports ``info["xy"]`` itself,
    #: stepped by the batched MuJoCo collector, its sizes known without building it (``dims``).
    builtin: bool = False
    #: (observation size, action size) of a built-in env, known without building it; None for a user env.
    dims: tuple[int, int] | None = None

    def goal_list(self, seed: int) -> tuple[NDArray[np.float32] | None, NDArray[np.float64]]:
        """The goals of ``goals(seed)``, checked: states [G, obs] (float32, or None for "the start observation
        with the goal's coordinates in its first values") and coordinates [G, 2] (a single coordinate padded with
        0, as ``info["xy"]`` is); EnvError naming the env for a wrong shape or NaN."""
        if self.goals is None:
            raise EnvError(f"env {self.name!r} has no goals (register it with goals=...)")
        try:
            raw_states, raw_coords = self.goals(seed)
            coords = np.asarray(raw_coords, np.float64)
            states = None if raw_states is None else np.asarray(raw_states, np.float32)
        except Exception as err:
            raise EnvError(f"env {self.name!r}: goals({seed}) failed: {type(err).__name__}: {err}") from err
        if coords.ndim == 1:
            coords = coords[:, None]
        if coords.ndim != 2 or not len(coords) or coords.shape[1] not in (1, 2) or (
                states is not None and (states.ndim != 2 or len(states) != len(coords))):
            raise EnvError(f"env {self.name!r}: goals must return states [G, obs] (or None) and coordinates "
                           f"[G, 1 or 2] with G >= 1; got shapes {None if states is None else states.shape} and "
                           f"{coords.shape}")
        if states is None and coords.shape[1] != 2:
            raise EnvError(f"env {self.name!r}: goals without states (None: the start observation with its first two "
                           f"values replaced) need 2 coordinates per goal; got shape {coords.shape}")
        if not (np.isfinite(coords).all() and (states is None or np.isfinite(states).all())):
            raise EnvError(f"env {self.name!r}: goals returned a non-finite state or coordinate")
        if coords.shape[1] == 1:
            coords = np.concatenate([coords, np.zeros_like(coords)], axis=1)
        return states, coords

    @property
    def threshold(self) -> float:
        """The distance within which a goal counts as reached."""
        return self.cell_size if self.goal_threshold is None else self.goal_threshold

    def build(self) -> gymnasium.Env[Any, Any]:
        try:
            env = gymnasium.make(self.make) if isinstance(self.make, str) else self.make()
        except EnvError:
            raise
        except Exception as err:  # a user's constructor: any failure is reported with the env's name
            raise EnvError(f"env {self.name!r}: making it failed: {type(err).__name__}: {err}") from err
        if not isinstance(env, gymnasium.Env):
            raise EnvError(f"env {self.name!r}: make() must return a gymnasium.Env, got {type(env).__name__}")
        return env


#: Every env known by name: the built-in envs (registered when :mod:`rsd.envs` is imported) and the users'.
_REGISTERED: dict[str, EnvSpec] = {}


def _positive_number(value: Any) -> bool:
    """A finite int or float > 0 (not a bool)."""
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value) and value > 0


def register(name: str, make: Callable[[], gymnasium.Env[Any, Any]] | str, *, coverage: Coverage | None = None,
             cell_size: float = 1.0, skill_dim: int | None = None, max_path_length: int | None = None,
             goals: Goals | None = None, goal_threshold: float | None = None) -> EnvSpec:
    """Make env ``name`` known to rsd (``rsd train --env NAME`` after ``--import`` of the registering module,
    ``make_config(..., env=NAME)``).

    ``make``: a callable returning a ``gymnasium.Env`` with 1-D ``Box`` observations and a ``Box`` action space
    with finite bounds, or a Gymnasium id. ``coverage(obs, info)``: the 1 or 2 coordinates CoverCoords counts
    (default: the first two observation values), counted in cells of side ``cell_size``. ``skill_dim``: what
    ``skill_dim = 0`` (auto) means on this env. ``max_path_length``: the episode length presets use.
    ``goals(seed)``: goal states [G, obs] (or None: the start observation with its first values replaced by the
    goal's coordinates) and their coverage coordinates [G, k] for zero-shot goal reaching (a goal is reached
    within ``goal_threshold``, default ``cell_size``, of its coordinates); without it zero-shot evaluation is
    skipped. A name that is already registered, or a built-in name, is refused."""
    origin = str(sys._getframe(1).f_globals.get("__name__", ""))
    return _add(_checked(name, make, coverage=coverage, cell_size=cell_size, skill_dim=skill_dim,
                         max_path_length=max_path_length, goals=goals, goal_threshold=goal_threshold, tasks=(),
                         origin=origin))


def register_builtin(name: str, gym_id: str, dims: tuple[int, int], *, goals: Goals | None = None,
                     goal_threshold: float | None = None, tasks: tuple[str, ...] = ()) -> EnvSpec:
    """Register one of rsd's own envs (:mod:`rsd.envs` does, for each of :data:`rsd._gym_ids.BUILTIN_ENVS`):
    the checks and the table of :func:`register`, with what only a built-in env has (its Gymnasium id under
    ``rsd/``, its sizes, and the kitchen's ``tasks``, scored by rsd.evaluation.kitchen in place of CoverCoords)."""
    spec = _checked(name, gym_id, coverage=None, cell_size=1.0, skill_dim=None, max_path_length=None, goals=goals,
                    goal_threshold=goal_threshold, tasks=tasks, origin="rsd.envs")
    return _add(dataclasses.replace(spec, builtin=True, dims=dims))


def _checked(name: str, make: Any, *, coverage: Any, cell_size: Any, skill_dim: Any, max_path_length: Any,
             goals: Any, goal_threshold: Any, tasks: Any, origin: str) -> EnvSpec:
    """The registration ``register`` describes, every argument checked; EnvError naming the env otherwise."""
    if not isinstance(name, str) or not name.strip() or any(c in name for c in "/\\\n") or name != name.strip():
        raise EnvError(f"env name must be a non-empty string without slashes or surrounding spaces; got {name!r}")
    if name in _REGISTERED:
        if _REGISTERED[name].builtin:
            raise EnvError(f"env {name!r} is built in; register your env under another name")
        raise EnvError(f"env {name!r} is already registered")
    if not (callable(make) or isinstance(make, str)):
        raise EnvError(f"env {name!r}: make must be a callable or a Gymnasium id, got {type(make).__name__}")
    if coverage is not None and not callable(coverage):
        raise EnvError(f"env {name!r}: coverage must be callable, got {type(coverage).__name__}")
    if not _positive_number(cell_size):
        raise EnvError(f"env {name!r}: cell_size must be a finite number > 0, got {cell_size!r}")
    if goals is not None and not callable(goals):
        raise EnvError(f"env {name!r}: goals must be callable, got {type(goals).__name__}")
    if goal_threshold is not None and not _positive_number(goal_threshold):
        raise EnvError(f"env {name!r}: goal_threshold must be a finite number > 0, got {goal_threshold!r}")
    for field, value in (("skill_dim", skill_dim), ("max_path_length", max_path_length)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise EnvError(f"env {name!r}: {field} must be a positive int or None, got {value!r}")
    if isinstance(tasks, str) or not isinstance(tasks, (tuple, list)) \
            or not all(isinstance(t, str) and t for t in tasks) or len(set(tasks)) != len(tasks):
        raise EnvError(f"env {name!r}: tasks must be a tuple of distinct non-empty names, got {tasks!r}")
    return EnvSpec(name, make, coverage=coverage or first_two, cell_size=float(cell_size), skill_dim=skill_dim,
                   max_path_length=max_path_length, origin=origin, goals=goals,
                   goal_threshold=None if goal_threshold is None else float(goal_threshold), tasks=tuple(tasks))


def _add(spec: EnvSpec) -> EnvSpec:
    _REGISTERED[spec.name] = spec
    return spec


def unregister(name: str) -> None:
    """Forget a registered env (tests, notebooks); built-in envs cannot be removed."""
    if name in _REGISTERED and not _REGISTERED[name].builtin:
        del _REGISTERED[name]


def builtin_names() -> tuple[str, ...]:
    """The built-in envs' names, in their registration order."""
    return tuple(name for name, spec in _REGISTERED.items() if spec.builtin)


def is_spec(name: str) -> bool:
    """Whether ``name`` has the form ``module:callable``."""
    module, sep, attr = name.partition(":")
    return bool(sep) and bool(module) and bool(attr) and "/" not in name


def import_modules(modules: str) -> None:
    """Import the comma-separated ``modules`` (a run's ``env_import``), each registering its envs; EnvError
    naming a module that cannot be imported."""
    for module in (m.strip() for m in modules.split(",")):
        if not module:
            continue
        try:
            importlib.import_module(module)
        except Exception as err:
            raise EnvError(f"cannot import {module!r} (it registers the run's env or method): {type(err).__name__}: "
                           f"{err}") \
                from err


def lookup(name: str) -> EnvSpec | None:
    """The registration of env ``name``: built in, registered, a ``module:callable`` spec (imported and registered
    now) or offered by an installed package. None for a name that is none of these."""
    if name in _REGISTERED:
        return _REGISTERED[name]
    if not is_spec(name):
        return _from_entry_point(name)
    module, _, attr = name.partition(":")
    try:
        target: Any = importlib.import_module(module)
        for part in attr.split("."):
            target = getattr(target, part)
    except Exception as err:
        raise EnvError(f"env {name!r}: cannot import {attr!r} from {module!r}: {type(err).__name__}: {err}") \
            from err
    if isinstance(target, EnvSpec):  # a module may expose a ready registration
        _REGISTERED[name] = target
        return target
    if not callable(target):
        raise EnvError(f"env {name!r}: {name} is not callable")
    return register(name, target)


#: The entry-point group through which an installed package offers envs: ``name = "module:attr"``, where
#: ``attr`` is a ``make`` callable or a ready :class:`EnvSpec` (docs/envs.md, "Your own environment").
ENTRY_POINT_GROUP = "rsd.envs"


def _from_entry_point(name: str) -> EnvSpec | None:
    """The env ``name`` an installed package offers through :data:`ENTRY_POINT_GROUP`, registered now; None when
    no package offers it."""
    from importlib.metadata import entry_points

    found = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
    if not found:
        return None
    if len({ep.value for ep in found}) > 1:
        raise EnvError(f"env {name!r} is offered by several installed packages ({', '.join(ep.value for ep in found)})"
                       f"; uninstall all but one, or register it under another name")
    entry = found[0]
    try:
        target = entry.load()
    except Exception as err:
        raise EnvError(f"env {name!r}: cannot load its entry point {entry.value!r} ({ENTRY_POINT_GROUP}): "
                       f"{type(err).__name__}: {err}") from err
    if name in _REGISTERED:  # importing the module registered it
        return _REGISTERED[name]
    if isinstance(target, EnvSpec):
        spec = dataclasses.replace(target, name=name, origin=target.origin or entry.module)
    elif callable(target):
        spec = dataclasses.replace(register(name, target), origin=entry.module)
    else:
        raise EnvError(f"env {name!r}: its entry point {entry.value!r} ({ENTRY_POINT_GROUP}) is neither callable "
                       f"nor an rsd.envs.EnvSpec")
    _REGISTERED[name] = spec
    return spec


class CoverageInfo(gymnasium.Wrapper[NDArray[np.float32], NDArray[np.float32], Any, Any]):
    """A user env as rsd trains it: actions in [-1, 1]^A rescaled to the env's bounds, observations as float32,
    ``info["xy"]`` the coverage coordinates (one coordinate padded with 0), and a clear error where the env
    cannot be trained on."""

    def __init__(self, env: gymnasium.Env[Any, Any], spec: EnvSpec) -> None:
        super().__init__(env)
        self.rsd_spec = spec
        name = spec.name
        obs_space, act_space = env.observation_space, env.action_space
        if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 1:
            raise EnvError(f"env {name!r}: observations must be a 1-D gymnasium.spaces.Box, got {obs_space}")
        if not isinstance(act_space, spaces.Box) or len(act_space.shape) != 1:
            raise EnvError(f"env {name!r}: actions must be a 1-D gymnasium.spaces.Box, got {act_space}")
        low, high = np.asarray(act_space.low, np.float64), np.asarray(act_space.high, np.float64)
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(high > low)):
            raise EnvError(f"env {name!r}: the action bounds must be finite with high > low, got {act_space}")
        self._low, self._scale = low, (high - low) / 2.0
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=obs_space.shape, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=act_space.shape, dtype=np.float32)
        self._step = 0

    def _xy(self, obs: Any, info: dict[str, Any]) -> NDArray[np.float64]:
        name = self.rsd_spec.name
        try:
            value = np.asarray(self.rsd_spec.coverage(obs, info), dtype=np.float64).reshape(-1)
        except Exception as err:
            raise EnvError(f"env {name!r}: coverage(obs, info) failed: {type(err).__name__}: {err}") from err
        if value.shape not in ((1,), (2,)):
            raise EnvError(f"env {name!r}: coverage(obs, info) must return 1 or 2 values, got shape {value.shape}")
        if not np.all(np.isfinite(value)):
            raise EnvError(f"env {name!r}: coverage(obs, info) returned a non-finite value {value.tolist()}")
        return value if value.shape == (2,) else np.array([value[0], 0.0])

    def _obs(self, obs: Any) -> NDArray[np.float32]:
        out = np.asarray(obs, dtype=np.float32).reshape(self.observation_space.shape)
        if not np.all(np.isfinite(out)):
            raise EnvError(f"env {self.rsd_spec.name!r}: a non-finite observation at step {self._step}")
        return out

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[NDArray[np.float32], dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._step = 0
        info = {**info, "xy": self._xy(obs, info)}
        return self._obs(obs), info

    def step(self, action: Any) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        scaled = (self._low + (a + 1.0) * self._scale).astype(self.env.action_space.dtype)
        obs, reward, terminated, truncated, info = self.env.step(scaled)
        self._step += 1
        if terminated:
            raise EnvError(
                f"env {self.rsd_spec.name!r} terminated its episode at step {self._step}: skill discovery trains on "
                "paths of a fixed length; make the env continuing (e.g. Gymnasium's MuJoCo envs with "
                "terminate_when_unhealthy=False)")
        info = {**info, "xy": self._xy(obs, info)}
        return self._obs(obs), float(reward), False, bool(truncated), info


def make_user_env(spec: EnvSpec, seed: int | None, max_episode_steps: int) -> gymnasium.Env[Any, Any]:
    """``spec``'s env wrapped as rsd trains it (:class:`CoverageInfo`), truncated after ``max_episode_steps``,
    its generator seeded with ``seed`` (a first ``reset(seed=...)``; later resets continue that stream)."""
    inner = spec.build()
    # The inner env's own time limit must not end a path before rsd's: rsd truncates at max_episode_steps.
    while isinstance(inner, gymnasium.wrappers.TimeLimit):
        inner = inner.env
    env: gymnasium.Env[Any, Any] = gymnasium.wrappers.TimeLimit(CoverageInfo(inner, spec), max_episode_steps)
    if seed is not None:
        env.reset(seed=seed)
    return env


@functools.lru_cache(maxsize=64)
def user_env_dims(spec: EnvSpec) -> tuple[int, int]:
    """(observation size, action size) of ``spec``'s env, built once per registration and closed (the memory
    check and ``rsd.load`` ask for both sizes; building a user's env can be slow)."""
    env = CoverageInfo(spec.build(), spec)
    try:
        return int(env.observation_space.shape[0]), int(env.action_space.shape[0])  # type: ignore[index]
    finally:
        env.close()
