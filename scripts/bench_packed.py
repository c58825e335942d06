"""Benchmark of packed runs (``pmform.simulate_many``), with the single run and the sweep
beside it, as medians and ratios (these machines are noisy).

Packed paper runs: K copies of the bundled paper scenario (4 agents) with ``control.beta``
spread over [1.5, 2.5] and ``control.alpha`` over [0.9, 1.1], so that no two runs are alike,
simulated by one ``simulate_many`` call in one process (one core): agent-steps per second
(the runs' steps times 4, over the call's wall time, building the pack included), beside
the same scenarios run one by one with ``pmform.simulate`` (a sample of them, the rate of
their loops), and the largest difference of a sampled run's positions from the run alone.

A sweep of the paper scenario over ``control.beta`` (``--sweep-pack`` runs, one local worker
process), with ``--pack`` equal to the number of runs and without: runs per second and
their ratio, and whether the tables agree (every column but ``wall_time``, floats to 1e-9).

Single run, sweep and pack, this tree against a reference tree (``--reference``, e.g. a
``git archive`` of the commit before packing), each measured in a fresh process,
alternating: the paper run's loop (``metrics["wall_time"]``, median of repeats), the
sweep's time per run beyond the runs' own loops (a sweep of the paper scenario over
``control.beta`` with one local worker process), and the agent-steps per second of one
``simulate_many`` call on the K runs.

Beside VMAS (``--vmas``, where ``vmas`` and PyTorch are installed; neither is a dependency
of pmform): VMAS 1.5 (M. Bettini, R. Kortvelesy, J. Blumenkamp, A. Prorok, "VMAS: A
Vectorized Multi-Agent Simulator for Collective Robot Learning", DARS 2022) stepping K
vectorised 4-agent environments of its ``simple_spread`` and ``navigation`` scenarios on
the CPU with one thread (``torch.set_num_threads(1)``), continuous actions drawn once and
given at every step (the step alone is timed), in the same run as pmform's pack: its
agent-steps per second and pmform's over it.

Usage::

    python scripts/bench_packed.py                       # K = 1000, 3 repeats
    python scripts/bench_packed.py --vmas --sweep-pack 0  # and VMAS beside the pack
    python scripts/bench_packed.py --runs 200 --repeats 5
    python scripts/bench_packed.py --reference /tmp/pmform-before --rounds 5
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import pmform


def paper_runs(k: int) -> list[pmform.Scenario]:
    """K paper scenarios, each with gains of its own."""
    base = pmform.load_scenario(pmform.PAPER_SCENARIO)
    spread = np.linspace(0.0, 1.0, k)
    return [base.with_overrides({"control.beta": 1.5 + float(s),
                                 "control.alpha": 0.9 + 0.2 * float((7 * s) % 1.0)})
            for s in spread]


def bench_pack(k: int, repeats: int, sample: int) -> None:
    scenarios = paper_runs(k)
    pmform.simulate_many(scenarios[:2])                        # compile, load
    rates, results = [], None
    for _ in range(repeats):
        started = time.perf_counter()
        results = pmform.simulate_many(scenarios)
        seconds = time.perf_counter() - started
        steps = sum(r.metrics["steps"] for r in results)
        rates.append(4 * steps / seconds)
    picked = np.linspace(0, k - 1, min(sample, k)).astype(int)
    alone = {int(i): pmform.simulate(scenarios[i]) for i in picked}
    single = [4 * a.metrics["steps"] / a.metrics["wall_time"] for a in alone.values()]
    worst = max(float(np.abs(results[i].positions - a.positions).max())
                for i, a in alone.items())
    statuses = {}
    for r in results:
        statuses[r.metrics["status"]] = statuses.get(r.metrics["status"], 0) + 1
    same = all(results[i].metrics["status"] == a.metrics["status"]
               and results[i].metrics["steps"] == a.metrics["steps"] for i, a in alone.items())
    print(f"packed paper runs, K = {k}: {statuses}")
    print(f"  simulate_many: {statistics.median(rates):12,.0f} agent-steps/s (median of "
          f"{repeats}: {', '.join(f'{r:,.0f}' for r in rates)})")
    print(f"  simulate, one by one ({len(alone)} of them): {statistics.median(single):12,.0f}"
          f" agent-steps/s (median, loop only)")
    print(f"  ratio packed / alone: {statistics.median(rates) / statistics.median(single):.2f}")
    print(f"  largest position difference from the run alone over {len(alone)} runs: "
          f"{worst:.2e} m; status and steps equal: {same}")


VMAS_SCENARIOS = ("simple_spread", "navigation")
"""The VMAS scenarios measured beside the pack (4 agents each)."""


def vmas_rate(name: str, k: int, steps: int) -> float:
    """Agent-steps per second of VMAS stepping ``k`` vectorised environments of scenario
    ``name`` (4 agents) for ``steps`` steps on the CPU, one thread, after 10 steps untimed."""
    import torch
    import vmas

    torch.set_num_threads(1)
    env = vmas.make_env(name, num_envs=k, device="cpu", continuous_actions=True, seed=0,
                        n_agents=4)
    env.reset()
    actions = [env.get_random_action(agent) for agent in env.agents]
    for _ in range(10):
        env.step(actions)
    started = time.perf_counter()
    for _ in range(steps):
        env.step(actions)
    return steps * k * len(env.agents) / (time.perf_counter() - started)


def bench_vmas(k: int, repeats: int) -> None:
    """VMAS beside pmform's pack of K paper runs, alternating (medians of ``repeats``)."""
    try:
        import vmas  # noqa: F401
    except ImportError:
        print("VMAS: not installed (pip install vmas, with PyTorch); skipped")
        return
    ours, theirs = [], {name: [] for name in VMAS_SCENARIOS}
    for _ in range(repeats):
        for name in VMAS_SCENARIOS:
            theirs[name].append(vmas_rate(name, k, 300))
        ours.append(measure_pack(k)["rate"])
    rate = statistics.median(ours)
    print(f"pmform, {k} packed paper runs: {rate:12,.0f} agent-steps/s (median of {repeats})")
    for name, rates in theirs.items():
        median = statistics.median(rates)
        print(f"VMAS {name}, {k} envs of 4 agents, one thread: {median:12,.0f} agent-steps/s;"
              f" pmform / VMAS {rate / median:.2f}")


def bench_sweep_pack(runs: int) -> None:
    base = pmform.load_scenario(pmform.PAPER_SCENARIO)
    grid = {"control.beta": [1.5 + k / runs for k in range(runs)]}
    rates, tables = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for pack in (1, runs):
            started = time.perf_counter()
            tables[pack] = pmform.sweep(base, grid=grid, out=Path(tmp) / f"pack{pack}",
                                        workers=1, pack=pack)
            rates[pack] = runs / (time.perf_counter() - started)
    agree = all(np.isclose(a[key], b[key], rtol=1e-9, atol=1e-9)
                if isinstance(a[key], float) else a[key] == b[key]
                for a, b in zip(tables[1], tables[runs], strict=True) for key in a
                if key != "wall_time")
    print(f"sweep of {runs} paper runs, one worker: {rates[1]:.1f} runs/s alone, "
          f"{rates[runs]:.1f} runs/s with --pack {runs} (ratio {rates[runs] / rates[1]:.1f});"
          f" tables agree: {agree}")


def measure_single(repeats: int) -> dict[str, float]:
    """Median loop time of the paper run (``metrics["wall_time"]``, s) and median processor
    time of the whole ``simulate`` call (s; less sensitive to other jobs than wall time)."""
    sc = pmform.load_scenario(pmform.PAPER_SCENARIO)
    pmform.simulate(sc)
    loops, cpu = [], []
    for _ in range(repeats):
        started = time.process_time()
        loops.append(pmform.simulate(sc).metrics["wall_time"])
        cpu.append(time.process_time() - started)
    return {"loop": statistics.median(loops), "cpu": statistics.median(cpu)}


def measure_sweep(runs: int) -> dict[str, float]:
    """The sweep's time per run beyond the runs' own loops (s), one worker process."""
    base = pmform.load_scenario(pmform.PAPER_SCENARIO)
    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        rows = pmform.sweep(base, grid={"control.beta": [1.5 + k / runs for k in range(runs)]},
                            out=Path(tmp) / "sweep", workers=1)
        total = time.perf_counter() - started
    return {"overhead": (total - sum(r["wall_time"] for r in rows)) / len(rows)}


def measure_pack(k: int) -> dict[str, float]:
    """Agent-steps per second of one ``simulate_many`` call on K paper runs (after a call on
    two of them, which compiles and loads what it needs)."""
    scenarios = paper_runs(k)
    pmform.simulate_many(scenarios[:2])
    started = time.perf_counter()
    steps = sum(r.metrics["steps"] for r in pmform.simulate_many(scenarios))
    return {"rate": 4 * steps / (time.perf_counter() - started)}


def child(what: str, repeats: int, runs: int, k: int) -> None:
    value = {"single": lambda: measure_single(repeats), "sweep": lambda: measure_sweep(runs),
             "pack": lambda: measure_pack(k)}[what]()
    print(json.dumps(value))


def in_process(tree: Path, what: str, repeats: int, runs: int, k: int) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, __file__, "--child", what, "--repeats",
                          str(repeats), "--sweep-runs", str(runs), "--runs", str(k)], env=env,
                         check=True, capture_output=True, text=True, cwd=tree).stdout
    return json.loads(out.strip().splitlines()[-1])


def bench_against(reference: Path, rounds: int, repeats: int, runs: int, k: int) -> None:
    """The paper run, the sweep's overhead and K packed paper runs, in fresh processes of
    this tree and the reference, alternating; medians and their ratio (this / reference)."""
    here = Path(pmform.__file__).resolve().parents[1]
    units = {"loop": ("ms per paper run's loop", 1e3),
             "cpu": ("ms processor time per simulate", 1e3),
             "overhead": ("ms per sweep run beyond its loop", 1e3),
             "rate": (f"agent-steps/s of {k} packed paper runs", 1.0)}
    for what in ("single", "sweep", "pack"):
        ours, theirs = [], []
        for _ in range(rounds):
            theirs.append(in_process(reference, what, repeats, runs, k))
            ours.append(in_process(here, what, repeats, runs, k))
        for key in ours[0]:
            a = statistics.median(o[key] for o in ours)
            b = statistics.median(o[key] for o in theirs)
            unit, scale = units[key]
            print(f"{what}: this tree {a * scale:,.1f}, reference {b * scale:,.1f} {unit} "
                  f"(medians of {rounds} processes); ratio {a / b:.3f}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=1000, help="K, runs in the pack")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--sample", type=int, default=8,
                        help="packed runs compared with the run alone")
    parser.add_argument("--reference", type=Path,
                        help="a tree holding another pmform (its folder with pmform/)")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--sweep-runs", type=int, default=24)
    parser.add_argument("--sweep-pack", type=int, default=200,
                        help="runs of the packed and unpacked sweep (0: skip)")
    parser.add_argument("--vmas", action="store_true",
                        help="VMAS beside the pack (needs vmas and PyTorch)")
    parser.add_argument("--child", choices=["single", "sweep", "pack"], help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child, args.repeats, args.sweep_runs, args.runs)
        return
    print(f"load average {os.getloadavg()[0]:.2f}, pmform from "
          f"{Path(pmform.__file__).resolve().parent}")
    bench_pack(args.runs, args.repeats, args.sample)
    if args.vmas:
        bench_vmas(args.runs, args.repeats)
    if args.sweep_pack:
        bench_sweep_pack(args.sweep_pack)
    if args.reference is not None:
        bench_against(args.reference, args.rounds, args.repeats, args.sweep_runs, args.runs)


if __name__ == "__main__":
    main()
