"""Design problems and control laws.

``synth.solvers`` solves the design problems, ``synth.laws`` holds one
module per law family, ``synth.references`` the r(t) generators,
``synth.law.Law`` the value handed to codegen and ``synth.options`` the
one option schema. ``FAMILIES`` maps the ``[law] family`` key of a design
file to its module; each module has ``OPTIONS``, ``design(plant, *,
rate_hz, **options)`` and ``law(design)``.
"""

from __future__ import annotations

import importlib

from synth.errors import DesignError

#: family name -> module path (imported lazily so one broken family does not hide the others)
FAMILIES = {
    "blf": "synth.laws.blf",  # seed 003 eqs. (11)-(13)
    "pid": "synth.laws.pid",  # seed 003 Sec. IV baseline
    "pd_feedforward": "synth.laws.pd_feedforward",
    "hinf_block": "synth.laws.hinf_block",  # seed 000 eqs. (7)-(18)
    "hinf_continuous": "synth.laws.hinf_continuous",  # seed 000 Sec. 6 comparison (stand-in law)
    "hinf_pd_gravity": "synth.laws.hinf_pd_gravity",  # seed 000 Sec. 6 cited comparison (Chavez-Guzman 2015 form)
    "preview": "synth.laws.preview",  # seed 001 eqs. (7)-(9)
    "lmi_output_feedback": "synth.laws.lmi_output_feedback",  # seed 001 eqs. (10)-(29)
}


def family(name: str):
    """The module of a law family.

    Raises
    ------
    ValueError
        If the family is unknown (lists the known ones).
    """
    if name not in FAMILIES:
        raise ValueError(f"unknown law family {name!r}; known: {', '.join(sorted(FAMILIES))}")
    return importlib.import_module(FAMILIES[name])


__all__ = ["FAMILIES", "DesignError", "family"]
