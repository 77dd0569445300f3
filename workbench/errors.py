"""Errors raised for bad user input.

Every error a user can cause by a scenario, a ``--set`` override, a data file or a CLI option is an
:class:`InputError`.  The CLI turns it into a one-line message and exit code 2, with no traceback.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input.

    Parameters
    ----------
    key : str
        The offending key, column, option or value, as the user wrote it.
    message : str
        What is wrong with it, in one line.
    """

    def __init__(self, key: str, message: str):
        self.key = key
        self.message = message
        super().__init__(f"{_one_line(str(key))}: {_one_line(str(message))}")


def _one_line(text: str) -> str:
    """``text`` with control characters escaped, so that the error prints on one line."""
    return text if text.isprintable() else repr(text)[1:-1]
