"""Self-calibrate a robot's sensor offsets from its static samples (default robot=irma4u).

    python scripts/calibrate.py dataset.path=FILE calibrate.parameters=[swivel_offsets,length_offsets]
Writes parameters.csv, poses.csv, residuals.csv, identifiability.txt, robot.yaml, figures/ and
tensorboard/ to the run dir (calibrate.samples=static: a recording's rests); prints estimates
and weak or unobservable modes; bad input exits 2 with one line. The calibrated robot, also
<run dir>/conf/robot/<name>_calibrated.yaml, tracks with `python scripts/track.py --config-dir
<run dir>/conf robot=<name>_calibrated ...` (or copy robot.yaml to DIR/robot/NAME.yaml, NAME not a shipped robot's: --config-dir DIR robot=NAME)."""

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.errors import HydraException
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from cdpr_fk import cli
from cdpr_fk.calibration import calibrate, calibration_summary, static_samples, write_calibration


def run(cfg: DictConfig, output_dir):
    """Compose → instantiate → calibrate → write_calibration → print; returns the result."""
    cli.configure_torch(cfg.torch_threads, 0)
    robot = cli.checked_robot(instantiate(cfg.robot))
    data = instantiate(cfg.dataset, robot=robot)
    c = OmegaConf.to_container(cfg.calibrate, resolve=True)
    samples, speed, window = (c.pop(k) for k in ("samples", "static_speed", "static_window_s"))
    if samples == "static":
        samples = static_samples(data, speed, window)
    elif isinstance(samples, str):
        raise ValueError(f"calibrate.samples must be null, static or row indices, got {samples!r}")
    result = calibrate(instantiate(cfg.objective, robot=robot), data, samples=samples, **c)
    ids = None if data.samples is None else data.samples[result.samples]
    files = write_calibration(result, output_dir, ids, tensorboard=cfg.tensorboard)
    print(f"{robot!r}, {len(result.samples)} of {len(data)} samples\n{calibration_summary(result)}")
    name = next(Path(k).stem for k in files if k.startswith("conf/robot/"))
    print(f"run dir {output_dir}; track with: --config-dir {output_dir}/conf robot={name}")
    return result


@hydra.main(version_base="1.3", config_path="../conf", config_name="calibrate")
def main(cfg: DictConfig):
    """Hydra entry point: :func:`run` in the run dir; bad input: exit 2, one line."""
    try:
        run(cfg, HydraConfig.get().runtime.output_dir)
    except (ValueError, HydraException, OmegaConfBaseException) as exc:
        print(f"calibrate: {cli.one_line(exc).removeprefix('calibrate: ')}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    try:  # before Hydra composes: a YAML key given twice
        cli.check_config_files(sys.argv[1:], Path(__file__).resolve().parents[1] / "conf")
    except ValueError as exc:
        print(f"calibrate: {exc}", file=sys.stderr)
        sys.exit(2)
    main()
