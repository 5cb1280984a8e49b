"""Stage 3, code generation: self-contained, embeddable C for a design, and its build.

Takes a :class:`~esiac_sym.synthesis.pipeline.DesignResult`; returns the files of
``generated/<name>/`` as a mapping name -> text (C sources and header, build
files, example program, ``manifest.json``, ``README.md``), byte-identical run
to run; :mod:`~esiac_sym.codegen.build` compiles and loads them.

Modules
-------
generate
    :func:`~esiac_sym.codegen.generate.generate`: CasADi code generation, renamed and prefixed symbols, float builds.
trig
    trigonometric rewriting before generation (shared sin/cos of angle sums).
c_literals
    the one C literal of a number (one rule for infinity and NaN).
render
    the one renderer of the template files in ``templates/`` (C, headers, Make, CMake, XML, the README) and
    the table of which template makes which file.
c_rewrite
    rewrites of CasADi's C text (helpers made static, unused parameters, float literals, sin/cos pairs).
folder_files
    the other files of the folder: header, build files, example, manifest, README.
build
    the one compiler: finding it, its flags, compiling the generated C (argument lists, no shell) and loading it.
compile_cache
    CasADi functions and C sources compiled once into shared libraries of a compile cache keyed by the
    source (the closed loops, SIL, the sampled runtime, MuJoCo).
runtime
    the embedded runtime ``<name>_esiac.c``: the whole adaptive loop per sample in one context, and its
    semantics in Python (``PyRuntime``).
fmu
    the runtime as an FMI 2.0 co-simulation FMU (``--fmu``).

May import: :mod:`esiac_sym.errors`, :mod:`esiac_sym.version`, :mod:`esiac_sym.numbers`,
:mod:`esiac_sym.artifacts`, the model and design (``synthesis``) stages; never verify or report.
"""
