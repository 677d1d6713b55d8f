"""The hand models: tables become loadable, physically possible PyBullet trees with the right kinematics."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator

import numpy as np
import pybullet as p
import pytest

from fingers_marl.errors import FingersMarlError
from fingers_marl.spec.hands import HANDS, HandSpec, get_hand_spec, matrix_rpy
from fingers_marl.urdf import (
    coupled_joint_pairs,
    describe_hand,
    finger_urdf_text,
    hand_part_urdf_paths,
    palm_urdf_text,
)
from fingers_marl.world import World

EXPECTED_JOINTS = {"allegro": (16, 16), "wessling": (20, 15), "pa10": (7, 7)}  # (revolute, actuated)
REACH_TOLERANCE_M = 1e-4
DT_S = 1e-3
CREEP_RAD_PER_STEP = 1e-4  # 0.1 rad/s set-point creep: the force builds over ~100 ms, not in one step
PRESS_FORCE_N = 5.0
PRESS_HOLD_FRACTION = 0.9
PRESS_HOLD_STEPS = 200  # hold the press for 200 ms
MAX_PRESS_STEPS = 3000
PLATE_GAP_M = 0.002
PLATE_HALF_EXTENTS_M = [0.015, 0.015, 0.005]
COUPLING_TOLERANCE_RAD = 0.01


@pytest.fixture(scope="module", autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Generate URDFs into a private cache, not the user's."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FINGERS_MARL_CACHE", str(tmp_path_factory.mktemp("urdf_cache")))
        yield


@pytest.fixture
def client() -> Iterator[int]:
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(cid)


def load(client: int, spec: HandSpec, *, fixed_base: bool = True) -> tuple[int, dict[str, int]]:
    """The hand's URDFs as the world loads them, at the origin: the palm's body and each finger's."""
    palm_path, finger_paths = hand_part_urdf_paths(spec)

    def body(path: object) -> int:
        return p.loadURDF(str(path), useFixedBase=fixed_base, flags=p.URDF_USE_INERTIA_FROM_FILE,
                          physicsClientId=client)

    return body(palm_path), {finger: body(path) for finger, path in finger_paths.items()}


def joint_indices(client: int, body: int) -> dict[str, int]:
    """URDF joint name -> PyBullet joint index of a loaded body."""
    return {p.getJointInfo(body, i, physicsClientId=client)[1].decode(): i
            for i in range(p.getNumJoints(body, physicsClientId=client))}


def link_indices(client: int, body: int) -> dict[str, int]:
    """URDF link name -> PyBullet link index (the base is -1)."""
    names = {p.getBodyInfo(body, physicsClientId=client)[0].decode(): -1}
    for i in range(p.getNumJoints(body, physicsClientId=client)):
        names[p.getJointInfo(body, i, physicsClientId=client)[12].decode()] = i
    return names


def set_finger(client: int, bodies: dict[str, int], spec: HandSpec, finger: str,
               angles: dict[str, float]) -> None:
    """Put the actuated joints of ``finger`` at ``angles`` (missing: 0) and coupled ones at their driver's."""
    body = bodies[finger]
    index = joint_indices(client, body)
    for joint in spec.finger(finger).joints:
        angle = angles.get(joint.coupled_to or joint.name, 0.0)
        p.resetJointState(body, index[f"{finger}_{joint.name}"], angle, physicsClientId=client)


def tip_pose(client: int, bodies: dict[str, int], finger: str) -> tuple[np.ndarray, np.ndarray]:
    """World position and rotation matrix of a fingertip (sensor) frame."""
    body = bodies[finger]
    state = p.getLinkState(body, link_indices(client, body)[f"{finger}_tip"], computeForwardKinematics=True,
                           physicsClientId=client)
    return np.array(state[4]), np.array(p.getMatrixFromQuaternion(state[5])).reshape(3, 3)


def pad_samples(client: int, bodies: dict[str, int], spec: HandSpec, finger: str,
                steps: int) -> tuple[np.ndarray, ...]:
    """Pad centre points and outward pad normals (-z of the tip frame) over a grid of joint angles."""
    actuated = spec.finger(finger).actuated_joints
    grids = [np.linspace(j.lower_rad, j.upper_rad, steps) for j in actuated]
    radius = spec.finger(finger).tip.capsule_radius_m
    points, normals = [], []
    for angles in itertools.product(*grids):
        set_finger(client, bodies, spec, finger, dict(zip([j.name for j in actuated], angles, strict=True)))
        position, rotation = tip_pose(client, bodies, finger)
        normals.append(-rotation[:, 2])
        points.append(position + radius * normals[-1])
    return np.array(points), np.array(normals)


def facing_pad_distance(a: tuple[np.ndarray, ...], b: tuple[np.ndarray, ...], max_angle_deg: float) -> float:
    """Least distance between two fingers' pad centres over poses where the pads face each other."""
    (pa, na), (pb, nb) = a, b
    d2 = (pa**2).sum(1)[:, None] + (pb**2).sum(1)[None, :] - 2 * pa @ pb.T
    facing = na @ nb.T < -math.cos(math.radians(max_angle_deg))
    return float(np.sqrt(np.maximum(d2[facing], 0.0).min()))


# --- names and bad input -------------------------------------------------------------------------
def test_hands_and_finger_orders() -> None:
    assert set(HANDS) == {"allegro", "wessling", "pa10"}
    assert get_hand_spec("allegro").finger_names == ("thumb", "index", "middle", "ring")
    assert get_hand_spec("wessling").finger_names == ("thumb", "index", "middle", "ring", "little")
    assert get_hand_spec("pa10").finger_names == ("finger",)
    assert {f.tip.sensor for f in get_hand_spec("allegro").fingers} == {"biotac"}
    assert {f.tip.sensor for f in get_hand_spec("wessling").fingers} == {"biotac_sp"}


def test_unknown_hand_and_finger_name_the_choices() -> None:
    with pytest.raises(FingersMarlError, match=r"hand='shadow'.*allegro.*wessling.*pa10"):
        get_hand_spec("shadow")
    with pytest.raises(FingersMarlError, match=r"finger='little'.*thumb"):
        get_hand_spec("allegro").finger("little")


def _with_joint(spec: HandSpec, **changes: object) -> HandSpec:
    finger = spec.fingers[0]
    joint = dataclasses.replace(finger.joints[1], **changes)
    joints = (finger.joints[0], joint, *finger.joints[2:])
    return dataclasses.replace(spec, fingers=(dataclasses.replace(finger, joints=joints), *spec.fingers[1:]))


def _with_tip(spec: HandSpec, **changes: object) -> HandSpec:
    finger = spec.fingers[0]
    tip = dataclasses.replace(finger.tip, **changes)
    return dataclasses.replace(spec, fingers=(dataclasses.replace(finger, tip=tip), *spec.fingers[1:]))


@pytest.mark.parametrize(
    ("build", "field", "value"),
    [
        (lambda s: _with_joint(s, link_mass_kg=-0.01), "link_mass_kg", "-0.01"),
        (lambda s: _with_joint(s, link_mass_kg=0.0), "link_mass_kg", "0.0"),
        (lambda s: _with_joint(s, lower_rad=1.0, upper_rad=0.5), "lower_rad", "1.0"),
        (lambda s: _with_tip(s, lateral_friction=-0.3), "lateral_friction", "-0.3"),
        (lambda s: _with_tip(s, spinning_friction_m=-0.001), "spinning_friction_m", "-0.001"),
        (lambda s: _with_tip(s, mass_kg=-1.0), "mass_kg", "-1.0"),
        (lambda s: dataclasses.replace(s, palm=dataclasses.replace(s.palm, mass_kg=0.0)), "mass_kg", "0.0"),
    ],
)
def test_bad_tables_are_refused_naming_hand_field_and_value(build, field: str, value: str) -> None:
    for spec in HANDS.values():
        with pytest.raises(FingersMarlError) as info:
            build(spec)
        message = str(info.value)
        assert repr(spec.name) in message and f"{field}={value}" in message


def test_finger_subsets_keep_the_canonical_order() -> None:
    spec = get_hand_spec("wessling").with_fingers(["middle", "thumb"])
    assert spec.finger_names == ("thumb", "middle")
    assert len(spec.actuated_joint_names) == 6
    with pytest.raises(FingersMarlError, match=r"finger='pinky'.*little"):
        get_hand_spec("wessling").with_fingers(["pinky"])
    with pytest.raises(FingersMarlError, match=r"fingers=\[\]"):
        get_hand_spec("allegro").with_fingers([])


def test_home_angles_lie_within_the_limits() -> None:
    for spec in HANDS.values():
        assert all(j.lower_rad <= j.home_rad <= j.upper_rad for f in spec.fingers for j in f.joints)
    assert get_hand_spec("allegro").finger("thumb").joints[0].home_rad == pytest.approx(0.263)


def test_coupling_to_a_missing_joint_is_refused() -> None:
    with pytest.raises(FingersMarlError, match=r"coupled_to='nope'"):
        _with_joint(get_hand_spec("wessling"), coupled_to="nope")


# --- URDF generation and the cache ---------------------------------------------------------------
def test_urdf_is_cached_by_content(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FINGERS_MARL_CACHE", str(tmp_path))
    spec = get_hand_spec("allegro")
    palm, fingers = hand_part_urdf_paths(spec)
    assert {path.parent for path in (palm, *fingers.values())} == {tmp_path}
    assert palm.read_text() == palm_urdf_text(spec)
    assert all(path.read_text() == finger_urdf_text(spec, f) for f, path in fingers.items())
    assert hand_part_urdf_paths(spec) == (palm, fingers)
    heavier = dataclasses.replace(spec, palm=dataclasses.replace(spec.palm, mass_kg=1.0))
    assert hand_part_urdf_paths(heavier)[0] != palm
    assert sorted(f.suffix for f in tmp_path.iterdir()) == [".urdf"] * 6  # no temp files left


@pytest.mark.parametrize("name", sorted(HANDS))
def test_each_finger_urdf_is_a_tree_rooted_at_its_mount(name: str) -> None:
    spec = get_hand_spec(name)
    for finger in spec.finger_names:
        root = ET.fromstring(finger_urdf_text(spec, finger))
        links = [link.get("name") for link in root.iter("link")]
        children = [joint.find("child").get("link") for joint in root.iter("joint")]
        parent_of = {j.find("child").get("link"): j.find("parent").get("link") for j in root.iter("joint")}
        assert len(set(links)) == len(links)
        assert len(set(children)) == len(children), "a link with two parents"
        mount = f"{finger}_mount"
        assert set(links) - set(children) == {mount}
        for link in links:  # every link reaches the mount without a cycle
            seen = set()
            while link != mount:
                assert link not in seen
                seen.add(link)
                link = parent_of[link]


# --- loaded in PyBullet --------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(HANDS))
def test_loads_as_a_tree_with_the_expected_joints(client: int, name: str) -> None:
    spec = get_hand_spec(name)
    palm, bodies = load(client, spec)
    assert p.getNumJoints(palm, physicsClientId=client) == 0
    revolute = []
    for finger, body in bodies.items():
        count = p.getNumJoints(body, physicsClientId=client)
        infos = [p.getJointInfo(body, i, physicsClientId=client) for i in range(count)]
        revolute += [info[1].decode() for info in infos if info[2] == p.JOINT_REVOLUTE]
        assert all(info[16] < info[0] for info in infos), "each link's one parent comes before it"
        assert {info[12].decode() for info in infos if info[2] == p.JOINT_FIXED} == {f"{finger}_tip"}
        for info in infos:
            if info[2] == p.JOINT_REVOLUTE:
                joint = info[1].decode().removeprefix(f"{finger}_")
                table = next(j for j in spec.finger(finger).joints if j.name == joint)
                assert (info[8], info[9], info[10]) == pytest.approx((table.lower_rad, table.upper_rad,
                                                                       table.max_torque_nm))
    assert (len(revolute), len(spec.actuated_joint_names)) == EXPECTED_JOINTS[name]
    assert tuple(revolute) == spec.joint_names


@pytest.mark.parametrize("name", sorted(HANDS))
def test_masses_positive_and_inertias_physically_possible(client: int, name: str) -> None:
    # a fixed base reports mass 0, so load these free (they are never stepped); a finger's base is
    # its massless mount in the palm's place
    palm, bodies = load(client, get_hand_spec(name), fixed_base=False)
    links = [(palm, -1)] + [(body, link) for body in bodies.values()
                            for link in range(p.getNumJoints(body, physicsClientId=client))]
    for body, link in links:
        mass, _, moments = p.getDynamicsInfo(body, link, physicsClientId=client)[:3]
        assert mass > 0, (body, link)
        a, b, c = moments
        assert min(moments) > 0, (body, link, moments)
        assert a + b >= c and b + c >= a and a + c >= b, (body, link, moments)
    assert all(p.getDynamicsInfo(body, -1, physicsClientId=client)[0] == 0.0 for body in bodies.values())
    total = sum(p.getDynamicsInfo(body, link, physicsClientId=client)[0] for body, link in links)
    assert total == pytest.approx(get_hand_spec(name).total_mass_kg)


@pytest.mark.parametrize("name", sorted(HANDS))
def test_fingertips_carry_the_compliant_skin(client: int, name: str) -> None:
    spec = get_hand_spec(name)
    _, bodies = load(client, spec)
    for finger in spec.fingers:
        body = bodies[finger.name]
        links = link_indices(client, body)
        info = p.getDynamicsInfo(body, links[f"{finger.name}_tip"], physicsClientId=client)
        mass, lateral, spinning, damping, stiffness = info[0], info[1], info[7], info[8], info[9]
        tip = finger.tip
        assert (mass, lateral, spinning) == pytest.approx(
            (tip.mass_kg, tip.lateral_friction, tip.spinning_friction_m))
        assert (stiffness, damping) == pytest.approx(
            (tip.contact_stiffness_n_per_m, tip.contact_damping_n_s_per_m))
        shape = p.getCollisionShapeData(body, links[f"{finger.name}_tip"], physicsClientId=client)[0]
        assert shape[2] == p.GEOM_CAPSULE
        assert shape[3][:2] == pytest.approx((tip.capsule_length_m, tip.capsule_radius_m))


@pytest.mark.parametrize("name", sorted(HANDS))
def test_fingertip_reach_at_zero_equals_link_sum(client: int, name: str) -> None:
    spec = get_hand_spec(name)
    _, bodies = load(client, spec)
    for finger in spec.fingers:
        body = bodies[finger.name]
        # the first joint's link: its frame at zero is the finger base frame
        base_link = link_indices(client, body)[f"{finger.name}_{finger.joints[0].name}_link"]
        state = p.getLinkState(body, base_link, computeForwardKinematics=True, physicsClientId=client)
        base = np.array(state[4])
        tip, _ = tip_pose(client, bodies, finger.name)
        assert np.linalg.norm(tip - base) == pytest.approx(finger.reach_at_zero_m, abs=REACH_TOLERANCE_M)


def test_pa10_is_the_dh_chain_standing_on_the_origin(client: int) -> None:
    spec = get_hand_spec("pa10")
    _, bodies = load(client, spec)
    tip, _ = tip_pose(client, bodies, "finger")
    d_sum = 0.315 + 0.45 + 0.50 + 0.08  # DH table of docs/sources.md 1, straight up at zero angles
    assert tip[2] > d_sum and np.linalg.norm(tip[:2]) < 0.01
    assert spec.default_base_xyz_m == (0.0, 0.0, 0.0)


def test_fingers_flex_toward_the_palm_side(client: int) -> None:
    for name in ("allegro", "wessling"):
        spec = get_hand_spec(name)
        _, bodies = load(client, spec)
        for finger in spec.finger_names[1:]:
            flexion = [j.name for j in spec.finger(finger).actuated_joints[1:]]
            set_finger(client, bodies, spec, finger, {})
            straight, rotation = tip_pose(client, bodies, finger)
            assert -rotation[:, 2] @ np.array([1.0, 0.0, 0.0]) > 0.9, "pad faces the palm side (+x)"
            set_finger(client, bodies, spec, finger, dict.fromkeys(flexion, 0.5))
            flexed, _ = tip_pose(client, bodies, finger)
            assert flexed[0] - straight[0] > 0.03, (name, finger)


def test_allegro_thumb_opposes_index_and_middle(client: int) -> None:
    spec = get_hand_spec("allegro")
    _, bodies = load(client, spec)
    thumb = pad_samples(client, bodies, spec, "thumb", steps=7)
    for finger in ("index", "middle"):
        other = pad_samples(client, bodies, spec, finger, steps=6)
        assert facing_pad_distance(thumb, other, max_angle_deg=45) < 0.01, finger


def test_wessling_thumb_opposes_little_and_ring_weakly(client: int) -> None:
    spec = get_hand_spec("wessling")
    _, bodies = load(client, spec)
    pads = {f: pad_samples(client, bodies, spec, f, steps=10) for f in spec.finger_names}
    distance = {f: facing_pad_distance(pads["thumb"], pads[f], max_angle_deg=30)
                for f in spec.finger_names[1:]}
    best = min(distance["index"], distance["middle"])
    assert best < 0.01, distance
    assert distance["ring"] > 3 * best and distance["little"] > 3 * best, distance
    assert distance["little"] > 0.02, distance


# --- the coupled DIP under load ------------------------------------------------------------------
def test_coupled_pairs() -> None:
    assert coupled_joint_pairs(get_hand_spec("allegro")) == ()
    assert coupled_joint_pairs(get_hand_spec("wessling")) == tuple(
        (f"{f}_pip", f"{f}_dip") for f in ("thumb", "index", "middle", "ring", "little"))


def test_world_dip_follows_pip_while_pressing_5n() -> None:
    """Press the middle fingertip into a fixed plate through the world (its servos and its coupling
    of the DIP): the set-points creep into the plate until ~5 N, then hold; the DIP follows the PIP."""
    finger = "middle"
    spec = get_hand_spec("wessling")
    with World() as world:
        assert world.settings.dt_s == DT_S
        hand = world.add_hand(spec)
        assert world.solver_iterations == spec.solver_iterations
        row = spec.finger_names.index(finger)
        c, body = world.client_id, hand.fingers[row].body
        index = joint_indices(c, body)
        columns = [hand.actuated_joints.index((body, index[f"{finger}_{j}"])) for j in ("mcp", "pip")]
        q = np.zeros(hand.n_actuated)
        q[columns] = 0.5
        world.set_joint_positions(q)
        position, orientation = world.tip_poses()
        rotation = np.reshape(p.getMatrixFromQuaternion(orientation[row]), (3, 3))
        normal = -rotation[:, 2]
        offset = spec.finger(finger).tip.capsule_radius_m + PLATE_GAP_M + PLATE_HALF_EXTENTS_M[2]
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=PLATE_HALF_EXTENTS_M, physicsClientId=c)
        plate = p.createMultiBody(0.0, shape, basePosition=(position[row] + normal * offset).tolist(),
                                  baseOrientation=_matrix_to_quaternion(rotation), physicsClientId=c)
        world.register_body(plate)
        creep = np.zeros_like(q)
        creep[columns] = CREEP_RAD_PER_STEP / DT_S

        def step(force: float) -> float:
            world.command_joint_velocities(creep if force < PRESS_FORCE_N else np.zeros_like(q))
            return float(world.step().normal_force_n[row])

        _press_and_hold(step, c, body, index, finger)


def _press_and_hold(step: Callable[[float], float], client: int, body: int, index: dict[str, int],
                    finger: str) -> None:
    """Step (``step(force) -> force``) until the tip force has held near PRESS_FORCE_N; the DIP must
    follow the PIP throughout."""
    force, lag, held = 0.0, [], 0
    for _ in range(MAX_PRESS_STEPS):
        force = step(force)
        pip, dip = (p.getJointState(body, index[f"{finger}_{j}"], physicsClientId=client)[0]
                    for j in ("pip", "dip"))
        lag.append(abs(pip - dip))
        held = held + 1 if force >= PRESS_HOLD_FRACTION * PRESS_FORCE_N else 0
        if held >= PRESS_HOLD_STEPS:
            break
    assert held >= PRESS_HOLD_STEPS, f"normal force {force:.2f} N never held near {PRESS_FORCE_N} N"
    assert force == pytest.approx(PRESS_FORCE_N, rel=0.3)
    assert max(lag) < COUPLING_TOLERANCE_RAD


def _matrix_to_quaternion(rotation: np.ndarray) -> list[float]:
    """PyBullet (x, y, z, w) quaternion of a rotation matrix."""
    return list(p.getQuaternionFromEuler(matrix_rpy(rotation)))


# --- describe ------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(HANDS))
def test_describe_hand_is_json_with_counts_and_reach(name: str) -> None:
    spec = get_hand_spec(name)
    summary = json.loads(json.dumps(describe_hand(spec)))
    assert summary["name"] == name
    assert (summary["n_joints"], summary["n_actuated"]) == EXPECTED_JOINTS[name]
    assert [f["name"] for f in summary["fingers"]] == list(spec.finger_names)
    for described, finger in zip(summary["fingers"], spec.fingers, strict=True):
        assert described["reach_at_zero_m"] == pytest.approx(finger.reach_at_zero_m)
        assert all(j["lower_rad"] <= j["upper_rad"] for j in described["joints"])
        assert all(j["actuated"] == (j["coupled_to"] is None) for j in described["joints"])
