"""Specs as data, the bottom floor of fingers-marl: hands, objects and fixtures, sensors.

Every other package imports these tables; they import nothing of the project but
``fingers_marl.errors`` and ``fingers_marl.constants``, so no circle can pass through them.

- :mod:`fingers_marl.spec.hands`: ``HandSpec`` and its parts, the tables ``HANDS``, ``get_hand_spec``;
- :mod:`fingers_marl.spec.objects`: ``ObjectSpec``, ``FixtureSpec``, ``OBJECTS``, ``FIXTURES``;
- :mod:`fingers_marl.spec.sensors`: ``SensorSpec``, ``SENSOR_SPECS``, ``get_sensor_spec`` and the
  shipped real recordings they are measured from.
"""
