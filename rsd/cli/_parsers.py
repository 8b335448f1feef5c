"""The one way a command's parser is added to `rsd`'s subcommands (a help line, a description, examples)."""

from __future__ import annotations

import argparse
from typing import Any


def add_command(sub: Any, name: str, *, help: str, description: str | None, epilog: str) -> argparse.ArgumentParser:
    """``rsd NAME``: its parser, with the description and examples shown as written (line breaks kept)."""
    return sub.add_parser(name, help=help, description=description, epilog=epilog,  # type: ignore[no-any-return]
                          formatter_class=argparse.RawDescriptionHelpFormatter)
