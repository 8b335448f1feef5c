"""Run pytest for the suite and turn "no tests collected" (exit code 5) into a failure.

An empty run means the suite did not load, which must never look green.
"""

import sys

import pytest

if __name__ == "__main__":
    code = pytest.main(["-q", *sys.argv[1:]])
    if code == pytest.ExitCode.NO_TESTS_COLLECTED:
        print("error: pytest collected no tests", file=sys.stderr)
        sys.exit(1)
    sys.exit(int(code))
