"""Every scene of the grasp tables, built and held still; the planner; solver-independent forces.

The conformance test (as MuJoCo Menagerie's, which steps every model and fails on any simulator
warning): every grip the grasp tables list (each hand's finger counts x every object), every pin
and the PA-10 joint hold is built by ``build_scene`` with a fixed seed and then held still for
HOLD_S. It fails, never skips, on a build error, a closing that did not settle at its targets well
before its timeout, an object that moves or drops, a tip that lets go, and any warning PyBullet
prints (to the C stdout/stderr, so the file descriptors are captured) or Python raises. The grips
that cannot be built are listed in IMPOSSIBLE with the reason, and checked to stay impossible.

Also: in a two-finger grip, which statics alone determine, the tangential tip forces do not depend
on the solver's iteration count (issue 2: they change by less than 5 % of the normal force between
100 and 150); the planner is deterministic and cached. (The Wessling thumb's weak opposition to
ring and little is a property of the hand model, tested in tests/test_hands.py; the planner leaves
the hand as it is.)
"""

from __future__ import annotations

import re
import warnings

import numpy as np
import pybullet as p
import pytest
from scene_cases import IMPOSSIBLE, SCENES, SceneCase

from fingers_marl.constants import SLIP_SPEED_THRESHOLD_MPS
from fingers_marl.errors import FingersMarlError
from fingers_marl.scenes.builders import (
    PIN_FINGER,
    GraspSettings,
    balanced_force_shares,
    build_scene,
    default_fingers,
)
from fingers_marl.scenes.grasps import GRASPS, plan_grasp
from fingers_marl.spec.objects import OBJECTS
from fingers_marl.world import World

TANGENTIAL_CHANGE_FRACTION = 0.05  # issue 2
SETTLE_STEPS = 300
SETTINGS = GraspSettings()


#: the paper's own grips (Fig. grip stabilisation) and a pin per hand on the box: fast; the rest is slow
FAST = {SceneCase("grip", *grip) for grip in [("allegro", 2, "can"), ("wessling", 2, "can"),
                                              ("allegro", 3, "ball"), ("wessling", 3, "ball"),
                                              ("allegro", 4, "box"), ("wessling", 4, "box")]}
FAST |= {SceneCase("pin", hand, 1, "box") for hand in PIN_FINGER}
FAST |= {SceneCase("joint_hold", "pa10", 1, "box")}

#: the scenes are held still this long (0.5 s: a released object that is not held has fallen 1.2 m)
HOLD_S = 0.5
#: ...and the object may move at most this: the mean speed of slip (the contact state's threshold,
#: 1 mm/s) over the hold. The grips and pins move 0.00..0.03 mm; a drop moves metres.
MAX_DISPLACEMENT_M = SLIP_SPEED_THRESHOLD_MPS * HOLD_S
#: a tip keeps at least this fraction of its force over the hold: the targets are initial_force_ratio
#: times the least force that holds, so below 1 / initial_force_ratio the margin is gone (the
#: scenes keep 97..100 %)
MIN_FORCE_KEPT = 1.0 / SETTINGS.initial_force_ratio
#: in the first steps of an episode no tip's force jumps by this fraction of its own from one step to
#: the next: half of the smallest jump a contact point gained or lost makes (a quarter: one of at
#: most four manifold points; the Wessling 5-finger cup's little finger went 1.05 -> 1.71 N when the
#: release's last creep gave its contact a second point). The scenes change by 3 % at most.
MAX_FORCE_STEP_FRACTION = 1.0 / 8
FORCE_STEPS_CHECKED = 50
#: a closing ends well inside its timeout: at most half of it, so a machine whose floating point
#: takes another path still has as long again (the closings take 0.26..1.7 s of 5 s)
MAX_CLOSING_FRACTION_OF_TIMEOUT = 0.5
#: what PyBullet prints when something is wrong: its b3Warning / b3Error reports, and the words of
#: its other messages (loading, solver, NaN)
SIMULATOR_WARNING = re.compile(
    r"b3Warning|b3Error|warn|error|invalid|fail|\bnan\b|not found|cannot|unsupported", re.IGNORECASE)


def simulator_warnings(text: str) -> list[str]:
    """The messages of captured simulator output that look like warnings: each b3Warning / b3Error
    report with its message (PyBullet prints the report's source line, a newline, then the message
    without one), and every other line that matches."""
    messages = []
    for chunk in re.split(r"(?=b3Warning|b3Error)", text):
        messages += [" ".join(chunk.split())] if chunk.startswith("b3") else chunk.splitlines()
    return [message for message in messages if SIMULATOR_WARNING.search(message)]


def test_the_warning_check_sees_what_pybullet_prints(capfd, tmp_path) -> None:
    """PyBullet's C code prints to the process's file descriptors: the capture and the pattern
    catch a warning it prints (a URDF link without inertia)."""
    urdf = tmp_path / "bare.urdf"
    urdf.write_text('<?xml version="1.0"?><robot name="bare"><link name="base"><collision><geometry>'
                    '<box size="0.1 0.1 0.1"/></geometry></collision></link></robot>')
    capfd.readouterr()
    with World() as world:
        p.loadURDF(str(urdf), physicsClientId=world.client_id)
    out, err = capfd.readouterr()
    assert any("No inertial data" in line for line in simulator_warnings(out + err))
    assert simulator_warnings("pybullet build time: Jan 29 2025 23:17:20\n") == []


def _param(case: SceneCase):
    return pytest.param(case, id=case.id, marks=[] if case in FAST else [pytest.mark.slow])


@pytest.mark.parametrize("case", [_param(c) for c in SCENES if c not in IMPOSSIBLE])
def test_every_scene_builds_settles_and_holds_still(case: SceneCase, capfd) -> None:
    capfd.readouterr()
    with warnings.catch_warnings(record=True) as python_warnings:
        warnings.simplefilter("always")
        with World() as world:
            scene = case.build(world)
            rows = scene.finger_rows()
            start = world.contact_state.select(rows)
            speed = float(np.linalg.norm(world.body_velocity(scene.object_id)[0]))
            forces = [start.normal_force_n]
            for _ in range(FORCE_STEPS_CHECKED):
                forces.append(world.step().normal_force_n[rows])
            world.step(int(round(HOLD_S / world.settings.dt_s)) - FORCE_STEPS_CHECKED)
            end = world.contact_state.select(rows)
            moved = float(np.linalg.norm(world.body_pose(scene.object_id)[0] - scene.hold_position_m))
    out, err = capfd.readouterr()
    assert not simulator_warnings(out + err), f"the simulator printed: {simulator_warnings(out + err)}"
    assert not python_warnings, f"warnings: {[str(w.message) for w in python_warnings]}"

    # every closing settled at its targets (not by the timeout's fallback), well inside the timeout
    closings = [(round(c.duration_s, 3), c.settled) for c in scene.closings]
    assert closings and all(settled for _, settled in closings), f"closings (s, settled): {closings}"
    longest = max(duration for duration, _ in closings)
    assert longest < MAX_CLOSING_FRACTION_OF_TIMEOUT * SETTINGS.close_timeout_s, f"closings (s): {closings}"
    if case.task != "grip":  # a pin presses its target at rest
        target = max(SETTINGS.initial_force_ratio * scene.least_holding_force_n, SETTINGS.min_initial_force_n)
        (force,) = start.normal_force_n
        assert abs(force - target) < SETTINGS.force_tolerance * target, f"{force:.3f} N, {target:.3f} N"

    # it starts at rest, every tip pressing, no contact point coming or going
    assert speed < SLIP_SPEED_THRESHOLD_MPS, f"the object moves at {speed * 1e3:.2f} mm/s at the start"
    assert start.in_contact.all() and (start.normal_force_n > 0).all(), f"{start.normal_force_n} N"
    jumps = np.abs(np.diff(forces, axis=0)).max(axis=0) / start.normal_force_n
    assert (jumps < MAX_FORCE_STEP_FRACTION).all(), f"force steps / force {jumps.round(3).tolist()}"

    # ...and holds still
    assert moved < MAX_DISPLACEMENT_M, f"the object moved {moved * 1e3:.2f} mm in {HOLD_S} s"
    kept = end.normal_force_n / start.normal_force_n
    assert end.in_contact.all() and (kept > MIN_FORCE_KEPT).all(), f"forces kept {kept.round(3).tolist()}"


@pytest.mark.parametrize("case", list(IMPOSSIBLE), ids=lambda c: c.id)
def test_the_impossible_grips_stay_impossible(case: SceneCase) -> None:
    """If one of them builds now, it belongs in the conformance test: take it off IMPOSSIBLE."""
    with World() as world:
        try:
            case.build(world)
        except FingersMarlError as error:
            assert "no collision-free grasp" in str(error), f"fails, but not for its reason: {error}"
        else:
            pytest.fail(f"{case.id} builds now; take it off IMPOSSIBLE ({IMPOSSIBLE[case]})")


def test_the_scene_list_is_the_grasp_tables() -> None:
    """Every hand of the grasp tables with every finger count it lists, and every object."""
    grips = {(c.hand, c.count, c.obj) for c in SCENES if c.task == "grip"}
    assert grips == {(h, n, o) for h, counts in GRASPS.items() for n in counts for o in OBJECTS}
    assert set(IMPOSSIBLE) < set(SCENES)
    assert len(SCENES) == len(set(SCENES)) == len(grips) + 4 * len(OBJECTS)


def tangential_by_iterations(hand: str, count: int, obj: str) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """|Ft| and N of every gripping tip after settling the same held grasp at 100 and at 150 solver
    iterations: the grasp is built once, then each setting starts from the saved state."""
    with World() as world:
        fingers = default_fingers(hand, count)
        scene = build_scene(world, "grip", hand, fingers, obj)
        world.step(SETTLE_STEPS)
        saved = p.saveState(physicsClientId=world.client_id)
        rows = scene.finger_rows()
        result = {}
        for iterations in (100, 150):
            p.restoreState(saved, physicsClientId=world.client_id)
            world.set_solver_iterations(iterations)
            state = world.step(SETTLE_STEPS)
            result[iterations] = (state.tangential_force_magnitude_n[rows], state.normal_force_n[rows])
        return result


CONVERGED_ITERATIONS = 3000
MAX_STEP_NORMAL_ERROR_N = 0.1  # assumption: a tenth of the ~1 N the grips' weakest tips press


def test_a_held_wessling_step_at_the_hands_iterations_is_near_the_converged_step() -> None:
    """Why the world servos the coupled DIPs instead of gearing them and the Wessling runs 100
    iterations: one step of its held 3-finger can grip after 100 is within 0.1 N (each contact's
    normal force) and half the slip threshold (the can's velocity) of the step after 3000. With
    JOINT_GEAR couplings after 100 it was 0.18 N and 1.26 mm/s off (benchmarks/solver_convergence.py)."""
    with World() as world:
        scene = build_scene(world, "grip", "wessling", default_fingers("wessling", 3), "can")
        assert world.solver_iterations == 100
        world.step(SETTLE_STEPS)
        c = world.client_id
        saved = p.saveState(physicsClientId=c)

        def one_step(iterations: int) -> tuple[np.ndarray, np.ndarray]:
            p.restoreState(saved, physicsClientId=c)
            world.set_solver_iterations(iterations)
            p.stepSimulation(physicsClientId=c)
            points = sorted(p.getContactPoints(bodyA=scene.object_id, physicsClientId=c),
                            key=lambda q: (q[2], q[4]))
            return (np.array([q[9] for q in points]),
                    np.array(p.getBaseVelocity(scene.object_id, physicsClientId=c)[0]))

        normal, velocity = one_step(100)
        normal_converged, velocity_converged = one_step(CONVERGED_ITERATIONS)
    assert normal.shape == normal_converged.shape and len(normal) >= 3
    assert np.abs(normal - normal_converged).max() < MAX_STEP_NORMAL_ERROR_N
    assert np.abs(velocity - velocity_converged).max() < SLIP_SPEED_THRESHOLD_MPS / 2


@pytest.mark.slow
@pytest.mark.parametrize(("hand", "obj"), [("wessling", "can"), ("allegro", "ball")])
def test_two_finger_tangential_forces_do_not_depend_on_solver_iterations(hand: str, obj: str) -> None:
    """Issue 2: with compliant tips each tip's |Ft| changes by < 5 % of its N from 100 to 150 iterations,
    from the grip settled at the hand's own count (``HandSpec.solver_iterations``).

    Only where statics determine |Ft|: two opposed tips share the weight in one way. With three or
    more tips the internal tangential forces are statically indeterminate and PyBullet's friction
    rows are rigid (no tangential compliance to pick one solution), so the solver's path sets them:
    ``benchmarks/holding_iterations.py`` shows them 1..33 % of N away from 300 iterations' after 1 s
    at 150, while normal forces stay within 1..11 %. (The 3-finger ball and 5-finger can this test
    used to take changed by 3.4 % and 4.3 % on the one-body hand, and 13.5 % and 10.7 % with one body
    per finger: a property of the grip picked, not of the physics.)"""
    result = tangential_by_iterations(hand, 2, obj)
    (tangential_100, normal_100), (tangential_150, normal_150) = result[100], result[150]
    assert np.all(normal_100 > 0) and np.all(normal_150 > 0)
    assert np.all(tangential_150 > 0.1 * normal_150)  # the tips do carry the weight tangentially
    change = np.abs(tangential_150 - tangential_100)
    assert np.all(change < TANGENTIAL_CHANGE_FRACTION * normal_150), (
        f"|Ft| 100 it {tangential_100.round(3).tolist()}, 150 it {tangential_150.round(3).tolist()}, "
        f"N {normal_150.round(3).tolist()}")


def test_plans_are_cached_and_deterministic() -> None:
    fingers = default_fingers("allegro", 3)
    first = plan_grasp("allegro", fingers, "ball")
    assert plan_grasp("allegro", fingers, "ball") is first
    from fingers_marl.scenes import grasps

    fresh = grasps._plan.__wrapped__("allegro", fingers, "ball")
    np.testing.assert_array_equal(fresh.joint_positions_rad, first.joint_positions_rad)
    np.testing.assert_array_equal(fresh.object_position_m, first.object_position_m)


def test_plan_force_weights_balance_the_object() -> None:
    plan = plan_grasp("allegro", default_fingers("allegro", 3), "ball")
    assert plan.imbalance < 0.05
    assert min(plan.force_weights.values()) == pytest.approx(1.0)


def test_the_balanced_shares_keep_the_equal_shares_friction_with_the_plans_proportions() -> None:
    plan = plan_grasp("wessling", default_fingers("wessling", 3), "box")
    mu = np.array([0.9, 0.5, 0.5])
    shares = balanced_force_shares(plan, mu)
    weights = np.array([plan.force_weights[f] for f in plan.fingers])
    assert mu @ shares == pytest.approx(mu.sum())
    np.testing.assert_allclose(shares / shares[1], weights / weights[1])
    assert shares[0] > 1.5 * shares[1]  # the thumb opposes two fingers


def test_bad_grasp_requests_name_the_problem() -> None:
    with pytest.raises(FingersMarlError, match="grasp counts"):
        plan_grasp("allegro", ("thumb",), "ball")
    with pytest.raises(FingersMarlError, match="finger"):
        plan_grasp("allegro", ("thumb", "little"), "ball")
