"""pyserial URL handlers of the URG driver (``urgtwin://``, see :mod:`headrig.drivers.urg.twin`)."""
