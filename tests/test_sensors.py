"""BioTac / BioTac SP sensor models: what the env, the agents and the datasets rely on."""

from __future__ import annotations

import copy
import json
import pickle

import numpy as np
import pytest

from fingers_marl.constants import PAD_NORMAL_TIP
from fingers_marl.contact import ContactState
from fingers_marl.errors import FingersMarlError
from fingers_marl.sensors import (
    COUNT_MAX,
    COUNT_MIN,
    MATERIALS,
    REST_STATISTICS,
    SENSOR_SPECS,
    BioTacArray,
    Grounding,
    estimate_contact_normal,
    get_sensor_spec,
    load_real_rest_frames,
)
from fingers_marl.sensors import scripted as S
from fingers_marl.sensors.normal import NO_CONTACT_DROP_COUNTS, ContactNormalEstimator

SENSORS = ("biotac", "biotac_sp")


def rest_contacts(n: int, steps: int):
    return [ContactState.empty(n)] * steps


def pac_rms(grounded: np.ndarray, spec) -> np.ndarray:
    return np.sqrt((grounded[..., spec.channel_slices["pac"]] ** 2).mean(axis=-1))


def grounded_run(name, contacts, n, seed=0, rest_s=0.05, material="box"):
    """Ground on rest frames first, then run ``contacts``; returns (spec, grounded frames)."""
    spec = get_sensor_spec(name)
    sensor = BioTacArray(name, n, np.random.default_rng(seed), material=material)
    rest = S.run(sensor, rest_contacts(n, int(rest_s * 1000)))
    grounding = Grounding.fit(spec, rest)
    return spec, grounding.apply(S.run(sensor, contacts))


# ---------------------------------------------------------------- specs


def test_frame_layouts_follow_the_published_channels():
    bt, sp = get_sensor_spec("biotac"), get_sensor_spec("biotac_sp")
    assert bt.n_electrodes == 19 and sp.n_electrodes == 24  # from the layouts, not the paper's 22
    assert bt.frame_len == 1 + 22 + 19 + 1 + 1 == 44
    assert sp.frame_len == 1 + 5 + 24 + 1 + 1 == 32
    for spec in (bt, sp):
        sl = spec.channel_slices
        assert [sl[c].start for c in ("pdc", "pac", "electrodes", "tdc", "tac")] == sorted(
            sl[c].start for c in sl)
        assert len(spec.channel_names) == spec.frame_len
        assert np.allclose(np.linalg.norm(spec.electrode_normals, axis=1), 1.0)
        # the electrodes face the pad (-z) and sit within the fingertip capsule
        assert (spec.electrode_positions_m[:, 2] < 0).all()
        assert (np.linalg.norm(spec.electrode_positions_m[:, 1:], axis=1) < spec.tip.radius_m).all()
    assert (bt.frame_rate_hz, bt.pac_rate_hz) == (100, 2200)
    assert (sp.frame_rate_hz, sp.pac_rate_hz, sp.temperature_rate_hz) == (1000, 4545, 200)


def test_rest_statistics_match_the_real_recording():
    real = load_real_rest_frames()
    assert real["pdc"].shape == (977, 3)  # 3 live sensors of 5
    r = REST_STATISTICS
    for key, rng_ in (("pdc", r.pdc_counts), ("pac0", r.pac_counts), ("tdc", r.tdc_counts),
                      ("tac", r.tac_counts)):
        means = real[key].mean(axis=0)
        assert rng_.low - 1 <= means.min() and means.max() <= rng_.high + 1, key
    for key, rng_ in (("pac0", r.pac_noise_std), ("tdc", r.tdc_noise_std), ("tac", r.tac_noise_std),
                      ("pdc", r.pdc_noise_std)):
        std = real[key].std(axis=0)
        assert rng_.low - 0.05 <= std.min() and std.max() <= rng_.high + 0.05, key
    el_mean = real["electrodes"].mean(axis=0)
    assert r.electrode_counts.low - 1 <= el_mean.min() and el_mean.max() <= r.electrode_counts.high + 1
    medians = np.median(real["electrodes"].std(axis=0), axis=1)
    assert r.electrode_noise_median_std.low - 0.05 <= medians.min()
    assert medians.max() <= r.electrode_noise_median_std.high + 0.05


def test_unknown_sensor_names_are_clear_errors():
    with pytest.raises(FingersMarlError, match="biotac_xl"):
        get_sensor_spec("biotac_xl")
    with pytest.raises(FingersMarlError, match="biotac_xl"):
        BioTacArray("biotac_xl", 2, np.random.default_rng(0))
    with pytest.raises(FingersMarlError, match="velvet"):
        BioTacArray("biotac", 2, np.random.default_rng(0), material="velvet")
    assert set(SENSOR_SPECS) == set(SENSORS)
    assert {"ball", "box", "can", "cup", "table", "wall", "support_plate"} <= set(MATERIALS)


# ---------------------------------------------------------------- counts and rates


@pytest.mark.parametrize("name", SENSORS)
def test_counts_are_integers_in_range_under_extreme_force(name):
    spec = get_sensor_spec(name)
    sensor = BioTacArray(name, 3, np.random.default_rng(0), material="can")
    loc, nrm = S.surface_point(spec, 0.0, 0.0)
    crush = S.make_contact(np.full(3, 1e4), loc, nrm, tangential_force_tip_n=(1e4, 0, 0),
                           sliding_velocity_tip_mps=(10.0, 0, 0), friction_coefficient=1.0)
    contacts = rest_contacts(3, 30) + [crush] * 60 + rest_contacts(3, 60)
    frames = S.run(sensor, contacts)
    assert frames.dtype == spec.dtype and np.issubdtype(frames.dtype, np.integer)
    assert frames.min() >= COUNT_MIN and frames.max() <= COUNT_MAX
    pac = frames[..., spec.channel_slices["pac"]]
    assert pac.max() == COUNT_MAX and pac.min() == COUNT_MIN  # make/break swing Pac to both rails


def test_biotac_delivers_one_frame_per_10_ms_with_22_pac_samples():
    sensor = BioTacArray("biotac", 2, np.random.default_rng(0))
    got = [sensor.step(ContactState.empty(2)) is not None for _ in range(100)]
    assert sum(got) == 10 and got[9] and not any(got[:9])
    assert sensor.pac_new_count == 22
    assert sensor.latest_frame.shape == (2, 44)


def test_biotac_sp_delivers_one_frame_per_ms_with_the_pac_samples_since_the_last():
    spec = get_sensor_spec("biotac_sp")
    sensor = BioTacArray("biotac_sp", 2, np.random.default_rng(0))
    new_counts, frames = [], []
    for _ in range(1000):
        frames.append(sensor.step(ContactState.empty(2)))
        new_counts.append(sensor.pac_new_count)
    assert all(f is not None and f.shape == (2, 32) for f in frames)
    assert set(new_counts) == {4, 5} and sum(new_counts) == 4545  # 4.545 kHz
    # when only 4 samples are new, the first Pac slot repeats the previous frame's newest sample
    pac = spec.channel_slices["pac"]
    k = new_counts.index(4, 1)
    assert (frames[k][:, pac.start] == frames[k - 1][:, pac.stop - 1]).all()
    # Tdc and Tac are sampled at 200 Hz and hold in between
    tdc = np.array([f[:, spec.channel_slices["tdc"].start] for f in frames])
    changes = np.flatnonzero((np.diff(tdc, axis=0) != 0).any(axis=1)) + 1
    assert len(changes) > 0 and (changes % 5 == 4).all()  # frame k ends at (k + 1) ms


def test_the_step_length_must_fit_the_frame_period():
    sensor = BioTacArray("biotac_sp", 1, np.random.default_rng(0))
    for bad in (0.0, -1e-3, 2e-3, float("nan"), 1.5e-7):
        with pytest.raises(FingersMarlError, match="dt_s"):
            sensor.step(ContactState.empty(1), dt_s=bad)


# ---------------------------------------------------------------- physics


@pytest.mark.parametrize("name", SENSORS)
def test_a_finger_pressing_still_shows_rest_noise_only_on_pac(name):
    spec = get_sensor_spec(name)
    sensor = BioTacArray(name, 4, np.random.default_rng(3))
    rest = S.run(sensor, rest_contacts(4, 300))
    press = S.run(sensor, S.press(spec, 4, 3.0, hold_s=0.6, approach_s=0.0, ramp_s=0.05))
    fps = spec.frame_rate_hz
    held = press[int(0.25 * fps):]  # 200 ms after the ramp: the 10 Hz high-pass has settled
    pac = spec.channel_slices["pac"]
    rest_std = rest[..., pac].std(axis=(0, 2))
    held_std = held[..., pac].astype(float).std(axis=(0, 2))
    assert np.all(held_std < 1.3 * rest_std) and np.all(held_std > 0.7 * rest_std)
    # ... while the press itself is plain on Pdc and the electrodes
    assert (held[-1, :, 0] - rest[-1, :, 0] > 150).all()
    ramp_peak = np.abs(press[..., pac] - rest[..., pac].mean()).max()
    assert ramp_peak > 10 * rest_std.max()  # making contact is a Pac transient


@pytest.mark.parametrize("name", SENSORS)
def test_pdc_rises_with_normal_force_and_saturates(name):
    spec = get_sensor_spec(name)
    forces = np.array([0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0])
    loc, nrm = S.surface_point(spec, -3e-3, 0.0)
    contacts = rest_contacts(len(forces), 50) + [S.make_contact(forces, loc, nrm)] * 100
    spec, g = grounded_run(name, contacts, len(forces))
    rise = g[-1, :, 0]
    assert np.all(np.diff(rise) > 0)
    per_newton = np.diff(rise) / np.diff(forces)
    assert np.all(np.diff(per_newton) < 0)  # concave: saturating
    assert 150 <= np.interp(6.0, forces, rise) <= 480  # docs/sources.md: presses raise Pdc by 150..480


@pytest.mark.parametrize("name", SENSORS)
def test_pac_energy_rises_with_slip_speed(name):
    spec = get_sensor_spec(name)
    medians = []
    for speed in (0.002, 0.01, 0.05):
        contacts = list(S.slide(spec, 3, 1.0, speed, 0.4))
        spec, g = grounded_run(name, contacts, 3, seed=5)
        medians.append(np.median(pac_rms(g[len(g) // 4:], spec)))
    assert medians[0] < medians[1] < medians[2]
    assert medians[0] > 2 * REST_STATISTICS.pac_noise_std.high


@pytest.mark.parametrize("name", SENSORS)
def test_partial_slip_precursors_rise_before_gross_slip(name):
    spec = get_sensor_spec(name)
    n = 6
    contacts = list(S.load_ramp(spec, n, 2.0, duration_s=2.0, settle_s=0.3))
    u = np.array([c.friction_utilization[0] for c in contacts])
    slipping = np.array([c.slip[0] for c in contacts])
    spec, g = grounded_run(name, contacts, n, seed=7)
    per = 1000 // spec.frame_rate_hz
    u_f, slip_f = u[per - 1::per], slipping[per - 1::per]
    rms = pac_rms(g, spec)
    low = (u_f > 0.1) & (u_f < 0.5)
    high = (u_f > 0.9) & ~slip_f
    assert not slip_f[high].any()  # all of this happens before gross slip
    assert rms[high].mean() > 2.0 * rms[low].mean()
    # the electrode pattern moves with the tangential load (shear drags the contact centre)
    el = g[..., spec.channel_slices["electrodes"]].mean(axis=1)
    settled = el[(u_f == 0)][-20:].mean(axis=0)
    shift = np.linalg.norm(el - settled, axis=1)
    noise = np.linalg.norm(el[(u_f == 0)][-20:] - settled, axis=1).mean()
    assert shift[high].mean() > 3 * noise
    assert shift[high].mean() > 1.5 * shift[low].mean()


@pytest.mark.parametrize("name", SENSORS)
def test_electrodes_drop_most_near_the_contact(name):
    spec = get_sensor_spec(name)
    rng = np.random.default_rng(11)
    points, normals = S.random_press_points(spec, rng, 40, max_angle_rad=np.deg2rad(60))
    contacts = rest_contacts(40, 20) + [S.make_contact(np.full(40, 4.0), points, normals)] * 30
    spec, g = grounded_run(name, contacts, 40, seed=2)
    el = g[-1][:, spec.channel_slices["electrodes"]]
    dist = np.linalg.norm(points[:, None, :] - spec.electrode_positions_m[None], axis=2)
    close = dist.min(axis=1) < 4e-3
    assert close.mean() > 0.7
    assert (el[close].min(axis=1) < -300).all()  # a 4 N press drops the nearest electrode by hundreds
    nearest3 = np.argsort(dist, axis=1)[:, :3]
    hits = [np.argmin(el[i]) in nearest3[i] for i in range(40)]
    assert np.mean(hits) >= 0.9
    far = dist > 12e-3
    assert np.abs(el[far]).mean() < 25  # far electrodes stay near rest


def test_tac_and_tdc_answer_heat_flow_by_material():
    spec = get_sensor_spec("biotac_sp")
    mats = ["can", "cup", "box", "ball"]
    contacts = list(S.press(spec, 4, 2.0, hold_s=1.0, approach_s=0.05))
    spec, g = grounded_run("biotac_sp", contacts, 4, material=mats)
    tac_peak = g[..., spec.channel_slices["tac"].start].max(axis=0)
    tdc_end = g[-1, :, spec.channel_slices["tdc"].start]
    assert tac_peak[0] > tac_peak[1] > tac_peak[2] > tac_peak[3] > 20
    assert 500 <= tac_peak[0] <= 1000  # docs/sources.md: Tac moves 500..1000 counts on a cool object
    assert tdc_end[0] < tdc_end[1] < 0


def test_tdc_warms_up_after_power_on():
    """Tdc rises toward the warm-up it reaches after power-on (here compressed to seconds)."""
    from dataclasses import replace

    from fingers_marl.sensors.model import DEFAULT_PARAMETERS

    params = replace(DEFAULT_PARAMETERS, tdc_warmup_tau_s=1.0, max_time_since_power_on_s=1e-3)
    spec = get_sensor_spec("biotac_sp")
    sensor = BioTacArray(spec, 2, np.random.default_rng(0), params=params)
    frames = S.run(sensor, rest_contacts(2, 3000)).astype(float)
    tdc = frames[..., spec.channel_slices["tdc"].start]
    rise = tdc[-100:].mean(axis=0) - tdc[:100].mean(axis=0)
    expected = params.tdc_warmup_counts * (np.exp(-0.05) - np.exp(-2.95))  # window centres
    np.testing.assert_allclose(rise, expected, rtol=0.1)


# ---------------------------------------------------------------- instances, grounding, normal


def test_two_sensors_never_share_baselines_and_grounding_removes_the_difference():
    spec = get_sensor_spec("biotac_sp")
    a = BioTacArray("biotac_sp", 2, np.random.default_rng(0))
    b = BioTacArray("biotac_sp", 2, np.random.default_rng(1))
    assert not np.allclose(a.rest_counts[0], a.rest_counts[1])
    assert not np.allclose(a.rest_counts, b.rest_counts)
    pdc_range = REST_STATISTICS.pdc_counts
    assert (pdc_range.low <= a.rest_counts[:, 0]).all() and (a.rest_counts[:, 0] <= pdc_range.high).all()
    raw = S.run(a, rest_contacts(2, 50) + list(S.press(spec, 2, 2.0, 0.2)))
    grounded = Grounding.fit(spec, raw[:50]).apply(raw)
    assert abs(raw[-1, 0, 0] - raw[-1, 1, 0]) > 5  # raw Pdc of two fingers differs ...
    assert abs(grounded[-1, 0, 0] - grounded[-1, 1, 0]) < 10  # ... grounded, the press agrees


def test_grounding_round_trips_and_refuses_to_run_before_rest_frames():
    spec = get_sensor_spec("biotac")
    sensor = BioTacArray("biotac", 3, np.random.default_rng(4))
    rest = S.run(sensor, rest_contacts(3, 200))
    empty = Grounding(spec, 3)
    with pytest.raises(FingersMarlError, match="rest frames"):
        empty.apply(rest[0])
    g = Grounding(spec, 3)
    g.add_rest(rest[:10])
    g.add_rest(rest[10:])
    again = Grounding.from_dict(json.loads(json.dumps(g.to_dict())))
    np.testing.assert_allclose(again.apply(rest), g.apply(rest), atol=1e-9)
    assert again.n_rest_frames == 20
    pac = spec.channel_slices["pac"]
    mean = g.apply(rest).mean(axis=0)
    assert np.abs(np.delete(mean, np.r_[pac], axis=1)).max() < 1e-9  # grounded rest is zero on average
    assert np.abs(mean[:, pac].mean(axis=1)).max() < 1e-9  # all Pac samples together
    assert np.ptp(g.baseline_counts[:, pac], axis=1).max() == 0  # one baseline for all Pac slots
    with pytest.raises(FingersMarlError, match="shape"):
        g.apply(np.zeros((3, 32)))
    with pytest.raises(FingersMarlError):
        Grounding.from_dict({"sensor": "biotac"})


@pytest.mark.parametrize("name", SENSORS)
def test_contact_normal_from_one_frame_within_20_degrees_median(name):
    spec = get_sensor_spec(name)
    rng = np.random.default_rng(21)
    n = 300
    points, normals = S.random_press_points(spec, rng, n)
    forces = rng.uniform(0.5, 5.0, n)
    mu = 0.6
    # random shear below the friction limit, tangent to the surface
    t = rng.normal(size=(n, 3))
    t -= normals * (t * normals).sum(axis=1, keepdims=True)
    t *= (rng.uniform(0.0, 0.8, n) * mu * forces / np.linalg.norm(t, axis=1))[:, None]
    press = S.make_contact(forces, points, normals, tangential_force_tip_n=t, friction_coefficient=mu)
    spec, g = grounded_run(name, rest_contacts(n, 30) + [press] * 30, n, seed=9)
    est = estimate_contact_normal(g[-1], spec)
    assert est.shape == (n, 3) and np.allclose(np.linalg.norm(est, axis=1), 1.0)
    err = np.degrees(np.arccos(np.clip((est * normals).sum(axis=1), -1, 1)))
    assert np.median(err) <= 20.0
    one = estimate_contact_normal(g[-1][0], spec)
    np.testing.assert_allclose(one, est[0])
    estimator = ContactNormalEstimator(spec)  # the control law's per-frame estimator: the same bits
    for frame in g[-1]:
        np.testing.assert_array_equal(estimator.estimate(frame), estimate_contact_normal(frame, spec))
    # no contact: the pad normal
    np.testing.assert_allclose(estimate_contact_normal(np.zeros(spec.frame_len), spec), (0, 0, -1))


@pytest.mark.parametrize("name", SENSORS)
def test_the_per_frame_normal_estimator_keeps_the_reference_bits_at_its_edges(name):
    """The estimator's cheaper checks (on floats) decide as the reference's do: frames at the contact
    threshold and either side of it, without contact, with finite values whose sum overflows, and
    frames holding NaN or inf in any channel (refused)."""
    spec = get_sensor_spec(name)
    rng = np.random.default_rng(4)
    electrodes = spec.channel_slices["electrodes"]
    estimator = ContactNormalEstimator(spec)
    frames = []
    for least in (-NO_CONTACT_DROP_COUNTS, -NO_CONTACT_DROP_COUNTS - 0.0625, -29.9375, 0.0, -400.0):
        frame = rng.normal(0.0, 10.0, spec.frame_len)
        frame[electrodes] = np.minimum(rng.uniform(-25.0, 40.0, electrodes.stop - electrodes.start), 0.0)
        frame[electrodes.start + int(rng.integers(electrodes.stop - electrodes.start))] = least
        frames.append(frame)
    huge = np.full(spec.frame_len, 1e308)  # finite, but its sum overflows: the full check runs, passes
    huge[electrodes] = frames[-1][electrodes]
    frames.append(huge)
    for frame in frames:
        np.testing.assert_array_equal(estimator.estimate(frame), estimate_contact_normal(frame, spec))
    # a drop of exactly the threshold is a contact, 1/16 count less is none
    assert estimator.estimate(frames[0]) != PAD_NORMAL_TIP and estimator.estimate(frames[2]) == PAD_NORMAL_TIP
    for channel in (spec.channel_slices["pdc"].start, electrodes.start, spec.frame_len - 1):
        for bad in (np.nan, np.inf, -np.inf):
            frame = np.zeros(spec.frame_len)
            frame[channel] = bad
            with pytest.raises(FingersMarlError, match="NaN or inf"):
                estimator.estimate(frame)


# ---------------------------------------------------------------- faults


def test_dropped_frames_repeat_the_last_delivered_frame():
    sensor = BioTacArray("biotac_sp", 2, np.random.default_rng(0))
    for _ in range(5):
        before = sensor.step(ContactState.empty(2))
    sensor.set_dropped_frames(1.0, sensors=[1])
    after = [sensor.step(ContactState.empty(2)) for _ in range(5)]
    assert all((f[1] == before[1]).all() for f in after)
    assert not (after[-1][0] == before[0]).all()
    assert sensor.delivered.tolist() == [True, False]
    sensor.set_dropped_frames(0.3)
    delivered = []
    for _ in range(400):
        sensor.step(ContactState.empty(2))
        delivered.append(sensor.delivered)
    assert 0.6 < np.mean(delivered) < 0.8


def test_a_stuck_channel_holds_its_value():
    spec = get_sensor_spec("biotac_sp")
    sensor = BioTacArray("biotac_sp", 1, np.random.default_rng(0))
    sensor.stick_channel(0, "pdc")
    frames = S.run(sensor, rest_contacts(1, 20) + list(S.press(spec, 1, 3.0, 0.1)))
    assert np.ptp(frames[:, 0, 0]) == 0
    assert np.ptp(frames[:, 0, spec.channel_slices["electrodes"]], axis=0).max() > 100
    with pytest.raises(FingersMarlError, match="channel"):
        sensor.stick_channel(0, "pdq")


def test_a_noise_burst_is_loud_and_ends():
    sensor = BioTacArray("biotac_sp", 2, np.random.default_rng(0))
    quiet = S.run(sensor, rest_contacts(2, 100)).astype(float)
    sensor.noise_burst(0, std_counts=100.0, duration_s=0.1)
    loud = S.run(sensor, rest_contacts(2, 100)).astype(float)
    calm = S.run(sensor, rest_contacts(2, 100)).astype(float)
    el = get_sensor_spec("biotac_sp").channel_slices["electrodes"]
    assert loud[:, 0, el].std(axis=0).mean() > 10 * quiet[:, 0, el].std(axis=0).mean()
    assert loud[:, 1, el].std(axis=0).mean() < 2 * quiet[:, 1, el].std(axis=0).mean()
    assert calm[:, 0, el].std(axis=0).mean() < 2 * quiet[:, 0, el].std(axis=0).mean()


def test_a_silent_sensor_reads_zero_and_is_not_delivered():
    sensor = BioTacArray("biotac", 3, np.random.default_rng(0))
    sensor.set_silent(2)
    frames = S.run(sensor, rest_contacts(3, 50))
    assert (frames[:, 2] == 0).all() and (frames[:, :2] > 0).any()
    assert sensor.delivered.tolist() == [True, True, False]
    sensor.clear_faults()
    S.run(sensor, rest_contacts(3, 10))
    assert sensor.delivered.all()


# ---------------------------------------------------------------- determinism and bad input


@pytest.mark.parametrize("name", SENSORS)
def test_same_seed_same_counts_bit_for_bit(name):
    spec = get_sensor_spec(name)

    def record(seed):
        np.random.seed(seed + 1000)  # noqa: NPY002 - global RNG disturbed on purpose: it must not matter
        sensor = BioTacArray(name, 3, np.random.default_rng(seed), material=["can", "box", "ball"])
        sensor.set_dropped_frames(0.2)
        contacts = rest_contacts(3, 50) + list(S.slide(spec, 3, 1.5, 0.003, 0.6))
        return S.run(sensor, contacts)

    a, b, c = record(42), record(42), record(43)
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()


@pytest.mark.parametrize("name", SENSORS)
def test_a_copied_sensor_continues_exactly_like_the_original(name):
    """Copies and pickles (checkpoints, branching rollouts) carry every state, noise stream included."""
    spec = get_sensor_spec(name)
    sensor = BioTacArray(name, 3, np.random.default_rng(5), material=["can", "box", "ball"])
    contacts = list(S.load_ramp(spec, 3, 2.0, 0.1))
    S.run(sensor, contacts[:150])
    twins = copy.deepcopy(sensor), pickle.loads(pickle.dumps(sensor))
    frames = S.run(sensor, contacts[150:])
    for twin in twins:
        assert np.array_equal(S.run(twin, contacts[150:]), frames)


def test_returned_frames_are_the_callers_and_contact_arrays_may_be_reused():
    """A later step changes no frame already returned, and a world that updates one set of contact
    arrays in place gets the same counts as one that makes new arrays every step."""
    spec = get_sensor_spec("biotac_sp")
    contacts = list(S.slide(spec, 3, 1.5, 0.01, 0.05))
    fresh = BioTacArray(spec, 3, np.random.default_rng(8))
    kept = [(f, f.copy()) for f in (fresh.step(c) for c in contacts)]
    assert all(np.array_equal(f, f_then) for f, f_then in kept)
    reused = BioTacArray(spec, 3, np.random.default_rng(8))
    state = ContactState.empty(3)
    frames = []
    for c in contacts:
        for key in vars(c):
            getattr(state, key)[...] = getattr(c, key)
        frames.append(reused.step(state))
    assert np.array_equal(np.stack(frames), np.stack([f for f, _ in kept]))


def test_bad_contact_states_are_clear_errors_and_never_reach_counts():
    spec = get_sensor_spec("biotac_sp")
    sensor = BioTacArray("biotac_sp", 2, np.random.default_rng(0))
    loc, nrm = S.surface_point(spec, 0.0, 0.0)
    good = S.make_contact(np.full(2, 1.0), loc, nrm)
    sensor.step(good)
    with pytest.raises(FingersMarlError, match="normal_force_n"):
        sensor.step(S.make_contact(np.array([1.0, np.nan]), loc, nrm))
    with pytest.raises(FingersMarlError, match="normal_force_n"):
        sensor.step(S.make_contact(np.array([1.0, -0.5]), loc, nrm))
    with pytest.raises(FingersMarlError, match="n_sensors=2"):
        sensor.step(ContactState.empty(3))
    with pytest.raises(FingersMarlError, match="location_tip_m"):
        sensor.step(S.make_contact(np.full(2, 1.0), (np.nan, 0, 0), nrm))
    with pytest.raises(FingersMarlError, match="tangential_force_tip_n"):
        sensor.step(S.make_contact(np.full(2, 1.0), loc, nrm, tangential_force_tip_n=(np.inf, 0, 0)))
    with pytest.raises(FingersMarlError, match="ContactState"):
        sensor.step({"normal_force_n": [1.0, 1.0]})
    frames = S.run(sensor, [good] * 50)  # the refused states left no trace
    assert np.isfinite(frames).all() and frames.min() >= COUNT_MIN and frames.max() <= COUNT_MAX
    for bad_n in (0, -1, 2.5, True):
        with pytest.raises(FingersMarlError, match="n_sensors"):
            BioTacArray("biotac", bad_n, np.random.default_rng(0))
    with pytest.raises(FingersMarlError, match="rng"):
        BioTacArray("biotac", 1, 42)


@pytest.mark.parametrize("name", SENSORS)
def test_solver_chatter_while_sliding_is_not_a_train_of_slip_onsets(name):
    """A contact that re-sticks for one step in three while sliding (PyBullet's chatter) sounds like
    a steady slide, not like a new let-go every 3 ms; a slide after a real stick still starts loud."""
    spec = get_sensor_spec(name)
    n = 4
    loc, nrm = S.surface_point(spec, -3e-3, 0.0)
    tangent = np.cross(nrm, [0.0, 1.0, 0.0])
    tangent /= np.linalg.norm(tangent)
    hold = [S.make_contact(np.full(n, 1.0), loc, nrm)] * 200

    def slide(chatter: bool):
        return [S.make_contact(np.full(n, 1.0), loc, nrm, tangential_force_tip_n=0.5 * tangent,
                               sliding_velocity_tip_mps=(0.0 if chatter and k % 3 == 2 else 0.02) * tangent)
                for k in range(600)]

    rms = {}
    for chatter in (False, True):
        spec, g = grounded_run(name, hold + slide(chatter), n, seed=3)
        rms[chatter] = np.median(pac_rms(g[-(400 * spec.frame_rate_hz) // 1000:], spec))
    assert rms[True] < 1.3 * rms[False]
    # the let-go after the 200 ms hold bursts: the first 10 ms of the slide are louder than its rest
    spec, g = grounded_run(name, hold + slide(False), n, seed=4)
    per = 1000 // spec.frame_rate_hz
    start = 200 // per  # the first frame of the slide (the 200 ms hold comes first)
    first = pac_rms(g[start:start + max(1, 10 // per)], spec).max()
    assert first > 1.5 * rms[False]


@pytest.mark.parametrize("name", SENSORS)
def test_one_sensors_counts_do_not_depend_on_another_sensors_slip(name):
    """Sensor 0 lets go for 30 ms in every 200 (a burst each time) and holds in between; whether
    sensor 1 holds or slides all along, sensor 0's counts are the same bit for bit (each finger agent
    sees only its own sensor). A burst that decayed while nobody slid once stayed frozen just under
    the floor, while another's slide kept decaying it: the next burst then rounded differently."""
    spec = get_sensor_spec(name)
    loc, nrm = S.surface_point(spec, -3e-3, 0.0)
    tangent = np.cross(nrm, [0.0, 1.0, 0.0])
    tangent /= np.linalg.norm(tangent)

    def contact(k: int, other_slides: bool) -> ContactState:
        speed = np.array([0.02 if k % 200 < 30 else 0.0, 0.02 if other_slides else 0.0])
        return S.make_contact(np.ones(2), loc, nrm, tangential_force_tip_n=0.5 * tangent,
                              sliding_velocity_tip_mps=speed[:, None] * tangent)

    frames = {}
    for other_slides in (False, True):
        sensor = BioTacArray(name, 2, np.random.default_rng(7), material="box")
        frames[other_slides] = S.run(sensor, [contact(k, other_slides) for k in range(4000)])
    assert not np.array_equal(frames[False][:, 1], frames[True][:, 1])  # sensor 1 did differ
    np.testing.assert_array_equal(frames[False][:, 0], frames[True][:, 0])
