"""The core's objects can be shared between Python threads: reads run side by side, writes one at a time,
and no call fails with "Already borrowed"."""

from __future__ import annotations

import threading

import numpy as np

from rsd._core import CoverageGrid, Population, SeenBuffer, TransitionBuffer


def run_threads(targets) -> list[BaseException]:
    errors: list[BaseException] = []

    def wrap(fn):
        def go():
            try:
                fn()
            except BaseException as e:  # noqa: BLE001 - collected for the assertion
                errors.append(e)
        return go

    threads = [threading.Thread(target=wrap(t)) for t in targets]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not any(t.is_alive() for t in threads), "a thread hung"
    return errors


def test_concurrent_nearest_queries_all_succeed():
    buf = SeenBuffer(4)
    buf.extend(np.random.default_rng(0).normal(size=(20_000, 4)))
    queries = np.random.default_rng(1).normal(size=(16, 4))
    expected = buf.nearest(queries)
    results = []

    def query():
        for _ in range(300):
            results.append(buf.nearest(queries))

    assert run_threads([query] * 3) == []
    assert len(results) == 900 and all(np.array_equal(r[0], expected[0]) for r in results)


def test_sampling_while_another_thread_adds_paths():
    buf = TransitionBuffer(100_000, 3, 2, 2, seed=0)
    z = np.zeros((50, 3), np.float32)
    a, s, d = np.zeros((50, 2), np.float32), np.zeros(2, np.float32), np.zeros(50, np.float32)
    buf.add_path(z, z, a, s, d)

    def add():
        for _ in range(200):
            buf.add_path(z, z, a, s, d)

    def sample():
        for _ in range(300):
            assert buf.sample(256)["obs"].shape == (256, 3)

    assert run_threads([add, sample, sample]) == []
    assert len(buf) == 201 * 50


def test_population_and_grid_under_threads():
    pop = Population(2, 50)
    grid = CoverageGrid(1.0)

    def grow():
        for i in range(40):
            pop.add([i * 1.0, 0.0], [0.5, 0.5])
            grid.add(np.array([[i, 0.0], [i, 1.0]]))

    def read():
        for _ in range(200):
            if len(pop):
                pop.log_prob(np.zeros((8, 2)))
            grid.count()

    assert run_threads([grow, read, read]) == []
    assert len(pop) == 40 and grid.count() == 80
    grid.union(grid)  # a grid's union with itself adds nothing and does not wait for its own lock
    assert grid.count() == 80
