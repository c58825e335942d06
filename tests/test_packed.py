"""Packed runs (``pmform.simulate_many``, ``pmform sweep --pack``) against the same runs
alone (``pmform.simulate``, an unpacked sweep): statuses, reasons, steps, contact episodes
and metrics, positions to 1e-9 m; runs kept apart; refused inputs."""

import csv
import doctest
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse

import pmform
from pmform.cli import main
from pmform.core import graph, stops
from pmform.scenario.fields import FieldSpec, random_field
from pmform.scenario.load import library_file
from pmform.sim import kernels
from pmform.sim.packed import Layout, _Pack, passes_fit
from pmform.sim.script import Script
from pmform.sim.world import World
from pmform.sweeps import SweepSpec
from pmform.sweeps.runner import packs

simulate_many = pmform.simulate_many

POSITIONS = 1e-9
"""How far (m) a packed run's positions may be from the run alone (the bound the pack
states for runs without contacts; measured differences are about 1e-11 m)."""

EXACT = ("status", "reason", "reached_goal", "time_to_goal", "steps", "sim_time",
         "contacts_agent_obstacle", "contacts_agent_agent", "contacts_agent_wall", "script")
"""Metrics a packed run must give exactly as alone; the others (clearances, formation
errors, distances, fractions) are geometric and must agree to 1e-9."""


def paper(**overrides):
    return pmform.load_scenario(pmform.PAPER_SCENARIO).with_overrides(overrides)


def assert_as_alone(packed, alone):
    """``packed`` is the Result ``alone`` is: exact metrics and contacts, the rest to
    rounding; positions and velocities to :data:`POSITIONS` (relative to their size where
    that exceeds 1, as on a diverging run) without contacts, to 1e-6 with them."""
    for key in EXACT:
        assert packed.metrics[key] == alone.metrics[key], key
    for key, value in alone.metrics.items():
        if key in EXACT or key == "wall_time":
            continue
        if isinstance(value, float):
            assert packed.metrics[key] == pytest.approx(value, rel=1e-9, abs=1e-9), key
        else:                                     # None, a flag, a count or a text
            assert packed.metrics[key] == value, key
    assert packed.t.shape == alone.t.shape and np.array_equal(packed.t, alone.t)
    assert np.array_equal(packed.modes, alone.modes)
    tolerance = POSITIONS if not alone.contacts else 1e-6
    for name in ("positions", "velocities"):
        ours, theirs = getattr(packed, name), getattr(alone, name)
        assert (np.abs(ours - theirs) <= tolerance * np.maximum(1, np.abs(theirs))).all(), name
    assert [(e.kind, e.a, e.b, e.begin, e.end) for e in packed.contacts] == \
        [(e.kind, e.a, e.b, e.begin, e.end) for e in alone.contacts]
    for p, a in zip(packed.contacts, alone.contacts, strict=True):
        assert (p.x, p.y) == pytest.approx((a.x, a.y), abs=1e-9)


@pytest.fixture(scope="module", params=[True, False], ids=["passes", "per-run"])
def varied(request):
    """Runs that differ in gains, formation, obstacles, walls, target and duration; one
    drives into its obstacle (detection off: agent-obstacle contacts), one diverges at
    once (alpha = 400 with T = 0.05 s) and one ends at its duration long before the
    others reach the goal; packed with the stages as passes over all runs, and run by
    run."""
    scenarios = [
        paper(),
        paper(**{"control.beta": 1.5, "control.alpha": 0.8}),
        paper(**{"formation.shape": "polygon", "formation.size": 6.0,
                 "obstacles": [{"x": 30.0, "y": 30.0, "radius": 3.0},
                               {"x": 70.0, "y": 60.0, "radius": 4.0}]}),
        paper(**{"walls": [{"a": [20.0, 40.0], "b": [35.0, 30.0]}], "goal.x": 90.0}),
        paper(**{"obstacles": []}),
        paper(**{"control.detection_radius": 0.0}),
        paper(**{"control.alpha": 400.0}),
        paper(**{"simulation.duration": 20.0}),
    ]
    assert passes_fit(scenarios)
    packed = _Pack(scenarios, passes=request.param).run()
    return scenarios, packed, [pmform.simulate(sc) for sc in scenarios]


def test_packed_runs_give_each_run_as_alone(varied):
    scenarios, packed, alone = varied
    statuses = [r.metrics["status"] for r in alone]
    # the cases the fixture means to cover are there
    assert statuses.count("goal_reached") == 6 and "diverged" in statuses
    assert statuses[-1] == "finished" and alone[-1].metrics["steps"] == 2000
    assert alone[5].metrics["contacts_agent_obstacle"] > 0
    assert alone[3].metrics["min_clearance_walls"] is not None
    for p, a in zip(packed, alone, strict=True):
        assert_as_alone(p, a)
        assert p.scenario is not None and p.metrics["wall_time"] > 0


def test_a_run_that_ends_early_leaves_the_space_and_the_others_go_on(varied):
    _, packed, _ = varied
    steps = [r.metrics["steps"] for r in packed]
    assert min(steps) < 100 < 2000 < max(steps)      # diverged, duration, goal


def test_a_run_that_leaves_its_fence_goes_on_alone_as_alone():
    """A diverging run outruns its fence long before simulation.runaway_distance: it is
    finished in a world of its own, and ends as alone; the pack's space then holds only
    the other run's agents, until it ends too."""
    scenarios = [paper(**{"control.alpha": 400.0}), paper(**{"simulation.duration": 5.0})]
    pack = _Pack(scenarios)
    results = pack.run()
    assert pack.slots[0].alone is not None and pack.slots[1].alone is None
    assert len(pack.world.present) == 0
    for packed, sc in zip(results, scenarios, strict=True):
        assert_as_alone(packed, pmform.simulate(sc))


def test_runs_the_passes_cannot_serve_are_run_by_run_as_alone():
    """Blended mode and the safety filter are not among the passes: a pack holding one
    runs every run's own stages."""
    scenarios = [paper(), paper(**{"control.mode": "blended"}),
                 paper(**{"control.safety": "cbf", "simulation.duration": 30.0})]
    assert not passes_fit(scenarios) and passes_fit(scenarios[:1])
    pack = _Pack(scenarios)
    assert pack.passes is None
    for packed, sc in zip(pack.run(), scenarios, strict=True):
        assert_as_alone(packed, pmform.simulate(sc))


def narrow_gap_both_ways():
    """The narrow gap with its escape and without."""
    gap = pmform.load_scenario(library_file("narrow_gap.toml"))
    return [gap, gap.with_overrides({"control.escape": "none"})]


def wedge_fields_with_pockets():
    """Two random wedge fields (six agents) where a follower is caught in a pocket and
    follows a boundary out, with team avoidance."""
    spec = FieldSpec(team="wedge", starts="random")
    return [random_field(seed, spec).with_overrides({"control.escape": "boundary",
                                                     "control.team_avoidance": True})
            for seed in (13, 22)]


def test_escaping_runs_pass_through_the_passes_with_their_outcomes():
    """The boundary escape runs among the passes (its bookkeeping one pass over every run,
    the runs with an agent trapped or following in Python). Its trap clock is a threshold
    a cruising leader's slots meet on a tie (1 m in exactly ten control periods at
    2 m/s), so a packed run may begin following a period apart from the run alone (see
    ``docs/sweeps.md``); each run keeps its outcome: the goal, no contact, the follower
    out of its pocket by the escape."""
    scenarios = wedge_fields_with_pockets()
    assert passes_fit(scenarios)
    pack = _Pack(scenarios)
    assert pack.passes is not None and pack.passes.escape is not None
    results = pack.run()
    alone = [pmform.simulate(sc) for sc in scenarios]
    for run in results + alone:
        assert run.metrics["status"] == "goal_reached" and run.contact_count() == 0
        assert run.metrics["escape_episodes"] >= 1
    without = _Pack([sc.with_overrides({"control.escape": "none"}) for sc in scenarios]).run()
    assert [r.metrics["status"] for r in without] == ["finished", "finished"]


def test_the_narrow_gap_packed_keeps_its_stated_outcomes():
    """A mirror-symmetric trap is a tie the rounding of a pack breaks (see
    :mod:`pmform.sim.packed`): its steps may differ from the run alone, but packed through
    the passes, where the stall watch waits while the leader follows a boundary, the narrow
    gap still reaches the goal with the escape and stalls without it."""
    scenarios = narrow_gap_both_ways()
    pack = _Pack(scenarios)
    assert pack.passes is not None
    results = pack.run()
    assert [r.metrics["status"] for r in results] == ["goal_reached", "stalled"]
    assert results[0].metrics["escape_episodes"] >= 1
    assert [r.metrics["contacts_agent_obstacle"] + r.metrics["contacts_agent_agent"]
            for r in results] == [0, 0]


class _LeavesWhileFollowing(_Pack):
    """A pack whose first run leaves the shared space (as a run that left its fence does)
    at the first step one of its agents follows a boundary."""

    def _outside(self):
        passes, n = self.passes, self.n_agents
        if (self.slots[0].alone is None and passes is not None
                and passes.escape.following[:n].any()):
            self.left_at = self.world.time
            return [0]
        return super()._outside()


def test_a_run_that_leaves_the_pack_while_following_goes_on_as_alone():
    """The boundary following's state goes with a run that leaves the pack (moved to its
    own coordinates): it ends as alone."""
    scenarios = wedge_fields_with_pockets()[:1]
    pack = _LeavesWhileFollowing(scenarios)
    results = pack.run()
    assert pack.slots[0].alone is not None and 0 < pack.left_at < results[0].metrics[
        "sim_time"]
    for packed, sc in zip(results, scenarios, strict=True):
        assert_as_alone(packed, pmform.simulate(sc))


def test_packed_runs_are_kept_apart():
    """Cells far enough apart that no shape of one run can reach another's fence, and
    every scene inside its own fence; integer offsets (exact local coordinates)."""
    scenarios = [paper(**{"goal.x": 100.0 + 10 * k}) for k in range(10)]
    layout = Layout.of(scenarios)
    assert layout.cell == 2.0 ** round(math.log2(layout.cell))
    assert np.array_equal(layout.offsets, np.round(layout.offsets))
    centers = layout.centers
    gaps = np.abs(centers[:, None] - centers[None]).max(axis=2)
    np.fill_diagonal(gaps, np.inf)
    assert gaps.min() >= layout.cell and layout.fence <= 0.375 * layout.cell
    for sc, offset, center in zip(scenarios, layout.offsets, centers, strict=True):
        corners = [sc.positions, sc.goal[None], sc.obstacle_centers]
        for points in corners:
            assert (np.abs(points + offset - center) <= layout.fence).all()
    assert (np.abs(centers).max(axis=1) == 0).sum() == 1       # one run at the origin


def test_removing_agents_leaves_the_others_as_alone():
    """An agent taken out of the space no longer moves the others: the one left moves bit
    for bit as in a world of its own."""
    both = World(np.array([[0.0, 0.0], [0.5, 0.0]]), radius=0.4)
    alone = World(np.array([[0.0, 0.0]]), radius=0.4)
    both.remove_agents([1])
    assert both.present.tolist() == [0]
    for world in (both, alone):
        world.apply_accelerations(np.array([[1.0, 0.25]]))
        for _ in range(100):
            world.step(0.01)
    assert np.array_equal(both.state()[0], alone.state()[0])
    assert both.contacts.episodes == []


@pytest.mark.parametrize("change, shown", [
    ({"agents.count": 5, "agents.positions": [[0, 8], [8, 0], [14, 4], [4, 14], [0, 0]],
      "graph.kind": "complete"}, "agents.count = 5: expected 4"),
    ({"graph.kind": "complete"}, "graph.kind = 'complete': expected 'paper'"),
    ({"simulation.dt": 0.005}, "simulation.dt = 0.005: expected 0.01"),
    ({"simulation.control_period": 0.1}, "simulation.control_period = 0.1"),
    ({"obstacles.0.velocity": [0.1, 0.0]}, "obstacles.0.velocity = [0.1, 0.0]: expected "
     "standing obstacles only"),
    ({"agents.model": "unicycle"}, "agents.model = 'unicycle': expected 'double-integrator'"),
])
def test_what_cannot_share_a_space_is_refused_naming_the_field(tmp_path, change, shown):
    other = paper(**change)
    with pytest.raises(pmform.ScenarioError, match=None) as caught:
        simulate_many([paper(), other])
    message = str(caught.value)
    assert shown in message and "\n" not in message
    assert message.startswith(other.source)


def test_scripts_and_empty_packs_are_refused():
    scripted = paper().with_script(Script(hooks=[lambda view: None]))
    with pytest.raises(pmform.ScenarioError, match=r"script = .*: expected no script"):
        simulate_many([paper(), scripted])
    with pytest.raises(pmform.ScenarioError, match=r"scenarios = \[\]: expected at least"):
        simulate_many([])


def read_rows(path):
    with open(path / "results.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_sweep_pack_gives_the_rows_of_an_unpacked_sweep(tmp_path, capsys):
    """Six runs (three diverge) in packs of four (a pack of four and one of two) and
    alone: the same rows, floats to 1e-9 and every other column exactly (timing aside)."""
    common = ["sweep", "--grid", "control.beta=1.5,2,2.5", "--grid", "control.alpha=1,400",
              "--set", "simulation.duration=30", "--workers", "1", "--quiet"]
    assert main([*common, "--out", str(tmp_path / "alone")]) == 1      # diverged runs
    assert main([*common, "--out", str(tmp_path / "packed"), "--pack", "4"]) == 1
    alone, packed = read_rows(tmp_path / "alone"), read_rows(tmp_path / "packed")
    assert len(alone) == 6 and {r["status"] for r in alone} == {"finished", "diverged"}
    assert [r["run"] for r in packed] == [r["run"] for r in alone]
    for a, p in zip(alone, packed, strict=True):
        for key, value in a.items():
            if key == "wall_time":
                continue
            try:
                number = float(value)
            except ValueError:
                assert p[key] == value, key
                continue
            assert float(p[key]) == pytest.approx(number, rel=1e-9, abs=1e-9), key


def test_sweep_pack_must_be_positive(tmp_path, capsys):
    assert main(["sweep", "--grid", "control.beta=1,2", "--pack", "0",
                 "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("--pack = 0: expected an integer >= 1 (runs per pymunk space)")
    assert "\n" not in err and not (tmp_path / "s").exists()


def test_the_stop_rules_state_what_they_say():
    assert doctest.testmod(stops).failed == 0


def test_consensus_with_a_gain_for_every_agent_is_the_dense_product():
    """Per-agent gains (a pack's runs with gains of their own, block-diagonal L) give
    ``-L @ (alpha[:, None] (x - h) + beta[:, None] v)``; scalar gains the same as before."""
    rng = np.random.default_rng(3)
    blocks = [graph.laplacian(graph.build("complete", 3)), graph.laplacian(
        graph.build("cycle", 3))]
    lap = scipy.sparse.block_diag(blocks, format="csr")
    x, v, h = (rng.normal(size=(6, 2)) for _ in range(3))
    alpha, beta = np.repeat([0.5, 2.0], 3), np.repeat([1.5, 0.25], 3)
    dense = lap.toarray()
    got = kernels.laplacian_feedback(lap.indptr, lap.indices, lap.data, x, v, h, alpha, beta)
    assert np.allclose(got, -dense @ (alpha[:, None] * (x - h) + beta[:, None] * v),
                       rtol=1e-12, atol=1e-12)
    same = kernels.laplacian_feedback(lap.indptr, lap.indices, lap.data, x, v, h,
                                      np.full(6, 0.5), np.full(6, 1.5))
    assert np.array_equal(same, kernels.laplacian_feedback(lap.indptr, lap.indices, lap.data,
                                                           x, v, h, 0.5, 1.5))


def test_fences_are_checked_run_by_run():
    """A run is outside when one of its agents is beyond its fence, moves faster than the
    reach allows, or is not finite (brute force over the agents)."""
    n, centers = 2, np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 100.0], [100.0, 100.0]])
    x = np.repeat(centers, n, axis=0) + 1.0
    v = np.zeros_like(x)
    x[3] = [100.0, 30.0]                         # run 1: beyond a fence of 20 m
    v[4] = [0.0, -6.0]                           # run 2: faster than 5 m/s
    x[7, 0] = np.nan                             # run 3: not finite
    got = kernels.outside_fences(x, v, centers, n, 20.0, 5.0)
    oracle = [bool((np.abs(x[r * n:(r + 1) * n] - centers[r]).max() > 20)
                   or np.abs(v[r * n:(r + 1) * n]).max() > 5
                   or not np.isfinite(x[r * n:(r + 1) * n]).all()) for r in range(4)]
    assert got.tolist() == oracle == [False, True, True, True]


def test_a_thousand_paper_runs_stay_below_the_stated_magnitude():
    """The bound the pack states: 1000 paper runs in 256 m cells, every fence within
    2**13 m of the origin (an ulp of 2**-40 m)."""
    layout = Layout.of([paper()] * 1000)
    assert layout.cell == 256.0
    assert (np.abs(layout.centers).max() + layout.fence) < 2.0 ** 13
    assert np.spacing(2.0 ** 13 - 1) == 2.0 ** -40


def test_more_differences_between_runs_of_one_pack():
    """Sampling, no leader, an acceleration limit, no teammates' repulsion, another
    potential, start velocities and a leader that stalls (too slow to make progress within
    simulation.stall_time): each as alone, in one pack."""
    scenarios = [paper(**change) for change in (
        {"simulation.record_every": 7}, {"agents.leader": "none", "simulation.duration": 60},
        {"control.accel_limit": 0.5}, {"control.team_avoidance": False},
        {"potential.w2": 300.0, "potential.sigma": 6.0},
        {"agents.velocities": [[0.5, 0.0], [0, 0.3], [0, 0], [0.1, 0.1]]},
        {"control.cruise_speed": 0.01, "simulation.stall_time": 3.0})]
    pack = _Pack(scenarios)
    assert pack.passes is not None
    results = pack.run()
    alone = [pmform.simulate(sc) for sc in scenarios]
    assert alone[-1].metrics["status"] == "stalled" and len(alone[0].t) < 7152 / 6
    for packed, single in zip(results, alone, strict=True):
        assert_as_alone(packed, single)


def test_a_sweep_packs_the_runs_that_share_a_space_and_runs_the_others_alone():
    """Runs go into packs of at most K by what they must share (here simulation.dt), in
    plan order; a run with a script cannot be packed and runs alone."""
    base = paper(**{"simulation.duration": 5.0})
    spec = SweepSpec(grid={"simulation.dt": [0.01, 0.005], "control.beta": [1, 2, 3]})
    runs = spec.plan(base)
    groups = packs(runs, 2)
    assert [[r.params["simulation.dt"] for r in g] for g in groups] == [
        [0.01, 0.01], [0.01], [0.005, 0.005], [0.005]]
    assert [r for g in groups for r in g] == sorted(runs, key=lambda r: (
        r.params["simulation.dt"] != 0.01, runs.index(r)))
    assert packs(runs, 1) == [[r] for r in runs]
    modes = SweepSpec(grid={"control.mode": ["paper", "blended"], "control.beta": [1, 2]})
    assert [{r.params["control.mode"] for r in g} for g in packs(modes.plan(base), 4)] == [
        {"paper"}, {"blended"}]
    scripted = SweepSpec(grid={"control.beta": [1, 2]}).plan(
        base.with_script(Script(hooks=[lambda view: None])))
    assert packs(scripted, 8) == [[r] for r in scripted]


def test_a_library_scenario_with_another_team_graph_and_field_packs_as_alone():
    """cluttered.toml: six agents on another graph among nine obstacles."""
    base = pmform.load_scenario(Path(pmform.PAPER_SCENARIO).with_name("cluttered.toml"))
    scenarios = [base, base.with_overrides({"control.beta": 0.9 * base.data["control"]["beta"]})]
    pack = _Pack(scenarios)
    assert pack.passes is not None and base.n_agents == 6 and len(base.obstacle_radii) == 9
    for packed, sc in zip(pack.run(), scenarios, strict=True):
        assert_as_alone(packed, pmform.simulate(sc))


@pytest.mark.parametrize("passes", [True, False], ids=["passes", "per-run"])
def test_teammates_closing_fast_count_as_detected_in_a_pack_as_alone(passes):
    """Random-start wedge field 7 under paper+team, where a follower coming out of
    avoidance closes on a teammate fast enough to count as detected
    (``control.team_horizon``), packed with a copy whose horizon differs: each as alone."""
    from pmform.fields import FieldSpec, random_field

    from pmform.sweeps.compare import method_overrides

    base = random_field(7, FieldSpec(team="wedge", starts="random")).with_overrides(
        method_overrides("paper+team"))
    scenarios = [base, base.with_overrides({"control.team_horizon": 0.5})]
    alone = [pmform.simulate(sc) for sc in scenarios]
    off = pmform.simulate(base.with_overrides({"control.team_horizon": 0.0}))
    assert not np.array_equal(off.modes, alone[0].modes)   # the rule changes this run
    pack = _Pack(scenarios, passes=passes)
    assert (pack.passes is not None) == passes
    for packed, a in zip(pack.run(), alone, strict=True):
        assert_as_alone(packed, a)
