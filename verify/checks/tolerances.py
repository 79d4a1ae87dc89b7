"""Every numeric tolerance of the test suite and the reports, in one place.

Set per precision (OSQP style). Each value says why it is what it is.
"""

import numpy as np

#: float32 unit roundoff (2^-24 ~ 6e-8); machine epsilon 2^-23 ~ 1.2e-7
EPS_F32 = float(np.finfo(np.float32).eps)

#: CasADi model functions vs Pinocchio, double precision. Both evaluate the
#: same recursions in a different order; observed max ~1e-14 relative.
MODEL_REL_F64 = 1e-9

#: The per-step check of the generated float32 C step against the double
#: numpy step has no fixed tolerance: verify.checks.step_bound derives a bound for
#: every sample and output from the step's own expression graph (a running
#: error analysis, Higham 2002, section 3.3). Its constants:
#:
#: unit roundoff of IEEE-754 binary32, round to nearest: |fl(t) - t| <= u |t|
#: for t in the normal range (Higham, Thm 2.2); the host build (x86-64 SSE,
#: FLT_EVAL_METHOD 0) and the M4F's FPU round every add, sub, mul, div and
#: sqrt so, without contraction (-ffp-contract=off, no -ffast-math)
UNIT_ROUNDOFF_F32 = 2.0 ** -24
#: unit roundoff of binary64 (the double stand-in for the numpy step's error)
UNIT_ROUNDOFF_F64 = 2.0 ** -53
#: absolute error allowed per float32 rounding on top of u |t|, for results
#: below the normal range: gradual underflow errs by at most half the
#: subnormal spacing (2^-150), flush-to-zero (FPSCR.FZ, if a runtime sets it)
#: by less than FLT_MIN = 2^-126; the larger covers both
UNDERFLOW_ABS_F32 = 2.0 ** -126
#: the same for double (flush-to-zero bound DBL_MIN = 2^-1022)
UNDERFLOW_ABS_F64 = 2.0 ** -1022
#: 1 ulp of a normal float32 y is at most 2^-23 |y|: converts the fixed-cost
#: helpers' ulp bounds (codegen.fastmath, ulp of the exact value) to relative
ULP_REL_F32 = 2.0 ** -23
#: largest |sincos(x) - sin x| and |... - cos x| of codegen.fastmath's sincos,
#: absolute, over every float32 x in [0, SINCOS_DOMAIN] = [0, 512] (stride 1,
#: 1.14e9 floats; sin is odd and cos even bit for bit, tests/test_fastmath.py,
#: so this covers [-512, 512]) against glibc's double sin/cos of the same
#: float32 (their error, < 1e-16, is far below): sin 7.736003e-08 at
#: x = 113.904144, cos 7.773136e-08 at x = 2.38759589, i.e. 1.304 x 2^-24
#: (measured here once, 43 s in C; tests/test_step_bound.py re-checks a
#: stride-7 sweep and the floats next to every k pi/2)
SINCOS_ABS_MEASURED_F32 = 7.773136e-08
#: the bound used: the measured maximum times 1.25 (ours: room for a libm
#: reference off by an ulp and a compiler's different scheduling of the same
#: IEEE operations, which cannot change the result; it stays below the
#: 1.7 ulp x 2^-24 = 1.01e-7 that fastmath.SINCOS_MAX_ULP implies)
SINCOS_ABS_F32 = 1.25 * SINCOS_ABS_MEASURED_F32
#: double libm sin, cos, cbrt, pow (glibc, through numpy) within this many
#: ulp of the exact value (ours: glibc's table of known maximum errors lists
#: at most 1-2 ulp for these on x86-64; 4 is above it), for the double stand-in
LIBM_ULP_F64 = 4.0
#: a constant of the printed graph is the law's double constants folded in
#: double by codegen.casadi_c (1/c of a division, c1 c2 of a product of
#: constants, c1 + c2): ours, at most this many double roundings from the
#: exact constant expression (chains of folds are short: a product of two
#: constants folded again is a third rounding); the double stand-in's share
CONST_FOLD_ROUNDINGS_F64 = 4.0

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

#: double precision unit roundoff (2^-53)
EPS_F64_UNIT = float(np.finfo(np.float64).eps) / 2.0

#: Golden figures (verify/checks/golden.py): each figure's class says how its tolerance is derived. A
#: figure may move by max(floor_rel * |value| + GOLDEN_ABS, SPREAD_FACTOR * spread), where spread is
#: its largest deviation measured under the perturbations that stand for another machine
#: (verify.campaigns.perturb: Clarabel's tolerances x100 and /100, every input moved by up to
#: PERTURB_INPUT_ULPS ulps, the rounding along every run and of the Riccati solves moved by up to
#: PERTURB_ROUNDING_ULPS, BLAS on 1 and on several threads). The floors:
GOLDEN_CLASSES = {
    # bools, strings (a paper's claim answered, a reading chosen): equal or it drifted
    "exact": {"floor_rel": 0.0, "why": "a claim or a choice: equal, or it changed"},
    # integers (samples, runs, failures): only as far as the perturbations moved them
    "count": {"floor_rel": 0.0, "why": "an integer: moves only as far as the perturbations moved it"},
    # a double computation of the design: 1e4 unit roundoffs (2e-12) covers the ~1e3-1e4 roundings of a
    # Riccati or pencil solve with a condition ~1, which the spread then extends where a solver amplifies
    # the last bits
    "double": {"floor_rel": 1e4 * EPS_F64_UNIT,
               "why": "double computation of the design: 1e4 unit roundoffs, or the measured spread where a "
                      "solver amplifies the last bits (Clarabel x100 / 100 measures the solver's accuracy "
                      "times the problem's conditioning)"},
    # a figure measured along a double-precision simulation (a numpy or CasADi closed loop, a compared
    # design's or a variant's run): not one double evaluation but 1e3-1e5 steps, each rounded, and fed by
    # a reference and gains that solves computed; another machine rounds every one of them differently
    # (issue 29: biped6_blf's worst excursion moved 6.7x past a "double" floor on another CPU). The floor
    # is the double one; the tolerance is set by the spread, which the rounding member measures (every
    # step's state and the Riccati solves moved by PERTURB_ROUNDING_ULPS)
    "simulated": {"floor_rel": 1e4 * EPS_F64_UNIT,
                  "why": "double simulation: the measured spread under the perturbations, the rounding member's "
                         "(each simulated step's state and each Riccati solve moved by a few ulps) first, "
                         "or 1e4 unit roundoffs"},
    # the end of a bisection (gamma*, gamma_max): decided by solver or pencil answers within its bracket;
    # the relative bracket width is GAMMA_RTOL = 1e-6 (game Riccati) or 1e-3 (BLF), but a decision flips
    # only where a test point lies within the solver's accuracy of the edge, so the floor is 1e4 ulps
    # and the spread shows any flip the perturbations provoke
    "bisection": {"floor_rel": 1e4 * EPS_F64_UNIT,
                  "why": "end of a bisection bracket: moves only if a decision near the edge flips, which "
                         "the perturbations provoke when it can happen"},
    # the generated float32 C in a closed loop (tracking of the C run, campaigns, measured loop): 1e3
    # float32 unit roundoffs (6e-5) is the per-step bound's scale (~1e2 roundings) carried through a
    # stable loop; the spread covers a loop that amplifies it
    "float32_loop": {"floor_rel": 1e3 * EPS_F32 / 2.0,
                     "why": "float32 closed loop: 1e3 float32 unit roundoffs, or the measured spread"},
    # a certified margin: one feasible point among many, pinned from below at AT_LEAST_FRACTION of the
    # smallest value measured under the perturbations
    "at_least": {"floor_rel": 0.0, "why": "a certified margin: at least a stated fraction of its measured value"},
}

#: the tolerance is this many times the measured spread: the ensemble has 6 members (verify.campaigns.perturb)
#: and a machine outside it may land beyond the largest; the solver perturbation is 100x its stated
#: accuracy, so for a solver output that responds linearly this already over-covers by 100, and 4
#: covers a response that is up to 4x larger than the ensemble showed for the ulp and BLAS members
SPREAD_FACTOR = 4.0

#: a figure that the perturbations move by more than this fraction of its value is not determined by
#: the mathematics (one feasible point among many, a run at the edge of a limit): it is not pinned
UNDETERMINED_REL = 1e-2

#: a certified margin is pinned at this fraction of the smallest value measured under the perturbations
AT_LEAST_FRACTION = 0.5

#: absolute floor of every golden tolerance, for figures that are (near) zero (a 0 % overshoot)
GOLDEN_ABS = 1e-12

#: the perturbation test moves every floating-point input by up to this many ulps (verify.campaigns.perturb):
#: another machine's BLAS kernels differ from ours in the last one or two bits of each reduction
PERTURB_INPUT_ULPS = 4

#: the rounding member of the perturbation test (verify.campaigns.perturb, plants.perturbation
#: rounding_ulps) moves every entry of the plant state after each simulated period by a seeded count
#: of ulps in [-PERTURB_ROUNDING_ULPS, PERTURB_ROUNDING_ULPS] (uniform: 2.6 ulps RMS). What it stands for:
#: another CPU rounds a period's arithmetic differently (libm's sin/cos picked by CPU, BLAS kernels,
#: the order of a sum), by about half an ulp per rounding of the state's update x + h (...) at each RK4
#: substep; over the 10-100 substeps of a period those add up as a random walk to 0.3 sqrt(10..100)
#: = 0.9-2.9 ulps RMS. Ours: 4, so that the member's RMS covers the 100-substep periods of seed 003
PERTURB_ROUNDING_ULPS = 4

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

#: the compiled closed loop (verify.loops.compiled_loop) vs the Python loop, same
#: controller and plant: the same operations in the same order (the CasADi
#: virtual machine and the gcc -O2 build of its generated C, both IEEE
#: double without contraction on x86-64), so the runs are bit-identical
#: here; this bound only allows a libm that rounds sin/cos differently.
COMPILED_LOOP_REL = 1e-12
