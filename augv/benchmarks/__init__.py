"""Benchmarks behind ``augv bench TARGET``.

Every module here defines ``TARGET`` (a name such as ``"planner"`` or ``"decode"``) and
``run(quick: bool) -> list[dict]``: rows of measured figures, each with at least ``name``; several
modules may contribute rows to one target. Figures are medians and ratios against peers measured
in the same run; nothing here is asserted by a test.
"""
