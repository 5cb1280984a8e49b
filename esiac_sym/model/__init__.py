"""Stage 1, the model: the user's control-affine system ``xdot = f(x) + g(x) u, y = h(x)``.

Takes CasADi SX expressions, a domain box and names; returns a validated,
frozen :class:`~esiac_sym.model.system.System` (optionally with its
:class:`~esiac_sym.model.system.MechanicalForm`). Nothing here knows what is
done with a model.

Modules
-------
system
    ``System``, ``MechanicalForm``: shapes, symbols, domain and names checked once, early.
expressions
    checks of expressions and names shared with the design stage (SX conversion,
    stray symbols, non-finite constants, C identifiers).
parameters
    ``Parameters``: physical parameters of a mechanical model declared uncertain with
    their prior ranges, the model affine in them and its exact regressor.
payload
    ``Payload``: a rigid load fixed to a robot's link (known mass, or a mass range).

May import: :mod:`esiac_sym.errors` only.
"""
