"""Control allocation, Sections 2.2, 3.3 and 3.5: turn the n+2 virtual inputs ν into n·M inputs u."""

from workbench.allocation.api import AllocationOutcome, AllocationSolver, AllocationStatus, allocate
from workbench.allocation.dual import DualAllocation, DualOptions, FullStepTest, Loop, dual_allocation, warm_size
from workbench.allocation.pseudo_inverse import pseudo_inverse, pseudo_inverse_symbolic
from workbench.allocation.saturated import AllocationResult, SaturatedAllocator

__all__ = ["pseudo_inverse", "pseudo_inverse_symbolic", "SaturatedAllocator", "AllocationResult",
           "allocate", "AllocationOutcome", "AllocationSolver", "AllocationStatus",
           "dual_allocation", "DualAllocation", "DualOptions", "FullStepTest", "Loop", "warm_size"]
