"""The paper's tactile data collection (Tactile Training Data), in simulation.

Protocol, per trial (every number a field of :class:`CollectionProtocol`, the paper's values the
defaults):

1. the object is fixed between two support plates in the hand's workspace;
2. the three surveying fingers start just off the object; their sensors rest, and the grounding
   baselines are taken from those rest frames;
3. each finger flexes until it touches the object and a PID on its grounded Pdc brings it to the
   target pressure P* in {20, 50, 80} grounded counts;
4. the three fingers survey the surface at once: segments of random direction (in the tangent plane
   of the contact normal where each pressed) and random speed, including pauses, within a small
   radius of the pressed point, while the PID keeps the pressure along the contact normal;
5. the fingers lift off, so the trial also holds frames without contact.

Three trials per P* per training object (ball, box): 18 trials, 54 single-finger trials per hand;
the test-only objects (can, cup) get the same trials, for evaluation only.
Each finger of a trial becomes one :class:`~fingers_marl.evaluation.datasets.Trial`: raw counts,
its grounding baseline, automatic labels, the simulator's true slip and the fingertip position. A trial
is on disk as soon as it is finished, so an interrupted run keeps every finished trial and
``resume=True`` goes on from there.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from fingers_marl.errors import FingersMarlError, check_choice
from fingers_marl.evaluation.datasets import DatasetReader, DatasetWriter, Trial, TrialMeta
from fingers_marl.evaluation.labels import LabelConfig, automatic_labels
from fingers_marl.rig import SensorRig
from fingers_marl.scenes.geometry import matrix_from_quaternion, quaternion_from_matrix
from fingers_marl.scenes.grasps import GRASP_BASE_ORIENTATION, GRASP_BASE_POSITION_M, GRASPS, plan_grasp
from fingers_marl.sensors import BioTacArray, Grounding, get_sensor_spec
from fingers_marl.spec.hands import get_hand_spec
from fingers_marl.spec.objects import FIXTURES, get_object_spec
from fingers_marl.world import World

#: ``CollectionProtocol.quick()``: the survey's length and the rest before it (seconds)
QUICK_SURVEY_S, QUICK_REST_S = 2.0, 0.1


@dataclass(frozen=True)
class CollectionProtocol:
    """The collection protocol; the defaults are the paper's (Tactile Training Data)."""

    pressures_counts: tuple[float, ...] = (20.0, 50.0, 80.0)  # paper: P* = [20, 50, 80]
    trials_per_pressure: int = 3  # paper: "three trials are done for each value of P*"
    objects: tuple[str, ...] = ("ball", "box")  # paper: only ball and box are used for training
    #: collected the same way for testing only (paper: the can and the cup are never trained on)
    test_objects: tuple[str, ...] = ("can", "cup")
    n_fingers: int = 3  # paper: "three fingers simultaneously"
    rest_s: float = 0.2  # assumption: frames at rest for the grounding baselines
    approach_speed_mps: float = 0.003  # assumption: flexion toward the object, 3 mm/s
    #: assumption, tuned for a loop time constant of about 30 ms: Pdc rises about 6.5e5 counts per m of
    #: press (1e4 N/m tip, some 65 counts per N), so kp = 1 / (6.5e5 x 0.03 s); (kp, ki, kd) in m/s per
    #: count, per count s, per count/s
    pid_gains: tuple[float, float, float] = (5e-5, 2e-4, 0.0)
    #: assumption: the PID's speed along the approach is capped at 3 mm/s, the approach speed. It must
    #: stay below the label's 5 mm/s (0.05 mm per 10 ms, labels.py), which counts any fingertip motion:
    #: a 10 mm/s cap let the PID's normal motion label 6 % of the automatic slips on stuck tips, and
    #: steadied the pressure little
    pid_max_speed_mps: float = 0.003
    pressure_tolerance_counts: float = 4.0  # assumption: "target pressure reached" within 4 counts...
    settle_s: float = 0.1  # ...for 100 ms
    press_timeout_s: float = 3.0
    survey_s: float = 3.0  # assumption: the paper does not give the survey's duration
    #: assumption: random duration of one survey motion; the paper gives none. Segments of 0.2..0.6 s
    #: let each motion reach its speed (the servo takes some 50 ms) and hold it for tens of frames
    segment_s: tuple[float, float] = (0.2, 0.6)
    #: assumption: random speed, 8..20 mm/s (the paper says only "random direction and velocity";
    #: docs/sources.md's Pac calibration puts typical exploration at 20 mm/s). The range lies clear of the
    #: automatic label's 5 mm/s threshold (0.05 mm per 10 ms, labels.py) so that a moving segment is
    #: a slip segment and not half of one: a range straddling the threshold (the first cut's 0..15
    #: mm/s) made a third of the sliding frames "contact" by label while they slid
    survey_speed_mps: tuple[float, float] = (0.008, 0.020)
    pause_probability: float = 0.3  # assumption: a segment stands still (contact, no slip)
    #: assumption: a segment's direction is one the finger can follow, its tip moving at least this
    #: fraction of the commanded speed along it (redrawn up to survey_direction_tries times). Drawn
    #: anywhere in the tangent plane, a third of the thumb's sliding frames on the ball crept below
    #: the label's 5 mm/s: near-singular directions, where the joints turn the tip about its sensor
    #: frame, so the contact slid while the fingertip (the label's position) barely moved
    survey_min_reach: float = 0.8
    survey_direction_tries: int = 8
    #: assumption: the survey tracks a tip path (position feedback, 1/s) instead of commanding a bare
    #: velocity: the joint servo alone lets the tip stick and creep at 1..3 mm/s against friction,
    #: below the label threshold while truly sliding; the feedback holds a pause still as well
    survey_tracking_gain_per_s: float = 20.0
    #: the tracking command is capped at this multiple of the segment's top speed
    survey_tracking_max_factor: float = 2.0
    #: assumption, for the paper's "small surveying motions on the object surface": the tip's path
    #: stays within this distance of where it pressed, in the tangent plane of the contact normal
    #: there. Unbounded motion along the approach's tangent plane left the surface of the ball and
    #: the box (30-50 % of the moving frames lost contact); 4 mm off a 33.5 mm ball drops the
    #: surface by 0.24 mm, which the pressure PID follows.
    survey_radius_m: float = 0.004
    #: assumption: how much more the finger's motion along its contact normal counts than along the
    #: surface when joint velocities are solved for (weighted least squares, joints on a limit left
    #: out): plain damped least squares turned survey commands of fingers with a joint on its limit
    #: into lift-offs. Over 30 single-finger ball and box trials of 2 s (Allegro, seeds 3..7), 8 % of
    #: the moving frames were off the surface with this solver, 19 % with plain least squares.
    survey_normal_weight: float = 10.0
    #: assumption: before the rest frames, a finger that starts on the object backs off until it
    #: has this clearance ("all fingers are positioned in an initial configuration", off the object)
    start_clearance_m: float = 0.002
    lift_s: float = 0.3  # the fingers lift off at the end: frames without contact
    lift_speed_mps: float = 0.01

    def __post_init__(self) -> None:
        for name in ("trials_per_pressure", "n_fingers", "survey_direction_tries"):
            if int(getattr(self, name)) < 1:
                raise FingersMarlError(f"{name}={getattr(self, name)!r} is not allowed; it must be >= 1")
        for name in ("rest_s", "approach_speed_mps", "pid_max_speed_mps", "settle_s", "press_timeout_s",
                     "survey_s", "survey_radius_m", "survey_normal_weight", "survey_min_reach",
                     "start_clearance_m", "lift_s"):
            if not getattr(self, name) > 0:
                raise FingersMarlError(f"{name}={getattr(self, name)!r} is not allowed; it must be > 0")
        if not self.pressures_counts or min(self.pressures_counts) <= 0:
            raise FingersMarlError(f"pressures_counts={self.pressures_counts!r}: give one or more values > 0")
        for name in self.objects + self.test_objects:
            get_object_spec(name)

    def quick(self) -> CollectionProtocol:
        """A run of a few minutes: one trial per pressure, shorter surveys. The survey is where the
        slip frames come from: with 0.6 s surveys the quick predictor's held-out BioTac slip F1 at
        tau_f 10 was 0.57 against the full collection's 0.71, with 2 s surveys 0.67
        (docs/results.md, "Quick collection")."""
        return replace(self, trials_per_pressure=1, survey_s=QUICK_SURVEY_S, rest_s=QUICK_REST_S)

    @property
    def n_trials(self) -> int:
        return len(self.objects + self.test_objects) * len(self.pressures_counts) * self.trials_per_pressure


@dataclass(frozen=True)
class TrialPlan:
    """One multi-finger trial of the protocol."""

    hand: str
    object_name: str
    pressure_counts: float
    repeat: int
    seed: int

    @property
    def trial_id(self) -> str:
        return f"{self.hand}-{self.object_name}-p{self.pressure_counts:g}-r{self.repeat}"


def trial_plans(hand: str, protocol: CollectionProtocol, seed: int) -> list[TrialPlan]:
    """Every trial of the protocol for ``hand``, each with its own seed drawn from ``seed``."""
    seeds = np.random.SeedSequence(seed).generate_state(protocol.n_trials)
    plans = []
    k = 0
    for object_name in protocol.objects + protocol.test_objects:
        for pressure in protocol.pressures_counts:
            for repeat in range(protocol.trials_per_pressure):
                plans.append(TrialPlan(hand, object_name, float(pressure), repeat, int(seeds[k])))
                k += 1
    return plans


def collect(hand: str, out_path: str | Path, *, protocol: CollectionProtocol | None = None, seed: int = 0,
            resume: bool = True, progress: bool = True) -> Path:
    """Run the protocol for ``hand`` into one HDF5 file; finished trials survive an interruption."""
    from fingers_marl.progress import ProgressBar

    protocol = protocol or CollectionProtocol()
    spec = get_hand_spec(hand)
    check_choice("hand (data collection uses a hand with a grasp table)", hand, GRASPS)
    sensor = spec.fingers[0].tip.sensor
    out_path = Path(out_path)
    done = set()
    if resume and out_path.exists():
        with DatasetReader(out_path) as reader:
            done = {reader.meta(name).trial_id.rsplit("/", 1)[0] for name in reader.trial_names()}
    plans = [plan for plan in trial_plans(hand, protocol, seed) if plan.trial_id not in done]
    mode = "a" if resume and out_path.exists() else "w"
    with DatasetWriter(out_path, hand=hand, sensor=sensor, mode=mode) as writer:
        for plan in ProgressBar(plans, desc=f"collect {hand}", unit="trial", disable=not progress):
            # Simulate first, then write the fingers back to back: a trial is on disk whole or not at all
            # but for a window of milliseconds.
            for trial in list(run_trial(plan, protocol)):
                writer.append(trial)
    return out_path


def summarize_collection(path: str | Path) -> dict:
    """Trials, frames, label counts and the automatic labels' agreement with the true slip."""
    from fingers_marl.evaluation.labels import LABEL_NAMES, label_agreement

    with DatasetReader(path) as reader:
        pairs = [(t.labels, t.true_slip) for t in reader.iter_trials()]
    labels = np.concatenate([a for a, _ in pairs])
    truth = np.concatenate([b for _, b in pairs])
    return {
        "path": str(path), "single_finger_trials": len(pairs), "frames": int(labels.size),
        "label_counts": dict(zip(LABEL_NAMES, np.bincount(labels, minlength=len(LABEL_NAMES)).tolist(),
                                 strict=True)),
        "label_agreement": label_agreement(labels, truth).to_dict(),
    }


def run_trial(plan: TrialPlan, protocol: CollectionProtocol) -> Iterator[Trial]:
    """Simulate one multi-finger trial; yields one Trial per finger."""
    spec = get_hand_spec(plan.hand)
    sensor_spec = get_sensor_spec(spec.fingers[0].tip.sensor)
    fingers = GRASPS[plan.hand][protocol.n_fingers].fingers
    grasp = plan_grasp(plan.hand, fingers, plan.object_name)
    rng = np.random.default_rng(plan.seed)
    with World() as world:
        hand = world.add_hand(spec, GRASP_BASE_POSITION_M, GRASP_BASE_ORIENTATION)
        world.set_joint_positions(grasp.joint_positions_rad)
        object_spec = get_object_spec(plan.object_name)
        world.add_object(object_spec, tuple(grasp.object_position_m), grasp.object_orientation_xyzw,
                         mass_kg=0.0)  # fixed in the workspace
        _add_support_plates(world, object_spec, grasp.object_position_m, grasp.object_orientation_xyzw)
        rows = [spec.finger_names.index(f) for f in fingers]
        sensors = BioTacArray(sensor_spec, len(fingers), rng, material=plan.object_name)
        recorder = _Recorder(world, sensors, rows)
        steps_per_frame = round(sensor_spec.frame_period_us / (world.settings.dt_s * 1e6))
        pdc = sensor_spec.channel_slices["pdc"].start
        frame_s = steps_per_frame * world.settings.dt_s

        approach = np.array([grasp.approach_directions[f] for f in fingers])
        # 2. rest: baselines from frames that touch nothing
        still_joints = np.zeros(hand.n_actuated)
        _back_off_and_rest(world, fingers, rows, recorder, approach, still_joints, steps_per_frame, protocol)
        grounding = recorder.rig.tare(np.asarray(recorder.frames))
        pid = _PressurePid(protocol, len(fingers), frame_s)
        command = _PressCommand(world, fingers, rows, recorder, grounding, pid, plan.pressure_counts, pdc,
                                approach.copy(), protocol)
        # 3. flex to contact and to the target pressure
        still = np.zeros((len(fingers), 3))
        _press_to_target(recorder, command, still, steps_per_frame, frame_s, protocol)
        # 4. survey: random segments in each contact's tangent plane near the pressed point
        _survey(rng, world, fingers, recorder, command, still, steps_per_frame, frame_s, protocol)
        # 5. lift off
        press = command.press
        lift = _joint_velocities(world, fingers, -press * protocol.lift_speed_mps, press,
                                 protocol.survey_normal_weight)
        for _ in range(round(protocol.lift_s / frame_s)):
            recorder.frame(lift, steps_per_frame)
    yield from _finger_trials(plan, sensor_spec, fingers, recorder, grounding, pdc, frame_s)


def _back_off_and_rest(world: World, fingers: tuple[str, ...], rows: list[int], recorder: _Recorder,
                       approach: np.ndarray, still_joints: np.ndarray, steps_per_frame: int,
                       protocol: CollectionProtocol) -> None:
    """Step 2 of the protocol: the rest frames the grounding baselines are fitted on. The grasp table
    puts some tips on the object (the can's), so those first back off (unrecorded): a baseline taken
    while pressing hides the press from the grounded Pdc and with it the contact from the labels."""
    frame_s = steps_per_frame * world.settings.dt_s
    recorder.frame(still_joints, steps_per_frame, keep=False)  # a first contact query
    need = np.ceil(protocol.start_clearance_m / (protocol.lift_speed_mps * frame_s))
    backing = np.zeros(len(fingers), dtype=bool)
    clear = np.zeros(len(fingers))
    for _ in range(round(protocol.press_timeout_s / frame_s)):
        touching = world.contact_state.select(rows).in_contact
        backing |= touching
        clear = np.where(touching, 0.0, clear + 1.0)
        moving = backing & (clear < need)
        if not moving.any():
            break
        back = np.where(moving[:, None], -approach * protocol.lift_speed_mps, 0.0)
        recorder.frame(_joint_velocities(world, fingers, back, approach, protocol.survey_normal_weight),
                       steps_per_frame, keep=False)
    for _ in range(max(1, round(protocol.rest_s / frame_s))):
        recorder.frame(still_joints, steps_per_frame)


class _PressCommand:
    """The fingers' joint velocities for a tangential tip motion: flex at the approach speed while out
    of contact, hold P* by PID along the contact normal while in it (pressing along the approach
    instead slid the tips over the curved can; a finger that loses the surface flexes back to it as
    at the start). ``press`` is the direction pressed along: the contact normal once touched."""

    def __init__(self, world: World, fingers: tuple[str, ...], rows: list[int], recorder: _Recorder,
                 grounding: Grounding, pid: _PressurePid, pressure_counts: float, pdc: int,
                 press: np.ndarray, protocol: CollectionProtocol) -> None:
        self.world, self.fingers, self.rows, self.recorder = world, fingers, rows, recorder
        self.grounding, self.pid, self.pressure_counts, self.pdc = grounding, pid, pressure_counts, pdc
        self.press, self.protocol = press, protocol

    def grounded_pdc(self) -> np.ndarray:
        """Each finger's grounded Pdc in the last recorded frame."""
        return self.grounding.apply(self.recorder.frames[-1])[:, self.pdc]

    def __call__(self, tangential_mps: np.ndarray) -> np.ndarray:
        press, protocol = self.press, self.protocol
        press[:] = _press_directions(self.world, self.rows, press)
        # the surface motion lies in the tangent plane of the contact as it is now: a segment's
        # direction, drawn where it began, tilts into or off a curved surface as the tip moves
        tangential_mps = tangential_mps - np.sum(tangential_mps * press, axis=1, keepdims=True) * press
        grounded = self.grounded_pdc()
        in_contact = grounded > LabelConfig().contact_threshold_counts
        normal_speed = np.where(in_contact, self.pid.update(self.pressure_counts - grounded, in_contact),
                                protocol.approach_speed_mps)
        return _joint_velocities(self.world, self.fingers, press * normal_speed[:, None] + tangential_mps,
                                 press, protocol.survey_normal_weight)


def _press_to_target(recorder: _Recorder, command: _PressCommand, still: np.ndarray, steps_per_frame: int,
                     frame_s: float, protocol: CollectionProtocol) -> None:
    """Step 3: flex to contact and press until every finger holds P* within the tolerance for
    ``settle_s`` (or the press timeout)."""
    settled, limit = 0, round(protocol.press_timeout_s / frame_s)
    for _ in range(limit):
        recorder.frame(command(still), steps_per_frame)
        error = command.pressure_counts - command.grounded_pdc()
        settled = settled + 1 if np.all(np.abs(error) < protocol.pressure_tolerance_counts) else 0
        if settled * frame_s >= protocol.settle_s:
            break


def _survey(rng: np.random.Generator, world: World, fingers: tuple[str, ...], recorder: _Recorder,
            command: _PressCommand, still: np.ndarray, steps_per_frame: int, frame_s: float,
            protocol: CollectionProtocol) -> None:
    """Step 4: random segments in each contact's tangent plane within ``survey_radius_m`` of the
    pressed point, the tip tracking its path while the PID holds the pressure."""
    press = command.press
    velocity = still.copy()
    remaining = np.zeros(len(fingers))
    centre = np.array(recorder.positions[-1], dtype=float)
    path = centre.copy()
    cap = protocol.survey_tracking_max_factor * max(protocol.survey_speed_mps[1], 1e-6)
    for _ in range(round(protocol.survey_s / frame_s)):
        tip = recorder.positions[-1]
        for i in range(len(fingers)):
            offset = path[i] - centre[i]
            offset -= (offset @ press[i]) * press[i]
            outside = np.linalg.norm(offset) >= protocol.survey_radius_m
            if remaining[i] <= 0 or (outside and velocity[i] @ offset > 0):
                velocity[i] = _segment_velocity(rng, world, fingers[i], press[i], protocol)
                if outside and velocity[i] @ offset > 0:  # mirrored to head back inside
                    velocity[i] -= 2.0 * (velocity[i] @ offset) / (offset @ offset) * offset
                remaining[i] = rng.uniform(*protocol.segment_s)
                path[i] = tip[i]
        remaining -= frame_s
        path += velocity * frame_s
        error = path - tip
        error -= np.sum(error * press, axis=1, keepdims=True) * press  # tangential part only
        tangential = velocity + protocol.survey_tracking_gain_per_s * error
        speed = np.linalg.norm(tangential, axis=1, keepdims=True)
        tangential *= np.minimum(1.0, cap / np.maximum(speed, 1e-12))
        recorder.frame(command(tangential), steps_per_frame)


def _finger_trials(plan: TrialPlan, sensor_spec, fingers: tuple[str, ...], recorder: _Recorder,
                   grounding: Grounding, pdc: int, frame_s: float) -> Iterator[Trial]:
    """The recorded trial cut into one Trial per finger, with its automatic labels."""
    counts = np.asarray(recorder.frames)  # (T, n_fingers, frame_len)
    positions = np.asarray(recorder.positions)
    true_slip = np.asarray(recorder.slipped, dtype=np.int8)
    baselines = grounding.baseline_counts
    grounded_pdc = grounding.apply(counts)[:, :, pdc]
    for i, finger in enumerate(fingers):
        labels = automatic_labels(grounded_pdc[:, i], positions[:, i], frame_s, LabelConfig())
        meta = TrialMeta(hand=plan.hand, sensor=sensor_spec.name, finger=finger, object_name=plan.object_name,
                         p_target_counts=plan.pressure_counts, seed=plan.seed,
                         frame_rate_hz=int(sensor_spec.frame_rate_hz), source="sim",
                         trial_id=f"{plan.trial_id}/{finger}")
        yield Trial(meta=meta, counts=counts[:, i].astype(np.int16), baseline_counts=baselines[i],
                    labels=labels, true_slip=true_slip[:, i], fingertip_pos_m=positions[:, i])


class _Recorder:
    """Steps the world one sensor frame at a time (a :class:`~fingers_marl.rig.SensorRig`) and keeps
    what the trial records."""

    def __init__(self, world: World, sensors: BioTacArray, rows: list[int]) -> None:
        self.world, self.rows = world, rows
        self.rig = SensorRig(world, sensors, rows)
        self.frames: list[np.ndarray] = []
        self.positions: list[np.ndarray] = []
        self.slipped: list[np.ndarray] = []

    def frame(self, joint_velocities: np.ndarray, steps: int, keep: bool = True) -> None:
        """One sensor frame of physics; ``keep=False`` steps world and sensors but records nothing."""
        self.world.command_joint_velocities(joint_velocities)
        step = self.rig.step(steps)
        if step.frame is None:
            raise FingersMarlError("the sensor delivered no frame in one frame period")
        if keep:
            self.frames.append(step.frame)
            self.positions.append(self.world.tip_poses()[0][self.rows])
            self.slipped.append(step.slip_steps > 0)


class _PressurePid:
    """Per-finger PID from grounded-Pdc error (counts) to a speed along the approach (m/s)."""

    def __init__(self, protocol: CollectionProtocol, n: int, dt_s: float) -> None:
        self.kp, self.ki, self.kd = protocol.pid_gains
        self.limit = protocol.pid_max_speed_mps
        self.dt = dt_s
        self.integral = np.zeros(n)
        self.previous = np.zeros(n)

    def update(self, error_counts: np.ndarray, active: np.ndarray | None = None) -> np.ndarray:
        """The speed per finger; the integral of a finger not ``active`` (out of contact) stands still."""
        derivative = (error_counts - self.previous) / self.dt
        self.previous = error_counts
        integral = self.integral + error_counts * self.dt
        speed = self.kp * error_counts + self.ki * integral + self.kd * derivative
        # Anti-windup by clamping: the integral stands still while the output is saturated in the
        # direction the error pushes. A wound-up integral kept a finger retracting for most of a
        # second after a hard press and lost the contact.
        hold = (np.abs(speed) > self.limit) & (np.sign(speed) == np.sign(error_counts))
        if active is not None:
            hold |= ~active
        self.integral = np.where(hold, self.integral, integral)
        return np.clip(speed, -self.limit, self.limit)


def _press_directions(world: World, rows: list[int], previous: np.ndarray) -> np.ndarray:
    """Each finger's contact normal (world frame, into the object); ``previous`` where it touches nothing."""
    contact = world.contact_state.select(rows)
    _, rotations = world.tip_frames()
    directions = previous.copy()
    for i, row in enumerate(rows):
        if contact.in_contact[i]:
            directions[i] = rotations[row] @ contact.normal_tip[i]
    return directions / np.linalg.norm(directions, axis=1, keepdims=True)


def _segment_velocity(rng: np.random.Generator, world: World, finger: str, normal: np.ndarray,
                      protocol: CollectionProtocol) -> np.ndarray:
    """A survey segment's tip velocity: a pause, or a random direction in the tangent plane of
    ``normal`` at a random speed, among the directions the finger can follow.

    A direction is redrawn (up to ``survey_direction_tries``) while the joints, solved as they will
    be, move the tip less than ``survey_min_reach`` of it along it; the best draw is kept if none
    does.
    """
    if rng.random() < protocol.pause_probability:
        return np.zeros(3)
    speed = rng.uniform(*protocol.survey_speed_mps)
    best, best_reach = np.zeros(3), -np.inf
    linear, _ = world.tip_jacobian(finger)
    for _ in range(protocol.survey_direction_tries):
        direction = rng.standard_normal(3)
        direction -= (direction @ normal) * normal
        direction /= np.linalg.norm(direction)
        solution = _finger_joint_velocities(world, finger, direction, normal, protocol.survey_normal_weight)
        reach = float(direction @ linear @ solution)
        if reach > best_reach:
            best, best_reach = direction, reach
        if reach >= protocol.survey_min_reach:
            break
    return best * speed


def _joint_velocities(world: World, fingers: tuple[str, ...], tip_velocities_mps: np.ndarray,
                      normals: np.ndarray, normal_weight: float) -> np.ndarray:
    """Joint velocities of the whole hand that move each finger's tip as asked
    (:func:`_finger_joint_velocities` per finger, the other joints still)."""
    hand = world.hand
    qdot = np.zeros(hand.n_actuated)
    for finger, velocity, normal in zip(fingers, tip_velocities_mps, normals, strict=True):
        qdot[hand.finger_slice(finger)] = _finger_joint_velocities(world, finger, velocity, normal,
                                                                   normal_weight)
    return qdot


def _finger_joint_velocities(world: World, finger: str, velocity_mps: np.ndarray, normal: np.ndarray,
                             normal_weight: float) -> np.ndarray:
    """``finger``'s joint velocities that move its tip as asked, the motion along its normal first:
    :meth:`World.tip_velocity_to_joints` weighted ``normal_weight`` along the normal, so that where
    a tangential command cannot be followed (the grasp tables put some joints on their limits) the
    finger falls short along the surface instead of lifting off it."""
    weight = np.eye(3) + (normal_weight**2 - 1.0) * np.outer(normal, normal)
    return world.tip_velocity_to_joints(finger, velocity_mps, weight)


def _add_support_plates(world: World, object_spec, center_m: np.ndarray, orientation_xyzw) -> None:
    """Two plates against the object's ends along its own z axis, where the fingers do not touch."""
    plate = FIXTURES["support_plate"]
    rotation = matrix_from_quaternion(orientation_xyzw)
    z_axis = rotation[:, 2]
    # The plate's thin side (its x) along the object's z axis.
    plate_rotation = np.column_stack((z_axis, rotation[:, 0], rotation[:, 1]))
    for side in (-1.0, 1.0):
        position = center_m + side * z_axis * (object_spec.half_height_m + plate.half_extents_m[0])
        world.add_fixture(plate, tuple(position), quaternion_from_matrix(plate_rotation))
