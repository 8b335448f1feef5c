"""A user's own module (an env or a method), written to a folder of its own and importable as a user's would be."""

from __future__ import annotations

import os
from pathlib import Path

import pytest


def install_user_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, folder: str, module: str, source: str,
                        subprocesses: bool = False) -> Path:
    """``module``.py with ``source`` in ``tmp_path / folder``, importable in this process (and, with
    ``subprocesses``, in the ones it starts, through PYTHONPATH); the folder."""
    path = tmp_path / folder
    path.mkdir()
    (path / f"{module}.py").write_text(source)
    monkeypatch.syspath_prepend(str(path))
    if subprocesses:
        monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(path), os.environ.get("PYTHONPATH", "")]))
    return path
