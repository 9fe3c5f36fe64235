"""pyserial URL handlers of the IMU twins (registered by :mod:`headrig.drivers.imu.transport`)."""
