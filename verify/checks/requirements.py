"""The requirements the board's gates judge by: the design file's ``[board.requirements]``, with today's defaults.

The margins of the loop that runs (:mod:`verify.checks.loop_margins`) and the
two bounds on the measured loop (:mod:`verify.checks.readiness`) are the
user's requirements: a robot whose actuators are calibrated needs less gain
margin than one driven through a guessed torque constant, and a law whose own
ideal-state loop has ±3.8 dB (seed 000's Block Control at 100 Hz) cannot meet
±6 dB by any estimator. Each has the default the gates had, with its reason
(the constants below); a changed value must come with ``reason``, which the
report quotes beside the values in force. What a lowered requirement risks is
then measured, not assumed: the measured loop, firmware in the loop and the
campaign's drawn plants still gate the image.
"""

from __future__ import annotations

from dataclasses import dataclass

from synth.options import Option, OptionError, Schema

from .loop_margins import DELAY_MARGIN_OVER_LATENCY, GAIN_MARGIN_MIN_DB, PHASE_MARGIN_MIN_DEG
from .readiness import MAX_ERROR_RATIO_TO_IDEAL, MAX_SATURATED_SHARE

__all__ = ["REQUIREMENT_OPTIONS", "Requirements", "requirements", "margin_slack", "DEG_PER_DB"]

#: a margin's phase slack counts as this many degrees per dB of gain slack in :func:`margin_slack` (ours: the
#: default requirements, 30° and 6 dB, in that ratio)
DEG_PER_DB = 5.0

REQUIREMENT_OPTIONS = Schema(
    "[board.requirements]",
    Option("gain_margin_db", GAIN_MARGIN_MIN_DB, "dB", "least disk-based gain margin, per joint and all joints at "
           "once (default ±6 dB: the torque per unit duty is known to a factor of 2; "
           "verify.checks.loop_margins.GAIN_MARGIN_MIN_DB)", low=0.0),
    Option("phase_margin_deg", PHASE_MARGIN_MIN_DEG, "deg", "least disk-based phase margin (default 30°: the "
           "lag nobody models, the H-bridge's current rise and the actuator's friction)", low=0.0, high=90.0),
    Option("delay_over_latency", DELAY_MARGIN_OVER_LATENCY, "-", "the delay margin must exceed this many times the "
           "output latency (default 2: the latency is an estimate, and a latency that varies is a jitter)", low=0.0),
    Option("multiloop", True, "-", "judge the margins for all joints at once too (default true: the factors of "
           "independent actuators move together or apart)", kind="bool"),
    Option("saturated_share", MAX_SATURATED_SHARE, "-", "largest share of the measured loop's samples with a "
           "saturated torque (default 5 %: a loop at its limit has no authority left)", low=0.0, high=1.0),
    Option("error_ratio", MAX_ERROR_RATIO_TO_IDEAL, "-", "largest RMS tracking error of the measured loop over the "
           "ideal-state loop's and one count's noise in quadrature, per output (default 3)", low=1.0),
    Option("reason", None, "-", "why a requirement differs from its default (required when one does): quoted in "
           "the report beside the values in force", kind="any"),
)

#: the requirement keys, in the order the report lists them
KEYS = ("gain_margin_db", "phase_margin_deg", "delay_over_latency", "multiloop", "saturated_share", "error_ratio")


@dataclass(frozen=True)
class Requirements:
    """The values in force, which of them the design file changed, and its reason."""

    gain_margin_db: float
    phase_margin_deg: float
    delay_over_latency: float
    multiloop: bool
    saturated_share: float
    error_ratio: float
    changed: tuple = ()
    reason: str | None = None

    def summary(self) -> dict:
        """JSON-able: every value in force, ``changed`` (the keys off their default) and ``reason``."""
        out = {k: getattr(self, k) for k in KEYS}
        out.update(changed=list(self.changed), reason=self.reason,
                   defaults={k: REQUIREMENT_OPTIONS[k].default for k in KEYS})
        return out

    def lines(self) -> list:
        """One report line: the values in force, the changed ones marked, and the reason."""
        def fmt(k):
            v = getattr(self, k)
            text = {"gain_margin_db": f"gain margin ±{v:g} dB", "phase_margin_deg": f"phase margin {v:g}°",
                    "delay_over_latency": f"delay margin > {v:g} x the latency",
                    "multiloop": "all joints at once" if v else "per joint only",
                    "saturated_share": f"saturated at most {100 * v:g} % of samples",
                    "error_ratio": f"error at most {v:g} x the ideal loop's"}[k]
            return text + (f" (**changed** from {REQUIREMENT_OPTIONS[k].default!r})" if k in self.changed else "")
        line = "- requirements in force (`[board.requirements]`): " + "; ".join(fmt(k) for k in KEYS)
        return [line + (f". Reason: {self.reason}" if self.reason else "; all defaults")]


def requirements(table: dict | None) -> Requirements:
    """Validate ``[board.requirements]`` (None or {} for the defaults).

    Raises
    ------
    synth.options.OptionError
        An unknown key, a value out of range, or a changed requirement without ``reason``.
    """
    opt = REQUIREMENT_OPTIONS.validate(dict(table or {}))
    changed = tuple(k for k in KEYS if opt[k] != REQUIREMENT_OPTIONS[k].default)
    reason = opt["reason"]
    if reason is not None and not isinstance(reason, str):
        raise OptionError(f"[board.requirements] reason must be a sentence (a string), got {reason!r}", "reason")
    if changed and not (reason and reason.strip()):
        raise OptionError(f"[board.requirements]: {', '.join(changed)} differ from the default; say why with "
                          f"reason = \"...\" (the report quotes it beside the values in force)", "reason")
    return Requirements(**{k: opt[k] for k in KEYS}, changed=changed, reason=reason)


def margin_slack(margins: dict, req: Requirements) -> float:
    """The least slack of a loop's margins (:func:`verify.checks.loop_margins.loop_margins`) over ``req``.

    dB of disk gain margin, degrees of disk phase margin / :data:`DEG_PER_DB`, per joint and (with
    ``multiloop``) all joints at once; -inf for an unstable loop. > 0: every margin meets its requirement.
    """
    import math

    if not margins["stable"]:
        return -math.inf
    items = list(margins["per_joint"].values()) + ([margins["multiloop"]] if req.multiloop else [])
    return min(min(float(r["disk_gain_margin_upper_db"]) - req.gain_margin_db,
                   (float(r["disk_phase_margin_deg"]) - req.phase_margin_deg) / DEG_PER_DB) for r in items)
