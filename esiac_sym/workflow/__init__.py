"""The stages in order, as the command line runs them.

Takes a model file (or a design) and the command line's choices; returns what each stage returned
(:class:`~esiac_sym.workflow.stages.RunResult`) after writing the output folders.

stages
    :func:`~esiac_sym.workflow.stages.run_model_file` (design, generate, verify, report, write the
    folders atomically: the command line's one call), ``es.verify_design``, ``--check`` and ``--pil``.
campaigns
    :func:`~esiac_sym.workflow.campaigns.run_campaigns`: a model file's robustness campaigns, run on an
    engine and written with their report (``--campaign``).

May import every stage and :mod:`esiac_sym.modelfile`; nothing of the package imports it but the command line
(``cli/``) and the package root's public API.
"""

__all__: list = []
