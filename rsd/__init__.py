"""rsd: Regret-aware Skill Discovery (ICML 2025) and its baselines, with a Rust core.

The compiled core lives in :mod:`rsd._core` (replay buffer, seen-state KD-tree, skill population,
coverage grid); environments, networks, training and analysis are Python.
"""

from rsd._core import CoverageGrid, Population, SeenBuffer, TransitionBuffer

__version__ = "0.1.0"

__all__ = ["CoverageGrid", "Population", "SeenBuffer", "TransitionBuffer", "__version__"]
