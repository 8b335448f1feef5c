"""Type stubs for the compiled core `rsd._core` (checked against the module by `make stubtest`)."""

from os import PathLike
from typing import final

import numpy as np
import numpy.typing as npt

__version__: str
__all__ = ["CoverageGrid", "Population", "SeenBuffer", "TransitionBuffer", "__version__"]

_FloatArray = npt.NDArray[np.float32] | npt.NDArray[np.float64]

@final
class TransitionBuffer:
    """FIFO replay ring of transitions; each slot is one contiguous f32 row, s0 stored once per path."""

    def __new__(cls, capacity: int, obs_dim: int, action_dim: int, skill_dim: int, seed: int = 0) -> TransitionBuffer: ...
    def add_path(
        self, obs: _FloatArray, next_obs: _FloatArray, actions: _FloatArray, skills: _FloatArray, dones: npt.NDArray[np.generic]
    ) -> None:
        """Append one path: obs/next_obs [T, obs_dim], actions [T, action_dim], skills [T, skill_dim] or
        [skill_dim], dones [T] or [T, 1] (float or bool). s0 of every transition is obs[0]."""
    def add_paths(
        self, obs: _FloatArray, next_obs: _FloatArray, actions: _FloatArray, skills: _FloatArray, dones: npt.NDArray[np.generic]
    ) -> None:
        """Append B paths of equal length: every argument with a leading [B, T] (skills may be [B, skill_dim])."""
    def sample(self, batch_size: int) -> dict[str, npt.NDArray[np.float32]]:
        """Uniform with replacement: obs, next_obs, actions, skills, s0 [batch, ·] and dones [batch]."""
    def get(self, indices: npt.NDArray[np.integer]) -> dict[str, npt.NDArray[np.float32]]:
        """The transitions at the given slot indices, as `sample` returns them."""
    def age_order(self, slot: int) -> int:
        """Position of a slot in FIFO order (0 = oldest)."""
    def __len__(self) -> int: ...
    @property
    def capacity(self) -> int: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    @property
    def skill_dim(self) -> int: ...
    @property
    def paths_added(self) -> int: ...
    @property
    def nbytes(self) -> int: ...
    def rng_state(self) -> list[int]: ...
    def set_rng_state(self, state: list[int] | tuple[int, int, int, int]) -> None: ...
    def clear(self) -> None: ...
    def save(self, path: str | PathLike[str]) -> None:
        """Write contents, FIFO position and RNG state atomically (temporary file + rename)."""
    @staticmethod
    def load(path: str | PathLike[str]) -> TransitionBuffer:
        """Read a file written by `save`; truncated, corrupt or foreign files raise ValueError."""

@final
class CoverageGrid:
    """CoverCoords: distinct cells (floor(x / bin_size), floor(y / bin_size)) visited."""

    def __new__(cls, bin_size: float = 1.0) -> CoverageGrid: ...
    @property
    def bin_size(self) -> float: ...
    def add(self, xy: _FloatArray) -> int:
        """Mark the cells of xy [N, 2]; returns how many were new."""
    def count(self) -> int: ...
    def __len__(self) -> int: ...
    def cells(self) -> npt.NDArray[np.int64]:
        """Visited cells as int64 [K, 2], sorted."""
    def clear(self) -> None: ...
    def union(self, other: CoverageGrid) -> None: ...
    def copy(self) -> CoverageGrid: ...
    def to_dict(self) -> dict[str, object]: ...
    @staticmethod
    def from_dict(d: dict[str, object]) -> CoverageGrid: ...

# ---- SeenBuffer ----
@final
class SeenBuffer: ...

# ---- Population ----
@final
class Population: ...
