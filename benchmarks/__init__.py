"""Benchmarks of esiac_sym (issue 5): ``python -m benchmarks`` runs every section and rewrites BENCHMARKS.md.

Sections: 1 design pipeline, 2 scaling with the arm's size, 3 generated C,
4 closed-loop verification, 5 peak memory (collected from the others),
6 Monte Carlo verification, 7 the stiff loop and 8 the main job (issue 13), 9 the runtime on the host and on
a Cortex-M4F (issue 14), 10 robustness campaigns (issue 15), 11 a 7-joint arm from its URDF (issue 16), 12 tuning
over the prior on the Panda payload (issue 28). Timings live here, never in the test suite.
"""

__all__ = ["SECTIONS"]

#: Module of each section, in report order (section 5 is assembled from the others).
SECTIONS = {1: "pipeline", 2: "scaling", 3: "ccode", 4: "closed_loop", 6: "montecarlo", 7: "stiff_loop", 8: "main_job",
            9: "runtime", 10: "campaign", 11: "urdf", 12: "payload_tuning"}
