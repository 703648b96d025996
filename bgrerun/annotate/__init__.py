"""Annotated MCAP copies: the recording's records copied as they are, plus the analysis and
the evidence over time as ``/bgrerun/analysis`` and ``/bgrerun/evidence`` JSON channels
(:mod:`~bgrerun.annotate.annotation`). Above the library (:mod:`bgrerun.api`); below batch
and the CLI.
"""
