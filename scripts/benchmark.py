"""Speed and accuracy of the project's LM and UFKNN beside scipy ``least_squares``, one process.

Composes ``conf/benchmark.yaml`` (its header lists the parts and a tiny run), runs
:func:`cdpr_bench.run_benchmark`, writes ``benchmark.csv`` and ``benchmark.md`` to the run dir
and prints the table.
"""

from __future__ import annotations

from pathlib import Path

import hydra
import torch
from cdpr_bench import OPTIONS, run_benchmark, to_markdown, write_report
from hydra import compose
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from cdpr_fk.solvers import set_kernel_policy, set_thread_policy


@hydra.main(version_base="1.3", config_path="../conf", config_name="benchmark")
def main(cfg: DictConfig) -> float:
    """Run the benchmark; returns the median B = 1 waypoint time of ``lm`` [µs] (NaN if absent)."""
    if cfg.torch_threads is not None:
        torch.set_num_threads(int(cfg.torch_threads))
    set_thread_policy(cfg.thread_policy)
    set_kernel_policy(cfg.kernels)  # the warm solvers are measured: missing kernels built first
    task_overrides = list(HydraConfig.get().overrides.task)
    robot = instantiate(cfg.robot)
    path = instantiate(cfg.path, robot=robot)

    def make_lm(rob, **overrides):
        return instantiate(cfg.lm, objective=instantiate(cfg.objective, robot=rob), **overrides)

    def make_ufknn(optimizer: str, threshold: float, max_steps: int | None):
        # Re-compose so that the optimizer group's defaults and interpolations resolve as usual.
        extra = [f"ufknn/optimizer={optimizer}", f"ufknn.threshold={threshold}"]
        if max_steps is not None:  # a cap holds for the warm-up too (Algorithm 1: up to 2e5)
            extra += [f"ufknn.max_steps={max_steps}", f"ufknn.warmup_max_steps={10 * max_steps}"]
        sub = compose(config_name="benchmark", overrides=[*task_overrides, *extra])
        return instantiate(sub.ufknn, objective=instantiate(sub.objective, robot=robot))

    rows = run_benchmark(
        robot,
        path,
        make_lm,
        make_ufknn,
        tol=float(cfg.scipy_tol),
        mu=float(cfg.objective.mu),  # the objective's weight, for scipy's residuals too
        seed=int(cfg.seed),
        parts=list(cfg.parts),
        b1_threads=cfg.b1_threads,
        load=bool(cfg.load),
        load_parts=list(cfg.load_parts),
        load_max_s=float(cfg.load_max_s),
        fresh_process=(str(Path(__file__).resolve().parents[1] / "conf"), task_overrides),
        **{key: OmegaConf.to_container(cfg[key], resolve=True) for key in OPTIONS},
    )
    csv_path, md_path = write_report(rows, HydraConfig.get().runtime.output_dir)
    print(to_markdown(rows))
    print(f"wrote {csv_path} and {md_path}")
    lm_rows = [r for r in rows if r.part == "latency" and r.solver == "lm"]
    return float(lm_rows[0].median_us) if lm_rows else float("nan")


if __name__ == "__main__":
    main()
