"""The host side of a training run, by job: ``folder`` is the run folder's files (read and written here alone).

``spgjax.runner`` (argv to files) builds on these; ``policy``, ``transfer``, ``evaluate`` and the experiment
scripts read run folders through ``folder`` and never import the loop.
"""
