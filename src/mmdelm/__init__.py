"""mmdelm: robotic grasp recognition with a multi-modal deep extreme learning machine."""

import os

# numpy's and scipy's wheels each bundle an OpenBLAS with its own thread pool, and after a call a
# pool's idle threads spin for 2**OPENBLAS_THREAD_TIMEOUT CPU cycles before they sleep (default
# 2**28, about 0.1 s). The models alternate numpy products with scipy LAPACK calls, so the next
# call of one library shared the cores with the other's spinning threads: on 2 cores the first
# sgemm after a scipy getrf took 25-65 ms longer, and a sweep job took 18-23 % longer
# (scipy/scipy#15050, OpenMathLib/OpenBLAS#5171). 2**20 cycles (well under a millisecond) keeps a
# pool awake between back-to-back calls. OpenBLAS reads the variable when it loads, so this only
# acts if mmdelm is imported before numpy (the stages, the CLI, the benchmarks and the tests do);
# a value already in the environment is kept.
OPENBLAS_THREAD_TIMEOUT = "20"
os.environ.setdefault("OPENBLAS_THREAD_TIMEOUT", OPENBLAS_THREAD_TIMEOUT)

__version__ = "0.1.0"
