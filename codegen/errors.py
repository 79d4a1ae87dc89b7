"""Errors raised by the code generator."""

__all__ = ["CodegenError", "BudgetError"]


class CodegenError(RuntimeError):
    """A generated build failed, or failed one of its gates.

    Raised when a compiler or linker exits with an error (the message
    carries the command and its output), when the linked target ELF
    contains double-precision or heap symbols, or when the footprint does
    not fit the target. Invalid *inputs* (prefix, law fields) raise
    ``ValueError`` instead.
    """


class BudgetError(CodegenError):
    """A budget was missed, or the image cannot be analysed (recursion,
    indirect call, dynamic stack)."""
