"""The random streams of a run: one independent seed per use, derived from the run's seed.

Training and evaluation both derive their seeds here, so a stream's use never shifts another's and nearby
run seeds share no stream.
"""

from __future__ import annotations

import numpy as np

#: Seed offsets of the independent random streams.
ENV_STREAM, GENERATOR_STREAM, BUFFER_STREAM, PRIOR_STREAM, REGRET_S0_STREAM, EVAL_STREAM = 0, 1, 2, 3, 4, 5


def stream_seed(seed: int, stream: int) -> int:
    """A 32-bit seed for stream `stream` of run seed `seed`; runs with nearby seeds share no stream."""
    return int(np.random.SeedSequence([seed, stream]).generate_state(1)[0])
