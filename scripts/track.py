"""Track the paper's reference path with the LM baseline and UFKNN, and report (paper §6).

    python scripts/track.py                                   # make track: craft4, spiral, both solvers
    python scripts/track.py experiment=paper                  # Table 1 exactly
    python scripts/track.py robot=craft8_measured path.mode=gravity
    python scripts/track.py solvers=[lm] lm.tol=1e-12
    python scripts/track.py -m ufknn.hidden=40,160            # a sweep (hydra/launcher=local: joblib)
    python scripts/track.py hparams_search=ufknn_optuna       # Optuna over UFKNN hyperparameters

Writes to the Hydra run dir (outputs/track/<date_time>/): waypoints.csv, cables.csv, summary.csv,
summary.txt, figures/*.png, tensorboard/, .hydra/; prints the summary table. Returns the
configured metric (``optimized_metric``) for sweepers. Bad input exits with status 1 and a
one-line reason.
"""

from __future__ import annotations

import dataclasses
import logging
import re
import sys
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.errors import HydraException
from hydra.utils import instantiate
from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException

from cdpr_fk.experiment import as_tracking_input, run_tracking

log = logging.getLogger("track")


def _one_line(exc: BaseException) -> str:
    """The innermost message of an exception chain, on one line."""
    key = re.search(r"full_key: (\S+)", str(exc))
    while exc.__cause__ is not None:
        exc = exc.__cause__
    text = " ".join(str(exc).split())
    if not isinstance(exc, ValueError):
        text = f"{type(exc).__name__}: {text}"
    return f"{text} (config: {key.group(1)})" if key and key.group(1) not in text else text


def run(cfg: DictConfig, output_dir: str | Path) -> float | None:
    """Compose → instantiate → :func:`cdpr_fk.experiment.run_tracking` → print → the metric."""
    if cfg.get("torch_threads"):
        torch.set_num_threads(int(cfg.torch_threads))
    torch.manual_seed(int(cfg.seed))
    out = Path(output_dir)
    solvers = list(cfg.solvers)
    unknown = [
        s for s in solvers if not isinstance(cfg.get(s), DictConfig) or "_target_" not in cfg[s]
    ]
    if not solvers or unknown:
        raise ValueError(
            f"solvers must be a non-empty list of solver configs (lm, ufknn); "
            f"no solver config for {unknown or solvers}"
        )

    robot = instantiate(cfg.robot)
    source = cfg.dataset if cfg.get("dataset") is not None else cfg.path
    data = as_tracking_input(instantiate(source, robot=robot))
    if cfg.get("init_pose") is not None:
        init_pose = robot.as_tensor(list(cfg.init_pose), "init_pose")
        data = dataclasses.replace(data, init_pose=init_pose)
    trackers = {name: instantiate(cfg[name], robot=robot) for name in solvers}
    loggers = []
    if cfg.get("tensorboard"):
        from cdpr_fk.loops.loggers import TensorBoardLogger

        hparams = {
            "robot": robot.name or "robot",
            "source": data.source,
            "num_waypoints": len(data),
            "mu": cfg.mu,
            "seed": cfg.seed,
            "solvers": ",".join(solvers),
        }
        for name in solvers:  # the scalar knobs of each solver, e.g. ufknn.hidden, lm.tol
            for key, value in cfg[name].items():
                if isinstance(value, (int, float, str, bool)) and not key.startswith("_"):
                    hparams[f"{name}.{key}"] = value
            opt = cfg[name].get("optimizer")
            if isinstance(opt, DictConfig) and "_target_" in opt:
                hparams[f"{name}.optimizer"] = opt._target_.rsplit(".", 1)[-1]
                if "lr" in opt:
                    hparams[f"{name}.optimizer.lr"] = opt.lr
        loggers.append(
            TensorBoardLogger(
                out / "tensorboard",
                robot,
                data.lengths,
                data.wrenches,
                data.poses,
                data.tensions,
                hparams=hparams,
            )
        )
    try:
        result = run_tracking(robot, data, trackers, out, loggers=loggers, figures=cfg.figures)
    finally:
        for logger in loggers:
            logger.close()
    print(f"{robot!r}, {len(data)} waypoints ({data.source}); run dir {out}")
    print(result.table)
    metric = result.metric(cfg.optimized_metric.name, cfg.optimized_metric.solver)
    if metric is None:
        log.warning(
            "optimized_metric %s is not available (no ground truth?)", cfg.optimized_metric.name
        )
    return metric


@hydra.main(version_base="1.3", config_path="../conf", config_name="track")
def main(cfg: DictConfig) -> float | None:
    """Hydra entry point: :func:`run` in the run dir, bad input → exit 1 with a one-line reason."""
    try:
        return run(cfg, HydraConfig.get().runtime.output_dir)
    except (ValueError, HydraException, OmegaConfBaseException) as exc:
        log.debug("bad input", exc_info=True)
        sys.exit(f"track.py: error: {_one_line(exc)}")


if __name__ == "__main__":
    main()
