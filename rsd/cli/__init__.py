"""The `rsd` command line: `rsd.cli.main` builds the parser and dispatches; each other command has its module
here (`eval`, `analyze`, `sweep`, `video`, `smoke`)."""

from rsd.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
