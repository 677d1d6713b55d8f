"""Simulated BioTac statistics against real ones, side by side; Pac slide separability; figures.

Drives the sensor model with scripted contact states (fingers_marl.sensors.scripted: presses, a
slow tangential load ramp up to gross slip, slides at a few speeds); no physics world.

Real figures: rest noise and per-frame Pac RMS at rest from the shipped BioTac SP recording
(3 live sensors, 977 frames at 100 Hz); the others from docs/sources.md section 2, which gives ranges,
not recordings: press Pdc rise 150..480 counts (midpoint 315), electrodes from 2500..3300 to
500..2000 on a press (midpoint drop 1650), sliding Pac per-frame RMS median about 110, Tac
500..1000 counts on a cool object (midpoint 750). The force of the recorded presses is not
known; "firm" is taken as 6 N here (an assumption).

Prints a table and a final JSON line: {"figures": {name: {"sim": x, "real": y}}, "worst_factor",
"pac_slide_auc", ...}. Writes docs/figures/sensor_partial_slip.png and sensor_realism.png.
Run: python benchmarks/sensor_realism.py
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib
import numpy as np
from sklearn.metrics import roc_auc_score

from fingers_marl.contact import ContactState
from fingers_marl.sensors import BioTacArray, Grounding, get_sensor_spec, load_real_rest_frames
from fingers_marl.sensors import scripted as S

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

SEED = 20240601
FIG_DIR = Path(__file__).resolve().parents[1] / "docs" / "figures"
OBJECTS = ("ball", "box", "can", "cup")
FIRM_PRESS_N = 6.0  # assumption: what "a press" in docs/sources.md means
SLIDE_FORCE_N = 1.0  # the model's reference force (ModelParameters.force_ref_n)
SLIDE_SPEEDS_MPS = (0.005, 0.01, 0.02, 0.04)
REAL_PRESS_PDC_RISE = (150 + 480) / 2  # docs/sources.md section 2
REAL_PRESS_ELECTRODE_DROP = (2500 + 3300) / 2 - (500 + 2000) / 2  # docs/sources.md section 2
REAL_SLIDE_PAC_RMS = 110.0  # docs/sources.md section 2, BioTac, 20 materials
REAL_COOL_TAC = (500 + 1000) / 2  # docs/sources.md section 2
REAL_RECORDING_FRAME_STEPS = 10  # the real recording is 100 Hz: every 10th simulated SP frame


def rest_frames(sensor: BioTacArray, steps: int) -> np.ndarray:
    return S.run(sensor, [ContactState.empty(sensor.n_sensors)] * steps)


def rest_noise(rng: np.random.Generator) -> dict[str, dict[str, float]]:
    """Rest noise std per channel and per-frame Pac RMS at rest: simulated SP vs the recording."""
    spec = get_sensor_spec("biotac_sp")
    sl = spec.channel_slices
    real = load_real_rest_frames()
    n_frames = real["pdc"].shape[0]
    sim = BioTacArray(spec, 30, rng)
    every = REAL_RECORDING_FRAME_STEPS
    frames = rest_frames(sim, n_frames * every)[::every].astype(float)
    out = {}
    for ch, real_key in (("pac", "pac0"), ("pdc", "pdc"), ("tdc", "tdc"), ("tac", "tac")):
        sim_std = frames[:, :, sl[ch].start].std(axis=0)
        real_std = real[real_key].std(axis=0)
        out[f"rest_std_{ch}"] = {"sim": float(np.median(sim_std)), "real": float(np.median(real_std))}
    sim_el = np.median(frames[:, :, sl["electrodes"]].std(axis=0), axis=1)
    real_el = np.median(real["electrodes"].std(axis=0), axis=1)
    out["rest_std_electrodes_median"] = {"sim": float(np.median(sim_el)), "real": float(np.median(real_el))}
    # per-frame Pac RMS at rest, grounded by each sensor's own mean (real frames carry 2 samples)
    real_pac = np.stack([real["pac0"], real["pac1"]], axis=-1)
    real_rms = np.sqrt(((real_pac - real_pac.mean(axis=(0, 2), keepdims=True)) ** 2).mean(axis=-1))
    sim_pac = frames[:, :, sl["pac"]]
    sim_rms = np.sqrt(((sim_pac - sim_pac.mean(axis=(0, 2), keepdims=True)) ** 2).mean(axis=-1))
    out["rest_pac_frame_rms"] = {"sim": float(np.median(sim_rms)), "real": float(np.median(real_rms))}
    return out


def press_figures(rng: np.random.Generator) -> dict[str, dict[str, float]]:
    """A firm press on the pad: Pdc rise, largest electrode drop, Tac on a steel can."""
    out = {}
    for name in ("biotac", "biotac_sp"):
        spec = get_sensor_spec(name)
        sl = spec.channel_slices
        sim = BioTacArray(spec, 10, rng, material="can")
        grounding = Grounding.fit(spec, rest_frames(sim, 100))
        g = grounding.apply(S.run(sim, S.press(spec, 10, FIRM_PRESS_N, hold_s=1.0)))
        out[f"press_pdc_rise_{name}"] = {"sim": float(np.median(g[-1, :, 0])), "real": REAL_PRESS_PDC_RISE}
        drop = -g[-1, :, sl["electrodes"]].min(axis=1)
        out[f"press_electrode_drop_{name}"] = {"sim": float(np.median(drop)),
                                               "real": REAL_PRESS_ELECTRODE_DROP}
        tac = g[:, :, sl["tac"].start].max(axis=0)
        out[f"cool_object_tac_{name}"] = {"sim": float(np.median(tac)), "real": REAL_COOL_TAC}
    return out


def slide_pac_rms(rng: np.random.Generator) -> dict[str, dict[str, float]]:
    """BioTac (22-sample frames, as the real figure) sliding over the four objects."""
    spec = get_sensor_spec("biotac")
    rms = []
    for obj in OBJECTS:
        for speed in SLIDE_SPEEDS_MPS:
            sim = BioTacArray(spec, 3, rng, material=obj)
            grounding = Grounding.fit(spec, rest_frames(sim, 100))
            g = grounding.apply(S.run(sim, S.slide(spec, 3, SLIDE_FORCE_N, speed, 0.5)))[10:]
            rms.append(np.sqrt((g[..., spec.channel_slices["pac"]] ** 2).mean(axis=-1)).ravel())
    sim = float(np.median(np.concatenate(rms)))
    return {"slide_pac_frame_rms_biotac": {"sim": sim, "real": REAL_SLIDE_PAC_RMS}}


def pac_energy(g: np.ndarray, spec) -> np.ndarray:
    return (g[..., spec.channel_slices["pac"]] ** 2).sum(axis=-1)


def slide_vs_press_auc(rng: np.random.Generator) -> tuple[dict[str, float], dict[str, float]]:
    """Grounded Pac energy of one frame: steady slides (label 1) against still presses (label 0)."""
    auc, by_speed = {}, {}
    for name in ("biotac", "biotac_sp"):
        spec = get_sensor_spec(name)
        settle = int(0.1 * spec.frame_rate_hz)
        press_e, slide_e = [], {v: [] for v in (0.002, *SLIDE_SPEEDS_MPS)}
        for obj in OBJECTS:
            for force in (0.5, 1.5, 3.0):
                sim = BioTacArray(spec, 1, rng, material=obj)
                grounding = Grounding.fit(spec, rest_frames(sim, 50))
                g = grounding.apply(S.run(sim, S.press(spec, 1, force, hold_s=0.5)))
                press_e.append(pac_energy(g[-int(0.3 * spec.frame_rate_hz):], spec).ravel())
                for v in slide_e:
                    g = grounding.apply(S.run(sim, S.slide(spec, 1, force, v, 0.3)))
                    slide_e[v].append(pac_energy(g[settle:], spec).ravel())
        neg = np.concatenate(press_e)
        pos = np.concatenate([np.concatenate(slide_e[v]) for v in SLIDE_SPEEDS_MPS])
        auc[name] = float(roc_auc_score(np.r_[np.zeros(len(neg)), np.ones(len(pos))], np.r_[neg, pos]))
        for v, e in slide_e.items():
            e = np.concatenate(e)
            by_speed[f"{name}@{v * 1000:g}mm/s"] = float(
                roc_auc_score(np.r_[np.zeros(len(neg)), np.ones(len(e))], np.r_[neg, e]))
    return auc, by_speed


def partial_slip_figure(rng: np.random.Generator, path: Path) -> dict[str, float]:
    """Grounded Pac RMS and electrodes against friction utilisation in a slow load ramp (SP)."""
    spec = get_sensor_spec("biotac_sp")
    sl = spec.channel_slices
    n = 8  # eight sensors, same ramp: the mean shows the trend, the spread the noise
    sim = BioTacArray(spec, n, rng, material="box")
    rest = rest_frames(sim, 100)
    grounding = Grounding.fit(spec, rest)
    rest_rms = float(np.median(np.sqrt((grounding.apply(rest)[..., sl["pac"]] ** 2).mean(axis=-1))))
    settle_s = 0.3
    contacts = list(S.load_ramp(spec, n, 2.0, duration_s=3.0, settle_s=settle_s, slide_after_mps=0.005))
    u = np.array([c.friction_utilization[0] for c in contacts])
    slip = np.array([c.slip[0] for c in contacts])
    g = grounding.apply(S.run(sim, contacts))
    rms = np.sqrt((g[..., sl["pac"]] ** 2).mean(axis=-1))
    win = 20  # 20 ms moving average
    kernel = np.ones(win) / win
    rms_s = np.array([np.convolve(rms[:, i], kernel, mode="same") for i in range(n)]).T
    el = g[..., sl["electrodes"]].mean(axis=1)
    stuck = ~slip
    ref = el[(u == 0)][-50:].mean(axis=0)
    top = np.argsort(-np.abs(el[stuck][-1] - ref))[:4]
    onset = int(np.argmax(slip))
    x = np.where(stuck, u, 1.0 + (np.arange(len(u)) - onset) / 1000.0)  # after onset: time in s past 1
    shown = np.arange(len(u)) >= int((settle_s - 0.05) * spec.frame_rate_hz)  # not the contact making
    x, rms_s, el = x[shown], rms_s[shown], el[shown]

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    ax1.plot(x, rms_s, color="tab:blue", alpha=0.25, lw=0.8)
    ax1.plot(x, rms_s.mean(axis=1), color="tab:blue", lw=2, label="grounded Pac RMS per frame (20 ms mean)")
    ax1.axhline(rest_rms, color="grey", ls=":", label="rest (no contact)")
    ax1.set_ylabel("Pac RMS [counts]")
    ax1.set_yscale("log")
    for i in top:
        ax2.plot(x, el[:, i] - ref[i], label=f"E{i + 1}")
    ax2.set_ylabel("grounded electrode, change\nfrom the pressed pattern [counts]")
    for ax in (ax1, ax2):
        ax.axvline(1.0, color="k", lw=1)
        ax.legend(loc="upper left", fontsize=8)
    ax2.set_xlabel("friction utilisation |Ft| / (mu N)     (past 1: seconds of gross slip)")
    ax1.set_title("BioTac SP, slow tangential load ramp at 2 N to gross slip (8 sensors)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    band = lambda lo, hi: float(np.median(rms[(u >= lo) & (u < hi) & stuck]))  # noqa: E731
    return {"u<0.5": band(0.0, 0.5), "0.8<=u<0.9": band(0.8, 0.9), "0.9<=u<1": band(0.9, 1.0),
            "gross slip": float(np.median(rms[slip][50:]))}


def realism_figure(figures: dict[str, dict[str, float]], path: Path) -> None:
    names = list(figures)
    sim = np.array([figures[k]["sim"] for k in names])
    real = np.array([figures[k]["real"] for k in names])
    fig, ax = plt.subplots(figsize=(8, 4.5))
    y = np.arange(len(names))
    ax.barh(y - 0.2, sim, 0.4, label="simulated")
    ax.barh(y + 0.2, real, 0.4, label="real")
    ax.set_yticks(y, names, fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("counts")
    ax.legend()
    ax.set_title("BioTac model against real figures")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    rng = np.random.default_rng(SEED)
    figures = {}
    figures.update(rest_noise(rng))
    figures.update(press_figures(rng))
    figures.update(slide_pac_rms(rng))
    factors = {k: max(v["sim"] / v["real"], v["real"] / v["sim"]) for k, v in figures.items()}
    auc, auc_by_speed = slide_vs_press_auc(rng)
    ramp = partial_slip_figure(rng, FIG_DIR / "sensor_partial_slip.png")
    realism_figure(figures, FIG_DIR / "sensor_realism.png")

    print(f"{'figure':36s} {'sim':>10s} {'real':>10s} {'factor':>7s}")
    for k, v in figures.items():
        print(f"{k:36s} {v['sim']:10.2f} {v['real']:10.2f} {factors[k]:7.2f}")
    print("Pac slide-vs-press AUC:", auc, "by speed:", auc_by_speed)
    print("partial slip, median grounded Pac RMS by friction utilisation:", ramp)
    result = {
        "figures": {k: {"sim": round(v["sim"], 3), "real": round(v["real"], 3)} for k, v in figures.items()},
        "worst_factor": round(max(factors.values()), 3),
        "worst_figure": max(factors, key=factors.get),
        "pac_slide_auc": round(min(auc.values()), 4),
        "pac_slide_auc_by_sensor": {k: round(v, 4) for k, v in auc.items()},
        "pac_slide_auc_by_speed": {k: round(v, 4) for k, v in auc_by_speed.items()},
        "partial_slip_pac_rms": {k: round(v, 2) for k, v in ramp.items()},
        "seed": SEED,
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
