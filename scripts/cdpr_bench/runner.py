"""One benchmark run: the selected parts in order, one list of rows, the system facts last.

With ``load=True`` each of ``load_parts`` runs twice: quiet, then beside one busy process
(:func:`~cdpr_bench.load.busy_process`, started for that part and killed after it); each load
row follows its quiet twin, with ``condition`` ``"load"`` and ``vs_quiet`` its time ÷ the quiet
one.
"""

from __future__ import annotations

import logging
import tempfile
import time

import torch

from cdpr_fk.solvers import get_thread_policy
from cdpr_fk.solvers.threads import last_choice

from . import sag_suite, suites, workspace_suite
from .load import busy_process
from .table import BenchRow
from .timing import load_average, machine_info, torch_threads

log = logging.getLogger(__name__)

PARTS = ("latency", "batched", "ufknn", "cuda", "real_robot", "sag", "first_call")
OPTIONS = ("lm_variants", "latency", "problems", "batched", "bench_ufknn", "cuda", "real_robot")
OPTIONS += ("sag",)
_B1_PARTS = ("latency", "ufknn")  # run with b1_threads torch threads
LOAD_PARTS = ("latency", "batched")  # the parts that load=True repeats under load


def _variants(lm_variants: dict | None) -> dict[str, dict]:
    """``{name: {"flags": bool, "overrides": LM arguments, "fused": bool}}`` (default: one
    plain ``lm``; ``fused: false``: batches without the fused kernel, the batch-last eager path)."""
    specs, keys = {}, {"flags", "overrides", "fused"}
    for name, spec in ({"lm": {}} if lm_variants is None else lm_variants).items():
        spec = dict(spec or {})
        if set(spec) - keys:
            raise ValueError(
                f"lm_variants.{name}: unknown keys {sorted(set(spec) - keys)}; a variant is"
                " {flags: bool, overrides: {LevenbergMarquardt arguments}, fused: bool}"
            )
        specs[name] = {
            "flags": bool(spec.get("flags")),
            "overrides": spec.get("overrides") or {},
            "fused": bool(spec.get("fused", True)),
        }
    if not specs:
        raise ValueError("lm_variants: give at least one variant")
    return specs


def system_rows(extra: dict[str, str]) -> list[BenchRow]:
    """Part 4: :func:`~cdpr_bench.timing.machine_info` and ``extra`` as ``system`` rows."""
    return [BenchRow(part="system", case=k, note=v) for k, v in {**machine_info(), **extra}.items()]


def run_benchmark(
    robot,
    path,
    make_lm,
    make_ufknn=None,
    *,
    tol,
    mu=50.0,
    seed=0,
    parts=PARTS,
    b1_threads=None,
    load=False,
    load_parts=LOAD_PARTS,
    load_max_s=1800.0,
    fresh_process=None,
    **options,
) -> list[BenchRow]:
    """The rows of ``parts`` on a float64 CPU ``robot``, system facts last.

    ``make_lm(robot, **overrides)`` -> LM; ``make_ufknn(optimizer, threshold, max_steps)`` ->
    UFKNN waypoint solver; ``options``: the :data:`OPTIONS` dicts of ``conf/benchmark.yaml``;
    ``load``: repeat ``load_parts`` beside one busy process (at most ``load_max_s`` [s] each);
    ``fresh_process``: ``(conf dir, overrides)`` of part ``first_call`` (the run's own config).
    """
    if set(parts) - set(PARTS) or set(options) - set(OPTIONS) or set(load_parts) - set(PARTS):
        bad = sorted(set(parts) - set(PARTS)) + sorted(set(options) - set(OPTIONS))
        bad += sorted(set(load_parts) - set(PARTS))
        raise ValueError(f"unknown parts or options {bad}; parts: {PARTS}, options: {OPTIONS}")
    if "first_call" in parts and fresh_process is None:
        raise ValueError("parts includes 'first_call' but fresh_process is None")
    if "ufknn" in parts and make_ufknn is None:
        raise ValueError("parts includes 'ufknn' but make_ufknn is None")
    specs = _variants(options.get("lm_variants"))
    opt = {k: dict(options.get(k) or {}) for k in OPTIONS if k != "lm_variants"}
    batched, cuda, uf = opt["batched"], opt["cuda"], opt["bench_ufknn"]
    name = batched.pop("lm_variant", None) or next(iter(specs))
    refs = batched.get("reference_variant")  # timed in turn with it (B >= 1000): a name or list
    refs = [] if refs is None else [refs] if isinstance(refs, str) else list(refs)
    for key, chosen in [("lm_variant", name)] + [("reference_variant", r) for r in refs]:
        if chosen not in specs:
            raise ValueError(f"batched.{key} {chosen!r} is not one of {sorted(specs)}")

    def variant(rob, key=name):
        spec = specs[key]
        return suites.LMVariant(make_lm(rob, **spec["overrides"]), spec["flags"], spec["fused"])

    lms = {key: variant(robot, key) for key in specs}
    sizes, scipy_sizes = batched.get("batch_sizes", [1]), batched.get("scipy_batch_sizes", [])
    large = batched.get("large_batch_sizes", [])
    need = [*sizes, *scipy_sizes] if "batched" in parts else [1]
    need += cuda.setdefault("batch_sizes", [1]) if "cuda" in parts else []
    gen = torch.Generator().manual_seed(int(seed))
    if {"batched", "cuda"} & set(parts):
        probs = suites.random_feasible_problems(robot, max(need), gen, **opt["problems"])

    def run(part: str) -> list[BenchRow]:
        if part == "latency":
            b1 = {k: v for k, v in lms.items() if v.fused}  # (fused: batches only)
            return suites.latency_b1(robot, b1, path, tol, mu, **opt["latency"])
        if part == "batched":
            reps = batched.get("repeats", 3)
            same = dict(part=part, solver=name)
            big = [b for b in sizes if b >= 1000] if refs else []
            pair = {k: lms[k] for k in [name, *refs]} if big else {}
            small = [b for b in sizes if b not in big]
            return (
                suites.batched_throughput([robot], lambda _: lms[name], probs, small, reps, **same)
                + suites.alternating_throughput(robot, pair, probs, big, reps, part)
                + suites.chunked_throughput(robot, lms[name], large, gen, opt["problems"], **same)
                + suites.scipy_throughput(robot, probs, scipy_sizes, tol, mu)
                + workspace_suite.workspace_rows(robot, batched.get("workspace_sizes", []), reps)
            )
        if part == "ufknn":
            args = (uf.get("optimizers", ["adam"]), uf.get("thresholds", [0.0015]), robot, path)
            return suites.ufknn_tracking(make_ufknn, *args, uf.get("max_steps"))
        if part == "sag":  # sagging cables: their own robots, paths and scipy baseline
            return sag_suite.sag_rows(make_lm, tol, mu, seed, **opt["sag"])
        if part == "first_call":
            return suites.first_call(*fresh_process)
        if part == "real_robot":
            rr = opt["real_robot"]
            with tempfile.TemporaryDirectory() as tmp:
                return suites.real_robot(
                    suites.pulley_robot(rr.get("robot", "irma4u")),
                    int(rr.get("samples", 100)),
                    int(rr.get("calibration_samples", 1000)),
                    int(seed),
                    tmp,
                )
        if not torch.cuda.is_available():
            note = "CUDA not available on this machine (torch.cuda.is_available() is False)"
            return [BenchRow(part="cuda", case="skipped", device="cuda", note=note)]
        dtypes = [getattr(torch, d) for d in cuda.get("dtypes", ["float64", "float32"])]
        gpus = [robot.to(device="cuda", dtype=dt) for dt in dtypes]
        reps = cuda.get("repeats", 3)
        return suites.batched_throughput(
            gpus, variant, probs, cuda["batch_sizes"], reps, part=part, solver=name
        )

    rows, facts = [], {"load_avg_1m_at_start": load_average()}
    facts["thread_policy"] = str(get_thread_policy())
    for part in (p for p in PARTS if p in parts):
        quiet = _part(run, part, b1_threads, "quiet", facts)
        if not (load and part in load_parts):
            rows += quiet
            continue
        with busy_process(load_max_s) as proc:
            facts[f"load_avg_1m_at_load_{part}"] = load_average()
            loaded = _part(run, part, b1_threads, "load", facts)
        facts[f"load_process_{part}"] = proc.describe()
        rows += side_by_side(quiet, loaded)
    return rows + system_rows(facts)


def _part(run, part: str, b1_threads, condition: str, facts: dict) -> list[BenchRow]:
    """The rows of ``run(part)``, labelled ``condition``; its wall time goes into ``facts``."""
    log.info("benchmark part %s (%s)", part, condition)
    start = time.perf_counter()
    with torch_threads(b1_threads if part in _B1_PARTS else None):
        rows = run(part)
    choice = last_choice()
    for r in rows:
        r.condition = condition
        notes = [r.note]
        notes += [f"torch threads {b1_threads}"] if part in _B1_PARTS and b1_threads else []
        if part in _B1_PARTS and choice is not None and not r.solver.startswith("scipy"):
            notes.append(f"solver threads {choice.threads} (policy {choice.policy})")
        r.note = "; ".join(x for x in notes if x)
    suffix = "" if condition == "quiet" else f"_{condition}"
    facts[f"time_part_{part}{suffix}_s"] = f"{time.perf_counter() - start:.1f}"
    return rows


def _twin_key(row: BenchRow) -> tuple:
    return row.part, row.case, row.solver, row.batch, row.device, row.dtype


def side_by_side(quiet: list[BenchRow], loaded: list[BenchRow]) -> list[BenchRow]:
    """``quiet`` with each of ``loaded`` after its twin (same part, case, solver, B, device,
    dtype), its ``vs_quiet`` = its ``median_us`` ÷ the twin's; unmatched load rows last."""
    twins = {_twin_key(r): r for r in loaded}
    out = []
    for r in quiet:
        out.append(r)
        twin = twins.pop(_twin_key(r), None)
        if twin is None:
            continue
        if r.median_us and twin.median_us is not None:
            twin.vs_quiet = twin.median_us / r.median_us
        out.append(twin)
    return out + list(twins.values())
