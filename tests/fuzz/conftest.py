"""Fuzzing the readers of user input with hypothesis.

Each reader must either accept its input or raise :class:`~workbench.errors.InputError`; any other
exception is a crash.  The default suite runs a short fuzz (``EXAMPLES`` per reader); set
``WORKBENCH_FUZZ_LONG=1`` for the long run of 10 000 examples per reader:

    WORKBENCH_FUZZ_LONG=1 python -m pytest tests/fuzz -q
"""

import os

from hypothesis import HealthCheck, settings

LONG = os.environ.get("WORKBENCH_FUZZ_LONG", "") not in ("", "0")
EXAMPLES = 10_000 if LONG else 60

FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=not LONG, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.filter_too_much])
