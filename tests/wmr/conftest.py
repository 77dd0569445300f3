# The engine's reset path calls ca.round, which CasADi 3.8 lacks; workbench.systems.wmr_swarm
# installs the shim until the engine is fixed (see that module).  Import it for every test here.
import workbench.systems.wmr_swarm  # noqa: F401
