"""IMU drivers: pure Xsens MT and Witmotion codecs, an incremental framer, a serial transport, the
``imu`` device kind and simulated twins (``imutwin://``)."""
