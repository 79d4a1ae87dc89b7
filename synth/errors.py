"""Errors raised by design problems."""


class DesignError(ValueError):
    """A design problem has no acceptable solution.

    The message names the problem (infeasible LMI, unstabilizable pair,
    gamma below the achievable level, gains below a stability bound, ...)
    and what to change to fix it.

    Parameters
    ----------
    message : str
    figures : dict, optional
        What the design had computed when it refused (its bounds, the gains it would have chosen), JSON-able;
        a refused build shows them (``refused.md``).
    binding : dict, optional
        The figure that refused it against its bound: ``figure`` (its name), ``value``, ``bound`` (a number),
        ``bound_name`` and ``must`` (``"above"`` or ``"below"``: where the value had to be).
    """

    def __init__(self, message: str, *, figures: dict | None = None, binding: dict | None = None):
        super().__init__(message)
        self.figures = dict(figures or {})
        self.binding = dict(binding) if binding else None


class ContractError(ValueError):
    """A law family, or the :class:`synth.law.Law` it built, breaks the family contract.

    The contract is the one of ``docs/WRITING_A_LAW.md`` (and
    ``docs/INTERFACES.md``, "synth"): ``OPTIONS`` (a
    :class:`synth.options.Schema` whose options have units and bounds),
    ``design()``, ``law()`` returning a Law with its numpy twin, signals of
    the plant's shapes, a finite z0 inside the stated z range, a
    certificate with its twin, operations the float32 printer prints. The
    message names the family and what is missing or wrong.

    Attributes
    ----------
    family : str or None
        The family as the design file names it (None: raised by Law itself).
    section : str or None
        The section of ``docs/WRITING_A_LAW.md`` that states the broken part (None: "The contract").
    sizes : dict or None
        Raised by Law for limits that do not fit the step's u: the entries of ``u``, ``u_min`` and ``u_max``
        (the family check judges them against the robot's joints).
    """

    def __init__(self, message: str, family: str | None = None, *, section: str | None = None,
                 sizes: dict | None = None):
        super().__init__(message)
        self.family = family
        self.section = section
        self.sizes = sizes
