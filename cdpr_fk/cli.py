"""The scripts' own layer: what ``scripts/*.py`` do around the one library function they call.

A script's ``__main__`` is :func:`script_main`: before Hydra composes,
:func:`check_config_files` refuses an unknown or repeated solver on the command line
(:func:`check_overrides`), a config file with a key given twice or a number YAML misreads
(``010``), and a user's config that a shipped one of the same name would shadow; the callback
:class:`ClaimRunDirectory` claims the run's (sweep's) directory before Hydra writes to it; its
Hydra task is :func:`run_job` (one failed job of a sweep does not stop the others); at the end
:func:`script_main` names the failed jobs, and after Ctrl-C what each run left. With the
composed config, :func:`merge_variants` merges the solver variants onto their base; with what it
instantiates, :func:`configure_torch` sets torch's threads and seed, :func:`checked_robot` checks
the robot, :func:`run_hparams` collects a run's settings for TensorBoard and
:func:`build_kernels` builds the compiled kernels of a run ahead of it; :func:`one_line` turns an
error into the one line a script exits with.

**Solver variants are diffs.** A solver config of ``conf/solvers/`` may be declared as a variant
of a base config (a top-level key of the composed config, e.g. ``lm`` or ``ufknn``): the key
``_base_`` names the base and the other keys are what the variant changes. ``conf/solvers/
lm_paper_regime.yaml``::

    solvers:
      lm_paper_regime:
        _base_: lm               # conf/lm/, with the command line's lm.* overrides
        name: lm_paper_regime
        stopping:
          residual_tol: 1.0e-3

:func:`merge_variants` merges each variant once, after composition: the base's settings, then
the variant's on top. Every setting of the base — ``lm.tol=…`` or ``ufknn.compile=false`` on
the command line included — reaches the variant unless the variant changes it itself. A
component the variant changes to another class (a mapping whose ``_target_`` differs from the
base's, e.g. UFKNN's optimizer) replaces the base's component whole, so none of the base's
arguments leak into it.
"""

from __future__ import annotations

import fcntl
import logging
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import torch
import yaml
from hydra.core.hydra_config import HydraConfig
from hydra.errors import HydraException
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf, open_dict
from omegaconf.errors import OmegaConfBaseException

from .data import PathData
from .model import CableRobot
from .solvers import LevenbergMarquardt, UFKNNSolver
from .solvers.kernels import stiffness_kernel_for

__all__ = [
    "BASE_KEY",
    "JOB_FAILED",
    "ClaimRunDirectory",
    "active_solvers",
    "build_kernels",
    "check_config_files",
    "check_overrides",
    "checked_robot",
    "configure_torch",
    "merge_variants",
    "one_line",
    "run_hparams",
    "run_job",
    "script_main",
    "unmerged_variant",
]

log = logging.getLogger(__name__)

BASE_KEY = "_base_"
"""The key of a solver config that names its base config (see the module docstring)."""


def _merged(base, diff):
    """``diff`` merged onto ``base`` (plain containers): mappings key by key, recursively, unless
    ``diff`` names another ``_target_`` (another component: it replaces ``base`` whole); any other
    value of ``diff`` replaces the base's."""
    if not isinstance(base, dict) or not isinstance(diff, dict):
        return diff
    if "_target_" in diff and diff["_target_"] != base.get("_target_"):
        return diff
    out = dict(base)
    for key, value in diff.items():
        out[key] = _merged(base[key], value) if key in base else value
    return out


_UNMERGED = "cdpr_fk.cli.unmerged_variant"


def unmerged_variant(**settings):
    """The ``_target_`` a variant's file declares (``_target_: cdpr_fk.cli.unmerged_variant``):
    instantiated without :func:`merge_variants` (its diff alone, e.g. a run's saved
    ``.hydra/config.yaml`` composed again), it refuses instead of making a half-configured
    solver.

    Raises:
        ValueError: always, naming the variant's base.
    """
    base = settings.get(BASE_KEY, "?")
    raise ValueError(
        f"this solver config is a variant of {base!r} (its {BASE_KEY} plus the keys it changes):"
        " call cdpr_fk.cli.merge_variants(cfg) on the composed config before instantiating it"
    )


def merge_variants(cfg: DictConfig) -> DictConfig:
    """Replace, in ``cfg.solvers``, every variant (a solver config with ``_base_``) by its base
    config with the variant's keys merged on top (module docstring); in place, and returned.

    The merged configs keep their interpolations (``${mu}``, ``${seed}``), resolved against
    ``cfg`` as before. A config without ``solvers`` or without variants is returned unchanged.

    Raises:
        ValueError: ``solvers.<name>._base_`` that is not a string naming a mapping of ``cfg``
            (e.g. ``'lm'``), or a base that is itself a variant.
    """
    solvers = cfg.get("solvers")
    if not isinstance(solvers, DictConfig):
        return cfg
    for name in list(solvers):
        node = solvers[name]
        if not isinstance(node, DictConfig) or BASE_KEY not in node:
            continue
        base_name = node[BASE_KEY]
        base = cfg.get(base_name) if isinstance(base_name, str) else None
        if not isinstance(base, DictConfig):
            raise ValueError(
                f"solvers.{name}.{BASE_KEY} must name a solver config of this run (e.g. 'lm',"
                f" 'ufknn'), got {base_name!r}"
            )
        if BASE_KEY in base:
            raise ValueError(f"solvers.{name}: its base {base_name!r} is a variant itself")
        diff = OmegaConf.to_container(node, resolve=False)
        diff.pop(BASE_KEY)
        if diff.get("_target_") == _UNMERGED:  # the guard against instantiating the diff alone
            diff.pop("_target_")
        merged = _merged(OmegaConf.to_container(base, resolve=False), diff)
        with open_dict(solvers):
            solvers[name] = merged
    return cfg


def active_solvers(cfg: DictConfig) -> dict:
    """``cfg.solvers`` without the solvers set to null, ``{name: config}``; those left out are
    logged. A robot's ``conf/robot_run/<path>_<robot>.yaml`` sets to null what cannot run on it
    (UFKNN's SGD rows on a sagging robot); ``solvers.NAME=null`` does it by hand.

    Raises:
        ValueError: every solver of the run is null (it names them and why).
    """
    solvers = cfg.get("solvers") or {}
    left_out = [name for name, c in solvers.items() if c is None]
    active = {name: c for name, c in solvers.items() if c is not None}
    robot = (cfg.get("robot") or {}).get("name")
    if left_out and not active:
        raise ValueError(
            f"no solver left to run: {left_out} set to null (robot {robot}: a robot's"
            " conf/robot_run/<path>_<robot>.yaml leaves out the solvers it cannot run, e.g. UFKNN's"
            " SGD rows on a sagging robot); choose one that runs, e.g. solvers=[lm]"
        )
    if left_out:
        log.warning("solvers left out (set to null for robot %s): %s", robot, ", ".join(left_out))
    return active


def configure_torch(threads, seed) -> None:
    """Set torch's intra-op threads (``None``: torch's default) and its global seed.

    Raises:
        ValueError: a thread count that is not an integer >= 1, a seed that is not an integer.
    """
    if threads is not None:
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"torch_threads must be null or an integer >= 1, got {threads!r}")
        torch.set_num_threads(threads)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"seed must be an integer, got {seed!r}")
    torch.manual_seed(seed)


def checked_robot(robot) -> CableRobot:
    """``robot`` if it is a :class:`~cdpr_fk.CableRobot`; else a ``ValueError`` that says why."""
    if not isinstance(robot, CableRobot):
        raise ValueError(
            "the robot config must make a CableRobot (does it have '_target_: cdpr_fk.CableRobot'?)"
            f", got {type(robot).__name__}"
        )
    return robot


def check_overrides(overrides: Sequence[str], known: Sequence[str] | None = None) -> None:
    """Refuse a ``solvers=[...]`` command-line override that names a solver twice (its results
    would silently be kept once) or, given the ``known`` solver configs, one that has none."""
    for item in overrides:
        key, _, value = item.partition("=")
        if key.lstrip("+~") != "solvers":
            continue
        for group in re.findall(r"\[([^\]]*)\]", value):  # a sweep has several lists
            names = [n.strip() for n in group.split(",") if n.strip()]
            twice = sorted({n for n in names if names.count(n) > 1})
            if twice:
                raise ValueError(f"solvers names {twice} more than once: {item}")
            missing = [] if known is None else [n for n in names if n not in known]
            if missing:
                raise ValueError(
                    f"solvers: no solver config {missing} (the solvers are {', '.join(known)})"
                )


def one_line(exc: BaseException) -> str:
    """The innermost message of an exception chain on one line, with the config key a
    composition or instantiation error names (``full_key: ...``) as ``(config: key)``."""
    key = re.search(r"full_key: (\S+)", str(exc))
    while exc.__cause__ is not None:
        exc = exc.__cause__
    text = " ".join(str(exc).split())
    text = text if isinstance(exc, ValueError) else f"{type(exc).__name__}: {text}"
    return f"{text} (config: {key.group(1)})" if key and key.group(1) not in text else text


class _UniqueKeys(yaml.SafeLoader):
    """A YAML loader that refuses a key given twice in one mapping (plain YAML keeps the last)
    and a number that YAML reads as another number than the one written (:func:`_misread`)."""


_OCTAL = re.compile(r"[-+]?0[0-7_]+")  # YAML 1.1 (PyYAML, OmegaConf, Hydra): 010 is 8
_BASE60 = re.compile(r"[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+(?:\.[0-9_]*)?")  # 1:30 is 90
_NUMBER_TAGS = ("tag:yaml.org,2002:int", "tag:yaml.org,2002:float")
_BOOL_TAG = "tag:yaml.org,2002:bool"


def _misread(node) -> str | None:
    """Why YAML reads the unquoted number ``node`` as another number than the one written, or
    None: a leading zero (``010``: octal, 8) or colons (``1:30``: base 60, 90)."""
    if not isinstance(node, yaml.ScalarNode) or node.tag not in _NUMBER_TAGS:
        return None  # a quoted scalar is a string: its tag says so
    text = node.value
    if _OCTAL.fullmatch(text):
        digits = text.replace("_", "")
        if int(digits, 8) != int(digits, 10):
            return (
                f"{text}: a number with a leading zero is read as octal by YAML"
                f" ({int(digits, 8)}); write {int(digits, 10)}"
            )
    elif _BASE60.fullmatch(text):
        value = yaml.load(text, Loader=yaml.SafeLoader)
        return (
            f"{text}: a number with colons is read in base 60 by YAML ({value}); write the"
            " number, or quote it if it is text"
        )
    return None


def _misread_numbers(node, where: str):
    """``(node, where, why)`` of every misread number (:func:`_misread`) in a mapping's value
    ``node``, through its lists (``where``: the key, with ``[i]`` per list level), and of
    every boolean in a list of numbers (``[2.1, -1.8, on]``: ``on`` is true, 1 as a number)."""
    if isinstance(node, yaml.SequenceNode):
        tags = [item.tag for item in node.value if isinstance(item, yaml.ScalarNode)]
        numbers = any(tag in _NUMBER_TAGS for tag in tags)
        for i, item in enumerate(node.value):
            if numbers and isinstance(item, yaml.ScalarNode) and item.tag == _BOOL_TAG:
                value = yaml.load(item.value, Loader=yaml.SafeLoader)
                why = f"{item.value}: YAML reads it as the boolean {value} in a list of numbers"
                yield item, f"{where}[{i}]", why + "; write the number"
            yield from _misread_numbers(item, f"{where}[{i}]")
    elif (why := _misread(node)) is not None:
        yield node, where, why


def _mapping(loader: _UniqueKeys, node, deep: bool = False):
    seen: dict = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        line = key_node.start_mark.line + 1
        if key in seen:
            raise ValueError(f"key {key!r} appears twice (lines {seen[key]} and {line})")
        seen[key] = line
        for bad, where, why in _misread_numbers(value_node, str(key)):
            raise ValueError(f"line {bad.start_mark.line + 1}, {where}: {why}")
    return loader.construct_mapping(node, deep)


_UniqueKeys.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping)


def _user_config_dirs(argv: Sequence[str]) -> list[Path]:
    """The config dirs a command line adds: ``--config-dir DIR`` / ``-cd DIR`` /
    ``--config-dir=DIR`` and the ``file://`` (or plain) entries of ``hydra.searchpath=[...]``."""
    dirs = []
    for i, arg in enumerate(argv):
        if arg in ("--config-dir", "-cd") and i + 1 < len(argv):
            dirs.append(Path(argv[i + 1]))
        elif arg.startswith("--config-dir="):
            dirs.append(Path(arg.split("=", 1)[1]))
        key, _, value = arg.partition("=")
        if key.lstrip("+") == "hydra.searchpath":
            for item in value.strip().strip("[]").split(","):
                item = item.strip().strip("'\"")
                if item and not item.startswith("pkg://"):
                    dirs.append(Path(item.removeprefix("file://")))
    return dirs


def _check_not_shadowed(user_dir: Path, conf_dir: Path) -> None:
    """Refuse a config of ``user_dir`` that has the path of a shipped one in ``conf_dir``:
    Hydra searches the scripts' own ``conf/`` first, so the shipped file would silently win."""
    if not user_dir.is_dir() or user_dir.resolve() == conf_dir.resolve():
        return
    for path in sorted(user_dir.rglob("*.yaml")):
        rel = path.relative_to(user_dir)
        if not (conf_dir / rel).is_file():
            continue
        new = f"{rel.stem}_mine"
        group = rel.parent.as_posix()
        select = f"--config-name {new}" if group == "." else f"{group}={new}"
        raise ValueError(
            f"{path} has the name of the shipped {conf_dir / rel}, which Hydra reads first: yours"
            f" would be silently ignored. Rename yours (e.g. {path.with_stem(new).name}) and"
            f" select it by its new name ({select})"
        )


def check_config_files(argv: Sequence[str], conf_dir: str | Path) -> None:
    """Refuse, before Hydra composes, a command line that names an unknown solver or a solver
    twice (:func:`check_overrides`), a config file with a key given twice or a number that
    YAML reads as another number (``mass: 010`` is octal, 8 kg; ``1:30`` is base 60, 90; a
    ``yes`` / ``on`` / ``true`` in a list of numbers is 1), and a config of the user's config
    dirs that a shipped one of the same name would shadow.

    Checks every ``*.yaml`` under ``conf_dir`` and under the user's config dirs of the command
    line ``argv``: ``--config-dir`` / ``-cd`` and ``hydra.searchpath=[...]``. (YAML also reads
    ``.inf`` as infinity and ``yes`` / ``no`` / ``on`` / ``off`` as booleans: every numeric
    setting refuses those by name; ``1e3`` and ``1.0e3`` are both the number 1000.)

    Raises:
        ValueError: ``<file>: key 'mass' appears twice (lines 4 and 33)``, ``<file>: line 27,
            mass: 010: a number with a leading zero is read as octal by YAML (8); write 10``,
            ``<DIR>/robot/irma4u.yaml has the name of the shipped conf/robot/irma4u.yaml, ...
            Rename yours ...``, or a YAML syntax error with its file.
    """
    conf_dir = Path(conf_dir)
    user = _user_config_dirs(argv)
    dirs = [conf_dir, *user]
    known = sorted({p.stem for d in dirs for p in (d / "solvers").glob("*.yaml")})
    check_overrides(argv, known)
    for folder in dirs:
        for path in sorted(folder.rglob("*.yaml")):
            try:
                yaml.load(path.read_text(), Loader=_UniqueKeys)  # a SafeLoader subclass
            except (ValueError, yaml.YAMLError) as exc:
                raise ValueError(f"{path}: {' '.join(str(exc).split())}") from None
    for folder in user:
        _check_not_shadowed(folder, conf_dir)


# ---------------------------------------------------------------------------- run directories
JOB_FAILED = "job_failed.txt"
"""The file a failed job of a sweep leaves in its directory: its one-line error."""

_STARTED: list[tuple[str, Path, str]] = []
"""``(kind, directory, job name)`` of every run (``"run"``) and sweep (``"sweep"``) that
:class:`ClaimRunDirectory` claimed in this process, for :func:`script_main`'s report."""

_LOCKS: list = []
"""The open lock files of the directories this process claimed: held until it exits."""


def _claim(directory, kind: str, job_name: str, resume: bool = False) -> Path:
    """Claim the ``kind`` (``run`` or ``sweep``) ``directory``, created if needed: take the
    lock ``.hydra/run.lock`` for the life of this process (``flock``: released when it ends,
    however it ends), then refuse a directory an earlier run or sweep left results in (its
    ``.hydra/`` and something besides it and the job's log) unless ``resume`` (a script's
    ``resume=true``: it continues what that run left). The claimed directory, absolute;
    else exits naming the directory and the setting to change."""
    out = Path(str(directory)).absolute()
    where = f"{job_name}.py: error: {kind} directory {out}"
    change = f"give another hydra.{kind}.dir (by default each gets a new one)"
    try:
        (out / ".hydra").mkdir(parents=True, exist_ok=True)
        lock = (out / ".hydra" / "run.lock").open("a")
    except OSError as exc:
        reason = "a file is there" if out.exists() and not out.is_dir() else exc.strerror
        raise SystemExit(f"{where} cannot be created: {reason}") from None
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        lock.close()
        raise SystemExit(f"{where} is in use by a run or a sweep still running: {change}") from None
    # decided under the lock: an earlier run left Hydra's record (.hydra/*.yaml) beside the lock
    earlier = any(p.name != "run.lock" for p in (out / ".hydra").iterdir())
    left = sorted(p.name for p in out.iterdir() if p.name not in (".hydra", f"{job_name}.log"))
    if earlier and left and not resume:
        lock.close()
        shown = ", ".join(left[:4]) + (", ..." if len(left) > 4 else "")
        raise SystemExit(
            f"{where} already holds a run or a sweep that finished or stopped ({shown}): {change}"
            " or delete that directory"
        )
    _LOCKS.append(lock)
    return out


class ClaimRunDirectory(Callback):
    """A Hydra callback (``hydra.callbacks`` of ``conf/hydra/default.yaml``) that claims a
    run's or a sweep's directory before Hydra writes anything to it, so that a run never
    overwrites another's files (its ``.hydra/`` record, its log, its tables).

    A second run given the directory of a run or sweep (``hydra.run.dir=DIR`` twice) exits
    before it writes: ``<script>.py: error: run directory DIR is in use by a run or a sweep
    still running: ...`` while the first runs (it holds the directory's lock), ``... already
    holds a run or a sweep that finished or stopped (cables.csv, ...): ...`` after it. A
    directory whose earlier run left nothing but Hydra's record and its log (bad input at the
    start) may be used again, and so may any, by a script whose config says ``resume: true``
    (it continues the run that directory holds).
    """

    def on_run_start(self, config: DictConfig, **kwargs) -> None:
        """Claim ``hydra.run.dir``."""
        name, resume = config.hydra.job.name, config.get("resume") is True
        _STARTED.append(("run", _claim(config.hydra.run.dir, "run", name, resume), name))

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        """Claim ``hydra.sweep.dir`` (its jobs' directories are inside it)."""
        name = config.hydra.job.name
        _STARTED.append(("sweep", _claim(config.hydra.sweep.dir, "sweep", name), name))


def run_job(run: Callable, cfg: DictConfig, prog: str):
    """A script's Hydra task: ``run(cfg, output_dir)`` in the job's directory, its return value
    returned.

    Bad input (a ``ValueError`` or a Hydra / OmegaConf error) in a single run exits with one
    line, ``<prog>: error: <reason>`` (exit status 1). In a sweep one job's error, bad input or
    any other, does not stop the others: it is logged (with its traceback when it is not bad
    input), written to ``<job dir>/job_failed.txt`` and the job returns None (a failed trial to
    Optuna, which goes on); :func:`script_main` names every failed job at the end and exits 1.
    """
    hydra_cfg = HydraConfig.get()
    out = hydra_cfg.runtime.output_dir
    sweep = hydra_cfg.mode == RunMode.MULTIRUN
    try:
        return run(cfg, out)
    except (ValueError, HydraException, OmegaConfBaseException) as exc:
        reason = one_line(exc)
        if not sweep:
            sys.exit(f"{prog}: error: {reason}")
        log.error("%s: error: %s", prog, reason)
    except Exception as exc:
        if not sweep:
            raise
        reason = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        log.exception("%s: this job failed", prog)
    Path(out, JOB_FAILED).write_text(reason + "\n")
    return None  # to Optuna a failed trial (not a number), which the search goes on past


def _job_dirs(sweep: Path) -> list[Path]:
    """The job directories of a sweep directory (each with its ``.hydra/``), in job order."""
    jobs = [p.parent for p in sweep.rglob(".hydra") if p.parent != sweep]
    key = lambda p: [int(x) if x.isdigit() else x for x in p.relative_to(sweep).parts]  # noqa: E731
    return sorted(jobs, key=key)


def _own_overrides(jobs: Sequence[Path]) -> dict[Path, list[str]]:
    """Each job's command-line overrides that not every job of the sweep shares."""
    lists = {}
    for job in jobs:
        path = job / ".hydra" / "overrides.yaml"
        lists[job] = (
            [str(o) for o in (yaml.safe_load(path.read_text()) or [])] if path.is_file() else []
        )
    common = set.intersection(*(set(v) for v in lists.values())) if lists else set()
    return {job: [o for o in v if o not in common] for job, v in lists.items()}


def _failed_jobs(sweep: Path) -> str:
    """The report of a sweep's failed jobs (:data:`JOB_FAILED`), or ``""`` when none failed."""
    jobs = _job_dirs(sweep)
    failed = [j for j in jobs if (j / JOB_FAILED).is_file()]
    if not failed:
        return ""
    own = _own_overrides(jobs)
    others = len(jobs) - len(failed)
    rest = f"the other {others} ran to the end" if others else "none ran to the end"
    lines = [f"{len(failed)} of {len(jobs)} jobs failed ({rest}; sweep dir {sweep}):"]
    for job in failed:
        label = " ".join(own[job]) or "-"
        reason = (job / JOB_FAILED).read_text().strip()
        lines.append(f"  job {job.relative_to(sweep)} [{label}]: {reason}")
    return "\n".join(lines)


_LOG_FORMAT = logging.Formatter("[%(asctime)s][%(name)s][%(levelname)s] - %(message)s")


def _interrupted(kind: str, directory: Path, job_name: str, outputs: Sequence[str]) -> str:
    """What an interrupted run or sweep left: every run (job) directory missing some of
    ``outputs`` is named with the missing files, and a line saying so is appended to its log
    (``<dir>/<job name>.log``), whose earlier lines may name files it never wrote."""
    runs = [directory] if kind == "run" else _job_dirs(directory)
    runs = [r for r in runs if not (r / JOB_FAILED).is_file()]  # reported as failed
    where = f"{kind} dir {directory}"
    if not runs:
        return f"{where}: no job had started"
    lines = []
    for run in runs:
        missing = [name for name in outputs if not (run / name).is_file()]
        if not missing:
            continue
        note = f"interrupted before writing {', '.join(missing)}"
        if (run / "waypoints.partial.csv").is_file():
            note += " (waypoints.partial.csv holds its finished waypoints)"
        logfile = run / f"{job_name}.log"
        if logfile.is_file():  # in the format of Hydra's job log
            record = log.makeRecord(__name__, logging.WARNING, __file__, 0, note, (), None)
            with logfile.open("a") as fh:
                fh.write(_LOG_FORMAT.format(record) + "\n")
        lines.append(f"  {run}: {note}")
    if not lines:
        return f"{where}: the tables of {'the run' if kind == 'run' else 'every job'} are there"
    return f"{where}; {len(lines)} of {len(runs)} without all their tables:\n" + "\n".join(lines)


def script_main(
    main: Callable, prog: str, conf_dir: str | Path, outputs: Sequence[str] = (), status: int = 1
):
    """A script's ``__main__``: :func:`check_config_files` on the command line, then its Hydra
    ``main()``; exits with one line on bad config files (``status``, 1 by default), with the report of the
    failed jobs after a sweep in which some failed (status 1, every job having run), and, on
    Ctrl-C, with what the run or sweep left (status 130): each run directory that lacks some of
    ``outputs`` (e.g. a job stopped while writing its tables) is named, with the missing files.
    """
    try:  # before Hydra composes: unknown or repeated solvers, a YAML key given twice, ...
        check_config_files(sys.argv[1:], conf_dir)
    except ValueError as exc:
        sys.stderr.write(f"{prog}: error: {exc}\n")
        raise SystemExit(status) from None
    try:
        main()
    except KeyboardInterrupt:
        report = "\n".join(_interrupted(*started, outputs) for started in _STARTED)
        sys.stderr.write(f"{prog}: interrupted (Ctrl-C)" + (f"; {report}" if report else "") + "\n")
        raise SystemExit(130) from None
    except SystemExit:  # e.g. Optuna when no trial finished: the failed jobs first
        if failed := _failed_sweeps():
            sys.stderr.write(f"{prog}: {failed}\n")
        raise
    if failed := _failed_sweeps():
        sys.exit(f"{prog}: {failed}")


def _failed_sweeps() -> str:
    """The failed jobs of every sweep of this process (:func:`_failed_jobs`), or ``""``."""
    return "\n".join(filter(None, (_failed_jobs(d) for k, d, _ in _STARTED if k == "sweep")))


def build_kernels(robot: CableRobot, solvers: Mapping, data: PathData) -> dict:
    """Build (or find on disk) the compiled kernels that tracking ``data`` with ``solvers``
    will use (:mod:`cdpr_fk.solvers.kernels`), so that the run itself compiles nothing.

    Returns ``{solver name: kernel file, or None where it could not be built}`` for every
    :class:`~cdpr_fk.solvers.LevenbergMarquardt` with ``compile="auto"`` (for the sensors
    of ``data``, a recording's multi-sensor FK) and every
    :class:`~cdpr_fk.UFKNNSolver` with ``compile="auto"`` and plain SGD or Gauss–Newton (the
    others: none), and under ``"flags"`` the stiffness kernel of ``robot`` that the path loop's
    trust check (the physical flags of each answer) uses.
    """
    out = {}
    wrench = data.wrenches is not None
    for name, solver in solvers.items():
        if getattr(solver, "compile", None) != "auto":
            continue
        if isinstance(solver, LevenbergMarquardt):
            kernel = solver.kernel(wrench, build=True, sensors=tuple(data.sensors or {}))
        elif isinstance(solver, UFKNNSolver):
            applies, kernel = solver.build_kernel(data.lengths, data.wrenches)
            if not applies:  # another optimizer: no kernel to build
                continue
        else:
            continue
        out[name] = None if kernel is None else kernel.path
    ref = stiffness_kernel_for(robot, wrench)
    if ref is not None:
        out["flags"] = None if ref.get(build=True) is None else ref.path
    return out


def run_hparams(robot: CableRobot, data: PathData, settings: Mapping) -> dict:
    """The hparams of a run for TensorBoard: robot, source, size and every scalar setting.

    Args:
        robot, data: the run's robot and path.
        settings: plain nested mappings (e.g. ``{"mu": 50, "lm": {"tol": 1e-10}}``); scalars
            are kept under dotted keys (``lm.tol``), a nested component (an optimizer) as its
            class name (``ufknn.optimizer: SGD``).

    Returns:
        ``{name: number | str | bool}``.
    """
    out: dict = {"robot": robot.name or "robot", "source": data.source, "num_waypoints": len(data)}

    def walk(prefix: str, node: Mapping) -> None:
        for key, value in node.items():
            name = f"{prefix}{key}"
            if isinstance(value, Mapping):
                if "_target_" in value and prefix:  # a nested component: its class name
                    out[name] = str(value["_target_"]).rsplit(".", 1)[-1]
                walk(f"{name}.", value)
            elif isinstance(value, (int, float, str, bool)) and not key.startswith("_"):
                out[name] = value

    walk("", settings)
    return out
