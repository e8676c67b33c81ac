"""The workspace map of a robot: equilibrium, feasibility, stability, FK sensitivity per point.
    python scripts/workspace.py robot=irma4u workspace.num_points=100000
    python scripts/workspace.py hydra.run.dir=DIR resume=true     # continue a killed map
    python scripts/workspace.py -m hydra/launcher=local workspace.num_parts=2 workspace.part=0,1
    python scripts/workspace.py workspace.merge=SWEEP_DIR           # merge a split map
Writes workspace.parquet, summary.txt, figures/ and tensorboard/ to the run dir and prints the
summary; bad input exits 1 with one line, Ctrl-C 130 (resume=true continues the map)."""

from pathlib import Path

import hydra
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from cdpr_fk import cli
from cdpr_fk.analysis import workspace_map as wm


def run(cfg: DictConfig, output_dir):
    """Compose → instantiate → map (or merge) → print the summary; returns it."""
    cli.configure_torch(cfg.torch_threads, 0)
    w = OmegaConf.to_container(cfg.workspace, resolve=True)
    merge, part, num_parts = w.pop("merge"), w.pop("part"), w.pop("num_parts")
    if merge is not None:
        summary = wm.merge_workspace(merge, output_dir, cfg.tensorboard)
        spec = wm.load_spec(output_dir)
    else:
        robot = cli.checked_robot(instantiate(cfg.robot))
        spec = wm.workspace_spec(robot, **w)
        summary = wm.map_workspace(
            robot, spec, output_dir, part, num_parts, cfg.resume, cfg.tensorboard, cfg.progress
        )
    if summary is None:
        print(f"part {part} of {num_parts} written to {output_dir}; merge the sweep dir after")
    else:
        print(f"{wm.format_summary(summary, spec)}\nrun dir {output_dir}")
    return summary


@hydra.main(version_base="1.3", config_path="../conf", config_name="workspace")
def main(cfg: DictConfig):
    """Hydra entry point: :func:`run` in the run dir (a sweep's failed jobs named at the end)."""
    return cli.run_job(run, cfg, "workspace.py")


if __name__ == "__main__":  # config files checked first; Ctrl-C: what the run left, named
    outputs = (wm.MAP_FILE, "summary.txt")
    cli.script_main(main, "workspace.py", Path(__file__).resolve().parents[1] / "conf", outputs)
