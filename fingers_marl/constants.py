"""The shared vocabulary: names and numbers several layers must agree on, each with its source.

It imports nothing, so every module may take its codes from here (the specs, the on-robot agents and
the evaluation alike) instead of from the layer that happens to use them most.
"""

from __future__ import annotations

#: the paper's experiments, each a scene the builders make and a task the env runs (Veiga, Edin &
#: Peters 2020: single-finger stabilisation, the multi-finger grip, human-robot joint holding)
TASKS: tuple[str, ...] = ("pin", "joint_hold", "grip")

#: per-frame label codes of the paper's automatic labels (Tactile Training Data: no contact, contact,
#: slip); also the column order of every ``predict_proba``
NO_CONTACT: int = 0
CONTACT: int = 1
SLIP: int = 2

#: a grounded frame is a contact when its Pdc exceeds this (docs/sources.md section 3, the lab's code:
#: "contact if grounded Pdc > 8"; section 2: about 8..10 counts)
CONTACT_THRESHOLD_COUNTS: float = 8.0

#: the pad's outward normal in the fingertip (sensor) frame of Lin et al. 2013 (x along the finger
#: toward its end; the pad electrodes E17..E19 face (0, 0, -1), docs/sources.md section 2)
PAD_NORMAL_TIP: tuple[float, float, float] = (0.0, 0.0, -1.0)

#: gravity's magnitude, pointing down world -z (standard gravity 9.80665 m/s^2, CGPM 1901, to three
#: figures; docs/sources.md section 5 puts it in the pin's slip threshold m g / (mu_wall + mu_tip))
GRAVITY_MPS2: float = 9.81

#: a fingertip slides when in contact and sliding faster than this (docs/sources.md section 5: "relative
#: tangential velocity at the contact above about 1 mm/s")
SLIP_SPEED_THRESHOLD_MPS: float = 1e-3

#: where a sweep's trials run (``fingers_marl.evaluation.sweep``): a process pool on this machine, or
#: a Ray cluster
SWEEP_BACKENDS: tuple[str, ...] = ("pool", "ray")
