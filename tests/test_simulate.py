"""End-to-end runs: the paper scenario avoids contact, the counter sees contact when avoidance
is off, consensus converges, the leader ignores its followers, divergence is reported."""

import numpy as np
import pytest

import pmform
from pmform.core.modes import AVOIDING

PAPER = pmform.load_scenario(pmform.PAPER_SCENARIO)
AVOIDANCE_OFF = {"paper": {"control.detection_radius": 0.0}, "blended": {"potential.w2": 0.0}}


@pytest.fixture(scope="module", params=["paper", "blended"])
def mode(request):
    return request.param


@pytest.fixture(scope="module")
def paper_runs(mode):
    sc = PAPER.with_overrides({"control.mode": mode})
    return pmform.simulate(sc), pmform.simulate(sc.with_overrides(AVOIDANCE_OFF[mode]))


def test_paper_scenario_avoids_contact_and_arrives_in_formation(paper_runs):
    res, _ = paper_runs
    m = res.metrics
    assert m["status"] == "goal_reached" and m["reached_goal"]
    assert res.contact_count("agent-obstacle") == 0 == m["contacts_agent_obstacle"]
    assert m["min_clearance_obstacle"] > 0
    assert m["final_formation_error"] < PAPER.data["goal"]["formation_tolerance"]
    leader_end = res.positions[-1, PAPER.leader]
    assert np.linalg.norm(leader_end - PAPER.goal) < PAPER.data["goal"]["tolerance"]
    # the geometric clearance agrees with the recorded positions
    gap = (np.linalg.norm(res.positions - PAPER.obstacle_centers[0], axis=-1)
           - PAPER.radius - PAPER.obstacle_radii[0])
    assert gap.min() == pytest.approx(m["min_clearance_obstacle"], abs=1e-9)


def test_without_avoidance_the_counter_sees_obstacle_contacts(paper_runs):
    _, off = paper_runs
    assert off.contact_count("agent-obstacle") >= 1
    assert off.metrics["min_clearance_obstacle"] <= 0.01
    first = min(off.contacts, key=lambda c: c.begin)
    # the first contact point lies on the obstacle's surface
    assert np.hypot(first.x - 50.0, first.y - 50.0) == pytest.approx(5.0, abs=0.05)


def test_paper_mode_switches_into_avoidance_near_the_obstacle():
    res = pmform.simulate(PAPER)
    avoiding = (res.modes == AVOIDING).any(axis=1)
    assert avoiding.any() and not avoiding[0]
    gap = (np.linalg.norm(res.positions - PAPER.obstacle_centers[0], axis=-1)
           - PAPER.radius - PAPER.obstacle_radii[0])
    # every recorded avoid mode was decided within one control period of being near
    assert gap[res.modes == AVOIDING].max() < 10.0 + 0.05 * 4.0 * 2


def test_the_team_splits_around_the_obstacle():
    res = pmform.simulate(PAPER)
    rel = res.positions - PAPER.obstacle_centers[0]
    side = np.sign(rel[..., 1] - rel[..., 0])      # which side of the line to the target
    near = np.linalg.norm(rel, axis=-1) < 15
    assert set(side[near].tolist()) == {-1.0, 1.0}


def free_team(graph, leader, seed, n=5):
    return pmform.Scenario.from_dict({
        "simulation": {"duration": 40.0, "seed": seed, "control_period": 0.01},
        "agents": {"count": n, "leader": leader, "box": [0, 0, 20, 20]},
        "graph": graph, "formation": {"shape": "polygon", "size": 4.0},
        "goal": {"x": 1.0e3, "y": 1.0e3},   # never reached: runs the full duration
    })


@pytest.mark.parametrize("graph", [{"kind": "complete"}, {"kind": "cycle", "directed": False},
                                   {"kind": "cycle", "directed": True},
                                   {"kind": "edges", "edges": [[1, 0], [2, 1], [3, 2], [4, 2]]}])
@pytest.mark.parametrize("seed", [0, 1])
def test_consensus_without_obstacles_reaches_the_formation(graph, seed):
    res = pmform.simulate(free_team(graph, "none", seed))
    assert res.metrics["status"] == "finished"
    assert res.formation_error[0] > 1.0
    assert res.metrics["final_formation_error"] < 1e-3
    # all velocities agree at the end (second-order consensus)
    v = res.velocities[-1]
    assert np.abs(v - v.mean(axis=0)).max() < 1e-3


def test_the_leader_is_unaffected_by_its_followers():
    base = PAPER.with_overrides({"simulation.duration": 20.0})
    moved = base.with_overrides({"agents.positions": [[-5.0, 20.0], [20.0, -6.0],
                                                      [25.0, 10.0], [4.0, 14.0]]})
    a, b = pmform.simulate(base), pmform.simulate(moved)
    assert np.array_equal(a.positions[:, 3], b.positions[:, 3])
    assert not np.array_equal(a.positions[:, 0], b.positions[:, 0])


def test_a_diverging_run_stops_and_says_so():
    # alpha*T^2 far beyond the sampled closed loop's stability limit
    sc = free_team({"kind": "complete"}, "none", 0).with_overrides(
        {"control.alpha": 400.0, "control.beta": 0.0, "simulation.control_period": 0.5})
    res = pmform.simulate(sc)
    assert res.metrics["status"] == "diverged"
    assert not res.metrics["reached_goal"]
    assert res.metrics["sim_time"] < 40.0
    assert "runaway" in res.metrics["reason"] or "non-finite" in res.metrics["reason"]


def test_result_save_load_round_trip(tmp_path):
    res = pmform.simulate(PAPER.with_overrides({"control.detection_radius": 0.0,
                                                "simulation.duration": 40.0}))
    assert res.contacts, "round trip must cover contact episodes"
    folder = res.save(tmp_path / "run")
    for name in ("scenario.toml", "result.npz", "contacts.csv", "metrics.json",
                 "trajectory.png"):
        assert (folder / name).is_file()
    back = pmform.Result.load(folder)
    for name in ("t", "positions", "velocities", "modes", "formation_error"):
        assert np.array_equal(getattr(back, name), getattr(res, name))
    assert back.metrics == res.metrics
    # every field exactly, an open episode's nan end included
    np.testing.assert_equal([vars(c) for c in back.contacts], [vars(c) for c in res.contacts])
    assert back.scenario.data == res.scenario.data
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]   # no temp left


def test_a_leader_trapped_in_a_local_minimum_stops_as_stalled():
    # Blended mode, leader heading straight at an obstacle on the line to the goal: attraction
    # and repulsion cancel in front of it (the classic potential-field trap).
    sc = pmform.Scenario.from_dict({
        "simulation": {"duration": 200.0, "stall_time": 15.0},
        "agents": {"count": 1, "leader": 0, "positions": [[0.0, 0.0]]},
        "graph": {"kind": "complete"}, "formation": {"shape": "line"},
        "control": {"mode": "blended", "escape": "none"},
        "obstacles": [{"x": 40.0, "y": 0.0, "radius": 5.0}],
        "goal": {"x": 80.0, "y": 0.0},
    })
    res = pmform.simulate(sc)
    assert res.metrics["status"] == "stalled" and not res.metrics["reached_goal"]
    assert res.metrics["sim_time"] < 200.0
    assert res.positions[-1, 0, 0] < 40.0 - 5.0          # still in front of the obstacle
    assert "stall_time" in res.metrics["reason"]
    assert res.contact_count() == 0
    # with the escape (the default with team avoidance) it follows the obstacle round
    out = pmform.simulate(sc.with_overrides({"control.escape": "auto"}))
    assert out.metrics["status"] == "goal_reached" and out.contact_count() == 0
    assert out.metrics["escape_episodes"] == 1


def test_a_recording_let_go_lends_its_pages_to_the_next_and_a_live_one_never_does():
    import gc

    from pmform.sim import loop

    team = pmform.Scenario.from_dict({
        "simulation": {"duration": 2.0},
        "agents": {"count": 400, "radius": 0.5, "leader": 0, "start": "formation",
                   "box": [0.0, 0.0, 10.0, 10.0]},
        "graph": {"kind": "knn", "k": 4}, "formation": {"shape": "grid", "spacing": 6.0},
        "control": {"mode": "blended"}, "obstacles": [], "goal": {"x": 300.0, "y": 5.0}})
    loop._PAGES._free.clear()
    kept = pmform.simulate(team)                        # 201 rows of 400 agents: 1.3 MB
    before = kept.positions.copy(), kept.velocities.copy()
    again = pmform.simulate(team)                       # `kept` is alive: fresh pages
    gc.collect()
    assert np.array_equal(kept.positions, before[0])
    assert np.array_equal(kept.velocities, before[1])
    assert np.array_equal(again.positions, kept.positions)
    def pooled():                                       # where the kept mappings start
        return {np.frombuffer(m, np.uint8, count=1).ctypes.data for m, _ in loop._PAGES._free}

    def starts(result):                                 # where its recorded rows start
        return {result.positions.ctypes.data, result.velocities.ctypes.data}

    assert not pooled() & (starts(kept) | starts(again))
    let_go = starts(again)
    del again
    gc.collect()                                        # its run and Result are gone
    assert let_go <= pooled()
    third = pmform.simulate(team)
    assert starts(third) == let_go
    # what the lent pages held before is overwritten: the run is the run
    assert np.array_equal(third.positions, kept.positions)
    assert np.array_equal(third.velocities, kept.velocities)


def test_the_page_pool_keeps_a_bounded_number_of_bytes_oldest_let_go_first():
    import mmap

    from pmform.sim.loop import _PagePool

    pool = _PagePool()
    pool.KEPT_BYTES = 1 << 19                           # 512 kB
    for size in (1 << 16, 1 << 17, 1 << 21, 1 << 18):   # 2 MB is more than it keeps
        pool.give([mmap.mmap(-1, size), 4096])
    assert [len(m) for m, _ in pool._free] == [1 << 16, 1 << 17, 1 << 18]
    pool.give([mmap.mmap(-1, 1 << 18), 0])              # 704 kB: the two oldest go
    assert [len(m) for m, _ in pool._free] == [1 << 18, 1 << 18]
    assert pool.take(1 << 16) is None                   # 256 kB is more than twice 64 kB
    mapping, ready = pool.take(1 << 17)
    assert len(mapping) == 1 << 18 and ready == 4096    # the older of the two fits first
    assert pool.take(1 << 19) is None and len(pool._free) == 1


def test_recorded_rows_are_put_in_place_chunk_by_chunk_and_hold_what_is_written():
    from pmform.sim.loop import _RecordedRows

    rows = _RecordedRows((300, 1000, 2))                # 4.8 MB: a mapping
    small = _RecordedRows((10, 4, 2))                   # a plain array
    assert rows.mapped and not small.mapped and rows.array.shape == (300, 1000, 2)
    rows.CHUNK = 1 << 20                                # four rows of 16 kB a page set
    for k in (0, 1, 70, 299):
        rows.ready(k)
        if rows.mapped:                                 # (an older kernel faults instead)
            assert (k + 1) * 16000 <= rows._ready <= len(rows._map)
        rows.array[k] = k
    assert [rows.array[k, 0, 0] for k in (0, 1, 70, 299)] == [0.0, 1.0, 70.0, 299.0]
