"""Build the compiled kernels of a tracking run ahead of it (`make kernels`, `make benchmark`).

    python scripts/build_kernels.py                     # the kernels of make track
    python scripts/build_kernels.py robot=craft8_measured solvers=[lm]

Takes the overrides of scripts/track.py, instantiates the run's robot, path and solvers, and
builds each kernel that is not on disk yet, here and now — the Levenberg-Marquardt solvers',
UFKNN's SGD and Gauss-Newton steps, the stiffness of one answer for the trust check's physical
flags (15-30 s each on two cores; solvers of the same structure
share one; cdpr_fk.solvers.kernels says where they are kept); prints one line per solver. Exit 1
if a kernel could not be built (the solver then runs its eager code). Without it, a run builds
its missing kernels in the background and solves eagerly meanwhile."""

import logging
import sys
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from cdpr_fk import cli

CONF = Path(__file__).resolve().parents[1] / "conf"


def main(overrides: list[str]) -> int:
    """Compose ``conf/track.yaml`` with ``overrides``; build the kernels of its LM solvers."""
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = cli.merge_variants(compose(config_name="track", overrides=overrides))
    robot = cli.checked_robot(instantiate(cfg.robot))
    data = instantiate(cfg.dataset if cfg.get("dataset") is not None else cfg.path, robot=robot)
    objective = instantiate(cfg.objective, robot=robot)
    solvers = {name: instantiate(c, objective=objective) for name, c in cfg.solvers.items()}
    built = cli.build_kernels(robot, solvers, data)
    for name, path in built.items():
        print(f"{name}: {path if path is not None else 'no kernel (the eager loop)'}")
    if not built:
        print("no solver of this run uses a compiled kernel")
    return int(any(path is None for path in built.values()))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
