"""One description of the controller step, run in float64 or as a bit-accurate integer model,
and emitted as C: ``program`` (the statements and their checks), ``emit_python``, ``emit_c``,
``tables`` (the periodic lookup tables of sin, cos and 1/det M̂)."""
