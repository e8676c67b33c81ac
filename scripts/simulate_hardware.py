"""Write a realistic simulated hardware recording (paper §7 set-up) for any robot config.

    python scripts/simulate_hardware.py robot=craft8_measured simulate.calibration_error=0.003

Thin: compose → instantiate → :func:`cdpr_fk.data.simulate.simulate_recording`.
"""

from __future__ import annotations

import logging
import sys

import hydra
from hydra.utils import instantiate
from omegaconf import DictConfig

log = logging.getLogger("simulate_hardware")


@hydra.main(version_base="1.3", config_path="../conf", config_name="simulate_hardware")
def main(cfg: DictConfig) -> str:
    try:
        robot = instantiate(cfg.robot)
        simulate = instantiate(cfg.simulate)
        sim = simulate(robot, output=cfg.output)
    except ValueError as exc:
        print(f"simulate_hardware: {' '.join(str(exc).split())}", file=sys.stderr)
        sys.exit(2)
    print(f"wrote {len(sim.table)} samples of {robot.name or 'robot'} to {sim.path}")
    return str(sim.path)


if __name__ == "__main__":
    main()
