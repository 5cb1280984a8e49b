"""Stage 5, the report: a verification rendered for an engineer, ``reports/<name>/``.

Takes a :class:`~esiac_sym.verify.verification.VerificationResult`; returns text
(tables, ``report.md``), JSON records and PNG figures, and writes them as one
folder, atomically.

Modules
-------
tables
    the summary table and the "paper claims vs. measured" table; the number formats.
describe
    the words for the design at hand: its control law and switching term, each
    scenario's integrator and why, the units of the axes.
record
    ``report.json`` (deterministic) and ``timing.json``.
figures
    the PNG figures of each scenario.
markdown
    ``report.md``.
write
    :func:`~esiac_sym.report.write.write_report`: the whole folder.
pil
    the processor-in-the-loop report (``reports/pil/<name>/report.md``).
campaign
    a robustness campaign's report (``reports/<name>/campaign_<campaign>/``): bands, histograms,
    pass rate, worst samples, sensitivity.

May import: :mod:`esiac_sym.errors`, :mod:`esiac_sym.version`, :mod:`esiac_sym.artifacts`
and the model, design (``synthesis``) and verify stages (it reads their data); nothing imports it but
the top-level runner.
"""
