"""Compiled code, a leaf room: every room may use it, it imports none of them but :mod:`workbench.errors`.

- :mod:`.compile` -- the JIT: C code of a CasADi Function compiled once with the machine's C
  compiler and cached on disk (``jit``, ``cached_jit``, ``build_library``), and ``FastCall``;
- :mod:`.lanes` -- the lane vectoriser: batch kernels in which each scalar operation of a step acts
  on W members at once, from C templates in ``templates/*.c``.

When the engine compiles (``Compile.AUTO``) is a setting's policy, not this room's:
:mod:`workbench.simulation.jit_policy`.
"""
