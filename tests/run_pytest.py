"""Run pytest for the suite and turn "no tests collected" (exit code 5) into a failure.

An empty run means the suite did not load, which must never look green. The tests run in one worker process per
core (pytest-xdist, ``-n auto``; ``RSD_TEST_WORKERS=N`` sets the number, ``0`` runs them in this process), a
test file at a time per worker (``--dist loadfile``), so that a file's module-scoped fixtures are built once. The
25 slowest tests are listed at the end (``--durations``), so that CI's log shows where its time goes;
``-m "not slow"`` leaves out the tests marked slow (CI runs them all).
"""

import os
import sys

import pytest

if __name__ == "__main__":
    workers = os.environ.get("RSD_TEST_WORKERS", "auto")
    parallel = [] if workers == "0" else ["-n", workers, "--dist", "loadfile"]
    code = pytest.main(["-q", "--durations=25", *parallel, *sys.argv[1:]])
    if code == pytest.ExitCode.NO_TESTS_COLLECTED:
        print("error: pytest collected no tests", file=sys.stderr)
        sys.exit(1)
    sys.exit(int(code))
