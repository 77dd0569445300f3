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
        super().__init__(f"{one_line(key)}: {one_line(message)}")


def one_line(text: str) -> str:
    """``text`` with every character that is not printable escaped (``\\n``, ``\\x1e``,
    ``\\u2028`` ...): an error that echoes a user's value stays one line, whatever the value held
    (``str.splitlines`` also breaks at the separators \\x1c-\\x1e, \\x85, \\u2028, \\u2029)."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in str(text))
