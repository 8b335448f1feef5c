"""Sweeps: every combination of envs × methods × seeds, each trained by `rsd.trainer.train` in its own run folder.

    runs = plan_sweep(["pointmaze-large"], ["rsd", "metra"], [0, 1, 2], out="runs")
    for result in run_local(runs, jobs=2):
        print(result.line())

Planning validates every configuration before anything is written (a bad env, method or override is a
`ConfigError`). Executing a run (:func:`run_one`, shared by the local backend and `rsd.sweep_ray`) is
idempotent, which is what makes a re-run of the same sweep continue where the last one stopped:

* the run folders under ``out`` whose ``config.json`` has this run's config hash are its earlier attempts
  (the hash ignores `RESUME_MUTABLE_FIELDS` such as ``total_env_steps``, so a longer ``--steps`` still matches);
* one whose newest complete checkpoint reached ``epochs_for(cfg)`` → the run is finished and skipped;
* otherwise the attempt with the newest checkpoint is resumed (``train(cfg, resume_dir=...)``);
* no attempt → a new run folder.

Two sweeps that share a combination and run at the same time (or a sweep and a re-run of itself) would
otherwise both start a new folder or both resume the same one. :func:`run_one` therefore holds an exclusive
``flock`` on ``{out}/.sweep-locks/{hash}.lock`` while it decides and trains; the second process reports the
run as ``busy`` and leaves it alone. The kernel drops the lock when its process dies, so a killed sweep
leaves no stale lock. Where ``flock`` is unavailable (Windows) or does not work (some network filesystems)
this protection is absent; a plain ``rsd train`` of the same configuration never takes the lock.

Each run writes its stdout and stderr (progress lines, the trainer's messages, a traceback on failure) to
``{run_dir}/train.log``, so parallel runs do not interleave on the terminal; the sweep itself prints one
line per run as it ends (:meth:`RunResult.line`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import time
import traceback
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from rsd import config as config_mod
from rsd.config import ConfigError, TrainConfig
from rsd.runlog import check_out_folder

LOG_FILE = "train.log"
LOCK_DIR = ".sweep-locks"
#: Flags of the sweep command that set these fields; ``--set`` must not set them too.
FLAG_FIELDS = {"env": "--env", "method": "--method", "seed": "--seeds", "out": "--out"}
#: Seconds the local backend waits for its runs to stop after Ctrl-C before terminating them.
STOP_GRACE_S = 30.0


# ---------------------------------------------------------------- planning


def parse_list(text: str, what: str) -> list[str]:
    """``"a,b, c"`` → ``["a", "b", "c"]`` (duplicates dropped, order kept); an empty list is an error."""
    items = list(dict.fromkeys(part.strip() for part in text.split(",") if part.strip()))
    if not items:
        raise ConfigError(f"{what}: expected a comma-separated list; got {text!r}")
    return items


#: The most runs one sweep plans (planning validates and looks up each one; beyond this it is a typo).
MAX_RUNS = 100_000


def parse_seeds(text: str) -> list[int]:
    """Seeds from ``"0-2"`` (inclusive range), ``"0,3,5"`` or a mix such as ``"0-2,7"``, in the order given."""
    seeds: list[int] = []
    for part in parse_list(text, "--seeds"):
        low, dash, high = part.partition("-")
        try:
            first, last = (int(low), int(high)) if dash else (int(part), int(part))
        except ValueError:
            raise ConfigError(f"--seeds: {part!r} is neither a seed (0) nor a range (0-2); seeds are >= 0") from None
        if first > last:
            raise ConfigError(f"--seeds: range {part!r} is empty (start > end)")
        if last - first + 1 + len(seeds) > MAX_RUNS:
            raise ConfigError(f"--seeds: {text!r} names more than {MAX_RUNS:,} seeds; a sweep plans at most "
                              f"{MAX_RUNS:,} runs")
        seeds.extend(range(first, last + 1))
    return list(dict.fromkeys(seeds))


@dataclass
class ExistingRun:
    """An earlier attempt at a run: its folder and the epoch of its newest complete checkpoint (0: none)."""

    path: Path
    epoch: int


@dataclass
class SweepRun:
    """One planned run: its resolved, validated config and what a sweep started now would do with it."""

    cfg: TrainConfig
    #: "new", "resume" or "skip" (finished), as seen when planning; `run_one` decides again under its lock.
    action: str = "new"
    existing: ExistingRun | None = None

    @property
    def label(self) -> str:
        """``env__method__seed``: the run folder's name without its time stamp."""
        return f"{self.cfg.env}__{self.cfg.method}__{self.cfg.seed}"

    @property
    def epochs(self) -> int:
        return target_epochs(self.cfg)

    def describe(self) -> str:
        """One line of the --dry-run listing."""
        if self.existing is None:
            return f"new     {self.label}  ({self.epochs} epochs)"
        where = f"{self.existing.path} (epoch {self.existing.epoch} of {self.epochs})"
        return f"{'skip' if self.action == 'skip' else 'resume':<7} {self.label}  {where}"


def target_epochs(cfg: TrainConfig) -> int:
    """The trainer's epoch count for ``cfg`` (imported lazily: `rsd.trainer` pulls in torch)."""
    from rsd.trainer import epochs_for

    return epochs_for(cfg)


def plan_sweep(
    envs: Sequence[str],
    methods: Sequence[str],
    seeds: Sequence[int],
    preset: str = "cpu",
    steps: int | None = None,
    overrides: Sequence[str] = (),
    out: str = "runs",
) -> list[SweepRun]:
    """Every env × method × seed as a validated `SweepRun`, with what it would do given the runs in ``out``.

    Raises ConfigError on the first bad value before anything is written. ``overrides`` are ``key=value``
    items applied to every run; ``steps`` (``--steps``) sets total_env_steps.
    """
    if not envs or not methods or not seeds:
        raise ConfigError("a sweep needs at least one env, one method and one seed")
    if (total := len(envs) * len(methods) * len(seeds)) > MAX_RUNS:
        raise ConfigError(f"the sweep would plan {total:,} runs; at most {MAX_RUNS:,} are accepted")
    check_out_folder(out)  # before planning: a dry run must fail as the real one would
    changes = _override_changes(overrides, steps)
    runs = []
    for env in envs:
        for method in methods:
            for seed in seeds:
                cfg = config_mod.make_config(preset, method, env)
                cfg = config_mod.resolve(dataclasses.replace(cfg, **changes, seed=seed, out=out))
                config_mod.validate(cfg)
                runs.append(SweepRun(cfg))
    for run in runs:
        run.action, run.existing = decide(run.cfg)
    return runs


def _override_changes(overrides: Sequence[str], steps: int | None) -> dict[str, Any]:
    changes: dict[str, Any] = {}
    for item in overrides:
        key, value = config_mod.parse_override(item)
        if key in FLAG_FIELDS:
            raise ConfigError(f"--set {key}=… is not accepted by rsd sweep; use {FLAG_FIELDS[key]}")
        changes[key] = value
    if steps is not None:
        if changes.get("total_env_steps", steps) != steps:
            raise ConfigError(f"total_env_steps given twice: --steps {steps} and --set total_env_steps="
                              f"{changes['total_env_steps']}")
        changes["total_env_steps"] = steps
    return changes


# ---------------------------------------------------------------- earlier attempts


def existing_runs(cfg: TrainConfig) -> list[ExistingRun]:
    """The run folders under ``cfg.out`` with ``cfg``'s config hash, oldest folder name first.

    Folders whose config.json cannot be read are not attempts of any sweep run and are ignored.
    """
    from rsd.runlog import RunDir, RunDirError

    out = Path(cfg.out)
    if not out.is_dir():
        return []
    digest = config_mod.config_hash(cfg)
    found = []
    for config_file in sorted(out.glob("*/config.json")):
        try:
            run = RunDir.open(config_file.parent)
        except (RunDirError, config_mod.ConfigError):
            continue
        if run.config_hash == digest:
            found.append(ExistingRun(run.path, newest_checkpoint_epoch(run.path, digest)))
    return found


def newest_checkpoint_epoch(run_dir: Path, digest: str) -> int:
    """Epoch of the newest complete checkpoint with hash ``digest`` (0 when none).

    File hashes are not recomputed (replay buffers can be large); `train` verifies them fully when it resumes.
    """
    from rsd.checkpoint import CheckpointError, checkpoint_epoch, list_checkpoints, verify_checkpoint

    for path in reversed(list_checkpoints(run_dir)):
        try:
            verify_checkpoint(path, digest, check_hashes=False)
        except CheckpointError:
            continue
        return checkpoint_epoch(path)
    return 0


def decide(cfg: TrainConfig) -> tuple[str, ExistingRun | None]:
    """("skip", finished attempt) | ("resume", most advanced attempt) | ("new", None); see the module doc."""
    attempts = existing_runs(cfg)
    if not attempts:
        return "new", None
    target = target_epochs(cfg)
    finished = [a for a in attempts if a.epoch >= target]
    if finished:
        return "skip", finished[-1]
    # Most advanced first; among equals the newest folder (names sort by creation time).
    return "resume", max(reversed(attempts), key=lambda a: a.epoch)


# ---------------------------------------------------------------- running one run


@dataclass
class RunResult:
    """How one run of a sweep ended. ``status``: ok | failed | skipped | busy | interrupted."""

    label: str
    status: str
    run_dir: str | None = None
    #: epoch the run started from (0 for a new run) and the epoch count it trains to
    from_epoch: int = 0
    epochs: int = 0
    resumed: bool = False
    cover_coords: float | None = None
    error: str | None = None
    seconds: float = 0.0

    def line(self) -> str:
        """The one-line summary printed when the run ends."""
        where = f"  {self.run_dir}" if self.run_dir else ""
        if self.status == "ok":
            how = f"resumed from epoch {self.from_epoch}" if self.resumed else "new run"
            cover = "" if self.cover_coords is None else f", CoverCoords {self.cover_coords:g}"
            return f"ok       {self.label}  {how}, {self.epochs} epochs{cover} ({self.seconds:.0f} s){where}"
        if self.status == "skipped":
            return f"skipped  {self.label}  finished ({self.from_epoch} of {self.epochs} epochs){where}"
        if self.status == "busy":
            return f"busy     {self.label}  another process is training it; left alone{where}"
        if self.status == "interrupted":
            return f"stopped  {self.label}  interrupted; the next sweep resumes it{where}"
        return f"failed   {self.label}  {self.error}{where}"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def run_one(config: dict[str, Any]) -> RunResult:
    """Train (or resume, or skip) the run of ``config`` (a `config.to_dict` dict); never raises.

    This is the function both backends execute in their worker processes. It takes the run's lock, decides
    again what to do (another sweep may have progressed it since planning), sends its output to the run
    folder's train.log and returns how the run ended.
    """
    started = time.perf_counter()
    cfg = config_mod.from_dict(config)
    label = SweepRun(cfg).label
    try:
        with run_lock(cfg) as held:
            if not held:
                return RunResult(label, "busy", epochs=target_epochs(cfg))
            result = _train_decided(cfg, label)
    except KeyboardInterrupt:
        return RunResult(label, "interrupted", epochs=target_epochs(cfg), seconds=time.perf_counter() - started)
    except Exception as e:  # the lock folder could not be made, a run folder is unreadable, ...
        return RunResult(label, "failed", error=last_line(e), seconds=time.perf_counter() - started)
    result.seconds = time.perf_counter() - started
    return result


def _train_decided(cfg: TrainConfig, label: str) -> RunResult:
    from rsd.checkpoint import list_checkpoints
    from rsd.runlog import RunDir
    from rsd.trainer import train

    action, existing = decide(cfg)
    target = target_epochs(cfg)
    if action == "skip":
        assert existing is not None
        return RunResult(label, "skipped", run_dir=str(existing.path), from_epoch=existing.epoch, epochs=target)
    # A new run's folder is made here rather than by train(), so that its log can live inside it from the start.
    run_dir = existing.path if existing is not None else RunDir.create(cfg).path
    result = RunResult(label, "ok", run_dir=str(run_dir), from_epoch=existing.epoch if existing else 0,
                       epochs=target, resumed=existing is not None)
    with redirect_output(run_dir / LOG_FILE) as log:
        print(f"rsd sweep: {'resuming' if result.resumed else 'new run'} {label} in {run_dir} "
              f"(epoch {result.from_epoch} of {target}, pid {os.getpid()})", flush=True)
        try:
            # An attempt stopped before its first checkpoint only holds rows that training from epoch 0 recomputes;
            # they are moved aside (restart). An attempt whose checkpoints all fail their checks stops instead.
            train(cfg, resume_dir=run_dir, restart=not list_checkpoints(run_dir))
        except KeyboardInterrupt:
            print("rsd sweep: interrupted", file=log, flush=True)
            result.status = "interrupted"
            return result
        except Exception as e:
            traceback.print_exc(file=log)
            result.status, result.error = "failed", last_line(e)
            return result
    result.cover_coords = final_cover_coords(run_dir)
    return result


def last_line(error: BaseException) -> str:
    """``"Type: last line of the message"``, what a summary line can show of an error."""
    lines = str(error).strip().splitlines()
    return f"{type(error).__name__}: {lines[-1]}" if lines else type(error).__name__


def final_cover_coords(run_dir: Path) -> float | None:
    """The last CoverCoords in the run's metrics (any ``eval_cover_coords*`` column), or None if never evaluated."""
    from rsd.runlog import read_metrics

    try:
        frame = read_metrics(run_dir)
    except Exception:  # no metrics file yet (a run stopped in its first epoch)
        return None
    for column in sorted(c for c in frame.columns if c.startswith("eval_cover_coords")):
        values = [v for v in frame[column].to_list() if v is not None and math.isfinite(v)]
        if values:
            return float(values[-1])
    return None


@contextlib.contextmanager
def run_lock(cfg: TrainConfig) -> Iterator[bool]:
    """Hold ``{out}/.sweep-locks/{config hash}.lock`` exclusively; yields False when another process holds it."""
    try:
        import fcntl
    except ImportError:  # Windows: no flock, no protection (see the module doc)
        yield True
        return
    folder = Path(cfg.out) / LOCK_DIR
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / f"{config_mod.config_hash(cfg)[:32]}.lock", "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield False
            return
        try:
            f.truncate(0)
            f.write(f"{os.getpid()} {SweepRun(cfg).label}\n")  # for a person wondering who holds it
            f.flush()
            yield True
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


@contextlib.contextmanager
def redirect_output(path: Path) -> Iterator[IO[str]]:
    """Send this process's stdout and stderr — Python's and file descriptors 1 and 2 — to ``path`` (appended).

    The descriptors matter as well as ``sys.stdout``: native code (MuJoCo, the Rust core) writes to them.
    """
    with open(path, "a", buffering=1) as log:
        for stream in (sys.stdout, sys.stderr):
            _flush(stream)
        saved = [os.dup(1), os.dup(2)]
        os.dup2(log.fileno(), 1)
        os.dup2(log.fileno(), 2)
        try:
            with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
                yield log
        finally:
            for stream in (sys.stdout, sys.stderr):
                _flush(stream)
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)


def _flush(stream: IO[str] | None) -> None:
    with contextlib.suppress(OSError, ValueError, AttributeError):
        if stream is not None:
            stream.flush()


# ---------------------------------------------------------------- the local backend


def threads_per_run(jobs: int) -> int:
    """Torch threads for each of ``jobs`` parallel runs: the cores shared out, at least one."""
    return max(1, (os.cpu_count() or 1) // jobs)


def with_threads(cfg: TrainConfig, threads: int) -> TrainConfig:
    """``cfg`` with torch_threads = ``threads`` unless the user chose a value (torch_threads is resume-mutable)."""
    return cfg if cfg.torch_threads > 0 else dataclasses.replace(cfg, torch_threads=threads)


def split_finished(runs: Sequence[SweepRun]) -> tuple[list[RunResult], list[SweepRun]]:
    """(skipped results of the runs planned as finished, the runs left to execute): no worker for a finished run."""
    finished, pending = [], []
    for run in runs:
        if run.action == "skip" and run.existing is not None:
            finished.append(RunResult(run.label, "skipped", run_dir=str(run.existing.path),
                                      from_epoch=run.existing.epoch, epochs=run.epochs))
        else:
            pending.append(run)
    return finished, pending


def _worker(conn: multiprocessing.connection.Connection, config: dict[str, Any]) -> None:
    """Entry point of one local worker process: run, send the result back as a dict."""
    conn.send(run_one(config).to_dict())
    conn.close()


def run_local(runs: Sequence[SweepRun], jobs: int = 1) -> Iterator[RunResult]:
    """Run the runs that are not finished, at most ``jobs`` at a time; yields each `RunResult` as it ends.

    Every run gets its own freshly spawned process (spawn, not fork: torch and fork do not mix), so a run
    that crashes its interpreter — a segfault, the OOM killer — fails alone. Runs planned as finished are
    yielded as skipped without a process. On Ctrl-C (KeyboardInterrupt in this process) the running
    processes get SIGINT, are given `STOP_GRACE_S` to write their metrics and are then terminated; the
    KeyboardInterrupt is re-raised. Whatever they trained past their last checkpoint is retrained next time.
    """
    if jobs < 1:
        raise ConfigError(f"--jobs must be >= 1; got {jobs}")
    threads = threads_per_run(jobs)
    finished, pending = split_finished(runs)
    yield from finished
    pending.reverse()
    ctx = multiprocessing.get_context("spawn")
    running: dict[Any, tuple[Any, SweepRun, float]] = {}
    try:
        while pending or running:
            while pending and len(running) < jobs:
                run = pending.pop()
                receiver, sender = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_worker, args=(sender, config_mod.to_dict(with_threads(run.cfg, threads))),
                                   name=f"rsd-sweep-{run.label}", daemon=False)
                proc.start()
                sender.close()  # only the child holds the sending end: its death makes `receiver` readable
                running[receiver] = (proc, run, time.perf_counter())
            for ready in multiprocessing.connection.wait(list(running)):
                proc, run, started = running.pop(ready)
                yield _collect(ready, proc, run, started)
    except KeyboardInterrupt:
        _stop([proc for proc, _, _ in running.values()])
        raise


def _collect(receiver: Any, proc: Any, run: SweepRun, started: float) -> RunResult:
    try:
        data = receiver.recv()
    except EOFError:
        data = None
    proc.join()
    receiver.close()
    if data is not None:
        return RunResult(**data)
    code = proc.exitcode
    why = f"killed by signal {-code}" if code is not None and code < 0 else f"exit code {code}"
    return RunResult(run.label, "failed", error=f"worker process died ({why}); see its train.log",
                     epochs=run.epochs, seconds=time.perf_counter() - started)


def _stop(procs: list[Any]) -> None:
    """SIGINT, a grace period, then SIGTERM: the trainer writes its metrics on KeyboardInterrupt."""
    for proc in procs:
        if proc.is_alive() and proc.pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, signal.SIGINT)
    deadline = time.monotonic() + STOP_GRACE_S
    for proc in procs:
        proc.join(max(0.0, deadline - time.monotonic()))
        if proc.is_alive():
            proc.terminate()
            proc.join()


def summary(results: Sequence[RunResult]) -> str:
    """``"sweep: 3 ok (1 resumed), 1 failed, 2 skipped"``."""
    counts = {s: sum(r.status == s for r in results) for s in ("ok", "failed", "skipped", "busy", "interrupted")}
    resumed = sum(r.status == "ok" and r.resumed for r in results)
    parts = [f"{counts['ok']} ok" + (f" ({resumed} resumed)" if resumed else "")]
    parts += [f"{n} {s}" for s, n in counts.items() if s != "ok" and n]
    return "sweep: " + ", ".join(parts)


def describe_plan(runs: Sequence[SweepRun]) -> str:
    """The --dry-run listing: a header, then one line per planned run."""
    counts = {a: sum(r.action == a for r in runs) for a in ("new", "resume", "skip")}
    buf = io.StringIO()
    first = runs[0].cfg
    buf.write(f"{len(runs)} runs in {first.out}/ (preset {first.preset}, {first.total_env_steps:,} env steps each): "
              f"{counts['new']} new, {counts['resume']} to resume, {counts['skip']} finished\n")
    for run in runs:
        buf.write(f"  {run.describe()}\n")
    return buf.getvalue()
