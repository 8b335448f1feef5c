"""The `rsd` command line. Each subcommand is a thin layer over a Python function.

    rsd smoke        a short end-to-end check of the installation (seconds)
    rsd version      print the package and core versions
    rsd train        train one agent (rsd.training.trainer.train); `rsd train --help` lists every setting
    rsd config show  print a resolved configuration with the documentation of every field
    rsd eval         evaluate a run's checkpoint: CoverCoords, zero-shot goals, pictures (rsd.evaluation.cover)
    rsd analyze      tables and curves over many run folders (rsd.analysis; polars, no torch)
    rsd sweep        many runs: envs × methods × seeds, locally or through Ray (rsd.sweep)
    rsd video        a grid of skill rollouts of a trained agent as MP4 or GIF (rsd.viz.video)

Bad arguments or settings print a message on stderr and exit with code 2 before anything is written.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import io
import json
import os
import sys
from pathlib import Path
from typing import Any

from rsd import config as config_mod
from rsd.cli._parsers import add_command
from rsd.config import ConfigError, TrainConfig

EXIT_USAGE = 2
#: The exit code after Ctrl-C (128 + SIGINT), as shells report it.
EXIT_INTERRUPTED = 130

#: Subcommands that live in their own module: name → module with ``add_parser(sub)`` and ``run(args) -> int``.
#: Those modules import their heavy dependencies inside ``run`` so that building the parser stays fast.
COMMAND_MODULES = {
    "eval": "rsd.cli.eval",
    "analyze": "rsd.cli.analyze",
    "sweep": "rsd.cli.sweep",
    "video": "rsd.cli.video",
}

TRAIN_EXAMPLES = """\
examples:
  rsd train --env pointmaze-large --method rsd                      # cpu preset, ~10 min on 2 cores
  rsd train --env antmaze-large --method metra --preset authors --device cuda --precision bf16
  rsd train --env pointmaze-large --method rsd --set batch_size=512 kl_mode=mc
  rsd train --resume runs/pointmaze-large__rsd__0__20250101-120000 --steps 2e6
  rsd train --env pointmaze-large --method metra --seeds 0-3 --set torch_threads=1   # 4 seeds, one process

--set KEY=VALUE sets any field below (typed: booleans accept true/false/1/0, integers accept 3e6).
With --resume the configuration comes from RUN_DIR/config.json; only --steps, --device, --tensorboard,
--out and --set of {mutable} may change it.

settings (`rsd config show` prints a resolved configuration):
"""


# Flags that map one-to-one onto a config field: dest → field.
_FLAG_FIELDS = {
    "env_import": "env_import",
    "seed": "seed",
    "steps": "total_env_steps",
    "device": "device",
    "precision": "precision",
    "out": "out",
    "tensorboard": "tensorboard",
}
# Flags that a resumed run may change (the corresponding fields are outside the config hash).
_RESUME_FLAGS = {"steps", "device", "tensorboard", "out"}


def _version_line() -> str:
    from rsd import _core
    from rsd._version import __version__

    return f"rsd {__version__} (core {_core.__version__})"


class _ErrorsOnly(io.TextIOBase):
    """A stderr that passes the ``rsd: error:`` (and ``rsd: interrupted``) lines only: ``rsd -q``."""

    def __init__(self, target: Any) -> None:
        self.target, self.pending = target, ""

    def write(self, text: str) -> int:
        self.pending += text
        *lines, self.pending = self.pending.split("\n")
        for line in lines:
            if line.startswith(("rsd: error:", "rsd: interrupted")):
                self.target.write(line + "\n")
        return len(text)

    def flush(self) -> None:
        self.target.flush()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rsd", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=_version_line())
    loud = parser.add_mutually_exclusive_group()
    loud.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    loud.add_argument("-v", "--verbose", action="store_true",
                      help="more progress: a line after every epoch also when the output is not a terminal")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser("smoke", help="short end-to-end check of the installation")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    sub.add_parser("version", help="print versions")
    _add_train(sub)
    _add_config(sub)
    for module in COMMAND_MODULES.values():
        importlib.import_module(module).add_parser(sub)
    return parser


def _add_train(sub: Any) -> None:
    mutable = ", ".join(sorted(config_mod.RESUME_MUTABLE_FIELDS))
    p = add_command(sub, "train", help="train one agent", description="Train one agent and print the run folder.",
                    epilog=TRAIN_EXAMPLES.format(mutable=mutable) + config_mod.describe_fields())
    # Defaults are None so that "given" can be told from "not given" (needed for --resume).
    p.add_argument("--env", help=f"environment: {', '.join(config_mod.ENV_NAMES)}, a name your module registers "
                                 "(with --import), or a module:callable spec (docs/envs.md)")
    p.add_argument("--import", dest="env_import", metavar="MODULE[,MODULE]",
                   help="modules to import first: the ones that rsd.envs.register your env (recorded in the run "
                        "folder, so eval, video and resume import them too)")
    p.add_argument("--method", help=f"algorithm: {', '.join(config_mod.METHODS)}")
    p.add_argument("--preset", help=f"{' | '.join(config_mod.PRESETS)} (default cpu)")
    p.add_argument("--seed", help="random seed (default 0)")
    p.add_argument("--seeds", help="several seeds (0-3, 0,2,5) trained together in this process, each in its own "
                                   "run folder; faster per seed than one after another (docs/sweeps.md)")
    p.add_argument("--steps", help="total environment steps, e.g. 1152000 or 1e7 (default: the preset's)")
    p.add_argument("--device", help="cpu | cuda | cuda:N (default cpu)")
    p.add_argument("--precision", help="fp32 | bf16 (default fp32)")
    p.add_argument("--out", help="folder for run folders (default runs)")
    p.add_argument("--set", dest="overrides", action="extend", nargs="+", default=[], metavar="KEY=VALUE",
                   help="override any setting listed below (repeatable)")
    p.add_argument("--resume", metavar="RUN_DIR", nargs="+",
                   help="continue the run in RUN_DIR from its newest valid checkpoint (several RUN_DIRs of one "
                        "configuration: continue them together, as --seeds trained them)")
    p.add_argument("--restart", action="store_true",
                   help="with --resume: when RUN_DIR has no valid checkpoint, train it again from epoch 0 after "
                        "moving what it holds into RUN_DIR/discarded-TIME/ (without this, such a resume stops)")
    p.add_argument("--tensorboard", action="store_true", default=None, help="also write TensorBoard events")
    p.add_argument("--config", metavar="FILE",
                   help="start from the configuration in FILE — a run's config.json, or `rsd config show --json` "
                        "output — to train it again elsewhere; --seed, --steps, --out, --device, --set change it")


def _add_config(sub: Any) -> None:
    p = sub.add_parser("config", help="inspect configurations", description="Inspect configurations.")
    csub = p.add_subparsers(dest="config_command", metavar="ACTION")
    show = csub.add_parser(
        "show",
        help="print a resolved configuration with field docs",
        description="Print the resolved configuration of a preset/method/env with the documentation of every field.",
    )
    show.add_argument("--preset", default="cpu", help=f"{' | '.join(config_mod.PRESETS)} (default cpu)")
    show.add_argument("--method", default="rsd", help=f"{', '.join(config_mod.METHODS)} (default rsd)")
    show.add_argument("--env", default="pointmaze-large", help="environment (default pointmaze-large)")
    show.add_argument("--set", dest="overrides", action="extend", nargs="+", default=[], metavar="KEY=VALUE",
                      help="overrides, as for rsd train")
    show.add_argument("--json", action="store_true", help="print JSON instead of the annotated listing")


# ---------------------------------------------------------------- train


def _given_values(args: argparse.Namespace) -> dict[str, tuple[Any, str]]:
    """The fields set by run-level flags and --set items: ``{field: (typed value, how it was given)}``.

    A field given both as a flag and via --set with different values is refused.
    """
    given: dict[str, tuple[Any, str]] = {}
    for dest, field in _FLAG_FIELDS.items():
        raw = getattr(args, dest)
        if raw is not None:
            value = raw if isinstance(raw, bool) else config_mod.parse_value(field, raw)
            given[field] = (value, f"--{dest}" if isinstance(raw, bool) else f"--{dest} {raw}")
    for item in args.overrides:
        key, value = config_mod.parse_override(item)
        if key in ("env", "method"):
            raise ConfigError(f"--set {key}=… is not accepted; use --{key}")
        earlier = given.get(key)
        if earlier is not None and not earlier[1].startswith("--set ") and earlier[0] != value:
            raise ConfigError(f"{key} given twice: {earlier[1]} and --set {item}")
        given[key] = (value, f"--set {item}")
    return given


def config_from_file(path: str) -> TrainConfig:
    """The configuration stored in ``path``: a run's config.json (its ``config`` object) or a bare config object."""
    from rsd.storage.runfiles import RunFileError, read_json

    try:
        data = read_json(Path(path))
    except RunFileError as e:
        raise ConfigError(f"--config {path}: {str(e).removeprefix(str(Path(path)) + ': ')}") from None
    if isinstance(data, dict) and isinstance(data.get("config"), dict):
        data = data["config"]
    try:
        return config_mod.from_dict(data)
    except ConfigError as e:
        raise ConfigError(f"--config {path}: {e}") from None


def new_run_config(args: argparse.Namespace) -> TrainConfig:
    """The validated, resolved config of a new run from the parsed `rsd train` arguments."""
    if getattr(args, "config", None):
        for flag in ("env", "method", "preset"):
            if getattr(args, flag) is not None:
                raise ConfigError(f"--{flag} cannot be combined with --config (the file names the {flag}); "
                                  "change fields with --set")
        cfg = config_from_file(args.config)
        cfg = dataclasses.replace(cfg, **{k: v for k, (v, _) in _given_values(args).items()})
        cfg = config_mod.resolve(cfg)
        config_mod.validate(cfg)
        from rsd.storage.runlog import check_out_folder

        check_out_folder(cfg.out)
        return cfg
    if not args.env or not args.method:
        raise ConfigError("--env and --method are required (unless --resume RUN_DIR or --config FILE is given)")
    given = _given_values(args)
    imports = {"env_import": given["env_import"][0]} if "env_import" in given else {}
    cfg = config_mod.make_config(args.preset or "cpu", args.method, args.env, **imports)
    cfg = dataclasses.replace(cfg, **{k: v for k, (v, _) in given.items()})
    cfg = config_mod.resolve(cfg)
    config_mod.validate(cfg)
    from rsd.storage.runlog import check_out_folder

    check_out_folder(cfg.out)
    return cfg


def resume_config(args: argparse.Namespace) -> TrainConfig:
    """The stored config of ``args.resume`` with the changes a resumed run may make, validated."""
    from rsd.storage.runlog import RunDir

    stored = RunDir.open(args.resume[0]).config
    for dest in ("env", "method", "preset"):
        given = getattr(args, dest)
        if given is not None and given != getattr(stored, dest):
            raise _resume_refusal(f"--{dest} {given}", dest, getattr(stored, dest))
    changes: dict[str, Any] = {}
    for key, (value, how) in _given_values(args).items():
        if key in config_mod.RESUME_MUTABLE_FIELDS:
            changes[key] = value
            continue
        # Compare resolved values, so that e.g. --set skill_dim=auto matches a stored 2.
        proposed = getattr(config_mod.resolve(dataclasses.replace(stored, **{key: value})), key)
        if proposed != getattr(stored, key):
            raise _resume_refusal(how, key, getattr(stored, key))
    cfg = dataclasses.replace(stored, **changes)
    config_mod.validate(cfg)
    return cfg


def _resume_refusal(given: str, key: str, stored: Any) -> ConfigError:
    mutable = ", ".join(sorted(config_mod.RESUME_MUTABLE_FIELDS))
    return ConfigError(
        f"{given} conflicts with the resumed run's {key} = {stored!r}; a resumed run keeps its configuration "
        f"(only --steps, --device, --tensorboard, --out and --set of {mutable} may change)"
    )


def cmd_train(args: argparse.Namespace) -> int:
    from rsd.storage.runlog import tensorboard_unavailable_reason

    if args.restart and not args.resume:
        raise ConfigError("--restart needs --resume RUN_DIR")
    if args.seeds is not None and (args.seed is not None or args.resume):
        raise ConfigError("--seeds trains new runs; it cannot be combined with --seed or --resume")
    if args.config and args.resume:
        raise ConfigError("--config starts a new run; a resumed run keeps its own configuration")
    if args.resume and len(args.resume) > 1 or args.seeds is not None:
        return _train_group(args)
    cfg = resume_config(args) if args.resume else new_run_config(args)
    if cfg.tensorboard and (reason := tensorboard_unavailable_reason()) is not None:
        raise ConfigError(reason)
    from rsd.training import trainer
    resume_dir = Path(args.resume[0]) if args.resume else None
    try:
        run_dir = trainer.train(cfg, resume_dir=resume_dir, restart=args.restart)
    except (trainer.TrainingDiverged, trainer.RunWriteError) as e:  # a full or read-only disk while writing the run
        print(f"rsd: error: {e}", file=sys.stderr)
        return 1
    except trainer.TrainingInterrupted as e:
        print(f"rsd: {e}", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(f"run folder: {run_dir}")
    return 0


def _train_group(args: argparse.Namespace) -> int:
    """`rsd train --seeds …` or `rsd train --resume DIR DIR …`: several seeds in this process."""
    from rsd.storage.runlog import tensorboard_unavailable_reason
    from rsd.sweep.plan import parse_seeds

    if args.seeds is not None:
        base = new_run_config(args)
        cfgs = [dataclasses.replace(base, seed=seed) for seed in parse_seeds(args.seeds)]
        dirs: list[Path | None] = [None] * len(cfgs)
    else:
        cfgs, dirs = [], []
        for run_dir in dict.fromkeys(args.resume):
            cfgs.append(resume_config(argparse.Namespace(**{**vars(args), "resume": [run_dir]})))
            dirs.append(Path(run_dir))
    if cfgs[0].tensorboard and (reason := tensorboard_unavailable_reason()) is not None:
        raise ConfigError(reason)
    from rsd.training import trainer, vectorised

    try:
        run_dirs = vectorised.train_seeds(cfgs, dirs, restart=args.restart)
    except (trainer.TrainingDiverged, trainer.RunWriteError) as e:
        print(f"rsd: error: {e}", file=sys.stderr)
        return 1
    except trainer.TrainingInterrupted as e:
        print(f"rsd: {e}", file=sys.stderr)
        return EXIT_INTERRUPTED
    for run_dir in run_dirs:
        print(f"run folder: {run_dir}")
    return 0


# ---------------------------------------------------------------- config show


def cmd_config_show(args: argparse.Namespace) -> int:
    cfg = config_mod.make_config(args.preset, args.method, args.env)
    cfg = config_mod.resolve(config_mod.apply_overrides(cfg, args.overrides))
    config_mod.validate(cfg)
    if args.json:
        print(json.dumps(config_mod.to_dict(cfg), indent=2))
    else:
        print(f"# rsd config: preset {cfg.preset}, method {cfg.method}, env {cfg.env} "
              f"(auto values resolved; hash {config_mod.config_hash(cfg)[:12]})")
        print(config_mod.format_config(cfg), end="")
    return 0


# ---------------------------------------------------------------- entry point


def _user_errors() -> tuple[type[BaseException], ...]:
    """Errors that mean "bad input" (exit 2): config, run-folder and checkpoint errors."""
    from rsd.storage.checkpoint import CheckpointError
    from rsd.storage.runlog import RunDirError

    return (ConfigError, RunDirError, CheckpointError)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse: --help (0) or a usage error (2, message already printed)
        return e.code if isinstance(e.code, int) else EXIT_USAGE
    if not (args.quiet or args.verbose):
        return _run(parser, args)
    # The sweep's worker processes inherit the setting through the environment.
    key, value = ("RSD_QUIET", "1") if args.quiet else ("RSD_VERBOSE", "1")
    before = os.environ.get(key)
    os.environ[key] = value
    saved = sys.stdout, sys.stderr
    try:
        if args.quiet:
            sys.stdout, sys.stderr = open(os.devnull, "w"), _ErrorsOnly(sys.stderr)
        return _run(parser, args)
    finally:
        if args.quiet:
            sys.stdout.close()
        sys.stdout, sys.stderr = saved
        if before is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = before


def _run(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    try:
        if args.command == "smoke":
            from rsd.cli import smoke as smoke_mod
            return smoke_mod.run(seed=args.seed)
        if args.command == "version":
            print(_version_line())
            return 0
        if args.command == "train":
            return cmd_train(args)
        if args.command == "config" and args.config_command == "show":
            return cmd_config_show(args)
        if args.command in COMMAND_MODULES:
            return int(importlib.import_module(COMMAND_MODULES[args.command]).run(args))
    except _user_errors() as e:
        print(f"rsd: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:  # Ctrl-C outside training (which says where its checkpoint is)
        print("rsd: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    if args.command == "config":
        print("rsd: error: `rsd config` needs an action: show (see `rsd config --help`)", file=sys.stderr)
        return EXIT_USAGE
    parser.print_help(sys.stderr)
    return EXIT_USAGE
