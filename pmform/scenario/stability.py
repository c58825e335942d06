"""``pmform check``: whether a scenario's graph, gains and control period can work.

:func:`check` applies the linear theory of :mod:`pmform.core.theory` to a scenario and returns a
:class:`CheckReport`: the graph's spanning-tree roots and Laplacian spectrum, the
continuous-time second-order consensus condition of Yu, Chen & Cao (2010) for eq. 6 / 14, the
sampled loop for the control period (§III.B) as the simulation runs it beside the exact
zero-order hold and the report's Euler approximation, and the predicted convergence rate and
settling time of the formation error. ``pmform run`` refuses a scenario whose report fails
unless ``--allow-unstable`` is given.

Only what the linear theory covers is checked: the consensus law of the followers (and of
every agent without a leader), and the velocity-tracking loop the leader and avoiding agents
run. The planner near obstacles, the switching and acceleration limits are outside it and
are named in the report's notes.

For unicycle robots (``agents.model = "unicycle"``) the conditions are those of their points
ahead, which move exactly as pymunk's point masses while no wheel saturates (eq. U1-U3 of
:mod:`pmform.core.unicycle`); one more condition says whether a point's step can be met in
one physics step, and the notes give the speed up to which no wheel saturates (eq. U5), what
saturation costs (eq. U6), what the theory leaves out (the headings) and what the larger
disc means for contacts.

Examples
--------
>>> import pmform
>>> report = pmform.check(pmform.load_scenario(pmform.PAPER_SCENARIO))
>>> report.ok, report.roots, report.eigenvalues.real.round(6).tolist()
(True, [3], [0.0, 1.0, 4.0, 4.0])
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass

import numpy as np

from ..core import formation, graph, theory
from ..core.barriers import gains_suit_period
from .model import Scenario

METHOD_LABELS = {"pymunk": "as simulated", "zoh": "exact ZOH", "euler": "Euler (report)"}
"""How the report names the discretisations of :func:`pmform.core.theory.discretize`."""
_WIDTH = 96


@dataclass(frozen=True)
class Condition:
    """One checked condition: ``holds`` is True, False, or None when it was not evaluated."""

    name: str
    holds: bool | None
    detail: str


@dataclass(frozen=True)
class SampledLoop:
    """The closed loop sampled with one discretisation (§III.B)."""

    method: str
    spectral_radius: float
    rate: float
    largest_stable_period: float


@dataclass(frozen=True)
class CheckReport:
    """What :func:`check` found; ``str(report)`` is the text ``pmform check`` prints.

    The spectral fields are None when the team is too large for the dense eigensolver
    (:data:`pmform.core.graph.MAX_EIGEN_NODES`).
    """

    source: str
    n_agents: int
    leader: int | None
    roots: list[int]
    source_groups: list[list[int]]
    alpha: float
    beta: float
    period: float
    dt: float
    substeps: int
    eigenvalues: np.ndarray | None
    formation_eigenvalues: np.ndarray | None
    bound: float | None
    critical_beta: float | None
    rate: float | None
    initial_error: float
    tolerance: float
    settling_time: float | None
    sampled: dict[str, SampledLoop]
    conditions: list[Condition]
    notes: list[str]

    @property
    def ok(self) -> bool:
        """True when no condition fails."""
        return not self.failures

    @property
    def failures(self) -> list[Condition]:
        """The conditions that fail."""
        return [c for c in self.conditions if c.holds is False]

    def __str__(self) -> str:
        return format_report(self)


def _roots_text(report: CheckReport) -> str:
    if report.roots:
        return f"roots {report.roots} (these agents' information reaches every agent)"
    groups = " and ".join("{" + ", ".join(map(str, g)) + "}" for g in report.source_groups)
    return (f"none: {len(report.source_groups)} groups hear no one outside themselves "
            f"({groups}), so no agent's information reaches every agent")


def _graph_condition(report_roots: list[int], groups: list[list[int]]) -> Condition:
    holds = bool(report_roots)
    detail = (f"roots {report_roots}" if holds else
              f"no directed spanning tree ({len(groups)} groups hear no one outside themselves)")
    return Condition("graph has a directed spanning tree", holds, detail)


def _consensus_condition(mu: np.ndarray, alpha: float, beta: float, bound: float,
                         beta_min: float) -> Condition:
    holds = theory.second_order_consensus(mu, alpha, beta)
    name = "continuous-time consensus (Yu-Chen-Cao)"
    if mu.size == 0:
        return Condition(name, True, "no formation modes (a single agent)")
    if alpha <= 0:
        return Condition(name, False, "alpha = 0: positions are not coupled, the formation "
                                      "error does not converge")
    detail = (f"beta^2/alpha = {beta**2 / alpha:.4g} {'>' if holds else '<='} "
              f"max Im(mu)^2/(Re(mu)|mu|^2) = {bound:.4g}")
    if not holds:
        detail += f"; needs beta > {beta_min:.4g} for alpha = {alpha:g}"
    return Condition(name, holds, detail)


def _sampled_condition(mu: np.ndarray, simulated: SampledLoop, period: float) -> Condition:
    name = "sampled loop as simulated"
    if mu.size == 0:
        return Condition(name, True, "no formation modes (a single agent)")
    holds = simulated.spectral_radius < 1.0 - theory.STABILITY_TOLERANCE
    return Condition(name, holds,
                     f"spectral radius {simulated.spectral_radius:.6f} {'<' if holds else '>='} "
                     f"1 at T = {period:g} s; largest stable T = "
                     f"{_number(simulated.largest_stable_period)} s")


def _tracking_condition(track_gain: float, period: float) -> Condition:
    factor = 1.0 - track_gain * period
    holds = abs(factor) < 1.0
    return Condition("sampled velocity tracking (leader, avoiding agents)", holds,
                     f"|1 - track_gain*T| = {abs(factor):.4g} {'<' if holds else '>='} 1")


def _notes(scenario: Scenario) -> list[str]:
    ctl = scenario.data["control"]
    notes = []
    if scenario.leader is not None:
        notes.append(f"agent {scenario.leader} is the leader: it runs its own input toward the "
                     "target (§IV); the conditions concern the followers' error relative to it, "
                     "whose modes are the nonzero eigenvalues of L (0 is the leader's mode)")
    else:
        notes.append("no leader: the eigenvalue 0 of L is the team's common motion, which the "
                     "formation error does not see")
    if len(scenario.obstacle_radii) and not (ctl["mode"] == "paper"
                                             and ctl["detection_radius"] <= 0):
        part = ("the planner (eq. 19) and the switching (§IV)" if ctl["mode"] == "paper"
                else "the obstacle force")
        notes.append(f"{part} near obstacles are outside the linear theory; the check covers "
                     "the consensus law away from obstacles")
    if math.isfinite(ctl["accel_limit"]):
        notes.append(f"accelerations saturate at control.accel_limit = {ctl['accel_limit']:g}; "
                     "the analysis holds while |u| stays below it")
    return notes


def _unicycle_checks(scenario: Scenario) -> tuple[list[Condition], list[str]]:
    """The condition and the notes of unicycle robots (none for point masses)."""
    robots = scenario.unicycle
    if robots is None:
        return [], []
    ctl, dt = scenario.data["control"], scenario.data["simulation"]["dt"]
    ahead, rho = robots.lookahead, robots.exact_speed
    step = ctl["max_speed"] * dt
    holds = step < ahead
    condition = Condition(
        "one-step linearisation of the unicycles (eq. U3)", holds,
        f"control.max_speed * dt = {_number(step)} m {'<' if holds else '>='} agents.lookahead "
        f"= {ahead:g} m (a point's step beyond the lookahead cannot be met in one physics step)")
    cruise = ctl["cruise_speed"]
    cruising = (f"control.cruise_speed = {cruise:g} m/s is below it (the leader's cruise is "
                "tracked exactly)" if cruise <= rho else
                f"control.cruise_speed = {cruise:g} m/s is above it (the leader's cruise "
                "saturates its wheels)")
    catching = ("" if ctl["max_speed"] <= rho else
                f"; control.max_speed = {ctl['max_speed']:g} m/s is above it, so an agent "
                "catching up fast saturates its wheels")
    notes = [
        f"the agents are unicycle robots: the conditions above are those of their points "
        f"{ahead:g} m ahead of the axle, which follow pymunk's point-mass update exactly "
        f"(eq. U1-U3) while no wheel saturates, that is for point speeds up to "
        f"{_number(rho)} m/s whatever the heading (eq. U5, wheelbase {robots.wheelbase:g} m, "
        f"wheels up to {robots.max_wheel_speed:g} m/s); {cruising}{catching}. A saturated "
        "point keeps its direction and falls behind the double integrator by at most "
        "(|q| - that speed) m/s (eq. U6), outside the linear theory",
        "the robots' headings are internal dynamics the theory leaves out: a point moving at a "
        "constant velocity turns its robot toward that velocity (facing exactly away is an "
        "unstable equilibrium), and a point at rest leaves the heading where it is",
        f"the controller and every avoidance method see discs of radius R + {ahead:g} m around the "
        "points ahead, which hold the bodies: a gap the CBF filter (control.safety = \"cbf\") "
        "keeps between those discs is a gap between the bodies; without the filter, as for "
        "point masses, nothing guarantees it",
    ]
    return [condition], notes


def _tracking_applies(scenario: Scenario) -> bool:
    ctl = scenario.data["control"]
    avoiding = (ctl["mode"] == "paper" and len(scenario.obstacle_radii) > 0
                and ctl["detection_radius"] > 0)
    return scenario.leader is not None or avoiding


def check(scenario: Scenario) -> CheckReport:
    """Check a scenario against the linear theory of eq. 6 / 14 and §III.B.

    Conditions (all must hold for :attr:`CheckReport.ok`):

    - the graph has a directed spanning tree (:func:`pmform.core.graph.spanning_tree_roots`);
    - continuous time: ``alpha > 0`` and ``beta^2 / alpha > Im(mu)^2 / (Re(mu) |mu|^2)`` for
      every formation eigenvalue ``mu`` (Yu, Chen & Cao, Automatica 2010);
    - the sampled loop as the simulation runs it (control period ``T``, ``substeps`` pymunk
      steps under a held input, :func:`pmform.core.theory.discretize` ``"pymunk"``) has spectral
      radius below 1;
    - when a leader or avoiding agents track a velocity: ``|1 - track_gain T| < 1``;
    - for unicycle robots: ``control.max_speed · dt < agents.lookahead``, so that eq. U3 of
      :mod:`pmform.core.unicycle` meets every point step the law asks.

    The exact zero-order hold and the report's Euler approximation are reported beside the
    loop as simulated, for comparison; they do not decide the outcome.

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    CheckReport

    References
    ----------
    W. Yu, G. Chen and M. Cao, "Some necessary and sufficient conditions for second-order
    consensus in multi-agent dynamical systems", *Automatica* 46(6), 1089-1095, 2010.
    The report: the law eq. 6 / 14, the digitisation §III.B, the leader §IV.
    """
    sim, ctl = scenario.data["simulation"], scenario.data["control"]
    alpha, beta, period, dt = ctl["alpha"], ctl["beta"], sim["control_period"], sim["dt"]
    roots = graph.spanning_tree_roots(scenario.adjacency)
    groups = theory.source_components(scenario.adjacency)
    initial_error = formation.formation_error(scenario.positions, scenario.offsets,
                                              scenario.leader)
    tolerance = scenario.data["goal"]["formation_tolerance"]
    conditions = [_graph_condition(roots, groups)]
    notes = _notes(scenario)
    spectral = dict(eigenvalues=None, formation_eigenvalues=None, bound=None,
                    critical_beta=None, rate=None, settling_time=None)
    sampled = {}
    if scenario.n_agents <= graph.MAX_EIGEN_NODES:
        eigenvalues = graph.laplacian_eigenvalues(graph.laplacian(scenario.adjacency))
        mu = theory.formation_eigenvalues(eigenvalues)
        bound = float(theory.consensus_bound(mu).max()) if mu.size else 0.0
        beta_min = theory.critical_beta(mu, alpha)
        conditions.append(_consensus_condition(mu, alpha, beta, bound, beta_min))
        for method in theory.DISCRETIZATIONS:
            radius = theory.sampled_spectral_radius(mu, alpha, beta, period, method,
                                                    scenario.substeps)
            sampled[method] = SampledLoop(
                method, radius, theory.sampled_convergence_rate(radius, period),
                theory.largest_stable_period(mu, alpha, beta, method, dt=dt))
        conditions.append(_sampled_condition(mu, sampled["pymunk"], period))
        spectral.update(
            eigenvalues=eigenvalues, formation_eigenvalues=mu, bound=bound,
            critical_beta=beta_min,
            rate=theory.convergence_rate(theory.closed_loop_poles(mu, alpha, beta)),
            settling_time=theory.settling_time(sampled["pymunk"].rate, initial_error,
                                               tolerance))
    else:
        reason = (f"not evaluated: {scenario.n_agents} agents exceed the dense eigensolver's "
                  f"limit of {graph.MAX_EIGEN_NODES}")
        conditions += [Condition("continuous-time consensus (Yu-Chen-Cao)", None, reason),
                       Condition("sampled loop as simulated", None, reason)]
    if _tracking_applies(scenario):
        conditions.append(_tracking_condition(ctl["track_gain"], period))
    if ctl["safety"] == "cbf":
        suits, detail = gains_suit_period(ctl["cbf_k0"], ctl["cbf_k1"], period)
        conditions.append(Condition("barrier gains for the control period (CBF)", suits,
                                    detail))
    robot_conditions, robot_notes = _unicycle_checks(scenario)
    conditions += robot_conditions
    notes += robot_notes
    return CheckReport(
        source=scenario.source, n_agents=scenario.n_agents, leader=scenario.leader,
        roots=roots, source_groups=groups, alpha=alpha, beta=beta, period=period, dt=dt,
        substeps=scenario.substeps, initial_error=initial_error, tolerance=tolerance,
        sampled=sampled, conditions=conditions, notes=notes, **spectral)


def _number(value: float, digits: int = 4) -> str:
    if not math.isfinite(value):
        return "inf" if value > 0 else "-inf"
    return f"{value + 0.0:.{digits}g}"


def _complex(mu: complex) -> str:
    re, im = round(mu.real, 6) + 0.0, round(mu.imag, 6) + 0.0
    if im == 0:
        return f"{re:.4g}"
    return f"{re:.4g}{'+' if im > 0 else '-'}{abs(im):.4g}j"


def _row(label: str, text: str) -> str:
    return textwrap.fill(text, _WIDTH, initial_indent=f"  {label:<17}",
                         subsequent_indent=" " * 19)


def _spectral_lines(r: CheckReport) -> list[str]:
    mu = r.formation_eigenvalues
    shown = ", ".join(_complex(m) for m in r.eigenvalues[:12])
    if len(r.eigenvalues) > 12:
        shown += f", ... ({len(r.eigenvalues)} in all)"
    lines = [_row("eigenvalues of L", shown),
             "continuous time: x'' = -alpha L (x - h) - beta L x' (eq. 6, 14), "
             f"alpha = {r.alpha:g}, beta = {r.beta:g}"]
    if mu.size == 0:
        return [*lines, _row("formation modes", "none: nothing to converge")]
    if r.alpha <= 0:
        condition = "needs alpha > 0: without it positions are not coupled"
    else:
        condition = (f"beta^2/alpha = {_number(r.beta**2 / r.alpha)} must exceed "
                     f"max Im(mu)^2/(Re(mu)|mu|^2) = {_number(r.bound)}")
    if math.isinf(r.critical_beta):
        smallest = "none: an eigenvalue has Re(mu) <= 0 (no spanning tree)"
    elif r.critical_beta == 0:
        smallest = f"any beta > 0 for alpha = {r.alpha:g}"
    else:
        smallest = f"beta > {_number(r.critical_beta)} for alpha = {r.alpha:g}"
    if r.rate > 0:
        slowest = f"rate {_number(r.rate)} 1/s, time constant {_number(1 / r.rate)} s"
    else:
        slowest = f"rate {_number(r.rate)} 1/s: the slowest mode does not decay"
    lines += [
        _row("condition", condition),
        _row("smallest beta", smallest),
        _row("slowest mode", slowest),
        f"sampled: T = {r.period:g} s = {r.substeps} physics step"
        f"{'s' if r.substeps > 1 else ''} of dt = {r.dt:g} s, zero-order hold (§III.B)",
        f"  {'':<17}{'spectral radius':>15}  {'rate (1/s)':>10}  {'largest stable T (s)':>20}",
    ]
    for loop in r.sampled.values():
        lines.append(f"  {METHOD_LABELS[loop.method]:<17}{loop.spectral_radius:>15.6f}  "
                     f"{_number(loop.rate):>10}  {_number(loop.largest_stable_period):>20}")
    euler, exact = r.sampled["euler"], r.sampled["zoh"]
    difference = f"spectral radius {euler.spectral_radius - exact.spectral_radius:+.3g}"
    if 0 < exact.largest_stable_period < math.inf:
        change = (euler.largest_stable_period / exact.largest_stable_period - 1.0) * 100.0
        difference += f", largest stable T {change:+.1f} %"
    if r.settling_time == 0:
        settle = "already within tolerance"
    elif math.isfinite(r.settling_time):
        settle = f"about {_number(r.settling_time, 3)} s at the rate as simulated"
    else:
        settle = "never: the loop as simulated does not converge"
    lines += [_row("Euler vs exact", difference),
              _row("settling", f"formation error {r.initial_error:.3g} m -> {r.tolerance:g} m: "
                               f"{settle}")]
    return lines


def format_report(r: CheckReport) -> str:
    """The text of ``pmform check``: graph, continuous and sampled conditions, verdict."""
    leader = f"leader {r.leader}" if r.leader is not None else "no leader"
    lines = [f"pmform check: {r.source}", "graph",
             _row("agents", f"{r.n_agents} ({leader})"),
             _row("spanning tree", _roots_text(r))]
    if r.eigenvalues is not None:
        lines += _spectral_lines(r)
    lines.append("conditions")
    for c in r.conditions:
        mark = {True: "ok", False: "FAIL", None: "--"}[c.holds]
        lines.append(textwrap.fill(f"{c.name}: {c.detail}", _WIDTH,
                                   initial_indent=f"  {mark:<6}", subsequent_indent=" " * 8))
    if r.notes:
        lines.append("notes")
        lines += [textwrap.fill(note, _WIDTH, initial_indent="  - ", subsequent_indent="    ")
                  for note in r.notes]
    failed = r.failures
    lines.append("result: " + ("all conditions hold" if not failed else
                               "FAILS: " + "; ".join(c.name for c in failed)))
    return "\n".join(lines)
