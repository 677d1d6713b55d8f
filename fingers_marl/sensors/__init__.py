"""BioTac and BioTac SP sensor models: contact state -> raw counts, grounding, and their specs.

Public names:

- :data:`SENSOR_SPECS`, :func:`get_sensor_spec`, :class:`SensorSpec` (frame layout, rates,
  electrode layout, count ranges), :func:`load_real_rest_frames` (the real SP recording): the data
  of :mod:`fingers_marl.spec.sensors`, here beside the models that use them;
- :class:`BioTacArray`: n simulated sensors, one ContactState per physics step in, frames out;
  :class:`ModelParameters` (every constant with its source);
- :data:`MATERIALS`, :func:`get_material`, :class:`Material`;
- :class:`Grounding`: per-channel rest baselines, explicit, serialisable;
- :func:`estimate_contact_normal`: the contact normal from one grounded frame.
"""

from fingers_marl.sensors.grounding import Grounding
from fingers_marl.sensors.materials import MATERIALS, Material, get_material
from fingers_marl.sensors.model import DEFAULT_PARAMETERS, BioTacArray, ModelParameters
from fingers_marl.sensors.normal import estimate_contact_normal
from fingers_marl.spec.sensors import (
    COUNT_DTYPE,
    COUNT_MAX,
    COUNT_MIN,
    REST_STATISTICS,
    SENSOR_SPECS,
    SensorSpec,
    get_sensor_spec,
    load_real_rest_frames,
)

__all__ = [
    "COUNT_DTYPE", "COUNT_MAX", "COUNT_MIN", "DEFAULT_PARAMETERS", "MATERIALS", "REST_STATISTICS",
    "SENSOR_SPECS", "BioTacArray", "Grounding", "Material", "ModelParameters", "SensorSpec",
    "estimate_contact_normal", "get_material", "get_sensor_spec", "load_real_rest_frames",
]
