"""Verification, robustness campaigns: many samples of one scenario's learning run.

spec
    ``Campaign``: what a campaign varies (plant parameters, Delta, x0, noise) and each sample's values.
distributions
    the distributions a campaign draws from (uniform, normal, truncated normal, choice, grid).
sample
    the campaign's runner, built once per worker: one scenario's learning run per sample, its record.
engines
    a campaign's chunks on local processes or a Dask cluster, stored as they arrive, resumable.
statistics
    what the records say: pass rate and its Wilson interval, bands, Spearman sensitivities, worst samples.

Takes a design, a scenario and a ``Campaign``; returns records (plain dicts, one per sample, streamed to
``results.jsonl``) and their statistics. The report stage renders them (:mod:`esiac_sym.report.campaign`);
:mod:`esiac_sym.workflow.campaigns` runs a model file's campaigns. May import the simulation core and
the targets folder.
"""

__all__: list = []
