"""The one exception type for bad input: the CLI prints its message on one line and exits 2."""


class EvofeatError(Exception):
    """Input a user can fix (bad value, missing run directory, ...); the message says what to do."""
