"""Self-calibrate a robot's sensor offsets from its static samples (default robot=irma4u):
    python scripts/calibrate.py dataset.path=FILE calibrate.parameters=[swivel_offsets,length_offsets]
Writes the tables, figures/, tensorboard/, then robot.yaml and conf/robot/<name>_calibrated.yaml
(track.py --config-dir <run dir>/conf robot=<name>_calibrated; a copy in DIR/robot/NAME.yaml needs
a NAME no shipped robot has); prints estimates [mm, deg, %] and robot.yaml's values [m, rad, -];
bad input or a robot the data cannot separate from the pose (without calibrate.force=true)
exits 2, Ctrl-C 130, each with one line."""

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.errors import HydraException
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from cdpr_fk import calibration as cal
from cdpr_fk import cli


def run(cfg: DictConfig, output_dir):
    """Compose → instantiate → calibrate → write_calibration → print; returns the result."""
    cli.configure_torch(cfg.torch_threads, 0)
    robot = cli.checked_robot(instantiate(cfg.robot))
    data = instantiate(cfg.dataset, robot=robot)
    c = OmegaConf.to_container(cfg.calibrate, resolve=True)
    static = [c.pop(k) for k in ("static_speed", "static_window_s", "static_rates")]
    force, c["prior"] = c.pop("force"), cal.check_prior(c["prior"], "calibrate.prior")
    samples = cal.pick_samples(data, c.pop("samples"), *static)
    res = cal.calibrate(instantiate(cfg.objective, robot=robot), data, samples=samples, **c)
    ids = None if data.samples is None else data.samples[res.samples]
    print(f"{robot!r}, {len(res.samples)} of {len(data)} samples\n{cal.calibration_summary(res)}")
    key = "calibrate.force=true"
    files = cal.write_calibration(res, output_dir, ids, cfg.tensorboard, force, key)
    name = next(Path(k).stem for k in files if k.startswith("conf/robot/"))
    print(f"run dir {output_dir}; track with: --config-dir {output_dir}/conf robot={name}")
    return res


@hydra.main(version_base="1.3", config_path="../conf", config_name="calibrate")
def main(cfg: DictConfig, output_dir=None):
    """:func:`run` in the run dir; bad input: exit 2, Ctrl-C: exit 130, one line on stderr."""
    try:
        return run(cfg, output_dir or HydraConfig.get().runtime.output_dir)
    except (ValueError, HydraException, OmegaConfBaseException, KeyboardInterrupt) as exc:
        stop = isinstance(exc, KeyboardInterrupt)
        text = "interrupted; no robot.yaml from an unfinished run" if stop else cli.one_line(exc)
        print(f"calibrate: {text.removeprefix('calibrate: ')}", file=sys.stderr)
        sys.exit(130 if stop else 2)


if __name__ == "__main__":  # config files checked first (a YAML key given twice, a shadowed robot)
    cli.script_main(main, "calibrate", Path(__file__).resolve().parents[1] / "conf", status=2)
