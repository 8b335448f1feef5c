"""Type stubs for the compiled core `rsd._core` (checked against the module by `make stubtest`)."""

from collections.abc import Sequence
from os import PathLike
from typing import Any, ClassVar, final

import numpy as np
import numpy.typing as npt

__version__: str
__all__ = ["CoverageGrid", "Population", "SeenBuffer", "TransitionBuffer", "__version__"]

_FloatArray = npt.NDArray[np.float32] | npt.NDArray[np.float64]

@final
class TransitionBuffer:
    """FIFO replay ring of transitions; each slot is one contiguous row (f32 columns; observations f32, or one byte
    per value with ``obs_dtype="uint8"`` for pixels), s0 stored once per path."""

    #: The keys of the dicts `sample` and `get` return, in order.
    FIELDS: ClassVar[tuple[str, str, str, str, str, str]]
    def __new__(
        cls, capacity: int, obs_dim: int, action_dim: int, skill_dim: int, seed: int = 0, obs_dtype: str = "float32"
    ) -> TransitionBuffer:
        """``obs_dtype``: "float32", or "uint8" (observations are whole numbers 0..255, such as pixels: given as
        uint8 arrays or as floats with those values; sampled as uint8)."""
    def add_path(
        self, obs: _FloatArray, next_obs: _FloatArray, actions: _FloatArray, skills: _FloatArray, dones: npt.NDArray[np.generic]
    ) -> None:
        """Append one path: obs/next_obs [T, obs_dim], actions [T, action_dim], skills [T, skill_dim] or
        [skill_dim], dones [T] or [T, 1] (float or bool). s0 of every transition is obs[0]."""
    def add_paths(
        self, obs: _FloatArray, next_obs: _FloatArray, actions: _FloatArray, skills: _FloatArray, dones: npt.NDArray[np.generic]
    ) -> None:
        """Append B paths of equal length: every argument with a leading [B, T] (skills may be [B, skill_dim])."""
    def sample(self, batch_size: int) -> dict[str, npt.NDArray[np.float32] | npt.NDArray[np.uint8]]:
        """Uniform with replacement: obs, next_obs, actions, skills, s0 [batch, ·] and dones [batch] (obs, next_obs
        and s0 in the buffer's ``obs_dtype``, the rest float32).
        MemoryError naming the bytes when the batch cannot fit in the machine's memory."""
    def get(self, indices: npt.NDArray[np.integer]) -> dict[str, npt.NDArray[np.float32] | npt.NDArray[np.uint8]]:
        """The transitions at the given slot indices, as `sample` returns them."""
    def age_order(self, slot: int) -> int:
        """Position of a slot in FIFO order (0 = oldest)."""
    def __len__(self) -> int: ...
    @property
    def capacity(self) -> int: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def obs_dtype(self) -> str: ...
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
        """Write contents, FIFO position and RNG state atomically (temporary file + rename). A path that exists
        and is not a regular file (a folder, a link, a device) is refused with ValueError; OS failures raise the
        matching OSError subclass."""
    @staticmethod
    def load(path: str | PathLike[str]) -> TransitionBuffer:
        """Read a file written by `save`; truncated, corrupt or foreign files (and non-regular files such as a
        FIFO) raise ValueError, a missing file FileNotFoundError. The header is checked against the file's
        length and checksum before the buffer's capacity is allocated (MemoryError if it cannot be)."""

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
class SeenBuffer:
    """Points in representation space with exact nearest-neighbour and max-Gaussian-density queries.

    An exact KD-tree (rebuilt lazily on the first query after `extend`/`clear`) answers every query
    exactly as a brute-force scan would; exact ties go to the lowest insertion index, like numpy's
    first-occurrence argmin/argmax. The GIL is released around tree building and queries.
    """

    def __new__(cls, dim: int) -> SeenBuffer:
        """An empty buffer of `dim`-dimensional points; `dim` must be > 0 (else ValueError)."""
    def extend(self, points: npt.NDArray[np.floating]) -> None:
        """Append points of shape [N, dim] (float32 or float64, finite); N = 0 is a no-op.

        TypeError for a non-array or a non-float dtype; ValueError for a wrong shape or NaN/inf.
        """
    def clear(self) -> None:
        """Remove all points."""
    def __len__(self) -> int: ...
    @property
    def dim(self) -> int:
        """Dimension of the points."""
    def points(self) -> npt.NDArray[np.float64]:
        """A float64 copy of all points, shape [N, dim], in insertion order."""
    def nearest(
        self, queries: npt.NDArray[np.floating]
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
        """For each query row of [M, dim]: (index of the nearest point, Euclidean distance), both [M].

        ValueError if the buffer is empty.
        """
    def argmax_log_prob(
        self,
        means: npt.NDArray[np.floating],
        stds: npt.NDArray[np.floating],
        chunks: int | None = None,
    ) -> npt.NDArray[np.int64]:
        """Index of the point of highest density under each diagonal Gaussian N(mean, diag(std²)).

        `means`, `stds`: [M, dim], same shape, stds finite and > 0. Returns int64 [M]. With
        `chunks = k` (the authors' chunked maximum, docs/reference.md §7.3): the first (N // k) * k points in
        insertion order are split into k contiguous chunks of N // k points and each chunk gets its
        own argmax (a global buffer index); returns int64 [M, k]. ValueError for an empty buffer,
        k < 1 or k > N, stds <= 0 or non-finite, and shape mismatches.
        """
    def max_log_prob(
        self,
        means: npt.NDArray[np.floating],
        stds: npt.NDArray[np.floating],
        chunks: int | None = None,
    ) -> npt.NDArray[np.float64]:
        """max over points of log N(x; m, s) = -1/2 Σ((x-m)/s)² - Σ ln s - (d/2) ln 2π, float64 [M]
        (or [M, k] with `chunks = k`, see `argmax_log_prob`)."""

# ---- Population ----
@final
class Population:
    """The skill-generator population P_z of RSD: diagonal-Gaussian components N(m_j, diag(s_j^2))
    (m_j = tanh(mu_j) of a trained generator) with stable integer ids (monotonic, never reused) and
    mixture weights. Weights become uniform after every add/remove (the authors' ``p_win``)."""

    def __new__(
        cls, dim: int, max_size: int, dedup_threshold: float = 0.1, min_weight_factor: float = 0.1
    ) -> Population: ...
    def add(
        self, mean: npt.ArrayLike, std: npt.ArrayLike, generator_mean: npt.ArrayLike | None = None
    ) -> int | None:
        """Add a component (``mean``, ``std``: 1-D, length ``dim``, std > 0). Returns its new id, or
        None when some member's mean is closer than ``dedup_threshold`` (Euclidean, strict ``<``).
        ``generator_mean``: the pre-tanh mean mu_j of the generator that proposed it (default
        ``mean``), kept with the member. Raises ValueError when the population is full. Weights
        become uniform."""
    def remove(self, id: int) -> None:
        """Remove the member with this id (ValueError if unknown). Weights become uniform."""
    def remove_lowest(self, scores: npt.ArrayLike) -> int:
        """Remove and return the id of the member with the lowest score (``scores`` aligned with
        ``ids()``; ties go to the earliest member). Weights become uniform."""
    def set_weights_from_scores(self, scores: npt.ArrayLike) -> None:
        """Weights p = softmax(scores), floored at ``min_weight_factor / max_size`` (the configured
        max_size), renormalised."""
    def set_weights(self, weights: npt.ArrayLike) -> None:
        """Set the mixture weights directly (non-negative, not all zero); renormalised to sum 1."""
    def means(self) -> npt.NDArray[np.float64]:
        """Component means, float64 [K, dim]."""
    def stds(self) -> npt.NDArray[np.float64]:
        """Component standard deviations, float64 [K, dim]."""
    def generator_means(self) -> npt.NDArray[np.float64]:
        """Each member's generator mean (``add``'s ``generator_mean``), float64 [K, dim]."""
    def weights(self) -> npt.NDArray[np.float64]:
        """Mixture weights, float64 [K], summing to 1."""
    def ids(self) -> npt.NDArray[np.int64]:
        """Member ids in row order, int64 [K]."""
    def __len__(self) -> int: ...
    @property
    def dim(self) -> int: ...
    @property
    def max_size(self) -> int: ...
    @property
    def dedup_threshold(self) -> float: ...
    @property
    def min_weight_factor(self) -> float: ...
    @property
    def next_id(self) -> int:
        """The id the next successful ``add`` will return (ids are never reused)."""
    def log_prob(self, z: _FloatArray) -> npt.NDArray[np.float64]:
        """Log-density of the weighted mixture at ``z`` (float32/float64 [N, dim]), float64 [N]."""
    def component_log_prob(self, z: _FloatArray) -> npt.NDArray[np.float64]:
        """Unweighted component log-densities log N_j(z_i), float64 [N, K]."""
    def sample(
        self, n: int, seed: int, clamp: tuple[float, float] | Sequence[float] | None = (-1.0, 1.0)
    ) -> npt.NDArray[np.float64]:
        """``n`` mixture samples, float64 [n, dim], each coordinate clipped to ``clamp`` (None
        disables). Same seed (0 <= seed < 2**64) -> same samples."""
    def sample_with_components(
        self, n: int, seed: int, clamp: tuple[float, float] | Sequence[float] | None = (-1.0, 1.0)
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
        """Like ``sample`` (the same points), plus the row index in ``ids()`` of each point's
        component, int64 [n]."""
    def entropy(self, n_samples: int, seed: int) -> float:
        """Monte-Carlo entropy -mean log p(z) over ``n_samples`` unclamped mixture samples."""
    def uniform_entropy(self, n_samples: int, seed: int) -> float:
        """``entropy`` of the mixture with equal weights; the population's own weights are left unchanged."""
    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable snapshot (plain lists/floats/ints) with ``"format": "rsd.Population"``
        and ``"version": 2``."""
    @staticmethod
    def from_dict(d: dict[str, Any]) -> Population:
        """Rebuild from ``to_dict()`` output; ValueError naming the bad key otherwise. A version-1
        snapshot (no ``generator_means``) reads with each member's generator mean = its mean."""
    def __reduce__(self) -> tuple[Any, ...]: ...
