"""Build the compiled kernels of a tracking run ahead of it (`make kernels`, `make benchmark`).

    python scripts/build_kernels.py                     # the kernels of make track
    python scripts/build_kernels.py robot=craft8_measured solvers=[lm]
    python scripts/build_kernels.py --config-dir DIR robot=myrobot   # DIR/robot/myrobot.yaml

Takes the overrides of scripts/track.py (and its --config-dir, a folder of your own configs
searched after conf/, as track.py searches it), instantiates the run's robot, path and solvers,
and builds each kernel that is not on disk yet, here and now — the Levenberg-Marquardt solvers',
UFKNN's SGD and Gauss-Newton steps, the stiffness of one answer for the trust check's physical
flags (15-30 s each on two cores; solvers of the same structure
share one; cdpr_fk.solvers.kernels says where they are kept); prints one line per solver. Exit 1
if a kernel could not be built (the solver then runs its eager code), or, with one line, on bad
input (a config folder that is not there, an unknown override or config); --help lists the
options. Without it, a run builds its missing kernels in the background and solves eagerly
meanwhile."""

import argparse
import logging
import sys
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.errors import HydraException
from hydra.utils import instantiate
from omegaconf.errors import OmegaConfBaseException

from cdpr_fk import cli

CONF = Path(__file__).resolve().parents[1] / "conf"


def parse(argv: list[str]) -> argparse.Namespace:
    """The command line: ``--config-dir DIR`` and track.py's overrides (``--help``: usage)."""
    parser = argparse.ArgumentParser(
        prog="build_kernels.py",
        description="Build the compiled kernels of a track.py run ahead of it.",
    )
    parser.add_argument(
        "--config-dir",
        "-cd",
        metavar="DIR",
        help="a folder of your own configs (DIR/robot/*.yaml, ...), searched after conf/",
    )
    parser.add_argument(
        "overrides", nargs="*", help="track.py's overrides, e.g. robot=craft8_measured solvers=[lm]"
    )
    return parser.parse_intermixed_args(argv)


def search_path(config_dir: str) -> str:
    """The override adding ``config_dir`` to the config search path after conf/ (where
    ``--config-dir`` puts it for track.py). Raises ``ValueError`` if it is not a folder."""
    folder = Path(config_dir).expanduser().resolve()
    if not folder.is_dir():
        raise ValueError(f"--config-dir {config_dir}: no such folder")
    quoted = str(folder).replace("\\", "\\\\").replace("'", "\\'")
    return f"hydra.searchpath=['file://{quoted}']"


def main(argv: list[str]) -> int:
    """Compose ``conf/track.yaml`` with the overrides (and ``--config-dir``); build the
    kernels of its solvers (:func:`cdpr_fk.cli.build_kernels`); exit status."""
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    args = parse(argv)
    overrides = list(args.overrides)
    try:
        extra = [] if args.config_dir is None else [search_path(args.config_dir)]
        dirs = [] if args.config_dir is None else ["--config-dir", args.config_dir]
        cli.check_config_files([*overrides, *dirs], CONF)  # a solver or YAML key given twice
        overrides += extra
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            cfg = cli.merge_variants(compose(config_name="track", overrides=overrides))
        robot = cli.checked_robot(instantiate(cfg.robot))
        data = instantiate(cfg.dataset if cfg.get("dataset") is not None else cfg.path, robot=robot)
        objective = instantiate(cfg.objective, robot=robot)
        active = cli.active_solvers(cfg)  # without those set to null (conf/robot_run/)
        solvers = {name: instantiate(c, objective=objective) for name, c in active.items()}
        built = cli.build_kernels(robot, solvers, data)
    except (ValueError, HydraException, OmegaConfBaseException) as exc:
        sys.exit(f"build_kernels.py: error: {cli.one_line(exc)}")
    for name, path in built.items():
        print(f"{name}: {path if path is not None else 'no kernel (the eager loop)'}")
    if not built:
        print("no solver of this run uses a compiled kernel")
    return int(any(path is None for path in built.values()))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
