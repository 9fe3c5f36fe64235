"""Hokuyo URG laser range finders (URG-04LX) over SCIP 2.0.

* :mod:`.protocol` — pure SCIP 2.0: command encoders, reply decoders, the incremental framer;
* :mod:`.timing` — the sensor's 24-bit millisecond clock mapped onto the host clock;
* :mod:`.driver` — the :class:`~headrig.device.Device` (kind ``urg``);
* :mod:`.twin` — a simulated URG-04LX behind a pyserial URL (``urgtwin://``);
* :mod:`.decode` — ``headrig decode urg``; :mod:`.bench` — ``headrig bench urg``.
"""
