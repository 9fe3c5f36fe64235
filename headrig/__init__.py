"""headrig: the daemon, fusion and modelers of a head-mounted stereo + laser + IMU rig."""

import os as _os

# BLAS thread pools hurt far more than they help here: the arrays are small (N×3 points, 3×3 rotations) and the
# cores are shared with the driver, writer and consumer threads. With OpenBLAS's default pool an N×3 @ 3×3
# product of 300k points took 148 ms on the 2-core machine under load, single-threaded 3.9 ms. Set before
# numpy loads; a user's own setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

__version__ = "0.1.0"
