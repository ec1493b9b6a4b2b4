"""Domain errors. Every error names the file (or catalog entry) and the problem; the CLI maps them to exit 2."""

from __future__ import annotations


class NestcraftError(Exception):
    """Base class: a problem with the user's input or a request that cannot be met.

    Parameters
    ----------
    problem : what is wrong, in one line.
    source : the file, catalog entry or structure the problem belongs to (optional).
    """

    def __init__(self, problem: str, source: str | None = None):
        self.problem = problem
        self.source = source
        super().__init__(f"{source}: {problem}" if source else problem)


class InputError(NestcraftError):
    """A missing, unreadable, empty or invalid input file."""


class MeshError(NestcraftError):
    """A mesh that is open, non-manifold, degenerate or otherwise unusable for the step."""


class CatalogError(NestcraftError):
    """A catalog entry with a missing, unknown or badly-typed field."""


class BudgetError(NestcraftError):
    """A face budget or size that cannot be met; the message says what was reached.

    outer_cut : the cut of a level's outer surface itself missed the limits (no change to its cavities helps)
    """

    def __init__(self, problem: str, source: str | None = None, *, outer_cut: bool = False):
        super().__init__(problem, source)
        self.outer_cut = outer_cut


class NestingError(NestcraftError):
    """Structures that intersect, or an inner part outside its parent."""


class UnfoldError(NestcraftError):
    """An unfolding or layout that cannot be produced as asked."""


class ResourceError(NestcraftError):
    """An input that would need more memory than the machine gives nestcraft (refused before allocating)."""


class Stopped(Exception):  # noqa: N818 - control flow, not an error of the input
    """A computation ended by its caller's `stop` callback: its result is no longer wanted (a plane search
    dropped the plane). Not a NestcraftError: it says nothing about the input."""
