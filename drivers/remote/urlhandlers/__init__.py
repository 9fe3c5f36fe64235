"""pyserial URL handler of the simulated remote (registered by :mod:`headrig.drivers.imu.transport`)."""
