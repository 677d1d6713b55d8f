"""BioTac and BioTac SP as data: electrode layout, channel rates, frame layout, count ranges.

A spec says what the device is and what one frame of it looks like; the physics that turns a
contact into counts lives in :mod:`fingers_marl.sensors.model`. Numbers come from
``reference/docs/sources.md`` section 2 (SynTouch BioTac SP manual V2 2015, BioTac spec sheet,
Lin et al. 2013, the paper) and from the real rest recording of BioTac SP sensors shipped as
``fingers_marl/data/biotacsp_rest_5sensors.csv`` (only 3 of its 5 sensors are live; the other
two read 0 on most channels, i.e. they were not connected).

Frame layouts (every value a 12-bit count, 0..4095, dtype :data:`COUNT_DTYPE`):

========== ====== =================================================================
sensor     length layout (index ranges, half-open)
========== ====== =================================================================
biotac     44     pdc [0:1], pac [1:23] (22 samples, oldest first, 2.2 kHz),
                  electrodes E1..E19 [23:42], tdc [42:43], tac [43:44]; 100 Hz
biotac_sp  32     pdc [0:1], pac [1:6] (the 5 newest samples, oldest first, 4.545 kHz),
                  electrodes E1..E24 [6:30], tdc [30:31], tac [31:32]; 1 kHz
========== ====== =================================================================

BioTac SP Pac: at 4.545 kHz a 1 ms frame gets 4 or 5 new samples. The frame always carries the
5 newest samples, so when only 4 are new its first Pac slot repeats the last sample of the
previous frame (``BioTacArray.pac_new_count`` says how many are new). The BioTac's 22 Pac slots
are exactly the samples since the previous frame. The order (Pdc, Pac, electrodes, Tdc, Tac)
is the lab's raw frame (docs/sources.md section 3: "44 values: Pdc, 22 Pac, 19 electrodes, Tdc, Tac").
"""

from __future__ import annotations

import csv
import functools
import json
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources

import numpy as np

from fingers_marl.errors import check_choice

#: integer type of a frame: 12-bit counts fit, and deltas of two frames still fit
COUNT_DTYPE = np.int16
#: 12-bit ADC on every channel (docs/sources.md section 2: "12-bit counts, 0..4095, on every channel")
COUNT_MIN = 0
COUNT_MAX = 4095

#: channel order in a frame (docs/sources.md section 3, the lab's raw 44-value frame)
CHANNELS = ("pdc", "pac", "electrodes", "tdc", "tac")

_MM = 1e-3  # metres per millimetre

#: BioTac electrodes: position (mm) and outward normal in the sensor frame, Lin et al. 2013
#: (ICRA), as tabulated in docs/sources.md section 2. x along the finger toward its end, pad at -z.
_BIOTAC_ELECTRODES_MM = (
    # (x, y, z), (nx, ny, nz)
    ((0.993, -4.855, -1.116), (0.196, -0.956, -0.220)),  # E1
    ((-2.700, -3.513, -3.670), (0.0, -0.692, -0.722)),  # E2
    ((-6.200, -3.513, -3.670), (0.0, -0.692, -0.722)),  # E3
    ((-8.000, -4.956, -1.116), (0.0, -0.976, -0.220)),  # E4
    ((-10.50, -3.513, -3.670), (0.0, -0.692, -0.722)),  # E5
    ((-13.40, -4.956, -1.116), (0.0, -0.976, -0.220)),  # E6
    ((4.763, 0.0, -2.330), (0.5, 0.0, -0.866)),  # E7
    ((3.031, -1.950, -3.330), (0.5, 0.0, -0.866)),  # E8
    ((3.031, 1.950, -3.330), (0.5, 0.0, -0.866)),  # E9
    ((1.299, 0.0, -4.330), (0.5, 0.0, -0.866)),  # E10
    ((0.993, 4.855, -1.116), (0.196, 0.956, -0.220)),  # E11
    ((-2.700, 3.513, -3.670), (0.0, 0.692, -0.722)),  # E12
    ((-6.200, 3.513, -3.670), (0.0, 0.692, -0.722)),  # E13
    ((-8.000, 4.956, -1.116), (0.0, 0.976, -0.220)),  # E14
    ((-10.50, 3.513, -3.670), (0.0, 0.692, -0.722)),  # E15
    ((-13.40, 4.956, -1.116), (0.0, 0.976, -0.220)),  # E16
    ((-2.800, 0.0, -5.080), (0.0, 0.0, -1.0)),  # E17
    ((-9.800, 0.0, -5.080), (0.0, 0.0, -1.0)),  # E18
    ((-13.60, 0.0, -5.080), (0.0, 0.0, -1.0)),  # E19
)

#: BioTac SP layout: normalised coordinates (3D Perception Lab, tactile-gcn, MIT) -> mm.
#: The file's note says its y column is the long axis, but the numbers say otherwise: electrodes
#: 1-10 mirror 11-20 in z (so z is across the finger), x spans 0.78 units against 0.57 in z
#: (the sensing surface is about 20 mm long and 14 mm wide, docs/sources.md section 2), and y spans only
#: -0.30..-0.10 with the centre row deepest, i.e. y is the depth toward the pad. So tip frame
#: (x, y, z) = scale * (file x, file z, file y): pad at -z as on the BioTac.
#: Scale: the electrodes sit on a core of radius 0.30 units; 17.5 mm per unit puts that core at
#: 5.3 mm, the BioTac core radius of Lin et al. (E17..E19 at 5.08 mm). Assumption.
_SP_MM_PER_UNIT = 17.5
#: assumption: the SP's centre row (electrodes 21-24, at +x) lies toward the fingertip, like the
#: BioTac's tip cluster E7-E10.
_SP_COORDS_FILE = "biotacsp_electrode_coords_approx.csv"
REST_FILE = "biotacsp_rest_5sensors.csv"


@dataclass(frozen=True)
class CountRange:
    """A closed interval of counts (or count standard deviations) seen on real sensors."""

    low: float
    high: float
    source: str

    def draw(self, rng: np.random.Generator, size, *, log: bool = False) -> np.ndarray:
        """Uniform (or log-uniform) draws in the range, from ``rng`` only."""
        if log:
            return np.exp(rng.uniform(np.log(self.low), np.log(self.high), size))
        return rng.uniform(self.low, self.high, size)


_CSV_SOURCE = ("real BioTac SP rest recording (3 live sensors, 977 frames, fingers_marl/data/"
               + REST_FILE + ")")


@dataclass(frozen=True)
class RestStatistics:
    """Per-channel rest values and rest noise of real sensors: where baselines are drawn from."""

    pdc_counts: CountRange
    pac_counts: CountRange
    electrode_counts: CountRange
    tdc_counts: CountRange
    tac_counts: CountRange
    pdc_noise_std: CountRange
    pac_noise_std: CountRange
    electrode_noise_median_std: CountRange  # the per-sensor median over its electrodes
    electrode_noise_max_std: float  # no electrode noisier than this
    tdc_noise_std: CountRange
    tac_noise_std: CountRange
    pac_lag1_correlation: float  # successive Pac samples at rest are correlated (pac0 vs pac1)


#: Measured from the CSV (the test ``test_rest_statistics_match_the_real_recording`` recomputes
#: them) and docs/sources.md section 2; ranges are the min..max over the live sensors, widened to the
#: docs/sources.md ranges where those are wider.
REST_STATISTICS = RestStatistics(
    pdc_counts=CountRange(1676.0, 2812.0, _CSV_SOURCE + "; docs/sources.md: 1676, 2779, 2812"),
    pac_counts=CountRange(2037.0, 2051.0, _CSV_SOURCE + "; docs/sources.md: rest about 2040"),
    electrode_counts=CountRange(1760.0, 3476.0, _CSV_SOURCE + "; docs/sources.md: 1760..3476"),
    tdc_counts=CountRange(2250.0, 2316.0, _CSV_SOURCE),
    tac_counts=CountRange(1987.0, 2009.0, _CSV_SOURCE),
    pdc_noise_std=CountRange(0.06, 2.08, _CSV_SOURCE + "; docs/sources.md: 0.06..2"),
    pac_noise_std=CountRange(9.4, 12.4, _CSV_SOURCE + "; docs/sources.md: 9..12"),
    electrode_noise_median_std=CountRange(4.26, 7.28, _CSV_SOURCE + "; docs/sources.md: median 4..7"),
    electrode_noise_max_std=12.2,
    tdc_noise_std=CountRange(2.06, 3.38, _CSV_SOURCE + "; docs/sources.md: 2..3.4"),
    tac_noise_std=CountRange(1.12, 1.40, _CSV_SOURCE + "; docs/sources.md: 1.1..1.4"),
    pac_lag1_correlation=0.59,  # CSV: corr(pac0, pac1) = 0.66, 0.58, 0.54 on the 3 live sensors
)


@dataclass(frozen=True)
class TipGeometry:
    """The fingertip surface as a capsule along tip x (docs/sources.md section 2: radius about 7-8 mm).

    The cylinder part runs from ``x_back_m`` to ``x_front_m``; the front cap (the fingertip's
    end) is a hemisphere about ``x_front_m``. Assumption placed to cover the electrodes; the world
    builds its own collision capsule and should use these numbers for BioTac-shaped tips.
    """

    radius_m: float
    x_back_m: float
    x_front_m: float
    source: str


@dataclass(frozen=True, eq=False)
class SensorSpec:
    """One sensor model as data. Rates are integers in Hz; times inside are whole microseconds."""

    name: str
    electrode_positions_m: np.ndarray  # (n_electrodes, 3), tip frame
    electrode_normals: np.ndarray  # (n_electrodes, 3), unit, outward
    frame_rate_hz: int
    pac_rate_hz: int
    pdc_rate_hz: int
    electrode_rate_hz: int
    temperature_rate_hz: int
    pac_slots: int  # Pac samples carried by one frame
    rest: RestStatistics
    tip: TipGeometry
    sources: tuple[str, ...] = field(default=())

    @property
    def n_electrodes(self) -> int:
        return int(self.electrode_positions_m.shape[0])

    @property
    def frame_period_us(self) -> int:
        return 1_000_000 // self.frame_rate_hz

    @cached_property
    def channel_slices(self) -> dict[str, slice]:
        """Where each channel sits in a frame: {"pdc", "pac", "electrodes", "tdc", "tac"} -> slice."""
        widths = {"pdc": 1, "pac": self.pac_slots, "electrodes": self.n_electrodes, "tdc": 1, "tac": 1}
        out, start = {}, 0
        for name in CHANNELS:
            out[name] = slice(start, start + widths[name])
            start += widths[name]
        return out

    @property
    def frame_len(self) -> int:
        return self.channel_slices["tac"].stop

    @cached_property
    def channel_names(self) -> tuple[str, ...]:
        """One label per frame index: pdc, pac_0 (oldest) .., e1 .., tdc, tac."""
        names = ["pdc"] + [f"pac_{i}" for i in range(self.pac_slots)]
        names += [f"e{i + 1}" for i in range(self.n_electrodes)] + ["tdc", "tac"]
        return tuple(names)

    @property
    def count_range(self) -> tuple[int, int]:
        return COUNT_MIN, COUNT_MAX

    @property
    def dtype(self) -> type:
        return COUNT_DTYPE


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


def _biotac_layout() -> tuple[np.ndarray, np.ndarray]:
    pos = np.array([p for p, _ in _BIOTAC_ELECTRODES_MM]) * _MM
    nrm = np.array([n for _, n in _BIOTAC_ELECTRODES_MM])
    return _frozen(pos), _frozen(nrm / np.linalg.norm(nrm, axis=1, keepdims=True))


def load_sp_electrode_layout() -> tuple[np.ndarray, np.ndarray]:
    """BioTac SP electrode positions (m, tip frame) and outward normals, from the shipped CSV.

    Normals are radial from the tip x axis (the layout file gives positions only): derived.
    """
    text = resources.files("fingers_marl.data").joinpath(_SP_COORDS_FILE).read_text()
    rows = list(csv.DictReader(text.splitlines()))
    units = np.array([[float(r["x"]), float(r["z"]), float(r["y"])] for r in rows])
    pos = units * _SP_MM_PER_UNIT * _MM
    radial = pos.copy()
    radial[:, 0] = 0.0
    return _frozen(pos), _frozen(radial / np.linalg.norm(radial, axis=1, keepdims=True))


def load_real_rest_frames() -> dict[str, np.ndarray]:
    """The real BioTac SP rest recording, live sensors only.

    Returns arrays of shape (n_frames, n_live_sensors[, 24]) for "pac0", "pac1", "pdc", "tac",
    "tdc", "electrodes". The data rows carry 6 columns per sensor (the header's "-" separators
    have no data column). A sensor is live when its electrodes are not all zero.
    """
    text = resources.files("fingers_marl.data").joinpath(REST_FILE).read_text()
    rows = list(csv.reader(text.splitlines()))[1:]
    first, per_sensor, n_sensors = 8, 6, 5
    names = ("pac0", "pac1", "pdc", "tac", "tdc")
    out: dict[str, list] = {k: [] for k in (*names, "electrodes")}
    for s in range(n_sensors):
        b = first + per_sensor * s
        for i, k in enumerate(names):
            out[k].append([float(r[b + i]) for r in rows])
        out["electrodes"].append([json.loads(r[b + 5]) for r in rows])
    arrays = {k: np.asarray(v, dtype=float).swapaxes(0, 1) for k, v in out.items()}
    live = np.any(arrays["electrodes"] != 0, axis=(0, 2))
    return {k: v[:, live] for k, v in arrays.items()}


@dataclass(frozen=True)
class ElectrodeRestPattern:
    """The pattern of rest levels across a BioTac SP's electrodes that real sensors share.

    Each electrode's rest level is a sensor's mean level plus ``pattern_counts`` (the mean over the
    shipped recording's live sensors of each electrode's level about its sensor's mean) plus a
    residual of its own (``residual_std_counts``, their spread about that pattern). Real sensors
    correlate with one another through it (docs/sources.md section 2: 0.70..0.88 between a user's
    recording and the shipped one); levels drawn independently do not.
    """

    pattern_counts: np.ndarray  # (24,)
    residual_std_counts: float
    mean_counts: CountRange  # a sensor's mean electrode level


#: a sensor's mean electrode level: the shipped live sensors' means (2815, 2984, 3257) up to the
#: in-contact mean of a user's real recording (3435, docs/sources.md section 2, issue 20)
SENSOR_MEAN_ELECTRODE_COUNTS = CountRange(
    2815.0, 3435.0, _CSV_SOURCE + "; docs/sources.md section 2: a real recording's mean 3435 in contact")


@functools.lru_cache(maxsize=1)
def electrode_rest_pattern() -> ElectrodeRestPattern:
    """The shared pattern, measured on the shipped rest recording (its live sensors)."""
    levels = load_real_rest_frames()["electrodes"].mean(axis=0)  # (n_live, 24)
    centred = levels - levels.mean(axis=1, keepdims=True)
    pattern = centred.mean(axis=0)
    residual = float(np.std(centred - pattern[None, :]))
    return ElectrodeRestPattern(_frozen(pattern), residual, SENSOR_MEAN_ELECTRODE_COUNTS)


_BT_POS, _BT_NRM = _biotac_layout()
_SP_POS, _SP_NRM = load_sp_electrode_layout()

_RATES_SOURCE = "paper, section Tactile Sensors; docs/sources.md section 2 rates table"

SENSOR_SPECS: dict[str, SensorSpec] = {
    "biotac": SensorSpec(
        name="biotac",
        electrode_positions_m=_BT_POS,
        electrode_normals=_BT_NRM,
        frame_rate_hz=100,
        pac_rate_hz=2200,
        pdc_rate_hz=100,
        electrode_rate_hz=100,
        temperature_rate_hz=100,
        pac_slots=22,
        rest=REST_STATISTICS,
        tip=TipGeometry(7.5 * _MM, -15.0 * _MM, 2.0 * _MM,
                        "assumption: radius 7.5 mm (docs/sources.md 7-8 mm); cylinder spans the electrodes "
                        "E19 (x=-13.6 mm) .. E10 (x=1.3 mm), cap beyond"),
        sources=("electrodes: Lin et al. 2013 ICRA (docs/sources.md section 2)", _RATES_SOURCE,
                 "rest values: BioTac SP recording (no BioTac recording shipped), docs/sources.md section 2"),
    ),
    "biotac_sp": SensorSpec(
        name="biotac_sp",
        electrode_positions_m=_SP_POS,
        electrode_normals=_SP_NRM,
        frame_rate_hz=1000,
        pac_rate_hz=4545,
        pdc_rate_hz=1000,
        electrode_rate_hz=1000,
        temperature_rate_hz=200,
        pac_slots=5,
        rest=REST_STATISTICS,
        tip=TipGeometry(7.5 * _MM, -9.0 * _MM, 3.0 * _MM,
                        "assumption: radius 7.5 mm (docs/sources.md 7-8 mm); cylinder spans the electrodes "
                        "(x = -7..+6.8 mm), surface about 20 mm long"),
        sources=("electrodes: tactile-gcn approximate layout (MIT), mapped as documented above",
                 _RATES_SOURCE, "rest values: " + _CSV_SOURCE),
    ),
}


def get_sensor_spec(name: str) -> SensorSpec:
    """The spec called ``name`` ("biotac" or "biotac_sp")."""
    check_choice("sensor", name, SENSOR_SPECS)
    return SENSOR_SPECS[name]
