"""The contract every law family keeps, built-in or from outside the package (docs/WRITING_A_LAW.md).

A family is a module with

- ``OPTIONS``: a :class:`synth.options.Schema`; every option has a unit
  (``"-"`` if dimensionless) and a one-line meaning, and every ``float``
  or ``int`` option a bound (``low`` and/or ``high``): a number a user
  types into a design file is refused outside a range the family states,
  never used as it comes;
- ``design(plant, *, rate_hz, **options)``, returning a design object with
  ``summary()`` and ``report_lines()``;
- ``law(design)``, returning a :class:`synth.law.Law` with its numpy twin
  (``numpy_step``), and the twin of its certificate when it has one.

:func:`check_family` holds a module to the first part when it is loaded
(:func:`synth.family`); :func:`checked_law` calls ``law()`` and holds the
Law it returns to the rest: the step is an SX function of the plant's
signal shapes (robot laws: ``x = [q, v]``, ``r = [q_d, v_d, a_d]``,
``u = tau``), the numpy twin exists and, at a probe point (the plant at
rest at the middle of its joint box on its own reference, z = z0), returns
finite arrays of the step's shapes, as does the step itself; z0 is finite
and inside the stated z range (:class:`synth.law.Law` refuses that
itself). Which operations the float32 printer prints is codegen's
knowledge (:func:`codegen.casadi_c.unprintable_operations`); the pipeline
checks that next, before any code is generated. Every breach raises a
:class:`synth.errors.ContractError` naming the family and what is missing
or wrong. The gates (per-step agreement, PIL, certificate, the
experiment's checks) then judge a family that keeps the contract exactly
as they judge a built-in one.
"""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import numpy as np

from synth.errors import ContractError
from synth.options import Schema

#: option kinds whose values are numbers a family must bound (vectors and matrices are weights,
#: output maps or gains the family checks itself: PSD, length, sign)
BOUNDED_KINDS = ("float", "int")

#: the page that states the contract, and its sections a breach names (held to the page's headings by the tests)
GUIDE = "docs/WRITING_A_LAW.md"
CONTRACT = "The contract"
TWINS = "The two implementations, and why they must be independent"
OPTIONS_SECTION = "The options schema"

#: the fields of synth.law.Law a family's law() must give: what each is, and the section of the guide that says so
LAW_FIELDS = {
    "name": ("the law's short identifier", CONTRACT),
    "step": ("the step, an SX casadi.Function (x, r, z) -> (u, z_next) the C is printed from", CONTRACT),
    "numpy_step": ("the numpy twin, the law's independent numpy implementation (x, r, z) -> (u, z_next) written "
                   "from the paper on Pinocchio's path (plants.reference), never calling the CasADi step", TWINS),
    "z0": ("the initial internal state (an empty array for a law without one)", "The internal state and its range"),
    "u_min": ("the lower input limits (one per entry of u, or a scalar)", CONTRACT),
    "u_max": ("the upper input limits (one per entry of u, or a scalar)", CONTRACT),
    "period": ("the sample period in seconds", CONTRACT),
}


def _breach(name: str, how: str, what: str, section: str | None = None) -> ContractError:
    where = f" ({how})" if how else ""
    return ContractError(f"law family {name!r}{where} breaks the family contract ({GUIDE}, section "
                         f"\"{section or CONTRACT}\"): {what}", name)


def _line_in(module, tb) -> str:
    """ " at line N of <file>": the last line of the family's own file in a traceback ("" if it is not in it)."""
    file = getattr(module, "__file__", None)
    if not file:
        return ""
    line = None
    while tb is not None:
        if Path(tb.tb_frame.f_code.co_filename).resolve() == Path(file).resolve():
            line = tb.tb_lineno
        tb = tb.tb_next
    return f" at line {line} of {Path(file).name}" if line else ""


def _law_arguments(exc: TypeError, module, name: str, how: str) -> ContractError | None:
    """A TypeError of ``synth.law.Law(...)`` inside law() as the breach it is (None: another TypeError).

    ``Law.__init__() missing 1 required positional argument: 'numpy_step'`` names Python's view of the
    call; the family's author needs the item, what it is, and the guide's section on it.
    """
    text = str(exc)
    missing = re.match(r"Law\.__init__\(\) missing \d+ required (?:positional|keyword-only) arguments?: (.*)$", text)
    unknown = re.match(r"Law\.__init__\(\) got an unexpected keyword argument '(\w+)'", text)
    at = _line_in(module, exc.__traceback__)
    if missing:
        names = re.findall(r"'(\w+)'", missing.group(1))
        items = "; ".join(f"{n}: {LAW_FIELDS[n][0]}" if n in LAW_FIELDS else n for n in names)
        section = LAW_FIELDS.get(names[0], ("", CONTRACT))[1] if names else CONTRACT
        what = "no numpy twin: " if "numpy_step" in names else ""
        return _breach(name, how, f"{what}law() builds its synth.law.Law{at} without {', '.join(names)} ({items})",
                       section)
    if unknown:
        return _breach(name, how, f"law() gives synth.law.Law{at} an item it does not have: {unknown.group(1)!r} "
                       f"(its fields: {', '.join(LAW_FIELDS)}, and the optional ones of docs/INTERFACES.md, "
                       "\"synth\")")
    return None


def check_family(module, name: str, how: str = "") -> None:
    """Hold a family module to the contract's module part: OPTIONS, design(), law().

    Parameters
    ----------
    module : module
        The family.
    name : str
        The family as the design file names it (for the message).
    how : str
        Where it came from (built in, a file, an entry point, a module).

    Raises
    ------
    synth.errors.ContractError
        Naming what is missing or wrong.
    """
    schema = getattr(module, "OPTIONS", None)
    if schema is None:
        raise _breach(name, how, "no OPTIONS (a synth.options.Schema of the family's options)", OPTIONS_SECTION)
    if not isinstance(schema, Schema):
        raise _breach(name, how, f"OPTIONS is a {type(schema).__name__}, not a synth.options.Schema", OPTIONS_SECTION)
    for fn in ("design", "law"):
        if not callable(getattr(module, fn, None)):
            raise _breach(name, how, f"no {fn}() function (" + ("design(plant, *, rate_hz, **options)" if fn == "design"
                                                                else "law(design) -> synth.law.Law") + ")")
    params = inspect.signature(module.design).parameters
    takes_kwargs = any(p.kind is p.VAR_KEYWORD for p in params.values())
    if not params or "rate_hz" not in params and not takes_kwargs:
        raise _breach(name, how, "design() must take (plant, *, rate_hz, **options); got design"
                      f"{inspect.signature(module.design)}")
    for opt in schema:
        if not isinstance(opt.unit, str) or not opt.unit.strip():
            raise _breach(name, how, f"option {opt.name!r} has no unit (give its SI unit, '-' if dimensionless)",
                          OPTIONS_SECTION)
        if not isinstance(opt.doc, str) or not opt.doc.strip():
            raise _breach(name, how, f"option {opt.name!r} has no doc (one line: its meaning and source)",
                          OPTIONS_SECTION)
        if opt.kind in BOUNDED_KINDS and opt.low is None and opt.high is None:
            raise _breach(name, how, f"option {opt.name!r} ({opt.kind}, {opt.unit}) has no bounds: give low and/or "
                          "high (the range a design file's value is refused outside)", OPTIONS_SECTION)


def probe_point(plant, law):
    """A point where every law must give finite numbers: ``(x, r, z)`` as numpy arrays.

    A robot at rest at the middle of its joint box (0 for a joint without
    position limits), on a reference at rest there, z = z0; any other plant
    at zero.
    """
    nq = getattr(plant, "nq", None)
    if nq is not None and hasattr(plant, "q_min") and law.nx == 2 * nq and law.nr == 3 * nq:
        from plants.model import configuration_box

        q = 0.5 * np.add(*configuration_box(plant))  # a continuous joint: 0, the middle of one turn
        return (np.concatenate([q, np.zeros(nq)]), np.concatenate([q, np.zeros(2 * nq)]),
                np.array(law.z0, dtype=float))
    return np.zeros(law.nx), np.zeros(law.nr), np.array(law.z0, dtype=float)


def _as_vector(value, n: int, what: str, name: str, how: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise _breach(name, how, f"{what} is not an array of numbers ({type(value).__name__})") from None
    if a.size != n or a.ndim > 2 or (a.ndim == 2 and 1 not in a.shape):
        raise _breach(name, how, f"wrong shapes: {what} has shape {a.shape}, the step's is ({n},)")
    a = a.reshape(-1)
    if not np.all(np.isfinite(a)):
        raise _breach(name, how, f"{what} is not finite at the probe point (the plant at rest on its reference, "
                      f"z = z0): {a}")
    return a


def _u_sizes(sizes: dict, nq: int, plant) -> str:
    """The breach of a Law whose u and limits disagree, judged against the robot: the step's u first."""
    robot = f"a robot law on {getattr(plant, 'name', 'this robot')} ({nq} joints)"
    if sizes["u"] != nq:
        entries = "1 entry" if sizes["u"] == 1 else f"{sizes['u']} entries"
        return (f"wrong shapes: the step returns u of {entries}; {robot} returns u = tau of {nq}, one per "
                f"joint, as u_min and u_max have ({sizes['u_min']} and {sizes['u_max']} entries): the step's u is "
                "what is wrong, not the limits")
    return (f"wrong shapes: u_min and u_max have {sizes['u_min']} and {sizes['u_max']} entries; the step's u and "
            f"{robot} have {nq}: give one limit per joint (or a scalar)")


def checked_law(module, design, name: str, how: str = "", plant=None):
    """``module.law(design)``, held to the contract's law part.

    Raises
    ------
    synth.errors.ContractError
        ``law()`` returned something other than a Law, a Law the Law class
        itself refuses (z0 not finite or outside its range, a certificate
        without its twin, ...), no numpy twin, signals of the wrong shapes
        for the plant, or non-finite outputs at the probe point.
    """
    from synth.law import Law

    nq = getattr(plant, "nq", None) if hasattr(plant, "q_min") else None
    try:
        law = module.law(design)
    except ContractError as exc:  # Law's own refusal: name the family it came from
        if exc.family is not None:
            raise
        at = _line_in(module, exc.__traceback__)
        sizes = getattr(exc, "sizes", None)
        if sizes and nq is not None:  # u against the robot first, then the limits against u (issue 29)
            raise _breach(name, how, _u_sizes(sizes, nq, plant) + (f" (the Law built{at})" if at else "")) from None
        raise _breach(name, how, str(exc) + (f" (the Law built{at})" if at else ""),
                      getattr(exc, "section", None)) from None
    except TypeError as exc:  # a Law called without an item it needs: say which, what it is, where it is documented
        breach = _law_arguments(exc, module, name, how)
        if breach is None:
            raise
        raise breach from None
    if not isinstance(law, Law):
        raise _breach(name, how, f"law() returned a {type(law).__name__}, not a synth.law.Law")
    if not law.step.is_a("SXFunction"):
        raise _breach(name, how, "the step is not an SX casadi.Function (the float32 printer reads an SX algorithm; "
                      "build it from casadi.SX symbols)")
    if not callable(law.numpy_step):
        raise _breach(name, how, "no numpy twin: Law.numpy_step must be the law's independent numpy implementation "
                      "(x, r, z) -> (u, z_next), written on Pinocchio's path (plants.reference)", TWINS)
    if nq is not None:
        want = {"x": 2 * nq, "r": 3 * nq, "u": nq}
        got = {"x": law.nx, "r": law.nr, "u": law.nu}
        if got != want:
            raise _breach(name, how, f"wrong shapes: the step has x, r, u of {got['x']}, {got['r']}, {got['u']} entries; "
                          f"a robot law on {getattr(plant, 'name', 'this robot')} ({nq} joints) has x = [q, v] of "
                          f"{want['x']}, r = [q_d, v_d, a_d] of {want['r']} and u = tau of {want['u']}")
    x, r, z = probe_point(plant, law)
    try:
        out = law.numpy_step(x, r, z)
        u_np, z_np = out
    except ContractError:
        raise
    except (TypeError, ValueError) as exc:
        raise _breach(name, how, f"the numpy twin failed at the probe point: {type(exc).__name__}: {exc} "
                      "(it must return the pair (u, z_next))", TWINS) from None
    _as_vector(u_np, law.nu, "the numpy twin's u", name, how)
    _as_vector(z_np, law.nz, "the numpy twin's z_next", name, how)
    u_ca, z_ca = law.evaluate(x, r, z)
    _as_vector(u_ca, law.nu, "the CasADi step's u", name, how)
    _as_vector(z_ca, law.nz, "the CasADi step's z_next", name, how)
    if law.certificate is not None:
        if not callable(law.numpy_certificate):
            raise _breach(name, how, "the certificate has no numpy twin (Law.numpy_certificate)", "The certificate")
        _as_vector(law.numpy_certificate(x, r, z), 1, "the numpy certificate's margin", name, how)
        _as_vector(law.margin(x, r, z), 1, "the CasADi certificate's margin", name, how)
    return law


__all__ = ["BOUNDED_KINDS", "ContractError", "check_family", "checked_law", "probe_point"]
