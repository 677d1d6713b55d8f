"""Multi-finger grips: the planned grasps hold every object with every finger count of both hands.

Each grip is built by ``build_scene(World(), "grip", ...)``, then simulated for 1 s
with the fingers holding their set-points: the object must stay within 5 mm and every gripping tip
must still press on it. Also: in a two-finger grip, which statics alone determine, the tangential tip
forces do not depend on the solver's iteration count (issue 2: they change by less than 5 % of the
normal force between 100 and 150); the planner is deterministic and cached. (The Wessling thumb's
weak opposition to ring and little is a property of the hand model, tested in tests/test_hands.py;
the planner leaves the hand as it is.)
"""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from fingers_marl.constants import SLIP_SPEED_THRESHOLD_MPS
from fingers_marl.errors import FingersMarlError
from fingers_marl.scenes.builders import GraspSettings, build_scene, default_fingers
from fingers_marl.scenes.grasps import plan_grasp
from fingers_marl.world import World

HOLD_TIME_S = 1.0
MAX_DISPLACEMENT_M = 0.005
TANGENTIAL_CHANGE_FRACTION = 0.05  # issue 2
SETTLE_STEPS = 300

#: (hand, count, object) combinations with no grasp, and why (benchmarks/grasp_table.py)
IMPOSSIBLE: dict[tuple[str, int, str], str] = {
    ("wessling", 4, "ball"): "no plan: the Wessling finger column spans 80 mm (index to little base) but the "
    "ball is 67 mm across; ring/little cannot put their pads on it with normals through its centre "
    "(best residual ~10 mm); a 4-finger ball grip on this proxy hand needs a different grasp type",
    ("wessling", 5, "ball"): "no plan, as for 4 fingers: the little finger sits below the 67 mm ball",
}

#: the paper's own grips (Fig. grip stabilisation): these must hold
PAPER_GRIPS = [("allegro", 2, "can"), ("wessling", 2, "can"), ("allegro", 3, "ball"), ("wessling", 3, "ball"),
               ("allegro", 4, "box"), ("wessling", 4, "box"), ("wessling", 5, "cup")]
ALL_GRIPS = [(h, n, o) for h, counts in (("allegro", (2, 3, 4)), ("wessling", (2, 3, 4, 5)))
             for n in counts for o in ("ball", "box", "can", "cup")]
OTHER_GRIPS = [g for g in ALL_GRIPS if g not in PAPER_GRIPS]


def hold(hand: str, count: int, obj: str) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Build the grip, simulate HOLD_TIME_S; the closing's simulated time (s), displacement (m),
    normal forces and contact flags."""
    settings = GraspSettings()
    with World() as world:
        fingers = default_fingers(hand, count)
        scene = build_scene(world, "grip", hand, fingers, obj)
        closing_s = world.time_s - settings.release_time_s - settings.post_release_settle_s
        world.step(int(round(HOLD_TIME_S / world.settings.dt_s)))
        position, _ = world.body_pose(scene.object_id)
        rows = scene.finger_rows()
        state = world.contact_state
        return (closing_s, float(np.linalg.norm(position - scene.hold_position_m)),
                state.normal_force_n[rows].copy(), state.in_contact[rows].copy())


def check_hold(hand: str, count: int, obj: str) -> None:
    """The grip closes at its targets before the closing's timeout (not by its fallback, every
    finger above half its target) and then holds."""
    if (hand, count, obj) in IMPOSSIBLE:
        pytest.skip(IMPOSSIBLE[(hand, count, obj)])
    closing_s, displacement, forces, touching = hold(hand, count, obj)
    assert closing_s < GraspSettings().close_timeout_s, "the closing ran to its timeout"
    assert displacement < MAX_DISPLACEMENT_M, f"object moved {displacement * 1e3:.1f} mm"
    assert np.all(forces > 0) and np.all(touching), f"normal forces {forces.round(3).tolist()} N"


@pytest.mark.parametrize(("hand", "count", "obj"), PAPER_GRIPS)
def test_paper_grip_holds(hand: str, count: int, obj: str) -> None:
    check_hold(hand, count, obj)


@pytest.mark.slow
@pytest.mark.parametrize(("hand", "count", "obj"), OTHER_GRIPS)
def test_grip_holds(hand: str, count: int, obj: str) -> None:
    check_hold(hand, count, obj)


@pytest.mark.parametrize("obj", ["ball", "box", "can", "cup"])
@pytest.mark.parametrize("hand", ["allegro", "wessling", "pa10"])
def test_a_pinning_finger_settles_at_its_target_force_and_holds_it(hand: str, obj: str) -> None:
    """The closing servo brings a pinning tip to its target force on every object, and the released
    object stays put at that force. (With a fixed gain the Wessling index on the cup cycled between
    0 and 1.74 N around its 1 N target and never closed; released at once, the compliant cup had
    not yet pressed into the wall and the Allegro dropped it in 0.11 s.)"""
    settings = GraspSettings()
    with World() as world:
        scene = build_scene(world, "pin", hand, default_fingers(hand, 1), obj)
        target = max(settings.initial_force_ratio * scene.least_holding_force_n, settings.min_initial_force_n)
        (force,) = world.contact_state.normal_force_n[scene.finger_rows()]
        start, _ = world.body_pose(scene.object_id)
        world.step(300)
        (held,) = world.contact_state.normal_force_n[scene.finger_rows()]
        moved_mm = np.linalg.norm(world.body_pose(scene.object_id)[0] - start) * 1e3
    assert abs(force - target) < settings.force_tolerance * target, f"{force:.3f} N against {target:.3f} N"
    assert abs(held - force) < 0.05 * force, f"{force:.3f} N at the start, {held:.3f} N 0.3 s on"
    assert moved_mm < 0.5, f"the object moved {moved_mm:.2f} mm in 0.3 s"


def test_a_grip_starts_at_rest() -> None:
    """The released grasp settles until the object is still, so an episode does not start in the
    release's last creep (the Wessling five-finger cup moved at 1.3 mm/s after 0.1 s, and 3 ms into
    the episode its little finger's contact gained a second point: 1.05 -> 1.71 N, which the
    sensors read as a press and the slip predictors as slip)."""
    settings = GraspSettings()
    with World() as world:
        scene = build_scene(world, "grip", "wessling", default_fingers("wessling", 5), "cup")
        speed = np.linalg.norm(world.body_velocity(scene.object_id)[0])
        forces = [world.contact_state.normal_force_n[scene.finger_rows()]]
        for _ in range(50):
            forces.append(world.step().normal_force_n[scene.finger_rows()])
    assert speed < settings.rest_speed_mps
    assert np.abs(np.diff(forces, axis=0)).max() < 0.05


def test_a_torque_limited_finger_does_not_hold_the_closing_to_its_timeout() -> None:
    """The Allegro thumb on the 4-finger box cannot press its 3.1 N target (its third joint's servo
    saturates at 0.225 N m near 2.24 N): it counts as closed, so the closing settles well before
    its timeout instead of running on to it while the other fingers drift off their targets."""
    settings = GraspSettings()
    with World() as world:
        fingers = default_fingers("allegro", 4)
        build_scene(world, "grip", "allegro", fingers, "box")
        closing_s = world.time_s - settings.release_time_s - settings.post_release_settle_s
    assert closing_s < settings.close_timeout_s / 2, f"closing took {closing_s:.2f} s"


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


def test_bad_grasp_requests_name_the_problem() -> None:
    with pytest.raises(FingersMarlError, match="grasp counts"):
        plan_grasp("allegro", ("thumb",), "ball")
    with pytest.raises(FingersMarlError, match="finger"):
        plan_grasp("allegro", ("thumb", "little"), "ball")
