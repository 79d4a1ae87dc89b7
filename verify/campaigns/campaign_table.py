"""The ``[campaign]`` table of a design file: its schema, its validation, the sample size of its statement and why a run fails it.

Apart from :mod:`verify.campaigns.campaign` (which runs campaigns) so that preparing a
design (:mod:`verify.driver.stages`) can refuse a bad table before any code is
generated without importing the campaign machinery, which imports the stages.
"""

from __future__ import annotations

import math

from synth.options import REQUIRED, Option, OptionError, Schema

OPTIONS = Schema(
    "[campaign]",
    Option("epsilon", 0.01, "-", "epsilon: the failure probability the statement bounds (issue 13: 1 %)",
           low=0.0, low_open=True, high=0.5),
    Option("delta", 1e-6, "-", "delta: one minus the statement's confidence (issue 13: 1e-6)",
           low=0.0, low_open=True, high=0.5),
    Option("runs", None, "-", "runs of the full campaign (default: the sample-size bound "
           "ceil(ln(1/delta) / ln(1/(1 - epsilon))), 1375 for the defaults)", kind="int", low=1, high=1_000_000),
    Option("short_runs", 32, "-", "runs of the short campaign of make synth (ours)", kind="int", low=1,
           high=100_000),
    Option("duration", None, "s", "length of each run of the full campaign (default: the scenario's)",
           low=0.0, low_open=True),
    Option("short_duration", 1.0, "s", "length of each run of the short campaign (shorter when the scenario is; "
           "ours)", low=0.0, low_open=True),
    Option("mass", 0.2, "-", "each link's mass off the model by up to +- this fraction (uniform, independent; "
           "issue 13: 20 %)", low=0.0, high=0.9),
    Option("com", 0.2, "-", "each link's centre-of-mass offset off by up to +- this fraction (the cart-table: its "
           "CoM height) (issue 13: 20 %)", low=0.0, high=0.9),
    Option("inertia", 0.2, "-", "each link's rotational inertia about its COM off by up to +- this fraction "
           "(issue 13: 20 %)", low=0.0, high=0.9),
    Option("adc_noise", 0.0, "counts", "RMS of the Gaussian noise on each ADC reading before it is rounded "
           "(designs with a board)", low=0.0, high=1000.0),
    Option("output_noise", 0.0, "output unit", "RMS of the Gaussian noise on each measured value (designs "
           "without a board)", low=0.0),
    Option("loop", "measured", "-", "a robot design's runs: the measured loop of its board (ADC, velocity estimate, "
           "delay) or the generated step on the plant state with one sample of delay (needs loop_reason)",
           kind="str", choices=("measured", "state")),
    Option("loop_reason", None, "-", "why a board design's campaign runs on the plant state (loop = \"state\"): "
           "stated in the report", kind="any"),
    Option("state_noise", 0.0, "rad, rad/s", "loop = \"state\": RMS of the Gaussian noise on each state the step "
           "reads", low=0.0),
    Option("disturbance", True, "-", "apply the experiment's disturbance torque (the seed's) in every run",
           kind="bool"),
    Option("stable_error", REQUIRED, "output unit", "a run is stable when its state stays finite and its "
           "tracking error stays below this over the last tenth of the run", low=0.0, low_open=True),
    Option("seed", 0, "-", "run i draws its plant and noise from numpy's default_rng([seed, i])", kind="int",
           low=0, high=2 ** 63 - 1),
    Option("scheduler", None, "-", "address of a Dask scheduler (\"tcp://host:8786\") for the full campaign "
           "(default: a local cluster on this machine's cores)", kind="any"),
)


def sample_size(epsilon: float, delta: float) -> int:
    """Runs that, all passing, bound the failure probability by epsilon with confidence 1 - delta.

    ``N = ceil(ln(1/delta) / ln(1/(1 - epsilon)))``: if the failure probability
    were epsilon or more, N passing runs would happen with probability
    ``(1 - epsilon)^N <= delta``.
    """
    if not (0.0 < epsilon < 1.0 and 0.0 < delta < 1.0):
        raise ValueError(f"epsilon and delta must be in (0, 1), got {epsilon}, {delta}")
    # a hair below the quotient: an exact integer quotient is not rounded up by its last bit
    return int(math.ceil(math.log(1.0 / delta) / math.log(1.0 / (1.0 - epsilon)) - 1e-12))


def failure_bound(failures: int, runs: int, delta: float) -> float:
    """One-sided Clopper-Pearson upper bound on the failure probability at confidence 1 - delta.

    For no failure it is ``1 - delta^(1/N)``: below epsilon exactly when N meets
    :func:`sample_size`.
    """
    from scipy.stats import beta

    if failures >= runs:
        return 1.0
    return float(beta.ppf(1.0 - delta, failures + 1, runs - failures))


def validate(table: dict, *, has_board: bool, where: str) -> dict:
    """The ``[campaign]`` options, validated (an :class:`OptionError` names the key and the fix)."""
    try:
        opt = OPTIONS.validate(dict(table))
    except OptionError as exc:  # named with the design file and the table
        msg = str(exc).removeprefix(f"{OPTIONS.owner}: ")
        raise OptionError(f"{where}: {msg}", exc.key) from None
    if has_board and opt["output_noise"]:
        raise OptionError(f"{where}: output_noise applies to designs without a board; this design reads ADC counts: "
                          "give adc_noise (counts) instead", "output_noise")
    if not has_board and opt["adc_noise"]:
        raise OptionError(f"{where}: adc_noise applies to designs with a board (ADC counts); this design has none: "
                          "give output_noise instead", "adc_noise")
    if not has_board and "loop" in table:
        raise OptionError(f"{where}: loop chooses between a board's measured loop and the state loop of a robot "
                          "design; this design has no board: remove it", "loop")
    if opt["loop"] == "state":
        why = opt["loop_reason"]
        if not (isinstance(why, str) and why.strip()):
            raise OptionError(f"{where}: loop = \"state\" leaves the board's ADC, estimator and pins out of the "
                              "campaign: say why in loop_reason (a sentence for the report)", "loop_reason")
        if opt["adc_noise"]:
            raise OptionError(f"{where}: adc_noise applies to the measured loop; loop = \"state\" reads the state: "
                              "give state_noise instead", "adc_noise")
    elif opt["state_noise"]:
        raise OptionError(f"{where}: state_noise applies to loop = \"state\"; the measured loop reads ADC counts: "
                          "give adc_noise instead", "state_noise")
    if not has_board:
        given = sorted({"mass", "inertia"} & set(table))
        if given:
            raise OptionError(f"{where}: {', '.join(given)} apply to a robot's links; this design's plant (the "
                              "cart-table) has one inertial parameter, its CoM height: give com only", given[0])
    sched = opt["scheduler"]
    if sched is not None and not (isinstance(sched, str) and "://" in sched):
        raise OptionError(f"{where}: scheduler must be a Dask scheduler address such as \"tcp://host:8786\", "
                          f"got {sched!r}", "scheduler")
    return opt


# --------------------------------------------------------------------------------------------------------
# what a worker gets: bytes and arrays only


#: why a run failed, in the order the reasons are looked for (a run is counted once, by its first reason)
FAILURE_REASONS = (
    ("diverged (state not finite)", lambda r: not r["finite"]),
    ("drivers off (safe state)", lambda r: r["drivers_off_samples"] > 0),
    ("position limit", lambda r: r.get("position_inside") is False),
    ("velocity limit", lambda r: r.get("velocity_inside") is False),
    ("torque limit", lambda r: r.get("torque_inside") is False),
    ("saturated input", lambda r: "position_inside" not in r and r["saturated_samples"] > 0),
    ("not settled (final error >= stable_error)", lambda r: not r["stable"]),
)


def failure_reasons(results: list) -> dict:
    """Failed runs counted by their first reason (:data:`FAILURE_REASONS`); only reasons that occur."""
    out = {}
    for r in results:
        if r["passed"]:
            continue
        why = next((name for name, test in FAILURE_REASONS if test(r)), "other")
        out[why] = out.get(why, 0) + 1
    return out
