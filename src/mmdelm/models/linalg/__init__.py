"""Dense linear algebra of the ELM, one module per job:

* :mod:`.ridge` - Gram matrices and regularised least squares (eqs. 5-8): :func:`~.ridge.gram`,
  :func:`~.ridge.ridge_system`, :func:`~.ridge.solve_ridge`;
* :mod:`.polar` - the polar factor and orthogonal Procrustes (eq. 13):
  :func:`~.polar.polar_factor`, :func:`~.polar.procrustes`;
* :mod:`.orthonormal` - random weights: :func:`~.orthonormal.random_orthonormal`,
  :func:`~.orthonormal.standard_normal`;
* :mod:`.activation` - the sigmoid in place: :func:`~.activation.bias_sigmoid_`;
* :mod:`.reflectors` - blocks of Householder reflectors (used by ``polar`` and ``orthonormal``);
* :mod:`.threads` - the thread pool of the elementwise passes;
* :mod:`.common` - :class:`~.common.SolveInfo`, :class:`~.common.NumericalWarning`,
  :func:`~.common.float_dtype`.

The flop profile the kernels report into is :mod:`mmdelm.profiling`. Callers import from the
module that defines a name (nothing is re-exported here; the public kernels are re-exported by
:mod:`mmdelm.models`), so a stage's import closure holds only the modules it runs.

Everything works in the dtype of its inputs (float32 or float64), calls BLAS/LAPACK through
:mod:`scipy.linalg` directly (``syrk``, ``potrf``/``potrs``, ``getrf``/``trtri``, ``symm``,
``trsm``, ``gemm``, ``geqrf``), keeps Fortran/C orders such that no hidden transposed copy is
made, and never forms an explicit inverse of a Gram matrix. Memory-bound elementwise passes
(activation, Newton updates, Gaussian draws) run in cache-sized blocks on a small thread pool
(:func:`.threads.n_threads`: the usable CPUs, capped by ``MMDELM_NUM_THREADS`` /
``OPENBLAS_NUM_THREADS`` / ``OMP_NUM_THREADS``); their results never depend on the number of
threads. Failures are never silent: a factorisation that fails or is too ill-conditioned falls
back to a robust float64 solver with a :class:`~.common.NumericalWarning`, and a non-finite
result raises :class:`numpy.linalg.LinAlgError`.

Conventions (paper, eqs. 2-8, 13): ``H`` is the ``N x L`` hidden-layer output, ``T`` the
``N x q`` target, the output weights ``beta`` are ``L x q`` with ``H @ beta ~ T``.
"""
