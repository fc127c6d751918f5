"""The one error type a user mistake raises; the CLI prints it as one line and exits 2."""


class TreegenError(Exception):
    """A user-facing error: bad input, a missing file, an invalid setting."""
