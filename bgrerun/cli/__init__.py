"""The top layer: the ``bgrerun`` command line (:mod:`~bgrerun.cli.main`, one module per
sub-command under :mod:`~bgrerun.cli.commands`) and the Rerun viewer's importer plugin
(:mod:`~bgrerun.cli.importer`, ``rerun-importer-bgrerun``). Only this layer speaks in flags
and exit codes; nothing imports it.
"""
