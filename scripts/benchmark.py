"""Benchmark: the project's LM and UFKNN beside scipy least_squares (issue 7).

Compose ``conf/benchmark.yaml``, build the robot, the path and the solvers, run
:func:`cdpr_bench.run_benchmark`, write ``benchmark.csv`` / ``benchmark.md`` to the run dir and
print the table. See the config for the parts and a tiny configuration.
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
import torch
from cdpr_bench import run_benchmark, to_markdown, write_report
from hydra import compose
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

log = logging.getLogger("benchmark")


@hydra.main(version_base="1.3", config_path="../conf", config_name="benchmark")
def main(cfg: DictConfig) -> float:
    if cfg.torch_threads is not None:
        torch.set_num_threads(int(cfg.torch_threads))
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    task_overrides = list(HydraConfig.get().overrides.task)
    robot = instantiate(cfg.robot)
    path = instantiate(cfg.path, robot=robot)

    def make_lm(rob, **overrides):
        return instantiate(cfg.lm, robot=rob, **overrides)

    def make_ufknn(optimizer: str, threshold: float, max_steps: int | None):
        # Re-compose so the optimizer group's defaults and interpolations resolve as usual.
        extra = [f"ufknn/optimizer={optimizer}", f"ufknn.threshold={threshold}"]
        if max_steps is not None:
            extra.append(f"ufknn.max_steps={max_steps}")
        sub = compose(config_name="benchmark", overrides=[*task_overrides, *extra])
        return instantiate(sub.ufknn, robot=robot)

    rows = run_benchmark(
        robot,
        path,
        make_lm,
        make_ufknn,
        tol=float(cfg.scipy_tol),
        mu=float(cfg.mu),
        seed=int(cfg.seed),
        parts=list(cfg.parts),
        lm_variants=OmegaConf.to_container(cfg.lm_variants, resolve=True),
        b1_threads=cfg.b1_threads,
        latency=OmegaConf.to_container(cfg.latency, resolve=True),
        problems=OmegaConf.to_container(cfg.problems, resolve=True),
        batched=OmegaConf.to_container(cfg.batched, resolve=True),
        ufknn=OmegaConf.to_container(cfg.bench_ufknn, resolve=True),
        cuda=OmegaConf.to_container(cfg.cuda, resolve=True),
    )
    csv_path, md_path = write_report(rows, out_dir)
    print(to_markdown(rows))
    log.info("wrote %s and %s", csv_path, md_path)
    lm_rows = [r for r in rows if r.part == "latency" and r.solver == "lm"]
    return float(lm_rows[0].median_us) if lm_rows else float("nan")


if __name__ == "__main__":
    main()
