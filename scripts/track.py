"""Track the paper's reference path with the LM baseline and UFKNN, and report (paper §6).

    python scripts/track.py                              # make track: craft4, spiral, both solvers
    python scripts/track.py robot=craft8_measured path.mode=gravity solvers=[lm] lm.tol=1e-12
    python scripts/track.py -m ufknn.hidden=40,160       # a sweep; hparams_search=ufknn_optuna

Writes the tables, figures/ and tensorboard/ to the Hydra run dir, prints the summary table and
returns ``optimized_metric``; bad input exits 1 with one line; a sweep runs every job and names
the failed ones at the end (exit 1); Ctrl-C names the run dirs left without their tables (130)."""

from pathlib import Path

import hydra
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from cdpr_fk import cli
from cdpr_fk.experiment import run_tracking

TABLES = ("waypoints.csv", "cables.csv", "summary.csv", "summary.txt")  # a run's, in that order


def run(cfg: DictConfig, output_dir):
    """Compose → instantiate → :func:`cdpr_fk.experiment.run_tracking` → print → the metric."""
    cli.merge_variants(cfg)  # solver variants: their base's settings, then their own
    cli.configure_torch(cfg.torch_threads, cfg.seed)
    robot = cli.checked_robot(instantiate(cfg.robot))
    data = instantiate(cfg.dataset if cfg.get("dataset") is not None else cfg.path, robot=robot)
    if cfg.init_pose is not None:
        data = data.replace(init_pose=robot.as_tensor(list(cfg.init_pose), "init_pose"))
    objective = instantiate(cfg.objective, robot=robot)  # once: every solver minimises it
    solvers = {n: instantiate(c, objective=objective) for n, c in cli.active_solvers(cfg).items()}
    loggers = {k: instantiate(v) for k, v in (cfg.logger or {}).items()} if cfg.tensorboard else {}
    plain = OmegaConf.to_container(cfg, resolve=True)
    hp = cli.run_hparams(robot, data, {**plain["solvers"], "mu": objective.mu, "seed": cfg.seed})
    opts = {k: plain[k] for k in ("figures", "flags", "trust")} | {"groups": plain["report_groups"]}
    result = run_tracking(robot, data, solvers, output_dir, loggers, hparams=hp, **opts)
    print(f"{robot!r}, {len(data)} waypoints ({data.source}); run dir {output_dir}")
    print(result.table)
    if result.kernel_note:
        print(result.kernel_note)
    return result.metric(cfg.optimized_metric.name, cfg.optimized_metric.solver)


@hydra.main(version_base="1.3", config_path="../conf", config_name="track")
def main(cfg: DictConfig):
    """Hydra entry point: :func:`run` in the run dir; bad input exits 1 with one line (in a
    sweep: the job fails, the others run, the failed ones are named at the end)."""
    return cli.run_job(run, cfg, "track.py")


if __name__ == "__main__":  # config files checked first; Ctrl-C: what the run left, named
    cli.script_main(main, "track.py", Path(__file__).resolve().parents[1] / "conf", TABLES)
