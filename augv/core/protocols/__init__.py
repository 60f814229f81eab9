"""Device protocols as pure code: framers, decoders and encoders side by side (NMEA 0183, SICK
LMS2xx binary, SICK CoLa A/B, the CAN messages of the DBC with their end-to-end protection), the
messages they produce (:class:`~augv.core.protocols.scan.Scan`, ``GpsFix``, ``VcuState``), and the
JSON-ready records of ``augv decode`` (:mod:`augv.core.protocols.records`). A decoder never raises
on device bytes: it counts rejects by reason and resynchronises."""
