"""Exceptions raised for problems a user can fix (bad input, missing files)."""


class NPFieldError(Exception):
    """Base class of every error the library raises on purpose."""


class InputError(NPFieldError, ValueError):
    """A value handed in by the user is malformed, out of range or inconsistent.

    The message names the offending item (a joint, a file, a row) so that the CLI can print it
    as a one-line diagnostic.
    """
