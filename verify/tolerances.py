"""Every numeric tolerance of the test suite and the reports, in one place.

Set per precision (OSQP style). Each value says why it is what it is.
"""

import numpy as np

#: float32 unit roundoff (2^-24 ~ 6e-8); machine epsilon 2^-23 ~ 1.2e-7
EPS_F32 = float(np.finfo(np.float32).eps)

#: CasADi model functions vs Pinocchio, double precision. Both evaluate the
#: same recursions in a different order; observed max ~1e-14 relative.
MODEL_REL_F64 = 1e-9

#: generated float32 C step vs the double numpy step, per step, as a
#: fraction of the law's output scale (max |u| limit). A model-based step
#: runs O(100-1000) float32 operations (trig, M, C, g); with error growing
#: like sqrt(ops) * eps and the condition of M up to ~1e2, the measured
#: error is ~1e-6 of the torque scale; 1e-4 leaves a factor ~100 margin
#: and still flags any real disagreement (a wrong sign, a missing term,
#: a double/float mix-up are all > 1e-3).
STEP_REL_F32 = 1e-4

#: closed-loop trajectories of the C controller vs the numpy step:
#: float32 differences are amplified by the loop; a stable loop keeps the
#: joint-position difference within this fraction of the joint range.
TRAJ_REL_F32 = 1e-3

#: energy drift of an unforced, undamped RK4 simulation over 1 s, relative
#: to the energy scale, at the substep used (RK4 error ~ h^4).
ENERGY_REL_RK4 = 1e-6

#: target (ARM, newlib) vs host (x86, glibc) float32 builds of the same C,
#: in float32 eps of the output scale (largest input limit): the arithmetic
#: is IEEE binary32 with the same contraction setting (-ffp-contract=off)
#: on both, so it is bit-identical; newlib's sinf/cosf differ from glibc's
#: by ~1 ulp (TOOLCHAIN-FACTS.md), which reaches u scaled by the terms it
#: multiplies (at most the output scale) and a few additions: a few eps.
PIL_MAX_EPS_OF_SCALE = 8.0

#: golden figures (verify/golden.py) of double-precision computations (designs,
#: numpy closed loops): deterministic on one machine; across machines BLAS and
#: libm may differ in the last bits, which a stable closed loop does not
#: amplify past ~1e-10 relative over these runs; 1e-6 flags any real change
#: (a changed gain or reading moves figures by > 1e-3) with room for that.
GOLDEN_REL_F64 = 1e-6

#: golden figures of the generated float32 C run: float32 rounding (eps
#: 1.2e-7) and a 1-ulp libm difference between C libraries are amplified by
#: the closed loop to ~1e-5 of an RMS figure; 1e-3 still flags a real change.
GOLDEN_REL_F32 = 1e-3

#: absolute floor for golden figures that are (near) zero, e.g. a 0 %
#: overshoot: below this a difference is rounding, not a change.
GOLDEN_ABS = 1e-9

#: double-precision computations against a closed form of the same quantity
#: (a handful of roundings of O(1) numbers): 1e-12 absolute or relative to
#: the scale, far above eps 2.2e-16 x the operation count, far below any
#: modelling error.
CLOSED_FORM_F64 = 1e-12

#: structural identities of a model in double (skew symmetry of dM/dt - 2C,
#: energy = kinetic + potential), relative to the largest entry: they hold
#: exactly in exact arithmetic; the AD/recursion paths round differently.
IDENTITY_REL_F64 = 1e-9

#: below this an RK4 energy drift is round-off, not truncation (the
#: fourth-order halving test cannot see a ratio there).
RK4_DRIFT_FLOOR = 1e-12

#: float32 host build vs the double law on a hand-made test law (codegen
#: tests): a few tens of float32 operations on O(1-100) numbers.
HOST_STEP_REL_F32 = 1e-5

#: float32 internal state z of the C wrapper vs the double law after one
#: step, absolute, for |z| = O(1): a few float32 roundings.
STATE_ABS_F32 = 1e-6

#: ARM vs host internal state after a step, relative: same IEEE binary32
#: arithmetic; 4 eps covers a 1-ulp libm difference feeding one update.
PIL_STATE_REL_F32 = 4 * EPS_F32

#: the compiled closed loop (verify.compiled_loop) vs the Python loop, same
#: controller and plant: the same operations in the same order (the CasADi
#: virtual machine and the gcc -O2 build of its generated C, both IEEE
#: double without contraction on x86-64), so the runs are bit-identical
#: here; this bound only allows a libm that rounds sin/cos differently.
COMPILED_LOOP_REL = 1e-12
