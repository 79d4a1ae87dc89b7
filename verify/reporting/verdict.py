"""The verdict of a build, first on its console line: ready to flash, not ready, no board, or refused (issue 29).

A build's one line on the console begins with what it decided, in the words a
user acts on:

- ``ready to flash``: every gate of board readiness passed and the image was installed;
- ``not ready (failing gates: ...)``: the build installed its host C and report but no image (a design file
  that says ``[board] measured_loop = "report"``, or a build without a target image); the gates that failed;
- ``no board``: a design without a board layer (the cart-table laws): every check passed, there is no image;
- ``refused``: a check, a gate or the design itself refused it, nothing was installed
  (``<out>/<design>/refused.md`` has its figures);
- ``failed (an internal error ...)``: an exception that is none of the toolchain's refusals, a defect of the
  toolchain rather than a verdict on the design.

After the verdict the line lists only the checks that applied and passed; a check that did not apply (no
golden figures for this length, no certificate, no campaign) is no pass and is not named.
"""

from __future__ import annotations

from ..scenarios.base import check_status

READY = "ready to flash"
NOT_READY = "not ready"
NO_BOARD = "no board"
REFUSED = "refused"
INTERNAL = "failed (an internal error of the toolchain, not a verdict on the design)"


def failing_gates(readiness: dict) -> list[str]:
    """The names of the board-readiness gates that applied and failed."""
    return [g["name"] for g in readiness.get("gates", []) if g.get("applies") and not g.get("pass")]


def build_verdict(metrics: dict) -> str:
    """The verdict of an installed build, from its metrics.json: ready to flash, not ready (...), or no board."""
    ready = metrics.get("board_readiness") or {}
    measured = metrics.get("measured_loop")
    if ready.get("applies"):
        if ready.get("ready"):
            return READY
        return f"{NOT_READY} (failing gates: {', '.join(failing_gates(ready))})"
    if isinstance(measured, dict) and measured.get("applies") is False:
        return NO_BOARD
    # a board layer, but nothing to decide on: no image was built (no cross compiler or C library)
    return f"{NOT_READY} ({ready.get('reason') or 'no firmware image'})"


def passed_checks(metrics: dict) -> list[str]:
    """The checks of a build that applied and passed, in the order they ran."""
    return [c["name"] for c in metrics.get("checks", []) if check_status(c) == "pass"]


def console_line(metrics: dict, *, report, seconds: float) -> str:
    """The console line of an installed build: its verdict first, then where its report is and what passed."""
    ps = metrics["per_step"]
    return (f"{build_verdict(metrics)}: {report} in {seconds:.1f} s; checks passed: {', '.join(passed_checks(metrics))}"
            f"; per-step max rel |u_C - u_numpy| = {ps['max_rel_u']:.2e} ({ps['bound']['max_ratio']:.2f} of its "
            "float32 bound)")


def refused_line(design, exc: BaseException, *, refusal: bool, record=None) -> str:
    """The console line of a build that installed nothing: ``refused: <design>: <error>: <message>``.

    Parameters
    ----------
    design : path
        The design file.
    exc : BaseException
        What stopped it.
    refusal : bool
        Whether ``exc`` is one of the toolchain's refusals (False: an internal error).
    record : path, optional
        The ``refused.md`` the refusal wrote, named on a line of its own.
    """
    head = REFUSED if refusal else INTERNAL
    line = f"{head}: {design}: {type(exc).__name__}: {exc}"
    if record is not None:
        line += f"\n   its options, figures and the binding figure: {record}"
    return line


def _value_text(v) -> str:
    if isinstance(v, (list, tuple)):
        return ", ".join(f"{x:.4g}" if isinstance(x, float) else str(x) for x in v)
    return f"{v:g}" if isinstance(v, float) else str(v)


def assumption_lines(assumptions: dict | None) -> list[str]:
    """The verdict's list of the board values taken by default, each "assumed", and the likely placeholder efforts.

    ``assumptions`` is :func:`verify.board.assumptions.assess` (metrics ``board_assumptions``); None or empty
    for a design without a board.
    """
    if not assumptions:
        return []
    rows = assumptions.get("assumed", [])
    if not rows:
        return ["Board values: every one stated by the design file's `[board]` table; none assumed.", ""]
    lines = ["Board values the design file's `[board]` table leaves to their defaults: **assumed**, not measured on "
             "this robot (state them in `[board]`):", ""]
    flagged = {p["joint"]: p for p in assumptions.get("placeholder", [])}
    for a in rows:
        unit = f" {a['unit']}" if a["unit"] not in ("-", "") else ""
        rule = f" ({a['rule']})" if a.get("rule") else ""
        lines.append(f"- `{a['option']}` = {_value_text(a['value'])}{unit}: **assumed**{rule}")
    for joint, p in flagged.items():
        lines.append(f"- **likely a placeholder**: the URDF effort limit of joint '{joint}', {p['effort_limit']:.4g} "
                     f"N m, taken as its actuator constant: " + "; and ".join(p["reasons"])
                     + ": give the actuator's real torque at full duty (`[board] actuator_constant`)")
    return lines + [""]
