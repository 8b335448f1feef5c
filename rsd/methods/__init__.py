"""Skill-discovery methods behind one interface (:class:`rsd.methods.base.Method`), chosen by name.

The built-in methods are :data:`METHODS`; :func:`register` adds your own under a new name (docs/library.md,
"Your own method"): a subclass of :class:`Method` in your module, which a run imports by naming the module in
``env_import`` (``rsd train --import``), as for your own env.
"""

from __future__ import annotations

import inspect
import re
from typing import Any

import torch

from rsd.config import METHODS, REGISTERED_METHODS
from rsd.methods.base import Method
from rsd.methods.dads import DADS
from rsd.methods.diayn import DIAYN
from rsd.methods.lsd import LSD
from rsd.methods.metra import METRA
from rsd.methods.rsd import RSD, RSDDiscrete

_CLASSES: dict[str, type[Method]] = {"rsd": RSD, "metra": METRA, "lsd": LSD, "diayn": DIAYN, "dads": DADS}
assert tuple(_CLASSES) == METHODS, "rsd.config.METHODS names the methods; each has its class here"


_REGISTERED = REGISTERED_METHODS  # by name, filled by register()
_NAME = re.compile(r"[a-z][a-z0-9_-]*")


def register(name: str, cls: type[Method]) -> None:
    """Make ``cls`` (a concrete subclass of :class:`Method` whose ``name`` is ``name``) trainable as method
    ``name``. It draws its skills from its :meth:`Method.prior_skills` and learns with the shared SAC; seeds
    trained together stack its SAC step, and its representation step when it declares ``stackable``
    (docs/library.md). ValueError or TypeError
    for a bad name or class, or a name already taken."""
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(f"a method name is lower-case letters, digits, '_' and '-', starting with a letter; got "
                         f"{name!r}")
    if name in _CLASSES:
        raise ValueError(f"{name!r} is a built-in method; register yours under another name")
    if not (inspect.isclass(cls) and issubclass(cls, Method)) or inspect.isabstract(cls):
        raise TypeError(f"method {name!r}: expected a subclass of rsd.methods.Method that implements every abstract "
                        f"method, got {cls!r}")
    if cls.name != name:
        raise ValueError(f"method {name!r}: its class's name attribute is {cls.name!r}; set name = {name!r} (the "
                         "name its checkpoints are stored under)")
    if name in _REGISTERED and _REGISTERED[name] is not cls:
        raise ValueError(f"method {name!r} is already registered (by {_REGISTERED[name].__module__}); unregister it "
                         "first")
    _REGISTERED[name] = cls


def unregister(name: str) -> None:
    """Forget a method :func:`register` added (KeyError for a name it did not add)."""
    if name in _CLASSES:
        raise ValueError(f"{name!r} is a built-in method and cannot be unregistered")
    del _REGISTERED[name]


def method_names() -> tuple[str, ...]:
    """The built-in methods, then the registered ones."""
    return (*METHODS, *_REGISTERED)


def make_method(
    name: str, cfg: Any, obs_dim: int, action_dim: int, skill_dim: int, device: torch.device | str
) -> Method:
    """The method called ``name`` (one of :func:`method_names`)."""
    cls = _CLASSES.get(name) or _REGISTERED.get(name)
    if cls is None:
        raise ValueError(f"unknown method {name!r}; expected one of {', '.join(method_names())}")
    if name == "rsd" and cfg.skill_type == "discrete":
        cls = RSDDiscrete
    return cls(cfg, obs_dim, action_dim, skill_dim, device)


__all__ = [
    "DADS",
    "DIAYN",
    "LSD",
    "METHODS",
    "METRA",
    "RSD",
    "RSDDiscrete",
    "Method",
    "make_method",
    "method_names",
    "register",
    "unregister",
]
